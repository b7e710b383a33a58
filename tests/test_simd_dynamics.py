"""The dynamics unit (hdl.simd_dynamics): the CORDIC front end's RTL against its bit-exact model
(sim.bitexact.simd_dynamics) and the golden torques, and the state codes it takes."""

import math

import numpy as np
import pytest

from robocordic.gen.program import dynamics_inputs, dynamics_outputs, dynamics_program
from robocordic.gen.robot import load_robot
from robocordic.gen.testrobots import random_states, stanford
from robocordic.hdl.simd_dynamics import (N_STATE, angle_constants, cordic_config_for, element_places, state_codes,
                                          trig_frac)
from robocordic.sim.bitexact.simd import run
from robocordic.sim.bitexact.simd_dynamics import front_end_model
from robocordic.sim.golden.dynamics import ne_base
from robocordic.sim.simd_run import simulate_dynamics


@pytest.mark.parametrize("name", ["puma560", "stanford"])
def test_cordic_front_end_rtl_equals_model(name):
    robot = load_robot("puma560") if name == "puma560" else stanford()
    program = dynamics_program(robot)
    q, qd, qdd = random_states(robot, 3, seed=4)
    codes = state_codes(program, robot, q, qd, qdd)
    out, ovf, stream = simulate_dynamics(program, robot, codes, out_ready_prob=0.8, seed=2)
    arr_in, inv = front_end_model(program, robot, cordic_config_for(program), codes)
    ref, ref_ovf = run(program, arr_in)
    assert np.array_equal(out, ref) and not ovf.any() and not (ref_ovf | inv).any()
    # cos/sin from the CORDIC are within a few LSB of the float values
    host = dynamics_inputs(program, robot, q, qd, qdd)
    assert np.abs(arr_in - host).max() <= 4
    tau = dynamics_outputs(program, robot, out)
    gold = ne_base(robot, q, qd, qdd)
    assert (np.abs(tau - gold).max(axis=1) / np.abs(gold).max(axis=1)).max() <= 1e-3


def test_state_codes_and_front_end_model_without_rtl():
    robot = stanford()
    program = dynamics_program(robot)
    F = trig_frac(program)
    config = cordic_config_for(program)
    assert config.frac == F and config.width == F + 4
    q, qd, qdd = random_states(robot, 4, seed=9)
    codes = state_codes(program, robot, q, qd, qdd)
    layout, places = element_places(program, robot)
    assert codes.shape == (4, program.lanes, N_STATE * layout.slots)
    theta0, d0, pi = angle_constants(program, robot)
    assert pi == round(math.pi * 2 ** F) and len(theta0) == len(d0) == robot.n
    arr_in, inv = front_end_model(program, robot, config, codes)
    assert not inv.any()
    # cos/sin within a few LSB of the host's float values, d, qd and qdd passed through
    assert np.abs(arr_in - dynamics_inputs(program, robot, q, qd, qdd)).max() <= 4
    j, t = places[0]
    assert (arr_in[:, j, 5 * t + 3] == codes[:, j, N_STATE * t + 1]).all()
    with pytest.raises(ValueError, match="external"):
        element_places(dynamics_program(robot, external=True), robot)
