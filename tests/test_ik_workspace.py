"""Workspace sampling and boundary margins of the IK pipeline (gen.ik_workspace)."""

import math

import numpy as np
import pytest

from robocordic.gen.ik_workspace import boundary_margins, sample_workspace
from robocordic.gen.robot import load_robot
from robocordic.sim.golden import kinematics as kin


@pytest.fixture(scope="module")
def puma():
    return load_robot("puma560")


def test_sample_workspace_reachable_and_configs(puma):
    rng = np.random.default_rng(0)
    q, T, configs = sample_workspace(puma, 300, rng, nonsingular=0.05)
    assert q.shape == (300, 6) and T.shape == (300, 4, 4) and configs.shape == (300, 4)
    # every indicator combination occurs (both FLIP encodings)
    assert len({tuple(c) for c in configs.tolist()}) == 16
    # the golden IK in that configuration gives back the sampled joint vector (mod 2 pi)
    for cfg in {tuple(c) for c in configs.tolist()}:
        sel = np.all(configs == cfg, axis=1)
        sol = kin.ikine_puma(puma, T[sel], config=cfg, full=True)
        assert not sol.reason.any()
        d = kin.wrap_angle(sol.q - q[sel])
        assert np.abs(d).max() < 1e-8
    m = boundary_margins(puma, q, T)
    assert all((v > 0.05).all() for v in m.values())


def test_boundary_margins_agree_with_golden_reasons(puma):
    """Negative shoulder/elbow margins are exactly the golden IK's unreachable poses."""
    rng = np.random.default_rng(1)
    n = 400
    q = rng.uniform(-math.pi, math.pi, (n, 6))
    T = kin.fkine(puma, q)
    # push half of the wrist centres around: scale the position to leave the workspace
    T[: n // 2, :3, 3] *= rng.uniform(0.0, 2.5, (n // 2, 1))
    m = boundary_margins(puma, q, T)
    sol = kin.ikine_puma(puma, T, config=(1, 1, 1, -1), full=True)
    shoulder = (sol.reason & kin.UNREACHABLE_SHOULDER) != 0
    elbow = (sol.reason & kin.UNREACHABLE_ELBOW) != 0
    assert shoulder.any() and elbow.any()
    assert ((m["shoulder"] < 0) == shoulder.ravel()).all()
    assert ((m["elbow"] < 0) == elbow.ravel()).all()
