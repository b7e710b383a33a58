"""The PUMA IK task graph against the closed form, its size/depth targets, domains and generality."""

import numpy as np
import pytest

from robocordic.gen.ik_workspace import boundary_poses
from robocordic.gen.puma_ik import graph_ikine, puma_ik_graph, workspace_ranges
from robocordic.gen.robot import Link, Robot, load_robot
from robocordic.sim.golden import kinematics as kin

PUMA = load_robot("puma560")


def poses(robot, n, seed):
    q = np.random.default_rng(seed).uniform(-np.pi, np.pi, (n, 6))
    return q, kin.fkine(robot, q)


@pytest.mark.parametrize("sqrt, ccms, depth", [("normalised", 28, 11), ("centred", 27, 12),
                                               ("direct", 24, 11)])
def test_size_and_depth(sqrt, ccms, depth):
    """The paper's decomposition has 25 CCMs of depth 18; the graph is shallower.  Two more CCMs turn
    the wrist's theta6 by theta4 (a solution at the wrist singularity); the normalised roots form
    rho^2 and K' from the wrist centre (two more linear CCMs, two fewer for the centred elbow root)."""
    g = puma_ik_graph(PUMA, sqrt=sqrt)
    assert len(g.ccms) == ccms
    assert g.depth() == depth < 18
    names = {n.name for n in g.ccms}
    assert {"wc_x", "wc_y", "wc_z", "s6", "c6"} <= names      # p - d6 a is part of the graph
    allowed = {"neg", "neg_if", "neg_if_negative"} | ({"normalise", "denormalise"} if sqrt == "normalised" else set())
    assert {n.op[0] for n in g.nodes.values() if n.kind == "switch"} == allowed


@pytest.mark.parametrize("sqrt", ["normalised", "centred", "direct"])
def test_graph_equals_closed_form_all_configurations(sqrt):
    g = puma_ik_graph(PUMA, sqrt=sqrt)
    _, T = poses(PUMA, 400, 0)
    q_graph, flags = graph_ikine(g, T, full=True)
    q_ref = kin.ikine_puma(PUMA, T)
    ok = ~flags["domain"]           # outside the PE's domain the hardware flags the pose; float still agrees
    diff = np.abs(kin.wrap_angle(q_graph - q_ref))
    assert diff[ok].max() <= 1e-9
    assert np.nanmax(diff) <= 1e-9
    assert ok.mean() == 1.0 if sqrt == "normalised" else ok.mean() > (0.6 if sqrt == "centred" else 0.4)


def test_normalised_graph_stays_in_every_domain_at_the_boundaries():
    """On and next to the shoulder, elbow and wrist boundaries, every CCM of the default graph stays
    inside its PE's domain for all 8 configurations, and the graph equals the closed form."""
    T = boundary_poses(PUMA, 600, np.random.default_rng(7))
    q_graph, flags = graph_ikine(puma_ik_graph(PUMA), T, full=True)
    assert not flags["domain"].any()
    q_ref = kin.ikine_puma(PUMA, T)
    both = np.isfinite(q_ref).all(-1) & ~flags["singular"]
    assert both.mean() > 0.95
    assert np.abs(kin.wrap_angle(q_graph - q_ref))[both].max() <= 1e-6


def test_wrist_singular_answer_reaches_the_pose():
    """At theta5 = 0 the graph's theta6 is computed for the theta4 it returns: the pair reaches the
    pose for every configuration (theta4 alone is undetermined there)."""
    q, _ = poses(PUMA, 50, 9)
    q[:, 4] = 0.0
    T = kin.fkine(PUMA, q)
    q_graph = graph_ikine(puma_ik_graph(PUMA), T)
    assert np.isfinite(q_graph).all()
    err = np.abs(kin.fkine(PUMA, q_graph.reshape(-1, 6)) - np.repeat(T, 8, axis=0)).max()
    assert err <= 1e-9


def test_graph_reproduces_pose_through_fk():
    g = puma_ik_graph(PUMA)
    _, T = poses(PUMA, 200, 1)
    for config in [(1, -1, 1, 1), (-1, 1, -1, -1)]:
        q = graph_ikine(g, T, config)
        assert np.abs(kin.fkine(PUMA, q) - T).max() <= 1e-9


def test_unreachable_and_singular_flags():
    g = puma_ik_graph(PUMA)
    q, T = poses(PUMA, 3, 2)
    T[0, :3, 3] *= 10                                    # out of reach
    T[1, :3, 3] = T[1, :3, 2] * 0.05625 + [0.01, 0.0, 0.3]   # r < d2
    qq, flags = graph_ikine(g, T, full=True)
    assert flags["unreachable"][:2].all() and np.isnan(qq[:2]).all()
    assert not flags["unreachable"][2].any()
    q1 = q[2].copy()
    q1[4] = 0.0
    _, flags = graph_ikine(g, kin.fkine(PUMA, q1), full=True)
    assert flags["singular"].any()


def test_generated_for_another_puma_geometry():
    links = [Link("revolute", -np.pi / 2, 0, 0, 0), Link("revolute", 0, 0.6, 0.25, 0),
             Link("revolute", np.pi / 2, 0.05, 0, 0), Link("revolute", -np.pi / 2, 0, 0.5, 0),
             Link("revolute", np.pi / 2, 0, 0, 0), Link("revolute", 0, 0, 0.1, 0)]
    robot = Robot("puma-like", np.array([0, 0, -9.81]), links)
    g = puma_ik_graph(robot)
    assert g.nodes["wc_x"].operands["z"].const == -0.1     # d6 of this robot, not the PUMA's
    _, T = poses(robot, 300, 3)
    diff = np.abs(kin.wrap_angle(graph_ikine(g, T) - kin.ikine_puma(robot, T)))
    assert np.nanmax(diff) <= 1e-9
    # negative a2 (mirror-image upper arm) goes through the sign switches
    links[1] = Link("revolute", 0, -0.6, 0.25, 0)
    robot = Robot("puma-mirror", np.array([0, 0, -9.81]), links)
    _, T = poses(robot, 300, 4)
    diff = np.abs(kin.wrap_angle(graph_ikine(puma_ik_graph(robot), T) - kin.ikine_puma(robot, T)))
    assert np.nanmax(diff) <= 1e-9


def test_refuses_other_geometry():
    bad = list(PUMA.links)
    bad[0] = Link("revolute", -np.pi / 2, 0.1, 0, 0)
    with pytest.raises(ValueError, match="link 1 a = 0.1 m; PUMA geometry needs a1 = 0"):
        puma_ik_graph(Robot("x", PUMA.gravity, bad))
    with pytest.raises(ValueError, match="sqrt must be one of"):
        puma_ik_graph(PUMA, sqrt="newton")


def test_workspace_ranges_and_domains():
    g = puma_ik_graph(PUMA)
    wr = workspace_ranges(PUMA, g, n=300)
    # direction cosines stay in [-1, 1]; positions within the reach; every CCM listed
    lo, hi = wr["ranges"][("f1a", "x")]
    assert -1 - 1e-12 <= lo and hi <= 1 + 1e-12
    assert set(wr["domain_violations"]) == {n.name for n in g.ccms}
    # the normalised square roots keep every CCM in its domain
    assert not any(wr["domain_violations"].values())
    # the centred roots: the elbow and shoulder square roots are the only limits
    wc = workspace_ranges(PUMA, puma_ik_graph(PUMA, sqrt="centred"), n=300, boundaries=False)
    bad = {k for k, v in wc["domain_violations"].items() if v > 0}
    assert bad <= {"rho", "W"}
    assert wc["domain_violations"]["W"] < 0.1
    # the direct square root is much worse on the elbow (|theta3 + gamma| <= asin(4/5) = 53 deg)
    wd = workspace_ranges(PUMA, puma_ik_graph(PUMA, sqrt="direct"), n=300, boundaries=False)
    assert wd["domain_violations"]["W"] > 2 * wc["domain_violations"]["W"]
