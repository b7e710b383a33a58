"""Run the RTL of the SIMD array (:class:`robocordic.hdl.simd.SimdArray`) and of the dynamics unit
(:class:`robocordic.hdl.simd_dynamics.SimdDynamics`) on integer codes, in the Amaranth simulator or Verilator.

Both go through :func:`robocordic.sim.rows.run_rows` and return ``(outputs, overflow, StreamRun)``
with ``outputs`` ``(N, lanes, n_outputs)`` int64 and ``overflow`` ``(N,)`` bool, directly comparable
with the bit-exact model :func:`robocordic.sim.bitexact.simd.run`.
"""

import numpy as np

from robocordic.hdl.simd import SimdArray
from robocordic.hdl.simd_dynamics import SimdDynamics
from robocordic.sim.rows import payload_rows, run_rows

__all__ = ["simulate", "simulate_dynamics"]


def _results(run, lanes):
    outs = np.array([[o["values"][j] for j in range(lanes)] for o in run.outputs], dtype=np.int64)
    ovf = np.array([bool(o["overflow"]) for o in run.outputs])
    return outs, ovf, run


def simulate(program, inputs, *, vcd=None, gtkw=None, traces=None, in_valid_prob=1.0, out_ready_prob=1.0,
             seed=0, simulator="amaranth"):
    """Run the RTL of ``program`` on integer ``inputs`` (N, lanes, n_inputs) in the Amaranth simulator
    (``simulator="verilator"``: Verilator on the emitted Verilog, no waveform).

    ``traces`` may be a function of the :class:`robocordic.hdl.simd.SimdArray` returning the waveform traces.
    Returns ``(outputs (N, lanes, n_outputs) int64, overflow (N,) bool, StreamRun)``; the run's
    ``out_cycles`` give the cycles per sample.
    """
    dut = SimdArray(program)
    inputs = np.asarray(inputs)
    payloads = payload_rows(inputs)
    if program.n_inputs == 0:
        payloads = [[[0] for _ in range(program.lanes)] for _ in range(inputs.shape[0])]
    # the cycle budget follows from the array's latency and period (sim.testbench.stream_coins)
    run = run_rows(dut, payloads, simulator=simulator, vcd=vcd, gtkw=gtkw, traces=traces,
                   in_valid_prob=in_valid_prob, out_ready_prob=out_ready_prob, seed=seed)
    return _results(run, program.lanes)


def simulate_dynamics(program, robot, codes, cordic_config=None, **kw):
    """RTL of :class:`robocordic.hdl.simd_dynamics.SimdDynamics` on state codes (N, lanes, 3 * slots) ->
    ``(outputs, overflow, StreamRun)``.

    ``kw``: :func:`robocordic.sim.testbench.simulate_stream`'s (``simulator="verilator"``: no waveform);
    ``traces`` may be a function of the component."""
    dut = SimdDynamics(program, robot, cordic_config)
    codes = np.asarray(codes)
    payloads = payload_rows(codes)
    # the front end adds its own latency (CORDIC, one joint per cycle) to the array's
    slack = 1.0 / min(kw.get("in_valid_prob", 1.0), kw.get("out_ready_prob", 1.0))
    kw.setdefault("max_cycles", int(10_000 + 2 * slack * (program.cycles + robot.n + 64) * (len(payloads) + 1)))
    run = run_rows(dut, payloads, **kw)
    return _results(run, program.lanes)
