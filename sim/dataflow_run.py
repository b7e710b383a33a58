"""Running a :class:`robocordic.hdl.dataflow.DataflowCore` in simulation: codes in, codes out."""

import numpy as np

from robocordic.hdl.dataflow import DataflowCore
from robocordic.hdl.dataflow_dynamics import DataflowDynamics
from robocordic.sim.testbench import simulate_stream

__all__ = ["run_core", "run_dynamics"]


def _outputs(plan, run):
    out = np.array([[o[nm] for nm in plan.output_names] for o in run.outputs],
                   dtype=np.int64).reshape(len(run.outputs), len(plan.output_names))
    return out, np.array([bool(o["overflow"]) for o in run.outputs])


def run_dynamics(plan, robot, states, *, simulator="amaranth", in_valid_prob=1.0, out_ready_prob=1.0, seed=0,
                 **kwargs):
    """State codes ``{name: (N,) int}`` through :class:`DataflowDynamics`: ``(outputs, overflow, run)``."""
    dut = DataflowDynamics(plan, robot)
    N = len(next(iter(states.values())))
    inputs = [{nm: int(v[k]) for nm, v in states.items()} for k in range(N)]
    run = simulate_stream(dut, inputs, simulator=simulator, in_valid_prob=in_valid_prob,
                          out_ready_prob=out_ready_prob, seed=seed, latency=dut.latency,
                          period=dut.initiation_interval, **kwargs)
    return (*_outputs(plan, run), run)


def run_core(plan, codes, *, simulator="amaranth", in_valid_prob=1.0, out_ready_prob=1.0, seed=0, **kwargs):
    """Input codes ``(N, n_inputs)`` through the core: ``(outputs (N, n_outputs), overflow (N,), run)``
    (``run``: the :class:`robocordic.sim.stream_run.StreamRun`, with the handshake cycles)."""
    dut = DataflowCore(plan)
    codes = np.atleast_2d(np.asarray(codes, dtype=np.int64))
    inputs = [{nm: int(v) for nm, v in zip(plan.input_names, row)} for row in codes]
    run = simulate_stream(dut, inputs, simulator=simulator, in_valid_prob=in_valid_prob,
                          out_ready_prob=out_ready_prob, seed=seed, latency=dut.latency,
                          period=dut.initiation_interval, **kwargs)
    return (*_outputs(plan, run), run)
