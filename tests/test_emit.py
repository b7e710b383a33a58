"""gen.emit: port lists, Verilog/RTLIL text and files, grouped waveforms, on a tiny stream component."""

import re

import pytest
from amaranth.hdl import Fragment, Module, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out
from amaranth.sim import Simulator

from robocordic.gen.emit import (emit_rtlil, emit_verilog, gtkw_signed_decimal, module_names, ports_of,
                      stream_traces, write_waveforms)

PAYLOAD = data.StructLayout({"a": signed(8), "b": signed(8)})


class AddOne(wiring.Component):
    """A one-stage stream pipeline: o.a = i.a + 1, o.b = i.b, with back-pressure; the ``flag`` output
    stream is ``always_ready`` (its ``ready`` is a Const member that :func:`ports_of` must skip)."""

    def __init__(self):
        super().__init__({
            "i": In(stream.Signature(PAYLOAD)),
            "o": Out(stream.Signature(PAYLOAD)),
            "flag": Out(stream.Signature(1, always_ready=True)),
            "count": Out(8),
        })

    def elaborate(self, platform):
        m = Module()
        with m.If(self.o.ready | ~self.o.valid):
            m.d.sync += [self.o.valid.eq(self.i.valid),
                         self.o.payload.a.eq(self.i.payload.a + 1),
                         self.o.payload.b.eq(self.i.payload.b)]
            with m.If(self.i.valid):
                m.d.sync += self.count.eq(self.count + 1)
        m.d.comb += [self.i.ready.eq(self.o.ready | ~self.o.valid),
                     self.flag.valid.eq(self.o.valid),
                     self.flag.payload.eq(self.o.payload.a[0])]
        return m


def inspected():
    """An AddOne that is only inspected, elaborated once so Amaranth does not warn it went unused."""
    dut = AddOne()
    Fragment.get(dut, None)
    return dut


def test_ports_skip_const_members():
    dut = inspected()
    ports = ports_of(dut)
    names = [p.name for p in ports]
    # i: payload, valid, ready; o: same; flag: payload, valid (its ready is Const 1); count.
    assert sorted(names) == sorted(["i__payload", "i__valid", "i__ready", "o__payload", "o__valid",
                                    "o__ready", "flag__payload", "flag__valid", "count"])
    with pytest.raises(TypeError, match="no wiring.Signature"):
        ports_of(object())


def test_verilog_module_and_ports(tmp_path):
    path = tmp_path / "sub" / "dir" / "addone.v"
    text = emit_verilog(AddOne(), name="addone", path=path)
    assert path.read_text() == text
    assert module_names(text) == ["addone"]
    header = text[text.index("module addone"):text.index(");")]
    for port in ("i__valid", "i__ready", "i__payload", "o__payload", "flag__valid", "count", "clk", "rst"):
        assert re.search(rf"\b{port}\b", header), port
    assert "flag__ready" not in header
    assert "endmodule" in text


def test_rtlil(tmp_path):
    text = emit_rtlil(AddOne(), name="addone", path=tmp_path / "a.il")
    assert (tmp_path / "a.il").read_text() == text
    assert "addone" in module_names(text)
    assert "wire width 16 input" in text.replace("  ", " ") or "input" in text


def test_bad_module_name_and_directory_path(tmp_path):
    with pytest.raises(ValueError, match="Verilog identifier"):
        emit_verilog(object(), name="1bad")  # the name is checked before elaboration
    with pytest.raises(ValueError, match="is a directory"):
        emit_verilog(AddOne(), name="ok", path=tmp_path)


def test_stream_traces_groups():
    dut = inspected()
    traces = stream_traces(dut)
    assert list(traces) == ["i", "o", "flag", "count"]
    assert [s.name for s in traces["i"]] == ["i__valid", "i__ready", "i__payload"]
    assert [s.name for s in traces["flag"]] == ["flag__valid", "flag__payload"]
    assert stream_traces(dut, names=["o"]).keys() == {"o"}
    with pytest.raises(ValueError, match="no port 'x'"):
        stream_traces(dut, names=["x"])


def test_waveform_written_with_groups(tmp_path):
    dut = AddOne()
    sim = Simulator(dut)
    sim.add_clock(1e-6)
    seen = []

    async def bench(ctx):
        ctx.set(dut.o.ready, 1)
        for k in range(5):
            ctx.set(dut.i.valid, 1)
            ctx.set(dut.i.payload, {"a": k, "b": -k})
            await ctx.tick()
            if ctx.get(dut.o.valid):
                seen.append(ctx.get(dut.o.payload).a)
        ctx.set(dut.i.valid, 0)
        await ctx.tick()
        assert not ctx.get(dut.o.valid)

    sim.add_testbench(bench)
    vcd = tmp_path / "w" / "t.vcd"
    gtkw = tmp_path / "w" / "t.gtkw"
    with write_waveforms(sim, vcd, gtkw, traces=stream_traces(dut)):
        sim.run()
    assert seen == [1, 2, 3, 4, 5]
    vcd_text = vcd.read_text()
    assert "i__payload.a" in vcd_text and "o__valid" in vcd_text
    gtkw_text = gtkw.read_text()
    # One group per port, holding that port's signals (GTKWave group markers are '-name' comment lines).
    for group in ("i", "o", "flag", "count"):
        assert re.search(rf"^-{group}$", gtkw_text, flags=re.MULTILINE), group
    assert "o__payload.a" in gtkw_text.replace("\\", "")
    assert str(vcd) in gtkw_text
    # Signed payload fields (a, b of i and o) are switched to signed decimal; 1-bit flags untouched.
    assert gtkw_signed_decimal(gtkw, dut) == 4
    lines = gtkw.read_text().splitlines()
    for k, line in enumerate(lines):
        name = line.replace("\\", "")
        if name.endswith(("payload.a[7:0]", "payload.b[7:0]")):
            assert lines[k - 1] == "@424" and lines[k + 1] == "@22", name
        if name.endswith(("valid", "ready", "flag__payload")):
            assert lines[k - 1] != "@424", name


def test_waveform_none_is_noop():
    sim = Simulator(AddOne())
    sim.add_clock(1e-6)
    with write_waveforms(sim, None):
        sim.run_until(3e-6)
    with pytest.raises(ValueError, match="needs a VCD"):
        with write_waveforms(sim, None, gtkw="x.gtkw"):
            pass
