"""The SIMD array on joint states and on recurrences: bit-exact model or RTL, and its benchmark.

What ``eval dynamics`` (SIMD backends), ``eval recurrence``, ``sim dynamics`` and ``bench dynamics``
compute, as library functions:

* :func:`dynamics_for` - the (cached) Newton-Euler torque program of a robot;
* :func:`torque_codes` - output codes and overflow flags of the array for joint states, sin/cos from
  the CORDIC front end (:class:`robocordic.hdl.simd_dynamics.SimdDynamics`) or from the host, by the bit-exact
  model or the RTL (:mod:`robocordic.sim.simd_run`);
* :func:`golden_recurrence`, :func:`recurrence_solution` - homogeneous linear recurrences in float
  (golden) and on the array;
* :func:`dynamics_bench` - the figures of ``bench dynamics`` (cycles, accuracy, width sweeps,
  register banks, RTL speed);
* :func:`paper_mult_steps`, :func:`paper_add_steps` - Lee & Chang's step counts.
"""

import math
import time

import numpy as np

from robocordic.gen.newton_euler_program import dynamics_real_inputs
from robocordic.gen.program import (dynamics_inputs, dynamics_outputs, dynamics_program, recurrence_inputs,
                                    recurrence_outputs, recurrence_program)
from robocordic.gen.testrobots import random_states
from robocordic.hdl.errors import RobocordicError
from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.simd_dynamics import DYN_INPUTS, cordic_config_for, element_places, state_codes, trig_frac
from robocordic.hdl.simd_isa import Layout
from robocordic.hdl.simd_regfile import RegisterBanks
from robocordic.sim.bitexact.simd import run as simd_model
from robocordic.sim.bitexact.simd_dynamics import front_end_model
from robocordic.sim.golden.dynamics import ne_base
from robocordic.sim.golden.recurrence import Recurrence, solve
from robocordic.sim.simd_run import simulate, simulate_dynamics

__all__ = ["PAPER_PUMA_MULT_STEPS", "FORMATS", "paper_mult_steps", "paper_add_steps", "dynamics_for",
           "torque_codes", "relative_error", "golden_recurrence", "recurrence_solution", "width_sweeps",
           "dynamics_bench"]

#: Lee & Chang: (27 ceil(log2 n) + 116) multiplication steps with p = n processors; 197 for n = 6.
PAPER_PUMA_MULT_STEPS = 197

#: Register formats of a program: one Q format for all, or one per quantity.
FORMATS = ("uniform", "per-quantity")


def paper_mult_steps(n):
    """The paper's multiplication steps with p = n processors (197 for n = 6)."""
    return 27 * math.ceil(math.log2(n)) + 116 if n > 1 else 116


def paper_add_steps(n):
    """The paper's addition steps with p = n processors (183 for n = 6)."""
    return 24 * math.ceil(math.log2(max(n, 2))) + 9 * math.ceil(math.log2(n + 1)) + 84


_CACHE = {}


def dynamics_for(robot, pes, width, external=False, stages=1, formats="uniform"):
    """The (cached) torque program of ``robot``."""
    key = (id(robot), robot.name, robot.n, pes, width, external, stages, formats)
    if key not in _CACHE:
        _CACHE[key] = dynamics_program(robot, lanes=pes, width=width, external=external, stages=stages,
                                       formats=formats)
    return _CACHE[key]


def _fits(fmt, values):
    """Boolean ``values.shape[:1]``: the rows whose values ``fmt`` holds after rounding."""
    bad = ~fmt.holds(values)
    return ~bad.reshape((bad.shape[0], -1)).any(axis=1)


def encodable_states(program, robot, q, qd, qdd, *, trig="cordic", f_ext=None, n_ext=None):
    """Boolean ``(N,)``: the states whose every input value the array's input formats hold.

    ``trig="cordic"``: q, qd, qdd in the formats :func:`robocordic.hdl.simd_dynamics.state_codes` converts
    them to (a revolute q in the CORDIC angle format, a prismatic q in the format of d); ``"host"``: the
    real inputs of :func:`robocordic.gen.newton_euler_program.dynamics_real_inputs` (cos/sin, d, qd, qdd,
    the external load) in each input register's format.
    """
    q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=np.float64)) for a in (q, qd, qdd))
    width, ok = program.fmt.width, np.ones(q.shape[0], dtype=bool)
    if trig == "cordic":
        layout, places = element_places(program, robot)
        for e, (_lane, t) in enumerate(places):
            base = DYN_INPUTS * t
            fq = trig_frac(program) if robot.links[e].joint == "revolute" else program.input_frac(base + 2)
            for frac, arr in ((fq, q), (program.input_frac(base + 3), qd), (program.input_frac(base + 4), qdd)):
                ok &= _fits(FixedFormat(width, frac), arr[:, e])
        return ok
    real = dynamics_real_inputs(robot, Layout(robot.n, program.lanes), q, qd, qdd, f_ext, n_ext,
                                program.meta.get("external", False))
    for k in range(real.shape[-1]):
        ok &= _fits(FixedFormat(width, program.input_frac(k)), real[..., k])
    return ok


def torque_codes(program, robot, q, qd, qdd, *, rtl, trig="cordic", f_ext=None, n_ext=None, **sim_kw):
    """Output codes, overflow flags and the RTL run of the array for joint states.

    ``trig="cordic"``: sin/cos from the CORDIC PE in front of the array (:mod:`robocordic.hdl.simd_dynamics`,
    bit-exact model or RTL); ``"host"``: computed in float64 and rounded (array alone).  ``rtl``:
    simulate (``sim_kw``: :func:`robocordic.sim.simd_run.simulate`'s, e.g. ``simulator``, ``vcd``), else the
    bit-exact model.  Returns ``(outputs, overflow, StreamRun or None)``.
    """
    if trig == "cordic":
        codes = state_codes(program, robot, q, qd, qdd)
        if rtl:
            return simulate_dynamics(program, robot, codes, **sim_kw)
        arr_in, inv = front_end_model(program, robot, cordic_config_for(program), codes)
        out, ovf = simd_model(program, arr_in)
        return out, ovf | inv, None
    if trig == "host":
        codes = dynamics_inputs(program, robot, q, qd, qdd, f_ext, n_ext)
        if rtl:
            return simulate(program, codes, **sim_kw)
        out, ovf = simd_model(program, codes)
        return out, ovf, None
    raise RobocordicError(f"--trig must be 'cordic' or 'host', not {trig!r}")


def relative_error(tau, gold):
    """Largest error of torque sets ``tau`` against ``gold``, relative to each set's largest torque."""
    return float((np.abs(tau - gold).max(axis=1) / np.abs(gold).max(axis=1)).max())


def golden_recurrence(op, direction, x):
    """Float solution of recurrence ``op`` over samples ``x`` (N, n, 3) or (N, n, 3, 3) (the golden model;
    ``matsum`` as cumulative sums of the 9 entries, which :mod:`robocordic.sim.golden.recurrence` has no operator for)."""
    if op == "matsum":
        flat = x.reshape(x.shape[0], x.shape[1], 9)
        acc = np.cumsum(flat, axis=1) if direction == "forward" else np.cumsum(flat[:, ::-1], axis=1)[:, ::-1]
        return acc.reshape(x.shape)
    operator = "vector_sum" if op == "vecsum" else "matrix_product"
    out = np.zeros_like(x)
    for i in range(x.shape[0]):
        elems = [tuple(map(float, e)) if op == "vecsum" else tuple(tuple(map(float, r)) for r in e) for e in x[i]]
        out[i] = np.array(solve(Recurrence("cli", operator, direction, elems), "serial"))
    return out


def recurrence_solution(op, direction, x, *, lanes, width, stages=1, simulator=None):
    """Recurrence ``op`` over samples ``x`` on the array: ``(y, overflow, program)``, overflowed
    samples NaN.  ``simulator`` ``None``: the bit-exact model; ``"amaranth"`` or ``"verilator"``:
    the RTL.  The format follows from the largest input magnitude."""
    peak = float(np.abs(x).max()) if x.size else 1.0
    program = recurrence_program(op, direction, x.shape[1], lanes=lanes, width=width, peak=max(peak, 1e-9),
                                 stages=stages)
    codes = recurrence_inputs(program, x)
    if simulator is not None:
        out, ovf, _ = simulate(program, codes, simulator=simulator)
    else:
        out, ovf = simd_model(program, codes)
    y = recurrence_outputs(program, out)
    if ovf.any():
        y[ovf] = np.nan
    return y, ovf, program


def width_sweeps(robot, pes, stages, trig, q, qd, qdd, gold):
    """Relative error of the bit-exact model by word width (16, 18, ... 40 bits; until below 1e-7)
    for each of :data:`FORMATS`: ``{formats: {width: error}}``.  Widths a program cannot be made
    for (no fraction bits left, a CORDIC wider than it supports) are left out."""
    sweeps = {}
    for mode in FORMATS:
        sweeps[mode] = {}
        for w in range(16, 41, 2):
            try:
                p = dynamics_program(robot, lanes=pes, width=w, stages=stages, formats=mode)
                o, _, _ = torque_codes(p, robot, q, qd, qdd, rtl=False, trig=trig)
            except ValueError:
                continue
            sweeps[mode][w] = relative_error(dynamics_outputs(p, robot, o), gold)
            if sweeps[mode][w] < 1e-7:
                break
    return sweeps


def dynamics_bench(robot, *, pes, width, stages, formats, trig, states, rtl_states, seed,
                   simulator="amaranth"):
    """The ``bench dynamics`` report of the torque program of ``robot`` (without its ``command``).

    ``states`` random joint states (:func:`robocordic.gen.testrobots.random_states`, ``seed``) measure the
    bit-exact model's error against :func:`robocordic.sim.golden.dynamics.ne_base`; the first ``rtl_states``
    of them run in the RTL on ``simulator`` (cycles between torque sets, latency, bit-exactness).
    Returns ``(report dict, program)``.
    """
    program = dynamics_for(robot, pes, width, stages=stages, formats=formats)
    q, qd, qdd = random_states(robot, states, seed=seed)
    gold = ne_base(robot, q, qd, qdd)
    t0 = time.perf_counter()
    out, ovf, _ = torque_codes(program, robot, q, qd, qdd, rtl=False, trig=trig)
    model_s = time.perf_counter() - t0
    rel = relative_error(dynamics_outputs(program, robot, out), gold)
    k = rtl_states
    rout, _rovf, srun = torque_codes(program, robot, q[:k], qd[:k], qdd[:k], rtl=True, trig=trig,
                                     simulator=simulator)
    sweeps = width_sweeps(robot, pes, stages, trig, q[:500], qd[:500], qdd[:500], gold[:500])
    sweep = sweeps[formats]

    def first(tol, mode=formats):
        return next((w for w, e in sweeps[mode].items() if e <= tol), None)

    br = program.meta["cycle_breakdown"]
    banks = RegisterBanks(program)
    report = {
        "robot": robot.name, "n": robot.n, "pes": pes, "width": width, "stages": program.stages, "format": str(program.fmt),
        "slots_per_pe": program.meta["slots"], "algorithm": "doubling" if program.meta["slots"] == 1 else "pfp",
        "trig": trig, "cycles_per_torque_set": program.cycles, "instructions": len(program.code),
        "mac_cycles": br["multiply"], "overhead_cycles": program.cycles - br["multiply"],
        "overhead": {"mac_add_or_merge": br["mac_add_or_merge"], "mac_idle": br["mac_idle"], "io": br["io"]},
        "adder_ops": br["adder"],
        "cycles_without_adder": dynamics_program(robot, lanes=pes, width=width, stages=stages, adder=False).cycles,
        "latency_cycles": program.latency,
        "rtl_cycles_between_torque_sets": int(np.diff(srun.out_cycles).max()) if k > 1 else program.cycles,
        "rtl_first_latency_cycles": int(srun.out_cycles[0] - srun.in_cycles[0] + 1),
        "cycle_breakdown": br, "paper_multiplication_steps": paper_mult_steps(robot.n),
        "paper_addition_steps": paper_add_steps(robot.n),
        "max_rel_error": rel, "states": states, "overflowed_states": int(ovf.sum()),
        "rtl_states": k, "rtl_max_rel_error": relative_error(dynamics_outputs(program, robot, rout), gold[:k]),
        "rtl_bit_exact_with_model": bool(np.array_equal(rout, out[:k])),
        "simulator": simulator, "sim_cycles_per_s": srun.cycles / srun.seconds, "model_torque_sets_per_s": states / model_s,
        "formats": formats, "rel_error_by_width": sweep, "width_for_1e-3": first(1e-3), "width_for_1e-5": first(1e-5),
        "widths_by_formats": {mode: {"1e-3": first(1e-3, mode), "1e-5": first(1e-5, mode),
                                     "rel_error_by_width": sweeps[mode]} for mode in FORMATS},
        "registers_per_pe": {"constants": program.n_const, "inputs": program.n_inputs, "working": program.n_temps},
        "register_bank_copies_per_pe": {f"{slot}:{port}": len(regs) for (port, slot), regs in banks.copies.items()},
        "register_bank_words_per_pe": banks.words,
    }
    return report, program
