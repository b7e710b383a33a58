"""Golden kinematics: FK against explicit DH products, closed-form IK round trips, indicators, refusals."""

import math

import numpy as np
import pytest

from robocordic.gen.robot import Link, Robot, chain, load_robot
from robocordic.sim.golden import kinematics as kin

PUMA = load_robot("puma560")


def random_q(n, seed):
    return np.random.default_rng(seed).uniform(-np.pi, np.pi, (n, 6))


def test_fkine_matches_explicit_product_and_broadcasts():
    robot = chain(4, seed=5, joints="mixed")
    q = np.random.default_rng(1).uniform(-1, 1, (3, 2, 4))
    T = kin.fkine(robot, q)
    assert T.shape == (3, 2, 4, 4)
    for idx in np.ndindex(3, 2):
        M = np.eye(4)
        for i, link in enumerate(robot.links):
            theta = link.theta + (q[idx][i] if link.joint == "revolute" else 0.0)
            d = link.d + (q[idx][i] if link.joint == "prismatic" else 0.0)
            ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(link.alpha), math.sin(link.alpha)
            M = M @ np.array([[ct, -st * ca, st * sa, link.a * ct], [st, ct * ca, -ct * sa, link.a * st],
                              [0, sa, ca, d], [0, 0, 0, 1]])
        np.testing.assert_allclose(T[idx], M, atol=1e-14)
    np.testing.assert_allclose(kin.fkine_all(robot, q)[..., -1, :, :], T, atol=0)


def test_puma_home_pose_by_hand():
    # q = 0 in Lee's frames, by hand from the DH table: x1 = x0, z1 = R_x(-90) z0 = +y0 (d2 along +y0);
    # x2 = x0 (a2 along +x0), z2 = y0, y2 = -z0; z3 = R_x(+90) z2 = -y2 = +z0 (d4 upwards, a3 along x0);
    # z4 = y0, z5 = z0, z6 = z0 (d6 upwards).  So p = (a2 + a3, d2, d4 + d6), a = (0, 0, 1).
    T = kin.fkine(PUMA, np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [0.4318 - 0.02032, 0.14909, 0.43307 + 0.05625], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0, 0, 1], atol=1e-15)


def test_fk_of_ik_reproduces_pose_in_all_configurations():
    q = random_q(500, 0)
    T = kin.fkine(PUMA, q)
    Q = kin.ikine_puma(PUMA, T)
    assert Q.shape == (500, 8, 6) and not np.isnan(Q).any()
    assert np.abs(kin.fkine(PUMA, Q) - T[:, None]).max() <= 1e-9
    assert np.all(np.abs(Q) <= np.pi)


def test_generating_joint_vector_is_among_the_8_and_indicators_pick_it():
    q = random_q(500, 1)
    T = kin.fkine(PUMA, q)
    Q = kin.ikine_puma(PUMA, T)
    dist = np.abs(kin.wrap_angle(Q - q[:, None])).max(axis=-1)      # (N, 8)
    assert dist.min(axis=1).max() < 1e-7
    # the 8 solutions are distinct
    for i in range(8):
        for j in range(i + 1, 8):
            assert np.median(np.abs(kin.wrap_angle(Q[:, i] - Q[:, j])).max(-1)) > 1e-3
    k = np.array([kin.config_index(c) for c in kin.config_indicators(PUMA, q)])
    assert np.abs(kin.wrap_angle(Q[np.arange(len(q)), k] - q)).max() < 1e-7


@pytest.mark.parametrize("config", [(a, e, w, f) for a in (1, -1) for e in (1, -1)
                                    for w in (1, -1) for f in (1, -1)])
def test_indicators_round_trip(config):
    T = kin.fkine(PUMA, random_q(200, 2))
    q = kin.ikine_puma(PUMA, T, config)
    assert q.shape == (200, 6)
    arm, elbow, wrist, flip = config
    expected = (arm, elbow, wrist if flip < 0 else -wrist, -1)
    assert (kin.config_indicators(PUMA, q) == expected).all()
    if flip > 0:   # FLIP = +1 is the other wrist encoding: (theta4 + pi, -theta5, theta6 + pi)
        q0 = kin.ikine_puma(PUMA, T, (arm, elbow, wrist, -1))
        np.testing.assert_allclose(kin.wrap_angle(q[:, [3, 5]] - q0[:, [3, 5]] - np.pi), 0, atol=1e-9)
        np.testing.assert_allclose(q[:, 4], -q0[:, 4], atol=1e-12)


def test_lee_arm_and_elbow_definitions():
    # Independent geometric meaning: ARM = +1 (right arm) puts the wrist centre behind the joint-1
    # axis's plane through the shoulder offset: u = C1 px + S1 py < 0 (Lee's sign convention).
    q = random_q(300, 3)
    T = kin.fkine(PUMA, q)
    p = T[:, :3, 3] - 0.05625 * T[:, :3, 2]
    u = np.cos(q[:, 0]) * p[:, 0] + np.sin(q[:, 0]) * p[:, 1]
    arm = kin.config_indicators(PUMA, q)[:, 0]
    assert (np.sign(u) == -arm).all()


def test_unreachable_and_singular_poses_flagged():
    T = kin.fkine(PUMA, random_q(3, 4))
    far = T.copy()
    far[0, :3, 3] *= 10.0                                   # out of reach
    far[1, :3, 3] = T[1, :3, 2] * 0.05625 + [0.01, 0.0, 0.3]   # wrist centre at r = 0.01 < d2
    sol = kin.ikine_puma(PUMA, far, full=True)
    assert np.isnan(sol.q[0]).all() and (sol.reason[0] & kin.UNREACHABLE_ELBOW).all()
    assert np.isnan(sol.q[1]).all() and (sol.reason[1] & kin.UNREACHABLE_SHOULDER).all()
    assert not np.isnan(sol.q[2]).any() and (sol.reason[2] == 0).all()
    assert sol.unreachable[0].all() and not sol.unreachable[2].any()
    assert "out of reach" in kin.reason_text(sol.reason[0, 0])
    q = random_q(1, 5)[0]
    q[4] = 0.0                                               # wrist singularity
    sol = kin.ikine_puma(PUMA, kin.fkine(PUMA, q), full=True)
    arm, elbow = kin.config_indicators(PUMA, q)[:2]
    same_arm = [i for i, c in enumerate(kin.CONFIGS) if c[:2] == (arm, elbow)]
    assert (sol.reason[same_arm] & kin.SINGULAR_WRIST).all() and sol.singular[same_arm].all()
    # only theta4 + theta6 is determined, but the pose is still reproduced
    assert np.abs(kin.fkine(PUMA, sol.q) - kin.fkine(PUMA, q)).max() <= 1e-9


def test_another_puma_geometry_works():
    links = [Link("revolute", -np.pi / 2, 0, 0, 0), Link("revolute", 0, 0.6, 0.2, 0),
             Link("revolute", np.pi / 2, 0.05, 0, 0), Link("revolute", -np.pi / 2, 0, 0.5, 0),
             Link("revolute", np.pi / 2, 0, 0, 0), Link("revolute", 0, 0, 0.1, 0)]
    robot = Robot("puma-like", np.array([0, 0, -9.81]), links)
    q = random_q(300, 6)
    T = kin.fkine(robot, q)
    Q = kin.ikine_puma(robot, T)
    assert np.abs(kin.fkine(robot, Q) - T[:, None]).max() <= 1e-9


def test_other_geometries_refused_clearly():
    with pytest.raises(ValueError, match="needs 6 links"):
        kin.ikine_puma(chain(5), np.eye(4))
    bad = list(PUMA.links)
    bad[4] = Link("revolute", np.pi / 2, 0.01, 0, 0)
    with pytest.raises(ValueError, match=r"link 5 a = 0.01 m; PUMA geometry needs a5 = 0"):
        kin.ikine_puma(Robot("x", PUMA.gravity, bad), np.eye(4))
    bad = list(PUMA.links)
    bad[1] = Link("revolute", 0.1, 0.4318, 0.149, 0)
    with pytest.raises(ValueError, match=r"link 2 alpha"):
        kin.puma_geometry(Robot("x", PUMA.gravity, bad))


def test_bad_poses_rejected_clearly():
    T = kin.fkine(PUMA, random_q(3, 7))
    with pytest.raises(ValueError, match=r"shape \(N, 4, 4\)"):
        kin.ikine_puma(PUMA, T[:, :3])
    bad = T.copy()
    bad[2, 0, 0] = np.nan
    with pytest.raises(ValueError, match="pose 2: contains NaN"):
        kin.ikine_puma(PUMA, bad)
    bad = T.copy()
    bad[1, :3, :3] *= 1.01
    with pytest.raises(ValueError, match="pose 1: rotation part"):
        kin.ikine_puma(PUMA, bad)
    bad = T.copy()
    bad[0, 3, 0] = 1
    with pytest.raises(ValueError, match="pose 0: bottom row"):
        kin.ikine_puma(PUMA, bad)
    with pytest.raises(ValueError, match="config must be"):
        kin.ikine_puma(PUMA, T, (1, 1, 0, 1))
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 6\)"):
        kin.fkine(PUMA, np.zeros(5))


def test_robotics_toolbox_agrees_with_lee_table():
    rtb = pytest.importorskip("roboticstoolbox")
    bot = rtb.DHRobot([rtb.RevoluteDH(d=lk.d, a=lk.a, alpha=lk.alpha) for lk in PUMA.links])
    q = random_q(20, 8)
    ours = kin.fkine(PUMA, q)
    for i in range(len(q)):
        np.testing.assert_allclose(bot.fkine(q[i]).A, ours[i], atol=1e-12)


def test_cli_eval_ik_and_fk_round_trip(tmp_path, cli):
    q = random_q(6, 9)
    np.savetxt(tmp_path / "q.csv", q, delimiter=",")
    cli.ok(["eval", "fk", "--in", str(tmp_path / "q.csv"), "--out", str(tmp_path / "T.npy")])
    T = np.load(tmp_path / "T.npy")
    np.testing.assert_allclose(T, kin.fkine(PUMA, q), atol=1e-15)
    T[2, :3, 3] *= 10                                     # unreachable: a NaN row and a reason
    np.save(tmp_path / "T.npy", T)
    for backend in ("golden", "graph"):
        code, _out, err = cli.run(["eval", "ik", "--backend", backend, "--in", str(tmp_path / "T.npy"),
                                   "--out", str(tmp_path / f"Q_{backend}.csv")])
        assert code == 0, err
        assert "pose 2" in err and "unreachable" in err
        Q = np.loadtxt(tmp_path / f"Q_{backend}.csv", delimiter=",").reshape(6, 8, 6)
        assert np.isnan(Q[2]).all() and not np.isnan(Q[[0, 1, 3, 4, 5]]).any()
        ok = [0, 1, 3, 4, 5]
        np.testing.assert_allclose(kin.fkine(PUMA, Q[ok]), np.repeat(T[ok, None], 8, axis=1), atol=1e-9)
    cli.ok(["eval", "ik", "--config", "left,below,up,flip", "--in", str(tmp_path / "T.npy"),
            "--out", str(tmp_path / "Q1.npy")])
    np.testing.assert_array_equal(np.load(tmp_path / "Q1.npy"), kin.ikine_puma(PUMA, T, (-1, -1, -1, 1)))
    assert "WRIST must be" in cli.error(["eval", "ik", "--config", "1,1,sideways,1", "--in",
                                         str(tmp_path / "T.npy"), "--out", str(tmp_path / "Q1.npy")])
    bad = T.copy()
    bad[0, :3, :3] *= 2
    np.save(tmp_path / "bad.npy", bad)
    assert "pose 0: rotation part" in cli.error(["eval", "ik", "--in", str(tmp_path / "bad.npy"),
                                                 "--out", str(tmp_path / "Q1.npy")])
    for backend in ("golden", "model", "verilator"):      # a waveform only from the Amaranth simulation
        assert "--vcd needs --backend rtl" in cli.error(["eval", "ik", "--backend", backend, "--vcd",
                                                         str(tmp_path / "w.vcd"), "--in", str(tmp_path / "T.npy"),
                                                         "--out", str(tmp_path / "Q2.npy")])
        assert not (tmp_path / "Q2.npy").exists()


def test_robotics_toolbox_numerical_ik_lands_on_one_of_our_8():
    rtb = pytest.importorskip("roboticstoolbox")
    bot = rtb.DHRobot([rtb.RevoluteDH(d=lk.d, a=lk.a, alpha=lk.alpha) for lk in PUMA.links])
    rng = np.random.default_rng(10)
    T = kin.fkine(PUMA, random_q(10, 11))
    Q = kin.ikine_puma(PUMA, T)
    for i in range(len(T)):
        sol = bot.ikine_LM(T[i], q0=rng.uniform(-3, 3, 6), ilimit=100, slimit=50, tol=1e-12)
        assert sol.success
        assert np.abs(kin.wrap_angle(Q[i] - sol.q)).max(axis=-1).min() < 1e-5
