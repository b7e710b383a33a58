"""What a stream simulation is given and what it gives, whichever simulator runs it.

:func:`stream_coins` is the stimulus (seeded per-cycle input-valid and output-ready coins),
:func:`flatten_payload` / :func:`payload_to_python` convert payloads to and from raw bits, and
:class:`StreamRun` / :class:`CycleRecord` are the result.  The Amaranth testbench
(:func:`robocordic.sim.testbench.run_stream`) and the Verilator harness (:func:`robocordic.sim.verilator.run_verilator`)
both build on these, so the two simulators see the same cycles and report the same way.
"""

from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from amaranth.hdl import Shape, Value
from amaranth.lib import data

__all__ = ["CycleRecord", "StreamRun", "payload_to_python", "flatten_payload", "payload_shape",
           "raw_payload", "stream_coins", "design_timing"]


@dataclass(frozen=True)
class CycleRecord:
    """What the testbench drove and saw in one clock cycle (sampled just before the active edge).

    ``in_payload`` is the raw integer bit pattern driven on the input payload (``None`` when the
    stream carries no payload); ``out_payload`` the raw bit pattern seen on the output payload.
    """

    cycle: int
    in_valid: int
    in_payload: int
    in_ready: int
    out_valid: int
    out_ready: int
    out_payload: int


@dataclass
class StreamRun:
    """The result of :func:`robocordic.sim.testbench.run_stream`.

    Attributes
    ----------
    outputs : list of dict
        Output payloads in arrival order, each a dict of Python ints (signed where the field is
        signed; nested layouts give nested dicts; enums give their integer value).  A payload
        that is a plain shape (not a layout) gives ``{"payload": int}``.
    in_cycles, out_cycles : list of int
        Cycle number of each input and each output handshake.
    cycles : int
        Cycles simulated.
    seconds : float
        Wall-clock time of the simulation.
    trace : list of CycleRecord
        Per-cycle record (only with ``record=True``).
    """

    outputs: list
    in_cycles: list
    out_cycles: list
    cycles: int
    seconds: float
    trace: list = field(default_factory=list)

    @property
    def cycles_per_s(self):
        return self.cycles / self.seconds if self.seconds > 0 else float("inf")

    @property
    def latencies(self):
        """Input-to-output handshake distance in cycles, sample by sample (in order)."""
        return [o - i for i, o in zip(self.in_cycles, self.out_cycles)]

    def column(self, name):
        """One output field as a numpy int64 array (``name`` may be dotted for nested fields)."""
        values = []
        for out in self.outputs:
            value = out
            for part in name.split("."):
                value = value[part]
            values.append(value)
        return np.asarray(values, dtype=np.int64)


def payload_to_python(value):
    """Convert what ``ctx.get`` returns for a payload into plain Python (dicts of ints)."""
    if isinstance(value, data.Const):
        layout = value.shape()
        if isinstance(layout, data.ArrayLayout):
            return [payload_to_python(value[i]) for i in range(layout.length)]
        return {name: payload_to_python(value[name]) for name, _ in layout}
    if isinstance(value, Enum):
        return value.value
    return int(value)


def flatten_payload(shape, value):
    """The raw bit pattern (a non-negative int) of a payload for a layout or a plain shape."""
    if isinstance(shape, data.Layout):
        if isinstance(value, int):
            return value & ((1 << shape.size) - 1)
        return shape.const(value).as_bits()
    width = Shape.cast(shape).width
    return int(value.value if isinstance(value, Enum) else value) & ((1 << width) - 1)


def stream_coins(n_in, n_out, in_valid_prob=1.0, out_ready_prob=1.0, seed=0, max_cycles=None,
                 latency=0, period=1):
    """The per-cycle input-valid and output-ready coins of :func:`robocordic.sim.testbench.run_stream`.

    The stimulus is a pure function of these arguments, so another simulator (Verilator, see
    :mod:`robocordic.sim.verilator`) driven with the same coins sees exactly the same cycles.  Returns
    ``(valid_coin, ready_coin, max_cycles)``: two boolean arrays of ``max_cycles`` entries.  The
    default ``max_cycles`` is ``10,000 + 8 s (n_in period + n_out + latency + 64)`` with the slack
    ``s = 1 / min(in_valid_prob, out_ready_prob)``: generous for a design that accepts a sample
    every ``period`` cycles and answers ``latency`` cycles later (both in clock cycles; see
    :func:`design_timing`).
    """
    latency, period = int(latency), int(period)
    if latency < 0 or period < 1:
        raise ValueError(f"latency must be >= 0 and period >= 1 cycles, not {latency!r}, {period!r}")
    if not 0 < in_valid_prob <= 1:
        raise ValueError(f"in_valid_prob must be in (0, 1], not {in_valid_prob!r}")
    if not 0 < out_ready_prob <= 1:
        raise ValueError(f"out_ready_prob must be in (0, 1], not {out_ready_prob!r}")
    if max_cycles is None:
        slack = 1.0 / min(in_valid_prob, out_ready_prob)
        max_cycles = int(10_000 + 8 * slack * (n_in * period + n_out + latency + 64))
    rng = np.random.default_rng(seed)
    valid_coin = rng.random(max_cycles) < in_valid_prob
    ready_coin = rng.random(max_cycles) < out_ready_prob
    return valid_coin, ready_coin, max_cycles


def design_timing(dut, latency=None, period=None):
    """``(latency, period)`` in clock cycles for the cycle budget of :func:`stream_coins`: the given
    values, else the design's own ``latency`` / ``period`` attributes (:class:`robocordic.hdl.cordic.CordicPE`,
    :class:`robocordic.hdl.pipeline.IKPipeline`), else 0 and 1."""
    if latency is None:
        latency = getattr(dut, "latency", 0)
    if period is None:
        period = getattr(dut, "period", 1)
    return int(latency), int(period)


def payload_shape(port):
    """The shape of a stream port's payload (a layout for a ``lib.data`` view); None without one."""
    payload = getattr(port, "payload", None)
    if payload is None:
        return None
    if isinstance(payload, data.View):
        return payload.shape()
    return Value.cast(payload).shape()


def raw_payload(value, port):
    """Raw bit pattern of a sampled payload value."""
    if isinstance(value, data.Const):
        return value.as_bits()
    if isinstance(value, Enum):
        return int(value.value) & ((1 << Value.cast(port.payload).shape().width) - 1)
    width = Value.cast(port.payload).shape().width
    return int(value) & ((1 << width) - 1)
