"""The link NE as a dataflow plan: torques against the golden models, hidden robots, errors."""

import math

import numpy as np
import pytest

from robocordic.gen.ne_dataflow import (dataflow_inputs, dataflow_plan, dataflow_torques, fuse_products, input_names,
                                        link_partition)
from robocordic.gen.robot import load_robot
from robocordic.gen.testrobots import chain, random_states, stanford
from robocordic.hdl.errors import RobocordicError
from robocordic.sim.golden.dynamics import ne_base
from robocordic.sim.golden.rne_link import rne_link
from robocordic.sim.opcount import count_rne_link


def _rel(tau, ref):
    return float(np.abs(tau - ref).max() / np.abs(ref).max())


def test_puma_torques_and_interval():
    robot = load_robot("puma560")
    plan = dataflow_plan(robot, multipliers=16)
    q, qd, qdd = random_states(robot, 1000, seed=21)
    tau, ovf = dataflow_torques(plan, robot, q, qd, qdd)
    assert not ovf.any()
    # independent references: the base-coordinate NE and Luh-Walker-Paul in float64
    assert _rel(tau, ne_base(robot, q, qd, qdd)) < 1e-6
    assert _rel(tau, rne_link(robot, q, qd, qdd)) < 1e-6
    # identical products are made once: no more multiplications than the counted algorithm
    assert plan.n_mul <= count_rne_link(robot).mults
    assert plan.ii == math.ceil(plan.n_mul / 16) and plan.multipliers == 16 and plan.adders >= 16


@pytest.mark.parametrize("robot", [chain(7, seed=1), chain(4, seed=2, prismatic="mixed"), stanford()],
                         ids=["7-joint", "prismatic-mixed", "stanford"])
def test_hidden_robots(robot):
    plan = dataflow_plan(robot, multipliers=6, width=28)
    q, qd, qdd = random_states(robot, 300, seed=4)
    tau, ovf = dataflow_torques(plan, robot, q, qd, qdd)
    assert not ovf.any()
    assert _rel(tau, ne_base(robot, q, qd, qdd)) < 1e-4
    assert plan.input_names == tuple(input_names(robot))


def test_link_partition_merges_idle_links_and_grows_the_interval():
    # link 1 cannot keep a multiplier busy at ii 7 (5 < 7): merged with link 2 (53 mul, 44 add);
    # link 3 alone (30, 20).  Pairs at ii 7: 8 + 5, at 8: 7 + 4, at 9: 6 + 4 = 10 <= 10.
    assert link_partition({1: (5, 4), 2: (48, 40), 3: (30, 20)}, 10, 7) == (9, (6, 4), {1: 0, 2: 0, 3: 1})
    # additions can need more pairs than multiplications
    assert link_partition({1: (8, 30), 2: (8, 2)}, 8, 4) == (5, (6, 2), {1: 0, 2: 1})
    # unpaired: the multipliers alone must fit, each cluster gets the adders its additions need
    assert link_partition({1: (8, 30), 2: (8, 2)}, 8, 4, paired=False) == \
        (4, {"mul": (2, 2), "add": (8, 1)}, {1: 0, 2: 1})
    # split at one multiplier a cluster: each link's units shared out over its parts
    assert link_partition({1: (8, 30), 2: (8, 2)}, 8, 4, paired=False, most=1) == \
        (4, {"mul": (1, 1, 1, 1), "add": (4, 4, 1, 0)}, {1: (0, 1), 2: (2, 3)})
    with pytest.raises(ValueError, match="most must be None or, unpaired, an integer >= 1"):
        link_partition({1: (8, 30)}, 8, 4, most=2)


def test_fuse_products_takes_single_use_products_only():
    # node 10 = x * y (used once), 11 = x * k (constant, used once), 12 = x * x (used twice)
    x, y, k = ("input", 0), ("input", 1), ("const", 5)
    ops = [(10, "mul", x, y, 4, None), (11, "mul", x, k, 2, None), (12, "mul", x, x, 3, None),
           (13, "add", ("op", 12), ("op", 10), 0, None),       # x*x + x*y -> muladd(x, y, x*x)
           (14, "sub", ("op", 13), ("op", 11), 0, None),       # s - x*k -> muladd(x, -k, s)
           (15, "sub", ("op", 12), y, 0, None)]                # x*x is used twice: stays
    fused = fuse_products(ops, [14, 15], 16)
    assert fused == [(12, "mul", x, x, 3, None), (13, "muladd", x, y, 4, ("op", 12)),
                     (14, "muladd", x, ("const", -5), 2, ("op", 13)), (15, "sub", ("op", 12), y, 0, None)]


@pytest.mark.parametrize("robot", [load_robot("puma560"), chain(7, seed=1)], ids=["puma560", "7-joint"])
def test_link_clusters_hold_their_links_and_the_torques(robot):
    plan = dataflow_plan(robot, multipliers=24, width=28, cluster="links")
    assert sum(plan.cluster) == plan.multipliers == plan.adders <= 24 and len(plan.cluster) > 2
    # every cluster's operations fit its units' slots, and each cluster has work
    for c, pairs in enumerate(plan.cluster):
        ops = [op for op in plan.ops if plan.home(op.unit) == c]
        assert 0 < sum(op.kind == "mul" for op in ops) <= pairs * plan.ii
    q, qd, qdd = random_states(robot, 300, seed=4)
    tau, ovf = dataflow_torques(plan, robot, q, qd, qdd)
    assert not ovf.any() and _rel(tau, ne_base(robot, q, qd, qdd)) < 1e-4


@pytest.mark.parametrize("robot", [load_robot("puma560"), chain(7, seed=1), chain(4, seed=2, prismatic="mixed")],
                         ids=["puma560", "7-joint", "prismatic-mixed"])
def test_multiply_adds_keep_the_torques(robot):
    plan = dataflow_plan(robot, multipliers=24, width=28, cluster="links", fuse=True)
    assert plan.n_fused > plan.n_add and set(plan.cluster) == {"mul", "add"}
    assert sum(plan.cluster["mul"]) == plan.multipliers <= 24 and sum(plan.cluster["add"]) == plan.adders
    q, qd, qdd = random_states(robot, 300, seed=4)
    tau, ovf = dataflow_torques(plan, robot, q, qd, qdd)
    assert not ovf.any() and _rel(tau, ne_base(robot, q, qd, qdd)) < 1e-4


def test_large_link_clusters_split():
    robot = load_robot("puma560")
    plan = dataflow_plan(robot, multipliers=24, width=26, cluster="links", fuse=True, max_cluster=5)
    whole = dataflow_plan(robot, multipliers=24, width=26, cluster="links", fuse=True)
    assert max(plan.cluster["mul"]) <= 5 < max(whole.cluster["mul"])
    assert sum(plan.cluster["mul"]) == sum(whole.cluster["mul"]) and len(plan.cluster["mul"]) > len(whole.cluster["mul"])
    q, qd, qdd = random_states(robot, 300, seed=4)
    tau, ovf = dataflow_torques(plan, robot, q, qd, qdd)
    assert not ovf.any() and _rel(tau, ne_base(robot, q, qd, qdd)) < 1e-4
    for bad in (dict(cluster=6, fuse=True), dict(cluster="links", fuse=False), dict(cluster="links", fuse=True, max_cluster=0)):
        with pytest.raises(RobocordicError, match="max_cluster=.*with cluster='links' and fuse=True"):
            dataflow_plan(robot, multipliers=24, width=26, **{"max_cluster": 5, **bad})


def test_narrow_words_are_flagged_not_wrapped():
    robot = load_robot("puma560")
    plan = dataflow_plan(robot, multipliers=8, width=24)
    q, qd, qdd = random_states(robot, 200, seed=5)
    qd = qd.copy()
    # rates near the largest the qd ports hold: squared terms far outside the sampled envelope
    for j in range(robot.n):
        frac = plan.input_fracs[plan.input_names.index(f"qd{j + 1}")]
        qd[:7, j] = 0.9 * 2.0 ** (plan.width - 1 - frac)
    tau, ovf = dataflow_torques(plan, robot, q, qd, qdd)
    ref = ne_base(robot, q, qd, qdd)
    assert ovf[:7].any()
    ok = ~ovf
    assert _rel(tau[ok][7:], ref[ok][7:]) < 1e-4


def test_bad_parameters():
    robot = load_robot("puma560")
    with pytest.raises(RobocordicError, match="multipliers must be an integer >= 1"):
        dataflow_plan(robot, multipliers=0)
    with pytest.raises(RobocordicError, match="width must be an integer in 8..32"):
        dataflow_plan(robot, width=40)
    with pytest.raises(RobocordicError, match="adders=8 with cluster='links'"):
        dataflow_plan(robot, multipliers=24, adders=8, cluster="links")
    plan = dataflow_plan(robot, multipliers=32, width=16)
    with pytest.raises(ValueError, match="outside the range"):
        dataflow_inputs(plan, robot, np.zeros((1, 6)), np.full((1, 6), 1e4), np.zeros((1, 6)))
