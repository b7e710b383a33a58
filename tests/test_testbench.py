"""The stream driver against small reference components whose behaviour is known by construction."""

import pytest
from amaranth.hdl import Module, Signal, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from robocordic.sim.testbench import flatten_payload, run_stream, simulate_stream

PAIR = data.StructLayout({"a": signed(8), "b": 4})


class RegisteredAdder(wiring.Component):
    """Output ``a + b`` one cycle after the input, with a one-entry skid-free register stage."""

    i: In(stream.Signature(PAIR))
    o: Out(stream.Signature(data.StructLayout({"sum": signed(10)})))

    def elaborate(self, platform):
        m = Module()
        m.d.comb += self.i.ready.eq(~self.o.valid | self.o.ready)
        with m.If(self.i.ready):
            m.d.sync += [
                self.o.valid.eq(self.i.valid),
                self.o.payload.sum.eq(self.i.payload.a + self.i.payload.b),
            ]
        return m


def _inputs(n):
    return [{"a": (k * 37) % 256 - 128, "b": k % 16} for k in range(n)]


@pytest.mark.parametrize("valid_prob,ready_prob", [(1.0, 1.0), (0.5, 0.7), (0.9, 0.2)])
def test_every_sample_arrives_once_in_order(valid_prob, ready_prob):
    inputs = _inputs(60)
    run = run_stream(RegisteredAdder(), inputs, in_valid_prob=valid_prob,
                     out_ready_prob=ready_prob, seed=3)
    assert [o["sum"] for o in run.outputs] == [x["a"] + x["b"] for x in inputs]
    assert all(lat >= 1 for lat in run.latencies)


def test_full_rate_latency_and_throughput():
    run = run_stream(RegisteredAdder(), _inputs(20))
    assert run.latencies == [1] * 20
    assert run.in_cycles == list(range(20))


def test_record_keeps_raw_bits():
    inputs = _inputs(5)
    run = run_stream(RegisteredAdder(), inputs, record=True)
    driven = [r.in_payload for r in run.trace if r.in_valid and r.in_ready]
    assert driven == [flatten_payload(PAIR, x) for x in inputs]
    # raw bits: a in bits 0..7 (two's complement), b in bits 8..11
    assert driven[1] == (inputs[1]["a"] & 0xFF) | (inputs[1]["b"] << 8)


def test_vcd_is_written(tmp_path):
    vcd, gtkw = tmp_path / "t.vcd", tmp_path / "t.gtkw"
    run_stream(RegisteredAdder(), _inputs(4), vcd=vcd, gtkw=gtkw)
    assert vcd.stat().st_size > 0 and "payload" in vcd.read_text()
    assert gtkw.exists()


def test_lost_output_times_out():
    class Sink(wiring.Component):
        i: In(stream.Signature(PAIR))
        o: Out(stream.Signature(PAIR))

        def elaborate(self, platform):
            m = Module()
            m.d.comb += self.i.ready.eq(1)   # swallows everything, never outputs
            count = Signal(4)
            m.d.sync += count.eq(count + 1)
            return m

    with pytest.raises(RuntimeError, match="0/3 outputs"):
        run_stream(Sink(), _inputs(3), max_cycles=50)


def test_bad_probability_rejected():
    with pytest.raises(ValueError, match="out_ready_prob"):
        run_stream(None, _inputs(1), out_ready_prob=0)


def test_simulate_stream_amaranth_is_run_stream():
    inputs = _inputs(30)
    a = simulate_stream(RegisteredAdder(), inputs, simulator="amaranth", in_valid_prob=0.6,
                        out_ready_prob=0.5, seed=4)
    b = run_stream(RegisteredAdder(), inputs, in_valid_prob=0.6, out_ready_prob=0.5, seed=4)
    assert a.outputs == b.outputs and a.in_cycles == b.in_cycles and a.out_cycles == b.out_cycles
    assert [o["sum"] for o in a.outputs] == [x["a"] + x["b"] for x in inputs]


@pytest.mark.parametrize("kwargs, message", [
    ({"simulator": "iverilog"}, "simulator must be one of amaranth, verilator, not 'iverilog'"),
    ({"simulator": "verilator", "vcd": "x.vcd"}, "vcd: the Verilator route writes no waveform"),
    ({"simulator": "verilator", "traces": {}}, "traces: the Verilator route"),
])
def test_simulate_stream_rejects_what_its_simulator_cannot_do(kwargs, message):
    # (refused before the design is looked at or Verilator looked for: the same error with or
    # without it installed)
    with pytest.raises(ValueError, match=message):
        simulate_stream(object(), _inputs(2), **kwargs)
