"""Instrumented operation counts: the counting scalar itself, then the published figures of Lee & Chang.

The published figures are the independent reference; which of them we reproduce exactly and where the
counts differ (and why) is explained in docs/dynamics.md.
"""

import json
import math

import numpy as np
import pytest

from robocordic.gen.cli import main
from robocordic.gen.robot import load_robot
from robocordic.gen.testrobots import chain, stanford
from robocordic.sim.golden import vec3
from robocordic.sim.golden.dynamics import PHASES, ne_base
from robocordic.sim.golden.rne_link import rne_link
from robocordic.sim.opcount import Counter, Sym, count_ne_base, count_rne_link, paper_figures, summary


def clog2(x):
    return math.ceil(math.log2(x)) if x > 1 else 0


def test_counting_scalar_rules():
    x, y = Sym(2.0), Sym(3.0)
    with Counter() as c:
        with vec3.at("t", 0):
            r = x * y + x           # 1 mult, 1 add
            r = r - y * 1.0 + 0.0   # *1 and +0 free; the subtraction counts
            r = r * 0.0 + r * -1.0  # *0 free, *-1 is a free negation, +0 of the structural zero free
            k = Sym(2.0, True) * Sym(4.0, True) + 1.0   # constants fold
    assert c.counts == {("t", 0): [1, 2]}
    assert r.value == -(2 * 3 + 2 - 3) and k.const and k.value == 9.0


def test_primitive_costs():
    u = tuple(Sym(v) for v in (1.0, 2.0, 3.0))
    w = tuple(Sym(v) for v in (4.0, 5.0, 6.0))
    A = tuple(tuple(Sym(i * 3 + j + 1.0) for j in range(3)) for i in range(3))
    for fn, args, cost in ((vec3.dot, (u, w), [3, 2]), (vec3.cross, (u, w), [6, 3]),
                           (vec3.matvec, (A, u), [9, 6]), (vec3.matmul, (A, A), [27, 18]),
                           (vec3.add, (u, w), [0, 3])):
        with Counter() as c, vec3.at("p"):
            fn(*args)
        assert c.counts[("p", 0)] == cost, fn.__name__


def test_counted_run_computes_the_same_torques():
    """The instrumented code is the production code: its values are the numpy model's torques."""
    robot = stanford()
    for count, ref_fn in ((count_ne_base(robot, "pfp", 4, external=False), ne_base),
                          (count_rne_link(robot, external=False), rne_link)):
        rng = np.random.default_rng(0)                       # the inputs opcount draws (seed 0)
        q, qd, qdd = (rng.uniform(-1.5, 1.5, robot.n) for _ in range(3))
        np.testing.assert_allclose(count.tau, ref_fn(robot, q, qd, qdd)[0], rtol=1e-13, atol=1e-13)


def general(n, seed=1):
    return chain(n, seed)                  # general twists, full inertia: no structural zeros


@pytest.mark.parametrize("n", range(1, 20))
def test_vector_sum_recurrences_reproduce_the_paper(n):
    """Item (b): 6 ceil(log2 n) + 9 ceil(log2(n + 1)) additions, no multiplications — exactly, unless the
    last doubling round of a recurrence only combines a structurally sparse operand (gravity pdd_0 =
    (0, 0, g), omega_1 = (0, 0, qd_1)): that happens when n or n + 1 is 2^k + 1, and for n <= 3."""
    g = count_ne_base(general(n), "doubling").groups.get("b_vector_sums", {"time_mults": 0, "time_adds": 0})
    paper = paper_figures(n)["parallel"]["b_vector_sums"]["adds"]
    assert g["time_mults"] == 0
    sparse_last_round = n <= 3 or any(m > 1 and (m - 1) & (m - 2) == 0 for m in (n, n + 1))
    if sparse_last_round:
        assert g["time_adds"] < paper
    else:
        assert g["time_adds"] == paper


@pytest.mark.parametrize("n", range(3, 14))
def test_per_joint_work_reproduces_the_paper(n):
    """Item (c): 135 multiplications and 98 additions per processor for a general arm."""
    g = count_ne_base(general(n), "doubling").groups["c_per_joint"]
    assert (g["time_mults"], g["time_adds"]) == (135, 98)


def test_rotation_recurrence_first_step_is_the_papers_8_and_4_for_the_puma():
    """Item (a): 27 ceil(log2 n) - 19 mults: the first doubling step multiplies two PUMA DH matrices
    (8 mults, 4 adds: the paper's -19 and -14), every later step a dense 3 x 3 product (27, 18)."""
    puma = count_ne_base(load_robot("puma560"), "doubling").phases
    assert (puma["rotation/000"]["time_mults"], puma["rotation/000"]["time_adds"]) == (8, 4)
    for n in (4, 6, 8, 12):
        ph = count_ne_base(general(n), "doubling").phases
        steps = sorted(k for k in ph if k.startswith("rotation/"))
        assert len(steps) == clog2(n)
        for k in steps[1:]:
            assert (ph[k]["time_mults"], ph[k]["time_adds"]) == (27, 18)


def test_pfp_with_one_processor_is_the_serial_algorithm():
    robot = load_robot("puma560")
    s, p1 = count_ne_base(robot, "serial"), count_ne_base(robot, "pfp", 1)
    assert (s.mults, s.adds) == (p1.mults, p1.adds) == (p1.time_mults, p1.time_adds)


def test_parallel_time_falls_with_processors_and_totals_do_not():
    robot = general(8)
    counts = [count_ne_base(robot, "pfp", p) for p in range(1, 9)]
    times = [c.time_mults for c in counts]
    assert times[0] > times[1] > times[3] > times[7]
    serial = count_ne_base(robot, "serial")
    assert all(c.mults >= serial.mults for c in counts)


def test_link_coordinates_are_cheaper_on_one_processor():
    """The paper's premise: link-coordinate NE is the better uniprocessor algorithm."""
    for robot in (load_robot("puma560"), general(6)):
        assert count_rne_link(robot).mults < count_ne_base(robot, "serial").mults


def test_summary_json_shape():
    d = summary(load_robot("puma560"))
    assert {"mults", "adds"} <= set(d["serial"])
    assert {"processors", "mults", "adds"} <= set(d["parallel"])
    assert d["parallel"]["processors"] == 6
    assert [e["processors"] for e in d["pfp"]] == [1, 2, 3, 4, 5, 6]


def test_cli_opcount_json(tmp_path):
    assert main(["opcount", "--robot", "puma560", "--n-max", "3", "--json", str(tmp_path / "c.json")]) == 0
    d = json.loads((tmp_path / "c.json").read_text())
    assert d["parallel"]["processors"] == 6 and {"mults", "adds"} <= set(d["serial"])
    assert [c["n"] for c in d["chains"]] == [1, 2, 3]
    assert d["chains"][2]["parallel"]["mults"] == count_ne_base(chain(3, 1), "doubling").time_mults


def test_counted_phases_follow_the_declared_program_order():
    seen = []
    for name in count_ne_base(general(6), "pfp", 3).phases:
        head = name.split("/")[0]
        if not seen or seen[-1] != head:
            seen.append(head)
    assert tuple(seen) == PHASES


@pytest.mark.parametrize("n", [2, 5, 9])
def test_luh_moment_form_costs_one_rotation_per_link_more(n):
    """Same torques; Luh-Walker-Paul's n_i = R[n_{i+1} + (R^T p*) x f] + ... costs one 3 x 3 rotation
    (9 mults, 6 adds) on each of the n - 1 links that have a successor."""
    robot = general(n)
    reuse = count_rne_link(robot, external=False, generic=True)
    luh = count_rne_link(robot, external=False, generic=True, moment_form="luh")
    assert (luh.mults - reuse.mults, luh.adds - reuse.adds) == (9 * (n - 1), 6 * (n - 1))
    np.testing.assert_allclose(luh.tau, reuse.tau, rtol=1e-12, atol=1e-12)


def test_generic_counting_never_counts_less():
    for robot in (load_robot("puma560"), general(6)):
        for fn in (lambda r, g: count_rne_link(r, generic=g), lambda r, g: count_ne_base(r, "doubling", generic=g)):
            a, b = fn(robot, False), fn(robot, True)
            assert b.mults >= a.mults and b.adds >= a.adds and b.time_mults >= a.time_mults
    # for the PUMA the structural zeros matter a lot
    assert count_rne_link(load_robot("puma560"), generic=True).mults > 2 * count_rne_link(load_robot("puma560")).mults


def test_dataflow_critical_path():
    """The dependence chain bounds every schedule: never longer than the processor time; recursive
    doubling shortens it from O(n) to O(log n) (chain of 32: 11 + 45 vs 37 + 105 for serial recurrences)."""
    robot = general(32)
    serial, dbl = count_ne_base(robot, "serial"), count_ne_base(robot, "doubling")
    for c in (serial, dbl, count_rne_link(robot)):
        assert c.path_mults <= c.time_mults and c.path_adds <= c.time_adds
    assert dbl.path_mults + dbl.path_adds < 0.5 * (serial.path_mults + serial.path_adds)
    # one serial vector-sum recurrence of 33 elements alone is a chain of 32 additions
    assert serial.path_adds >= 32
    x, y = Sym(1.0), Sym(2.0)
    with Counter():
        z = (x * y + x) * y      # chain: mult, add, mult
    assert z.depth == (2, 1)
