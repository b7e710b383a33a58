"""The link-coordinate reference (Luh-Walker-Paul) against NE in base coordinates, and against Pinocchio
when it is installed (an independent implementation: spatial algebra, its own kinematics)."""

import dataclasses

import numpy as np
import pytest

from robocordic.gen.pinocchio_ref import pinocchio_model
from robocordic.gen.robot import Link, Robot, load_robot
from robocordic.gen.testrobots import chain, random_states, stanford
from robocordic.sim.golden.dynamics import ne_base
from robocordic.sim.golden.rne_link import rne_link

ROBOTS = [load_robot("puma560"), stanford(), chain(1, 11), chain(3, 12, prismatic=True),
          chain(6, 13, prismatic="mixed"), chain(8, 14, alpha="right"), chain(12, 15, prismatic=[2, 7])]


@pytest.mark.parametrize("robot", ROBOTS, ids=[r.name for r in ROBOTS])
@pytest.mark.parametrize("algorithm", ["serial", "doubling", "pfp"])
def test_link_and_base_formulations_agree(robot, algorithm):
    q, qd, qdd = random_states(robot, 200, seed=21, scale=2.0)
    rng = np.random.default_rng(22)
    fe, me = rng.normal(size=(200, 3)) * 10, rng.normal(size=(200, 3))
    p = max(1, robot.n // 2) if algorithm == "pfp" else None
    base = ne_base(robot, q, qd, qdd, fe, me, algorithm=algorithm, processors=p)
    link = rne_link(robot, q, qd, qdd, fe, me)
    scale = np.abs(link).max()
    assert np.abs(base - link).max() <= 1e-10 * scale
    no_ext = rne_link(robot, q, qd, qdd)
    assert np.abs(ne_base(robot, q, qd, qdd) - no_ext).max() <= 1e-10 * np.abs(no_ext).max()


def test_link_reference_analytic_two_link_planar():
    """Planar 2R arm with point masses at the link ends, gravity along -y of the base (textbook closed form)."""
    m1, m2, l1, l2, g = 1.5, 0.8, 0.4, 0.3, 9.81
    rob = Robot("2r", np.array([0.0, -g, 0.0]),
                [Link("revolute", 0.0, l1, 0.0, 0.0, mass=m1, com=[0, 0, 0], inertia=np.zeros((3, 3))),
                 Link("revolute", 0.0, l2, 0.0, 0.0, mass=m2, com=[0, 0, 0], inertia=np.zeros((3, 3)))])
    rng = np.random.default_rng(0)
    q, qd, qdd = rng.normal(size=(3, 50, 2))
    c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
    c1, c12 = np.cos(q[:, 0]), np.cos(q[:, 0] + q[:, 1])
    M11 = m1 * l1**2 + m2 * (l1**2 + 2 * l1 * l2 * c2 + l2**2)
    M12 = m2 * (l1 * l2 * c2 + l2**2)
    M22 = m2 * l2**2
    h = m2 * l1 * l2 * s2
    tau1 = M11 * qdd[:, 0] + M12 * qdd[:, 1] - h * (2 * qd[:, 0] * qd[:, 1] + qd[:, 1]**2) \
        + (m1 + m2) * g * l1 * c1 + m2 * g * l2 * c12
    tau2 = M12 * qdd[:, 0] + M22 * qdd[:, 1] + h * qd[:, 0]**2 + m2 * g * l2 * c12
    tau = rne_link(rob, q, qd, qdd)
    np.testing.assert_allclose(tau, np.stack([tau1, tau2], axis=-1), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("robot", ROBOTS[:5], ids=[r.name for r in ROBOTS[:5]])
def test_against_pinocchio(robot):
    pin = pytest.importorskip("pinocchio")
    model = pinocchio_model(robot)
    data = model.createData()
    q, qd, qdd = random_states(robot, 20, seed=31)
    ours = rne_link(robot, q, qd, qdd)
    ref = np.array([pin.rnea(model, data, q[k], qd[k], qdd[k]) for k in range(len(q))])
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-10 * np.abs(ref).max())


def test_puma_preset_dynamics_are_corkes_data_moved_into_lees_frames():
    """gen/robots/puma560.toml carries Armstrong/Corke's rigid-body data transformed into Lee's frames.
    Check: Corke's model in Paul's frames (robotics-toolbox Puma560, rigid body, no pedestal) and the
    preset's dynamics on Lee's DH structure with Corke's geometry give the same torques for
    q_lee = q_paul + (pi, pi, pi, 0, 0, 0).  (Lee's geometry differs from Corke's by ~1 mm: d2 149.09
    vs 150.05, a3 20.32 vs 20.3, d4 433.07 vs 431.8; the link-2 centre of mass, stored relative to
    Lee's d2, is shifted by that difference for the comparison.)"""
    pi = np.pi
    paul_dh = [(pi / 2, 0, 0), (0, 0.4318, 0), (-pi / 2, 0.0203, 0.15005), (pi / 2, 0, 0.4318),
               (-pi / 2, 0, 0), (0, 0, 0)]
    mass = [0, 17.4, 4.8, 0.82, 0.34, 0.09]
    com = [[0, 0, 0], [-0.3638, 0.006, 0.2275], [-0.0203, -0.0141, 0.070], [0, 0.019, 0], [0, 0, 0],
           [0, 0, 0.032]]
    inertia = [[0, 0.35, 0], [0.13, 0.524, 0.539], [0.066, 0.086, 0.0125], [1.8e-3, 1.3e-3, 1.8e-3],
               [0.3e-3, 0.4e-3, 0.3e-3], [0.15e-3, 0.15e-3, 0.04e-3]]
    g = np.array([0, 0, -9.80621])
    paul = Robot("paul", g, [Link("revolute", al, a, d, 0.0, mass=m, com=c, inertia=np.diag(i))
                             for (al, a, d), m, c, i in zip(paul_dh, mass, com, inertia)])
    lee = load_robot("puma560")
    links = list(lee.links)
    links[1] = dataclasses.replace(links[1], d=0.15005,
                                   com=links[1].com - np.array([0, 0, 0.15005 - lee.links[1].d]))
    links[2] = dataclasses.replace(links[2], a=-0.0203)
    links[3] = dataclasses.replace(links[3], d=0.4318)
    lee_on_corke_geometry = Robot("lee-corke", g, links)
    q, qd, qdd = random_states(paul, 50, seed=41)
    offset = np.array([pi, pi, pi, 0, 0, 0])
    ref = rne_link(paul, q, qd, qdd)
    np.testing.assert_allclose(rne_link(lee_on_corke_geometry, q + offset, qd, qdd), ref,
                               rtol=0, atol=1e-12 * np.abs(ref).max())
