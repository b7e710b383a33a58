"""The Newton-Euler operations of gen.newton_euler_program: structure of what the builder holds and
the real inputs of the torque program."""

import numpy as np
import pytest

from robocordic.gen.newton_euler_program import DYN_INPUTS, NewtonEulerBuilder, dynamics_real_inputs
from robocordic.gen.robot import load_robot
from robocordic.gen.testrobots import chain, random_states
from robocordic.sim.golden.dynamics import RECURRENCES
from robocordic.sim.golden.recurrence import Trace, validate_trace


@pytest.mark.parametrize("robot,lanes,external", [(load_robot("puma560"), 8, False),
                                                  (chain(9, seed=6, prismatic="mixed"), 4, True)])
def test_builder_holds_every_recurrence_and_the_inputs(robot, lanes, external):
    b, layout, tau, schedules = NewtonEulerBuilder(robot, lanes, external).build()
    assert layout.n == robot.n and layout.lanes == lanes
    assert len(tau) == layout.slots
    assert [v.values for v in b.inputs[:len(DYN_INPUTS)]] == [f"{name}0" for name in DYN_INPUTS]
    assert len(b.inputs) == len(DYN_INPUTS) * layout.slots + (6 if external else 0)
    assert set(schedules) == {r.name for r in RECURRENCES}
    for name, sched in schedules.items():
        validate_trace(Trace.from_dict(sched))
        assert sched["direction"] == {r.name: r.direction for r in RECURRENCES}[name]


def test_real_inputs_place_every_joint():
    robot = chain(5, seed=2, prismatic="mixed")
    layout = NewtonEulerBuilder(robot, 2).layout
    q, qd, qdd = random_states(robot, 3, seed=1)
    vals = dynamics_real_inputs(robot, layout, q, qd, qdd)
    assert vals.shape == (3, 2, len(DYN_INPUTS) * layout.slots)
    for e, lk in enumerate(robot.links):
        j, t = layout.place(e)
        row = vals[:, j, len(DYN_INPUTS) * t:len(DYN_INPUTS) * (t + 1)]
        theta = lk.theta + (q[:, e] if lk.joint == "revolute" else np.zeros(3))
        d = lk.d + (q[:, e] if lk.joint == "prismatic" else np.zeros(3))
        np.testing.assert_array_equal(row, np.stack([np.cos(theta), np.sin(theta), d, qd[:, e], qdd[:, e]], axis=1))
    with pytest.raises(ValueError, match="external"):
        dynamics_real_inputs(robot, layout, q, qd, qdd, f_ext=[1.0, 0.0, 0.0])
