"""sim.waveforms: grouped traces, VCD and GTKWave files, on a tiny stream component (``add_one``)."""

import re

import pytest
from amaranth.sim import Simulator

from robocordic.sim.waveforms import gtkw_signed_decimal, stream_traces, write_waveforms


def test_stream_traces_groups(inspected_add_one):
    dut = inspected_add_one
    traces = stream_traces(dut)
    assert list(traces) == ["i", "o", "flag", "count"]
    assert [s.name for s in traces["i"]] == ["i__valid", "i__ready", "i__payload"]
    assert [s.name for s in traces["flag"]] == ["flag__valid", "flag__payload"]
    assert stream_traces(dut, names=["o"]).keys() == {"o"}
    with pytest.raises(ValueError, match="no port 'x'"):
        stream_traces(dut, names=["x"])


def test_waveform_written_with_groups(tmp_path, add_one):
    dut = add_one()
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


def test_waveform_none_is_noop(add_one):
    sim = Simulator(add_one())
    sim.add_clock(1e-6)
    with write_waveforms(sim, None):
        sim.run_until(3e-6)
    with pytest.raises(ValueError, match="needs a VCD"):
        with write_waveforms(sim, None, gtkw="x.gtkw"):
            pass
