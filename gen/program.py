"""Programs for the SIMD array (:mod:`robocordic.hdl.simd`), generated from the algorithm and the robot description.

Nothing here is written per robot: :func:`dynamics_program` walks Steps 1-11 of Lee & Chang's
Newton-Euler in base coordinates (:class:`robocordic.gen.newton_euler_program.NewtonEulerBuilder`, the same
recurrences as :data:`robocordic.sim.golden.dynamics.RECURRENCES`) for whatever links the :class:`robocordic.gen.robot.Robot`
has, and :func:`recurrence_program` solves one recurrence; :func:`robocordic.gen.program_scan.scan` turns every
recurrence into recursive doubling (``ceil(log2 L)`` network steps when the ``L`` elements fit the
``P`` lanes) or the p-fold parallel algorithm (PFP, when they do not).  The operations go through
:class:`robocordic.gen.program_builder.ProgramBuilder` (schedule, formats, register allocation, emission).

Element layout
--------------
A recurrence of ``n`` elements on ``P`` lanes uses ``s = ceil(n / P)`` *slots* per lane and
``L = ceil(n / s)`` lanes; element ``e`` lives in lane ``e // s``, slot ``e % s`` (PFP block ``j`` =
lane ``j``; :class:`robocordic.hdl.simd_isa.Layout`).  With ``s = 1`` (n <= P) this is one element per PE, the
paper's p = n case.

sin and cos of the joint angles are **inputs** of the array, together with ``d`` (the link offset,
the joint variable for prismatic joints), ``qd`` and ``qdd``: computed by the host
(:func:`dynamics_inputs`) or by the CORDIC front end of :class:`robocordic.hdl.simd_dynamics.SimdDynamics`.

Fixed-point format
------------------
By default all registers share one format ``Q(I, F)`` of ``width`` bits (``formats="per-quantity"``:
each quantity its own, see :func:`dynamics_program` and :class:`robocordic.gen.program_formats.QuantityFormats`).
:func:`dynamics_program` runs the generated program in float64 (:func:`robocordic.sim.bitexact.simd.run_float`)
on random states of the robot (``gen.testrobots.random_states``, angles over the full circle,
velocities and accelerations with standard deviation ``rate_scale``) and sets
``I = 1 + ceil(log2(headroom * peak))``, ``peak`` the largest magnitude any register takes,
``headroom`` 4 by default; ``F = width - I``.  States far outside that envelope are flagged by the
array's ``overflow`` output, never silently wrong.
"""

from dataclasses import replace
import math

import numpy as np

from robocordic.gen.newton_euler_program import DYN_INPUTS, NewtonEulerBuilder, dynamics_real_inputs
from robocordic.gen.program_builder import ProgramBuilder
from robocordic.gen.program_scan import OPS, scan, trace_dict
from robocordic.gen.testrobots import random_states
from robocordic.hdl.errors import RobocordicError
from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.simd_isa import Layout
from robocordic.sim.bitexact.simd import run_float

__all__ = ["Layout", "ProgramBuilder", "scan", "OPS", "recurrence_program", "recurrence_inputs",
           "recurrence_outputs", "dynamics_program", "dynamics_inputs", "dynamics_outputs",
           "DEFAULT_WIDTH", "DEFAULT_LANES", "DYN_INPUTS", "choose_format"]

DEFAULT_WIDTH = 32
DEFAULT_LANES = 8


def choose_format(peak, width, headroom=4.0):
    """``Q(I, width - I)`` with ``I = 1 + ceil(log2(headroom * peak))`` (at least 2: 1.0 must fit)."""
    if not isinstance(width, int) or not 8 <= width <= 40:
        raise RobocordicError(f"width must be an integer in 8..40, not {width!r}")
    int_bits = max(2, 1 + math.ceil(math.log2(max(headroom * peak, 1.0))))
    if int_bits >= width:
        advice = f"use a width above {int_bits}" if int_bits < 40 else "no width up to 40 bits does"
        raise RobocordicError(f"width {width} leaves no fraction bits for values up to {peak:.3g} "
                              f"(x{headroom:g} headroom); {advice}")
    return FixedFormat(width, width - int_bits)


_PROVISIONAL = FixedFormat(62, 30)


# ------------------------------------------------------------------------------------------------
# Standalone recurrences


def _rec_builder(op, direction, n, lanes):
    if op not in OPS:
        raise ValueError(f"op must be one of {tuple(OPS)}, not {op!r}")
    layout = Layout(n, lanes)
    b = ProgramBuilder(lanes)
    ncomp = OPS[op][0]
    x = [[b.input(f"e{t}_{k}") for k in range(ncomp)] for t in range(layout.slots)]
    trace = []
    sol = scan(b, layout, x, op, direction, trace)
    outs = [v for t in range(layout.slots) for v in sol[t]]
    return b, layout, outs, trace


def recurrence_program(op, direction, n, lanes=DEFAULT_LANES, width=DEFAULT_WIDTH, fmt=None, peak=None, stages=1,
                       adder=True):
    """Program solving one recurrence of ``n`` elements (operator ``op``) per sample.

    ``fmt`` default: from ``peak`` (the largest |element| expected; default 1.0) and the worst-case
    growth of the operator over ``n`` elements (x n for sums, unit norm assumed for products).
    """
    b, layout, outs, trace = _rec_builder(op, direction, n, lanes)
    if fmt is None:
        peak = 1.0 if peak is None else float(peak)
        grow = n if OPS[op][1] == "sum" else 3.0
        fmt = choose_format(peak * grow, width, headroom=2.0)
    meta = {"kind": "recurrence", "op": op, "direction": direction, "n": n, "slots": layout.slots,
            "used_lanes": layout.used_lanes, "trace": trace_dict(layout, direction, trace)}
    return b.finish(fmt, outs, name=f"{op}_{direction}_{n}", meta=meta, stages=stages, adder=adder)


def recurrence_inputs(program, elements):
    """Real elements ``(N, n, 3)`` or ``(N, n, 3, 3)`` -> input codes ``(N, lanes, n_inputs)``."""
    op, n = program.meta["op"], program.meta["n"]
    ncomp = OPS[op][0]
    arr = np.asarray(elements, dtype=np.float64)
    want = (n, 3) if ncomp == 3 else (n, 3, 3)
    if arr.ndim != 1 + len(want) or arr.shape[1:] != want:
        raise ValueError(f"elements for {op} must have shape (N, {', '.join(map(str, want))}), not {arr.shape}")
    N = arr.shape[0]
    flat = arr.reshape(N, n, ncomp)
    layout = Layout(n, program.lanes)
    real = np.zeros((N, program.lanes, program.n_inputs))
    for e in range(n):
        j, t = layout.place(e)
        real[:, j, t * ncomp:(t + 1) * ncomp] = flat[:, e, :]
    return program.input_codes(real, name="recurrence element")


def recurrence_outputs(program, outputs):
    """Output codes ``(N, lanes, n_outputs)`` -> real solution in the element shape."""
    op, n = program.meta["op"], program.meta["n"]
    ncomp = OPS[op][0]
    layout = Layout(n, program.lanes)
    outputs = np.asarray(outputs)
    N = outputs.shape[0]
    res = np.zeros((N, n, ncomp))
    for e in range(n):
        j, t = layout.place(e)
        res[:, e, :] = program.output_values(outputs[:, j, :])[:, t * ncomp:(t + 1) * ncomp]
    return res.reshape((N, n, 3) if ncomp == 3 else (N, n, 3, 3))


# ------------------------------------------------------------------------------------------------
# Newton-Euler in base coordinates


def dynamics_program(robot, lanes=DEFAULT_LANES, width=DEFAULT_WIDTH, fmt=None, rate_scale=1.0,
                     headroom=4.0, samples=512, seed=12345, external=False, load_scale=10.0, stages=1,
                     adder=True, formats="uniform"):
    """The whole Newton-Euler torque computation for ``robot`` on ``lanes`` PEs.

    Parameters
    ----------
    robot : gen.robot.Robot
        Any number of revolute / prismatic links (PFP when ``robot.n > lanes``).
    lanes : int
        ``P``, a power of two.
    width : int
        Register width ``W`` (bits); the format is chosen from the robot's value ranges (module
        docstring) unless ``fmt`` is given.
    rate_scale : float
        Standard deviation of the joint rates / accelerations of the sampled states that set the range.
    external : bool
        Add 6 inputs for the force and moment the last link exerts on the environment
        (``f_{n+1}, n_{n+1}``, base coordinates, moment about the origin of frame n): 6 more cycles.
    load_scale : float
        With ``external``: standard deviation (N, N m) of the random loads used for the range.
    stages : int
        PE pipeline (:data:`robocordic.hdl.simd_isa.PE_PIPELINES`): 1, 2 (a MAC result is readable one cycle
        later) or :data:`robocordic.hdl.simd_isa.PIPELINED_STAGES` (the fully registered PE: MAC results 7, ADD
        results 3 cycles after their instruction), which the
        scheduler respects.
    adder : bool
        Schedule additions onto the ADD slot (default); ``False`` runs every operation on the MAC
        (the same integer results: for comparison with the machine without the adder).
    formats : str
        ``"uniform"`` (default): one format ``Q(I, W - I)`` for every register (module docstring).
        ``"per-quantity"``: every quantity gets the fraction bits its own range allows, from the
        same sampled states and headroom (:class:`robocordic.gen.program_formats.QuantityFormats`); the MAC aligns products
        by per-instruction shifts.  Not with ``fmt``.
    """
    b, layout, tau, schedules = NewtonEulerBuilder(robot, lanes, external).build()
    meta = {"kind": "dynamics", "robot": robot.name, "n": robot.n, "slots": layout.slots,
            "used_lanes": layout.used_lanes, "joints": [lk.joint for lk in robot.links],
            "external": external, "schedules": schedules}
    if formats not in ("uniform", "per-quantity"):
        raise ValueError(f"formats must be 'uniform' or 'per-quantity', not {formats!r}")
    if formats == "per-quantity" and fmt is not None:
        raise ValueError("fmt fixes one format for every register; it cannot be combined with formats='per-quantity'")
    if fmt is None:
        prov = b.finish(_PROVISIONAL, tau, name="provisional", stages=stages, adder=adder)
        q, qd, qdd = random_states(robot, samples, seed=seed, scale=rate_scale)
        loads = {}
        if external:
            rng = np.random.default_rng(seed + 1)
            loads = dict(f_ext=rng.normal(scale=load_scale, size=(samples, 3)),
                         n_ext=rng.normal(scale=load_scale, size=(samples, 3)))
        _, peak, per_pc = run_float(prov, dynamics_real_inputs(robot, layout, q, qd, qdd, external=external, **loads),
                                    by_instruction=True)
        fmt = choose_format(float(peak.max()), width, headroom)
        meta.update(peak=float(peak.max()), headroom=headroom, rate_scale=rate_scale, formats=formats)
        if formats == "per-quantity":
            inputs = {("input", k): float(peak[prov.input_base + k]) for k in range(prov.n_inputs)}
            prog = b.finish(fmt, tau, name=f"dynamics_{robot.name}", meta=meta, stages=stages, adder=adder,
                            peaks=(inputs, per_pc), headroom=headroom)
            # the peaks are per instruction of the provisional program: the schedule must be the same
            assert [(i.wb, i.add_wb, i.mask, i.add_mask) for i in prog.code] == \
                [(i.wb, i.add_wb, i.mask, i.add_mask) for i in prov.code]
            nominal = FixedFormat(width, max(1, min(prog.output_fracs)))
            return replace(prog, fmt=nominal)
    return b.finish(fmt, tau, name=f"dynamics_{robot.name}", meta=meta, stages=stages, adder=adder)


def dynamics_inputs(program, robot, q, qd, qdd, f_ext=None, n_ext=None):
    """Joint states -> input codes ``(N, lanes, n_inputs)`` (cos/sin of the joint angles computed here).

    ``f_ext, n_ext`` ((3,) or (N, 3)) need a program generated with ``external=True``.
    """
    layout = Layout(robot.n, program.lanes)
    return program.input_codes(dynamics_real_inputs(robot, layout, q, qd, qdd, f_ext, n_ext,
                                                program.meta.get("external", False)), name="joint state")


def dynamics_outputs(program, robot, outputs):
    """Output codes -> torques ``(N, n)`` (N m or N)."""
    layout = Layout(robot.n, program.lanes)
    outputs = np.asarray(outputs)
    tau = np.zeros((outputs.shape[0], robot.n))
    for e in range(robot.n):
        j, t = layout.place(e)
        tau[:, e] = program.output_values(outputs[:, j, :])[:, t]
    return tau
