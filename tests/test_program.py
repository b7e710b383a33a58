"""Program generation for the SIMD array (gen.program), run on the bit-exact model."""

import math

import numpy as np
import pytest

from robocordic.gen.dynamics_eval import golden_recurrence as _golden
from robocordic.gen.program import (Layout, dynamics_inputs, dynamics_outputs, dynamics_program, recurrence_inputs,
                         recurrence_outputs, recurrence_program)
from robocordic.gen.robot import load_robot
from robocordic.gen.testrobots import chain, random_states, stanford
from robocordic.sim.bitexact.simd import run
from robocordic.sim.golden.dynamics import RECURRENCES, ne_base
from robocordic.sim.golden.recurrence import Trace, validate_trace

RNG = np.random.default_rng(2024)


def _elements(op, count, n):
    if op in ("matprod", "rotprod"):
        q = np.linalg.qr(RNG.normal(size=(count * n, 3, 3)))[0]
        if op == "rotprod":
            q[np.linalg.det(q) < 0] *= -1           # rotations: det +1
        return q.reshape(count, n, 3, 3)
    shape = (count, n, 3) if op == "vecsum" else (count, n, 3, 3)
    return RNG.uniform(-1, 1, size=shape)


def _bound(program, op, n):
    lsb = program.fmt.lsb
    if op in ("vecsum", "matsum"):
        return n * lsb / 2 * (1 + 1e-9)      # input rounding only: fixed-point additions are exact
    return 3 * n * lsb                      # orthogonal factors: <= 1.5 lsb (Frobenius) per rounding


@pytest.mark.parametrize("op", ["vecsum", "matsum", "matprod", "rotprod"])
@pytest.mark.parametrize("direction", ["forward", "backward"])
@pytest.mark.parametrize("n,lanes", [(6, 8), (8, 8), (12, 8), (13, 4), (3, 1)])
def test_recurrence_within_fixed_point_bound(op, direction, n, lanes):
    program = recurrence_program(op, direction, n, lanes=lanes, width=24)
    x = _elements(op, 40, n)
    out, ovf = run(program, recurrence_inputs(program, x))
    assert not ovf.any()
    err = np.abs(recurrence_outputs(program, out) - _golden(op, direction, x)).max()
    assert err <= _bound(program, op, n)


@pytest.mark.parametrize("direction", ["forward", "backward"])
@pytest.mark.parametrize("n,lanes", [(6, 8), (7, 8), (8, 8), (12, 8), (12, 16), (20, 4), (5, 1)])
@pytest.mark.parametrize("op,macs", [("matprod", 27), ("rotprod", 24)])
def test_schedule_is_a_valid_trace_with_paper_step_counts(direction, n, lanes, op, macs):
    program = recurrence_program(op, direction, n, lanes=lanes)
    trace = Trace.from_dict(program.meta["trace"])
    validate_trace(trace)
    layout = Layout(n, lanes)
    s, L = layout.slots, layout.used_lanes
    expected = (s - 1) + ((s - 1) + math.ceil(math.log2(L)) if L > 1 else 0)
    assert trace.n_steps == expected
    if n <= lanes:
        assert trace.n_steps == math.ceil(math.log2(n))
    # one operator application per trace step: 27 MACs (3 x 3 product; 18 + a 6-MAC cross product for
    # rotations), fewer only if zeros are known; the MAC slot never waits (length = MAC count)
    assert len(program.code) == macs * trace.n_steps or n == 1


def _max_rel(robot, program, count=200, seed=5, scale=1.0):
    q, qd, qdd = random_states(robot, count, seed=seed, scale=scale)
    out, ovf = run(program, dynamics_inputs(program, robot, q, qd, qdd))
    tau = dynamics_outputs(program, robot, out)
    gold = ne_base(robot, q, qd, qdd)
    return (np.abs(tau - gold).max(axis=1) / np.abs(gold).max(axis=1)).max(), ovf


@pytest.mark.parametrize("name,lanes", [("puma560", 8), ("stanford", 8), ("chain7", 8), ("chain12", 8),
                                        ("chain12", 16), ("mixed9", 4)])
def test_torques_within_1e3_of_golden(name, lanes):
    robot = {"puma560": lambda: load_robot("puma560"), "stanford": stanford,
             "chain7": lambda: chain(7, seed=1), "chain12": lambda: chain(12, seed=2),
             "mixed9": lambda: chain(9, seed=4, prismatic="mixed")}[name]()
    program = dynamics_program(robot, lanes=lanes)
    rel, ovf = _max_rel(robot, program)
    assert not ovf.any()
    assert rel <= 1e-3
    if name == "stanford":
        assert "prismatic" in program.meta["joints"]


def test_puma_cycle_budget():
    robot = load_robot("puma560")
    program = dynamics_program(robot, lanes=8)
    br = program.meta["cycle_breakdown"]
    assert br["multiply"] <= 197                       # the paper's multiplication steps for n = 6
    assert program.cycles == len(program.code) == br["multiply"] + br["mac_add_or_merge"] + br["mac_idle"] + br["io"]
    assert br["io"] == 0                               # samples overlap: no cycles of their own for I/O
    # the additions run on the ADD slot beside the MACs: at most 2 cycles beyond the MAC cycles
    assert program.cycles <= br["multiply"] + 2 and br["adder"] >= 40
    without = dynamics_program(robot, lanes=8, adder=False)
    assert without.meta["cycle_breakdown"]["adder"] == 0
    assert without.cycles >= program.cycles + 40


@pytest.mark.parametrize("name,lanes,stages,formats", [("puma560", 8, 1, "uniform"), ("stanford", 8, 2, "uniform"),
                                                        ("chain12", 8, 1, "uniform"),
                                                        ("puma560", 8, 2, "per-quantity")])
def test_adder_schedule_same_integers_as_mac_only(name, lanes, stages, formats):
    """The ADD slot computes exactly what the MAC computes for x * 1 + y: a program using it and one
    running everything on the MAC (another schedule, other registers) give the same codes."""
    robot = {"puma560": lambda: load_robot("puma560"), "stanford": stanford,
             "chain12": lambda: chain(12, seed=2)}[name]()
    with_adder = dynamics_program(robot, lanes=lanes, stages=stages, formats=formats)
    mac_only = dynamics_program(robot, lanes=lanes, stages=stages, adder=False, formats=formats)
    assert with_adder.fmt == mac_only.fmt and with_adder.code != mac_only.code
    assert with_adder.input_fracs == mac_only.input_fracs and with_adder.output_fracs == mac_only.output_fracs
    q, qd, qdd = random_states(robot, 100, seed=21, scale=3.0)
    codes = dynamics_inputs(with_adder, robot, q, qd, qdd)
    a, ovf_a = run(with_adder, codes)
    b, ovf_b = run(mac_only, codes)
    assert np.array_equal(a, b) and np.array_equal(ovf_a, ovf_b)


@pytest.mark.parametrize("name,lanes", [("puma560", 8), ("stanford", 8), ("chain12", 8)])
def test_per_quantity_formats(name, lanes):
    """Formats per quantity: within 1e-3 at 24 bits where one format is not, overflow still flagged."""
    robot = {"puma560": lambda: load_robot("puma560"), "stanford": stanford,
             "chain12": lambda: chain(12, seed=2)}[name]()
    per = dynamics_program(robot, lanes=lanes, width=24, formats="per-quantity")
    uni = dynamics_program(robot, lanes=lanes, width=24)
    assert per.cycles == uni.cycles and not per.uniform and uni.uniform
    assert len(set(per.input_fracs + per.output_fracs + per.const_fracs)) > 3
    r_per, ovf = _max_rel(robot, per)
    r_uni, _ = _max_rel(robot, uni)
    assert not ovf.any() and r_per <= 1e-3 and r_per < r_uni / 20
    q, qd, qdd = random_states(robot, 50, seed=9, scale=10.0)
    out, ovf = run(per, dynamics_inputs(per, robot, q, qd, qdd))
    assert ovf.any()


def test_wider_is_more_accurate_and_overflow_flagged():
    robot = load_robot("puma560")
    narrow = dynamics_program(robot, width=24)
    wide = dynamics_program(robot, width=36)
    r24, _ = _max_rel(robot, narrow, count=100)
    r36, _ = _max_rel(robot, wide, count=100)
    assert r36 < r24 / 100
    # rates 30x beyond the sampled envelope: the array must say so rather than return garbage silently
    q, qd, qdd = random_states(robot, 50, seed=9, scale=1.0)
    fmt = narrow.fmt
    qd = np.clip(qd * 30, fmt.min_value / 2, fmt.max_value / 2)
    out, ovf = run(narrow, dynamics_inputs(narrow, robot, q, qd, qdd))
    assert ovf.any()


def test_errors():
    with pytest.raises(ValueError, match="lanes must be a power of two"):
        dynamics_program(load_robot("puma560"), lanes=6)
    with pytest.raises(ValueError, match="op must be one of"):
        recurrence_program("dot", "forward", 4)
    with pytest.raises(ValueError, match="width must be"):
        dynamics_program(load_robot("puma560"), width=4)
    program = recurrence_program("vecsum", "forward", 4, lanes=4)
    with pytest.raises(ValueError, match="shape"):
        recurrence_inputs(program, np.zeros((2, 5, 3)))


def test_external_load_and_schedules():
    robot = chain(9, seed=6, prismatic="mixed")
    program = dynamics_program(robot, lanes=4, external=True)
    assert set(program.meta["schedules"]) == {r.name for r in RECURRENCES}
    for name, sched in program.meta["schedules"].items():
        trace = Trace.from_dict(sched)
        validate_trace(trace)
        assert trace.direction == {r.name: r.direction for r in RECURRENCES}[name]
    q, qd, qdd = random_states(robot, 100, seed=2)
    f_ext = RNG.normal(scale=10, size=(100, 3))
    n_ext = RNG.normal(scale=10, size=(100, 3))
    out, ovf = run(program, dynamics_inputs(program, robot, q, qd, qdd, f_ext, n_ext))
    tau = dynamics_outputs(program, robot, out)
    gold = ne_base(robot, q, qd, qdd, f_ext, n_ext)
    assert not ovf.any()
    assert (np.abs(tau - gold).max(axis=1) / np.abs(gold).max(axis=1)).max() <= 1e-3
    assert np.abs(gold - ne_base(robot, q, qd, qdd)).max() > 1.0      # the load matters
    with pytest.raises(ValueError, match="external"):
        dynamics_inputs(dynamics_program(robot, lanes=4), robot, q, qd, qdd, f_ext, n_ext)
