"""The PUMA IK task graph against the closed form, its size/depth targets, domains and generality."""

import numpy as np
import pytest

from robocordic.gen.puma_ik import graph_ikine, puma_ik_graph, workspace_ranges
from robocordic.gen.robot import Link, Robot, load_robot
from robocordic.sim.golden import kinematics as kin

PUMA = load_robot("puma560")


def poses(robot, n, seed):
    q = np.random.default_rng(seed).uniform(-np.pi, np.pi, (n, 6))
    return q, kin.fkine(robot, q)


@pytest.mark.parametrize("sqrt, ccms, depth", [("centred", 25, 11), ("direct", 22, 10)])
def test_size_and_depth_within_papers(sqrt, ccms, depth):
    g = puma_ik_graph(PUMA, sqrt=sqrt)
    assert len(g.ccms) == ccms <= 25
    assert g.depth() == depth <= 18
    names = {n.name for n in g.ccms}
    assert {"wc_x", "wc_y", "wc_z"} <= names          # p - d6 a is part of the graph
    assert all(n.kind != "switch" or n.op[0] in ("neg", "neg_if", "neg_if_negative") for n in g.nodes.values())


@pytest.mark.parametrize("sqrt", ["centred", "direct"])
def test_graph_equals_closed_form_all_configurations(sqrt):
    g = puma_ik_graph(PUMA, sqrt=sqrt)
    _, T = poses(PUMA, 400, 0)
    q_graph, flags = graph_ikine(g, T, full=True)
    q_ref = kin.ikine_puma(PUMA, T)
    ok = ~flags["domain"]           # outside the PE's domain the hardware flags the pose; float still agrees
    diff = np.abs(kin.wrap_angle(q_graph - q_ref))
    assert diff[ok].max() <= 1e-9
    assert np.nanmax(diff) <= 1e-9
    assert ok.mean() > (0.6 if sqrt == "centred" else 0.4)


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
    # circular CCMs never leave the domain; the elbow and shoulder square roots are the only limits
    bad = {k for k, v in wr["domain_violations"].items() if v > 0}
    assert bad <= {"rho", "W"}
    assert wr["domain_violations"]["W"] < 0.1
    # the direct square root is much worse on the elbow (|theta3 + gamma| <= asin(4/5) = 53 deg)
    wd = workspace_ranges(PUMA, puma_ik_graph(PUMA, sqrt="direct"), n=300)
    assert wd["domain_violations"]["W"] > 2 * wr["domain_violations"]["W"]
