"""gen.ik_coverage: the share of closed-form results the IK pipeline returns, on uniformly random
joint vectors with no margins, and the sorting of the rest."""

import numpy as np
import pytest

from robocordic.gen.ik_coverage import coverage, joint_differences
from robocordic.gen.ik_plan import build_ik_plan
from robocordic.gen.robot import load_robot
from robocordic.hdl.cordic_config import CordicConfig


@pytest.fixture(scope="module")
def puma():
    return load_robot("puma560")


def test_joint_differences_compare_the_wrist_sum_where_singular():
    q = np.array([[0.1, 0.2, 0.3, 1.0, 0.0, -0.5]])
    ref = np.array([[0.1, 0.2, 0.3, 0.0, 0.0, 0.5]])       # the same theta4 + theta6
    assert joint_differences(q, ref, np.array([True])).max() == pytest.approx(0.0, abs=1e-15)
    assert joint_differences(q, ref, np.array([False])).max() == pytest.approx(1.0)
    # wrapped: -pi and pi are the same angle
    assert joint_differences(np.array([[np.pi] * 6]), np.array([[-np.pi] * 6]), np.array([False])).max() < 1e-12


def test_the_default_pipeline_answers_the_whole_workspace(puma):
    """24 bits: nothing refused, every answer reaches its pose (3.4 um, 2.2e-6 in rotation
    entries at most), and at least 98.5 % of the closed form's results within 1e-4 rad; what is
    further lies near the shoulder cylinder, the stretched elbow or theta5 = 0."""
    cov = coverage(build_ik_plan(puma), puma, 400, seed=3)
    assert cov["results"] == 8 * 400
    assert sum(cov["refused"].values()) == 0
    assert cov["share"] >= 0.985, cov
    assert cov["max_fk_position_mm"] <= 0.005 and cov["max_fk_orientation"] <= 5e-6, cov
    assert cov["covered"] + cov["wrist_label"] + sum(cov["inaccurate"].values()) == cov["results"]
    assert cov["inaccurate"]["elsewhere"] <= 0.002 * cov["results"], cov
    assert cov["max_error_rad"] <= 1e-4 < cov["max_inaccurate_error_rad"] <= 1e-2, cov
    assert len(cov["per_config"]) == 8 and min(cov["per_config"]) >= 0.97


def test_wider_pipelines_cover_everything(puma):
    """28 bits: every closed-form result within 1e-4 rad (the 24-bit misses are rounding amplified
    near the boundaries, not a structural gap)."""
    plan = build_ik_plan(puma, base_config=CordicConfig(width=28, frac=25))
    cov = coverage(plan, puma, 300, seed=4)
    assert cov["share"] == 1.0, cov


def test_rounded_poses_are_what_the_pipeline_receives(puma):
    """``rounded_poses``: every field within half an LSB of the pose and encoded to the same codes."""
    from robocordic.sim.bitexact.pipeline import rounded_poses
    from robocordic.gen.ik_workspace import uniform_joints
    from robocordic.sim.bitexact.pipeline import encode_poses
    from robocordic.sim.golden import kinematics as kin
    plan = build_ik_plan(puma)
    T = kin.fkine(puma, uniform_joints(puma, 50, np.random.default_rng(7)))
    R = rounded_poses(plan, T)
    ones = np.ones((50, 4))
    a, b = encode_poses(plan, T, ones), encode_poses(plan, R, ones)
    assert all(np.array_equal(a[f], b[f]) for f in plan.input_formats)
    lsb = 2.0 ** -plan.input_formats["px"].frac
    assert 0 < np.abs(R - T).max() <= lsb / 2
    assert np.array_equal(R[:, 3], T[:, 3])


def test_internal_bits_bring_the_pipeline_to_its_input(puma):
    """24-bit ports: the default 3 internal bits (27-bit words) answer more of the workspace
    within 1e-4 rad than all-24-bit words on the same joint vectors, and at least 99.7 % within
    1e-4 rad of the closed form of the rounded pose the pipeline receives; the rest of the misses
    are the rounding of the pose itself (``input_limited``)."""
    wide = build_ik_plan(puma)
    narrow = build_ik_plan(puma, internal_bits=0)
    assert (wide.width, wide.word_width, narrow.word_width) == (24, 27, 24)
    assert {f.width for f in wide.output_formats.values()} == {24}
    assert {f.width for f in wide.input_formats.values()} == {24}
    cov3, cov0 = (coverage(p, puma, 600, seed=5) for p in (wide, narrow))
    assert cov3["covered"] > cov0["covered"], (cov3, cov0)
    assert cov3["share_own_input"] >= 0.997, cov3
    assert cov3["input_limited"] == cov0["input_limited"] > 0
