"""IK status codes: every answer flagged ok reaches its pose (checked by the golden FK), at and near the
wrist singularity too; out-of-range poses are reported per row; the input format holds the robot's reach."""

import math

import numpy as np
import pytest

from robocordic.gen.ik_eval import golden_solutions, graph_solutions, pipeline_solutions
from robocordic.gen.ik_formats import reach_bound
from robocordic.gen.ik_plan import build_ik_plan
from robocordic.gen.ik_workspace import sample_workspace
from robocordic.gen.robot import load_robot
from robocordic.hdl.fixed import FixedFormat
from robocordic.sim.golden import kinematics as kin

#: The README's accuracy: FK position residual (mm) and rotation-matrix entries.
POS_MM, ROT = 0.05, 1e-3
THETA5 = (0.0, 1e-7, -1e-7, 1e-5, 1e-3, -1e-3)


@pytest.fixture(scope="module")
def robot():
    return load_robot("puma560")


def _poses(robot, per_theta5=12, ordinary=24, seed=5):
    """Joint vectors with theta5 in :data:`THETA5` and ordinary ones, and their poses (golden FK)."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1.5, 1.5, (len(THETA5) * per_theta5 + ordinary, 6))
    q[:len(THETA5) * per_theta5, 4] = np.repeat(THETA5, per_theta5)
    return q, kin.fkine(robot, q)


def _misses(robot, angles, T):
    """Answers whose golden FK misses the pose: (N, K) bool (NaN answers count as missing)."""
    finite = np.isfinite(angles).all(axis=-1)
    back = kin.fkine(robot, np.where(finite[..., None], angles, 0.0))
    pos = 1000 * np.linalg.norm(back[..., :3, 3] - T[:, None, :3, 3], axis=-1)
    rot = np.abs(back[..., :3, :3] - T[:, None, :3, :3]).max(axis=(-1, -2))
    return ~finite | (pos > POS_MM) | (rot > ROT)


def test_status_helpers_follow_the_severity_order():
    ok, w, u, r = kin.IK_OK, kin.IK_WRIST_SINGULAR, kin.IK_UNREACHABLE, kin.IK_OUT_OF_RANGE
    np.testing.assert_array_equal(kin.worst_status([ok, w, u, ok], [w, ok, w, r]), [w, w, u, r])
    reason = np.array([0, kin.SINGULAR_WRIST, kin.SINGULAR_WRIST | kin.UNREACHABLE_ELBOW,
                       kin.SINGULAR_SHOULDER, kin.SINGULAR_ELBOW | kin.SINGULAR_SHOULDER])
    np.testing.assert_array_equal(kin.status_of_reason(reason),
                                  [ok, w, u, kin.IK_SHOULDER_SINGULAR, kin.IK_ELBOW_BOUNDARY])
    assert kin.status_counts([[0, 1], [0, 4]]) == "2 ok, 1 wrist-singular, 1 unreachable"


@pytest.mark.parametrize("backend", ["model", "rtl"])
def test_every_answer_reaches_the_pose(robot, backend):
    plan = build_ik_plan(robot)
    q, T = _poses(robot) if backend == "model" else _poses(robot, per_theta5=1, ordinary=1)
    angles, status = pipeline_solutions(plan, T, np.array(kin.CONFIGS), backend)
    ok = status == kin.IK_OK
    miss = _misses(robot, angles, T)
    assert not (ok & miss).any(), np.argwhere(ok & miss)
    # wrist-singular answers too: theta6 is computed for the theta4 the pipeline returns
    singular = status == kin.IK_WRIST_SINGULAR
    assert singular.any() and not (singular & miss).any(), np.argwhere(singular & miss)
    # the singular flag is raised where theta5 = 0 (the configurations that keep theta5 = 0 are
    # the joint vector's own arm and elbow), and most answers are ordinary
    exact = np.abs(q[:, 4]) == 0
    assert (status[exact] == kin.IK_WRIST_SINGULAR).sum() >= 2 * exact.sum()
    assert ok.mean() > 0.5
    if backend == "rtl":
        model_angles, model_status = pipeline_solutions(plan, T, np.array(kin.CONFIGS), "model")
        np.testing.assert_array_equal(status, model_status)
        np.testing.assert_array_equal(angles, model_angles)


def test_golden_and_graph_status(robot):
    q, T = _poses(robot)
    angles, status = golden_solutions(robot, T)
    # the closed form's wrist-singular answers are members of the family: they reach the pose too
    assert not (_misses(robot, angles, T) & np.isin(status, (kin.IK_OK, kin.IK_WRIST_SINGULAR))).any()
    assert (status[q[:, 4] == 0] == kin.IK_WRIST_SINGULAR).any()
    g_angles, g_status = graph_solutions(robot, T)
    assert not (_misses(robot, g_angles, T) & (g_status == kin.IK_OK)).any()
    # the graph's status is never better than the closed form's
    assert (kin.worst_status(g_status, status) == g_status).all()
    # ... and its wrist-singular answers (theta6 computed for the theta4 returned) reach the pose
    singular = g_status == kin.IK_WRIST_SINGULAR
    assert singular.any() and np.isfinite(g_angles[singular]).all()
    assert not (_misses(robot, g_angles, T) & singular).any()


def test_out_of_range_pose_is_reported_per_row(robot):
    plan = build_ik_plan(robot)
    _q, T = _poses(robot, per_theta5=0, ordinary=3)
    far = T.copy()
    far[1, 0, 3] = 5.0
    angles, status = pipeline_solutions(plan, far, np.array(kin.CONFIGS), "model")
    assert (status[1] == kin.IK_OUT_OF_RANGE).all() and np.isnan(angles[1]).all()
    ref_angles, ref_status = pipeline_solutions(plan, T[[0, 2]], np.array(kin.CONFIGS), "model")
    np.testing.assert_array_equal(angles[[0, 2]], ref_angles)
    np.testing.assert_array_equal(status[[0, 2]], ref_status)


def test_arms_of_any_reach_fit_the_input_format(robot, tmp_path):
    geom = kin.puma_geometry(robot)
    assert reach_bound(geom) == pytest.approx(math.hypot(geom.d2, geom.a2 + geom.L) + geom.d6)
    plan = build_ik_plan(robot)
    assert plan.length_log2 == 0 and set(plan.input_formats.values()) == {FixedFormat(24, 22)}
    # the PUMA 560 scaled by 3 (reach 2.8 m): positions in units of 4 m, the same formats
    text = "name = \"puma3x\"\n"
    for link in robot.links:
        text += (f"[[link]]\njoint = \"revolute\"\nalpha = {link.alpha!r}\na = {3 * link.a!r}\n"
                 f"d = {3 * link.d!r}\ntheta = 0.0\n")
    (tmp_path / "puma3x.toml").write_text(text)
    big = load_robot(str(tmp_path / "puma3x.toml"))
    big_plan = build_ik_plan(big, samples=1000)
    assert big_plan.length_log2 == 2 and big_plan.input_formats == plan.input_formats
    _q, T, _configs = sample_workspace(big, 40, np.random.default_rng(3))
    angles, status = pipeline_solutions(big_plan, T, np.array(kin.CONFIGS), "model")
    assert (status == kin.IK_OK).mean() > 0.8
    assert not (_misses(big, angles, T) & (status == kin.IK_OK)).any()
    # a pose beyond the 3x arm's reach but within 2 m * 4 is computed (and unreachable)
    far = T[:1].copy()
    far[0, 0, 3] = 5.0
    _a, far_status = pipeline_solutions(big_plan, far, np.array(kin.CONFIGS), "model")
    assert (far_status == kin.IK_UNREACHABLE).all()


def test_cli_status_file_and_summary(tmp_path, cli, robot):
    q = np.array([[0.3, -0.5, 0.4, 0.2, 0.0, 0.1], [0.3, -0.5, 0.4, 0.2, 0.7, 0.1]])
    T = kin.fkine(robot, q)
    T[1, 0, 3] = 5.0
    np.save(tmp_path / "T.npy", T)
    code, _out, err = cli.run(["eval", "ik", "--backend", "model", "--in", str(tmp_path / "T.npy"),
                               "--out", str(tmp_path / "q.csv"), "--status", str(tmp_path / "s.csv")])
    assert code == 0, err
    status = np.loadtxt(tmp_path / "s.csv", delimiter=",", dtype=np.int64)
    assert status.shape == (2, 8) and (status[1] == kin.IK_OUT_OF_RANGE).all()
    assert (status[0] == kin.IK_WRIST_SINGULAR).sum() == 2
    assert "6 ok, 2 wrist-singular, 8 out-of-range" in err and "px = 5" in err
    angles = np.loadtxt(tmp_path / "q.csv", delimiter=",").reshape(2, 8, 6)
    assert not (_misses(robot, angles[:1], T[:1]) & (status[:1] == kin.IK_OK)).any()
    code, _out, err = cli.run(["eval", "ik", "--config", "1,1,1,-1", "--in", str(tmp_path / "T.npy"),
                               "--out", str(tmp_path / "g.npy"), "--status", str(tmp_path / "g_s.npy")])
    assert code == 0, err
    np.testing.assert_array_equal(np.load(tmp_path / "g_s.npy"),
                                  kin.ikine_puma(robot, T, (1, 1, 1, -1), full=True).status)
    assert "--status" in cli.error(["eval", "ik", "--in", str(tmp_path / "T.npy"), "--out",
                                    str(tmp_path / "x.npy"), "--status", str(tmp_path / "s.txt")])
