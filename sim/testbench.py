"""Testbench helpers: drive ``lib.stream`` components with many samples in one simulation.

The Python simulator's per-cycle overhead dominates small designs, so one simulation should carry many
samples.  :func:`run_stream` pushes a list of payloads into a component's input stream and collects its
output stream under a (seeded, reproducible) random valid/ready pattern (:func:`robocordic.sim.stream_run.stream_coins`),
optionally writing a VCD and a GTKWave save file, and records the per-cycle activity so that other
simulators (Verilator) can be driven with exactly the same stimulus and compared cycle for cycle.
:func:`simulate_stream` runs the same stimulus on the chosen simulator (Amaranth or Verilator).
"""

import time

from amaranth.hdl import Const
from amaranth.sim import Simulator

from robocordic.sim.stream_run import (CycleRecord, StreamRun, design_timing, flatten_payload,
                                       payload_shape, payload_to_python, raw_payload, stream_coins)
from robocordic.sim.verilator import run_verilator
from robocordic.sim.waveforms import write_waveforms

__all__ = ["StreamRun", "CycleRecord", "run_stream", "simulate_stream", "SIMULATORS", "stream_coins",
           "design_timing", "payload_to_python", "flatten_payload"]


def _set_payload(ctx, payload_signal, value):
    """Drive a payload from a dict (by field) or an int (raw)."""
    if isinstance(value, dict):
        for name, field_value in value.items():
            _set_payload(ctx, payload_signal[name], field_value)
    elif isinstance(value, (list, tuple)):
        for index, element in enumerate(value):
            _set_payload(ctx, payload_signal[index], element)
    else:
        ctx.set(payload_signal, value)


def run_stream(dut, inputs, *, in_stream="i", out_stream="o", n_outputs=None,
               in_valid_prob=1.0, out_ready_prob=1.0, seed=0, vcd=None, gtkw=None, traces=None,
               max_cycles=None, record=False, setup=None, clock_period=1e-8, latency=None, period=None):
    """Simulate ``dut`` with ``inputs`` fed to its input stream; collect its output stream.

    Parameters
    ----------
    dut : wiring.Component
        Has stream members ``in_stream`` (``In``) and ``out_stream`` (``Out``) with ``valid``,
        ``ready`` and ``payload``.
    inputs : list
        Payloads, each a dict of field values (Python ints; nested dicts for nested layouts) or an
        int for a plain payload shape.
    n_outputs : int, optional
        Outputs to wait for; default ``len(inputs)``.
    in_valid_prob, out_ready_prob : float
        Probability in (0, 1] that the source offers data / the sink accepts data in a cycle.  A
        source never withdraws a sample once offered (the stream rule).
    seed : int
        Seed of the valid/ready pattern.
    vcd, gtkw : str or Path, optional
        Write a waveform (and a GTKWave save file; directories created).  ``traces`` (signals, interfaces, or a dict of
        groups) defaults to both streams.
    max_cycles : int, optional
        Give up (``RuntimeError``) after this many cycles; default from :func:`stream_coins`, which
        accounts for the valid/ready probabilities and the design's latency and period.
    latency, period : int, optional
        Clock cycles from input to output and between accepted samples, for the default
        ``max_cycles``; default the design's ``latency`` / ``period`` attributes (0 and 1 when
        it has none).
    record : bool
        Keep a per-cycle :class:`CycleRecord` trace.
    setup : callable, optional
        ``setup(ctx)`` is called before the first cycle to set static inputs (``ctx.set`` of
        configuration ports).
    """
    n_in = len(inputs)
    n_out = n_in if n_outputs is None else n_outputs
    valid_coin, ready_coin, max_cycles = stream_coins(n_in, n_out, in_valid_prob, out_ready_prob,
                                                      seed, max_cycles, *design_timing(dut, latency, period))
    i_port = getattr(dut, in_stream)
    o_port = getattr(dut, out_stream)
    # an always_ready stream (no back-pressure) has a constant ``ready``: the sink takes every result
    o_free = isinstance(o_port.ready, Const)
    if o_free and out_ready_prob != 1.0:
        raise ValueError(f"run_stream: {out_stream} has no back-pressure (always_ready), so "
                         f"out_ready_prob must be 1, not {out_ready_prob!r}")
    result = StreamRun(outputs=[], in_cycles=[], out_cycles=[], cycles=0, seconds=0.0)
    testbench = _stream_testbench(result, inputs, n_out, i_port, o_port, o_free, valid_coin, ready_coin,
                                  max_cycles, record, setup)
    sim = Simulator(dut)
    sim.add_clock(clock_period)
    sim.add_testbench(testbench)
    start = time.perf_counter()
    if vcd is not None:
        if traces is None:
            traces = {in_stream: i_port, out_stream: o_port}
        with write_waveforms(sim, vcd, gtkw, traces):
            sim.run()
    else:
        sim.run()
    result.seconds = time.perf_counter() - start
    return result


def _stream_testbench(result, inputs, n_out, i_port, o_port, o_free, valid_coin, ready_coin,
                      max_cycles, record, setup):
    """The testbench coroutine of :func:`run_stream`: offers ``inputs`` by the valid coins, takes
    outputs by the ready coins, and fills ``result`` (outputs, handshake cycles, trace, cycles)."""
    n_in = len(inputs)
    has_in_payload = hasattr(i_port, "payload")
    i_shape = payload_shape(i_port)

    async def testbench(ctx):
        if setup is not None:
            setup(ctx)
        sent = 0
        offering = False
        cycle = 0
        while len(result.outputs) < n_out or sent < n_in:
            if cycle >= max_cycles:
                raise RuntimeError(
                    f"run_stream: gave up after {cycle} cycles with {sent}/{n_in} inputs accepted "
                    f"and {len(result.outputs)}/{n_out} outputs received")
            if not offering and sent < n_in and valid_coin[cycle]:
                offering = True
                if has_in_payload:
                    _set_payload(ctx, i_port.payload, inputs[sent])
            ctx.set(i_port.valid, int(offering))
            ready = 1 if o_free else int(ready_coin[cycle])
            if not o_free:
                ctx.set(o_port.ready, ready)
            _, _, in_ready, out_valid, out_payload = await ctx.tick().sample(
                i_port.ready, o_port.valid, o_port.payload)
            if record:
                raw_in = flatten_payload(i_shape, inputs[sent]) \
                    if (offering and has_in_payload) else 0
                result.trace.append(CycleRecord(cycle, int(offering), raw_in, int(in_ready),
                                                int(out_valid), ready, raw_payload(out_payload, o_port)))
            if offering and in_ready:
                result.in_cycles.append(cycle)
                sent += 1
                offering = False
            if out_valid and ready:
                result.outputs.append(payload_to_python(out_payload))
                result.out_cycles.append(cycle)
            cycle += 1
        ctx.set(i_port.valid, 0)
        result.cycles = cycle

    return testbench


#: The RTL simulators of :func:`simulate_stream`: Amaranth's Python simulator (waveforms, any
#: host) and Verilator on the emitted Verilog (Debian ``verilator``; much faster on big designs).
SIMULATORS = ("amaranth", "verilator")


def simulate_stream(dut, inputs, *, simulator="amaranth", vcd=None, gtkw=None, traces=None, setup=None,
                    **kwargs):
    """:func:`run_stream` on the chosen ``simulator``: the same stimulus (coins, payloads) and
    the same :class:`StreamRun`, whichever simulator runs it.

    Parameters
    ----------
    simulator : {"amaranth", "verilator"} or callable
        ``"verilator"`` (:func:`robocordic.sim.verilator.run_verilator`) writes no waveform: ``vcd``,
        ``gtkw``, ``traces`` and ``setup`` are refused with it.  A missing Verilator or C++
        compiler raises ``RuntimeError`` naming what to install.  A callable
        ``simulator(dut, inputs) -> StreamRun`` runs the design elsewhere (the stimulus
        parameters do not apply): :meth:`robocordic.gen.host.Host.simulator`, the design on a board.
    **kwargs
        The stream and stimulus parameters of :func:`run_stream` (``in_stream``, ``out_stream``,
        ``n_outputs``, ``in_valid_prob``, ``out_ready_prob``, ``seed``, ``max_cycles``,
        ``record``, ``latency``, ``period``).
    """
    if callable(simulator):           # another runner of the same design (the host link to a board)
        return simulator(dut, inputs)
    if simulator == "amaranth":
        return run_stream(dut, inputs, vcd=vcd, gtkw=gtkw, traces=traces, setup=setup, **kwargs)
    if simulator != "verilator":
        raise ValueError(f"simulator must be one of {', '.join(SIMULATORS)}, not {simulator!r}")
    for name, value in (("vcd", vcd), ("gtkw", gtkw), ("traces", traces), ("setup", setup)):
        if value is not None:
            raise ValueError(f"{name}: the Verilator route writes no waveform and takes no testbench "
                             f"setup; use simulator='amaranth' for {name}")
    kwargs.pop("clock_period", None)          # a VCD time scale: meaningless without a VCD
    return run_verilator(dut, inputs, **kwargs)   # (its build checks for Verilator and a C++ compiler)
