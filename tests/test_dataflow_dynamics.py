"""Joint states to torques through the CORDIC front end and the dataflow core."""

import numpy as np
import pytest

from robocordic.gen.ne_dataflow import dataflow_outputs, dataflow_plan, dataflow_states, dataflow_torques
from robocordic.gen.robot import load_robot
from robocordic.gen.testrobots import chain, random_states, stanford
from robocordic.hdl.dataflow_dynamics import DataflowDynamics, front_end_config
from robocordic.sim.bitexact import dataflow as model
from robocordic.sim.dataflow_run import run_dynamics
from robocordic.sim.golden.dynamics import ne_base


def _rel(tau, ref):
    return float(np.abs(tau - ref).max() / np.abs(ref).max())


@pytest.mark.parametrize("robot", [load_robot("puma560"), stanford()], ids=["puma560", "stanford"])
def test_rtl_equals_model_and_golden(robot):
    plan = dataflow_plan(robot, multipliers=16)
    q, qd, qdd = random_states(robot, 8, seed=6)
    states = dataflow_states(plan, robot, q, qd, qdd)
    out, ovf, run = run_dynamics(plan, robot, states, in_valid_prob=0.7, out_ready_prob=0.6, seed=2)
    codes, invalid = model.front_end(plan, robot, front_end_config(plan), states)
    want, want_ovf = model.run(plan, codes)
    np.testing.assert_array_equal(out, want)
    np.testing.assert_array_equal(ovf, want_ovf | invalid)
    assert not ovf.any()
    assert _rel(dataflow_outputs(plan, out), ne_base(robot, q, qd, qdd)) < 1e-6


def test_interval_and_latency_at_full_rate_are_the_properties():
    robot = load_robot("puma560")
    plan = dataflow_plan(robot, multipliers=16)
    dut = DataflowDynamics(plan, robot)
    dut._MustUse__silence = True
    q, qd, qdd = random_states(robot, 6, seed=1)
    out, ovf, run = run_dynamics(plan, robot, dataflow_states(plan, robot, q, qd, qdd))
    assert set(np.diff(run.in_cycles)) == {dut.initiation_interval} == {plan.ii}
    assert {o - i for i, o in zip(run.in_cycles, run.out_cycles)} == {dut.latency}


def test_model_torques_over_many_states():
    robot = load_robot("puma560")
    plan = dataflow_plan(robot, multipliers=16)
    q, qd, qdd = random_states(robot, 2000, seed=11)
    tau, ovf = dataflow_torques(plan, robot, q, qd, qdd)
    assert not ovf.any() and _rel(tau, ne_base(robot, q, qd, qdd)) < 1e-6


@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")   # never elaborated
def test_errors():
    robot = load_robot("puma560")
    plan = dataflow_plan(robot, multipliers=16)
    with pytest.raises(ValueError, match="are not the link-NE inputs of"):
        DataflowDynamics(plan, chain(3, seed=1))
    with pytest.raises(ValueError, match="outside the range"):
        dataflow_states(plan, robot, np.full((1, 6), 5.0), np.zeros((1, 6)), np.zeros((1, 6)))
    with pytest.raises(Exception, match="trig must be 'cordic' or 'host'"):
        dataflow_torques(plan, robot, np.zeros((1, 6)), np.zeros((1, 6)), np.zeros((1, 6)), trig="numpy")
