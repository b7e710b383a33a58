"""Rebinding a scheduled plan: the same arithmetic and timing, fewer operand multiplexer inputs."""

import collections

import numpy as np
import pytest

from robocordic.gen.dataflow_binding import bind_operands, multiplexer_inputs
from robocordic.gen.ne_dataflow import dataflow_inputs, dataflow_plan
from robocordic.gen.robot import load_robot
from robocordic.gen.testrobots import chain, random_states
from robocordic.hdl.dataflow_plan import UNIT_CLASS
from robocordic.sim.bitexact import dataflow as model


@pytest.mark.parametrize("cluster, fuse", [(0, False), (6, False), ("links", False), ("links", True)])
def test_binding_keeps_times_clusters_and_values(cluster, fuse):
    robot = load_robot("puma560")
    plan = dataflow_plan(robot, multipliers=24, width=26, cluster=cluster, bind=False, fuse=fuse)
    bound = bind_operands(plan)                      # a DataflowPlan: its checks passed
    for op, new in zip(plan.ops, bound.ops):
        assert (op.kind, op.shift, op.time, op.c) == (new.kind, new.shift, new.time, new.c)
        assert plan.home_of(op) == bound.home_of(new)
        assert collections.Counter((op.a, op.b)) == collections.Counter((new.a, new.b))
    q, qd, qdd = random_states(robot, 200, seed=9)
    codes = dataflow_inputs(plan, robot, q, qd, qdd)
    for want, got in zip(model.run(plan, codes), model.run(bound, codes)):
        np.testing.assert_array_equal(got, want)
    assert plan.output_time == bound.output_time


def test_binding_shrinks_the_multiplexers():
    robot = load_robot("puma560")
    plan = dataflow_plan(robot, multipliers=24, width=26, bind=False)
    bound = bind_operands(plan)
    # counted from the multiplexers' inputs, as the hardware builds them
    count = lambda p: sum(len(v) for v in p.operand_sources().values())
    assert count(bound) == multiplexer_inputs(bound) < 0.9 * count(plan)
    # a port never has more inputs than operations in the interval
    sizes = collections.Counter()
    for op in bound.ops:
        sizes[(UNIT_CLASS[op.kind], op.unit)] += 1
    assert all(len(v) <= sizes[key[:2]] for key, v in bound.operand_sources().items())


def test_small_robot_binding_is_checked_by_the_plan():
    plan = dataflow_plan(chain(2, seed=3), multipliers=3, bind=False)
    assert multiplexer_inputs(bind_operands(plan, spread=0.0)) <= multiplexer_inputs(plan)
