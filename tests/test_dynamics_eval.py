"""gen.dynamics_eval: the paper's step counts, the golden recurrences, recurrences on the array, the
states the array's input formats hold."""

import numpy as np

from robocordic.gen.dynamics_eval import (PAPER_PUMA_MULT_STEPS, dynamics_for, encodable_states,
                                          golden_recurrence, paper_add_steps, paper_mult_steps,
                                          recurrence_solution, relative_error)
from robocordic.gen.program import dynamics_inputs
from robocordic.gen.robot import load_robot
from robocordic.gen.testrobots import random_states
from robocordic.hdl.simd_dynamics import state_codes


def test_paper_steps():
    assert paper_mult_steps(6) == PAPER_PUMA_MULT_STEPS == 197
    assert paper_add_steps(6) == 183
    assert paper_mult_steps(1) == 116


def test_golden_recurrences():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(2, 5, 3))
    np.testing.assert_allclose(golden_recurrence("vecsum", "forward", v), np.cumsum(v, axis=1))
    m = rng.normal(size=(2, 4, 3, 3))
    fwd = golden_recurrence("matprod", "forward", m)
    np.testing.assert_allclose(fwd[:, 2], m[:, 0] @ m[:, 1] @ m[:, 2])
    back = golden_recurrence("matprod", "backward", m)
    np.testing.assert_allclose(back[:, 1], m[:, 1] @ m[:, 2] @ m[:, 3])
    np.testing.assert_allclose(golden_recurrence("matsum", "backward", m)[:, 0], m.sum(axis=1))


def test_recurrence_on_the_array_model():
    m = np.random.default_rng(2).uniform(-1, 1, (3, 4, 3, 3))
    y, ovf, program = recurrence_solution("matprod", "forward", m, lanes=2, width=24)
    assert program.lanes == 2 and not ovf.any()
    assert np.abs(y - golden_recurrence("matprod", "forward", m)).max() < 1e-4


def test_relative_error():
    gold = np.array([[1.0, -2.0], [4.0, 0.5]])
    assert relative_error(gold, gold) == 0.0
    assert abs(relative_error(gold + [[0.0, 0.02], [0.0, 0.0]], gold) - 0.01) < 1e-12


def test_encodable_states_are_those_the_converters_accept():
    """The rows ``encodable_states`` passes are exactly those the front end's and the array's input
    converters (state_codes, dynamics_inputs) accept on their own."""
    robot = load_robot("puma560")
    program = dynamics_for(robot, 8, 32, False, 1, "uniform")
    q, qd, qdd = random_states(robot, 6, seed=3)
    q[1, 0], qd[3, 2], qdd[4, 5] = 1e6, 1e5, -1e7
    for trig, convert in (("cordic", state_codes), ("host", dynamics_inputs)):
        fits = encodable_states(program, robot, q, qd, qdd, trig=trig)
        for k in range(len(q)):
            try:
                convert(program, robot, q[k:k + 1], qd[k:k + 1], qdd[k:k + 1])
                accepted = True
            except ValueError:
                accepted = False
            assert fits[k] == accepted, (trig, k)
    assert not encodable_states(program, robot, q, qd, qdd)[[1, 3, 4]].any()


def test_eval_dynamics_answers_a_state_outside_the_range_alone(tmp_path, cli):
    robot = load_robot("puma560")
    q, qd, qdd = random_states(robot, 4, seed=5)
    states = np.stack([q, qd, qdd], axis=1)
    np.save(tmp_path / "good.npy", states[[0, 2, 3]])
    states[1, 1, 2] = 1e5                    # qd3 far outside the array's input format
    np.save(tmp_path / "s.npy", states)
    common = ["eval", "dynamics", "--backend", "model"]
    cli.ok([*common, "--in", str(tmp_path / "good.npy"), "--out", str(tmp_path / "good_t.npy")])
    code, _out, err = cli.run([*common, "--in", str(tmp_path / "s.npy"), "--out", str(tmp_path / "t.npy")])
    assert code == 0, err
    assert "1 of 4 states outside the input range" in err and "row 1 of" in err
    tau = np.load(tmp_path / "t.npy")
    assert np.isnan(tau[1]).all()
    np.testing.assert_array_equal(tau[[0, 2, 3]], np.load(tmp_path / "good_t.npy"))
