"""Formats, workspace sampling and float evaluation of the IK pipeline (gen.ik_formats)."""

import math

import numpy as np
import pytest

from robocordic.gen.ik_formats import (boundary_margins, choose_formats, float_evaluate, input_format,
                            node_int_bits, pose_inputs_float, sample_workspace)
from robocordic.gen.robot import load_robot
from robocordic.hdl.fixed import FixedFormat
from robocordic.sim.golden import kinematics as kin


@pytest.fixture(scope="module")
def puma():
    return load_robot("puma560")


def test_node_int_bits():
    # at least 3 integer bits (pi must fit a z port)
    assert node_int_bits(0.0, 24) == 3
    assert node_int_bits(math.pi, 24) == 3
    assert node_int_bits(3.1, 24, margin=1.25) == 3        # 3.875 < 4
    assert node_int_bits(3.3, 24, margin=1.25) == 4        # 4.125 > 4 - lsb
    assert node_int_bits(3.3, 24, margin=1.0) == 3
    assert node_int_bits(7.0, 24, margin=1.0) == 4
    assert node_int_bits(9.0, 24, margin=1.0) == 5
    for v in (0.5, 1.9, 3.9, 5.0, 17.0, 100.0):
        bits = node_int_bits(v, 24)
        fmt = FixedFormat(24, 24 - bits)
        assert fmt.max_value >= 1.25 * v or bits == 3
    with pytest.raises(ValueError, match="width"):
        node_int_bits(1e6, 16)


def test_choose_formats_and_input_format():
    f = choose_formats({"a": {"xy": 0.3, "z": 0.3}, "b": {"xy": 6.0, "z": 3.0},
                        "s": {"out": 0.7}}, 20)
    # x/y down to the sign bit alone, z at least 3 integer bits (pi fits), margin 1.25
    assert f == {"a": (FixedFormat(20, 19), FixedFormat(20, 17)),
                 "b": (FixedFormat(20, 16), FixedFormat(20, 17)),
                 "s": FixedFormat(20, 19)}      # 0.875 < 1
    assert node_int_bits(0.1, 24, min_bits=1) == 1
    assert input_format(24) == FixedFormat(24, 22)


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


def test_float_evaluate_toy_graph():
    """The float evaluator applies each CCM's golden function; checked against closed forms."""
    import sys
    sys.path.insert(0, "tests")
    from test_pipeline import toy_nodes
    nodes = toy_nodes()
    rng = np.random.default_rng(2)
    px, py, pz = rng.uniform(0.2, 1, 5), rng.uniform(-0.1, 0.1, 5), rng.uniform(-1, 1, 5)
    arm = np.array([0, 1, 0, 1, 1])
    vals = float_evaluate(nodes, {"px": px, "py": py, "pz": pz,
                                  "config": {"arm": arm, "elbow": arm, "wrist": arm, "flip": arm}})
    r, ang = np.hypot(px, py), 0.5 + np.arctan2(py, px)
    assert np.allclose(vals[("A", "x")], r) and np.allclose(vals[("A", "z")], ang)
    b_y = pz + r * ang                                      # linear rotation y + x z
    assert np.allclose(vals[("B", "y")], b_y)
    s = np.where(arm == 1, -b_y, b_y)
    assert np.allclose(vals[("S", "out")], s)
    with np.errstate(invalid="ignore"):
        assert np.allclose(vals[("C", "x")], np.sqrt(s ** 2 - vals[("A", "y")] ** 2), equal_nan=True)


def test_pose_inputs_float():
    T = np.eye(4)[None].repeat(2, axis=0)
    T[1, :3, 3] = [0.1, 0.2, 0.3]
    inp = pose_inputs_float(T, np.array([[1, -1, 1, -1], [-1, 1, -1, 1]]))
    assert inp["px"].tolist() == [0, 0.1] and inp["pz"].tolist() == [0, 0.3]
    assert inp["nx"].tolist() == [1, 1] and inp["sy"].tolist() == [1, 1] and inp["az"].tolist() == [1, 1]
    assert inp["config"]["arm"].tolist() == [1, 0] and inp["config"]["flip"].tolist() == [0, 1]


def test_ik_pe_budget_automatic_and_explicit():
    """Automatic guard / iterations of the IK's CCMs follow the 1-LSB budget (the smallest values
    meeting it, checked against the bound one step below); explicit values are kept."""
    from robocordic.gen.ik_formats import IK_ANGLE_LSB, build_ik_plan
    from robocordic.hdl.cordic_bound import bound_components, rounding_contribution
    from robocordic.hdl.cordic_config import CordicConfig
    plan = build_ik_plan("puma560", arch="serial", base_config=CordicConfig(width=24))
    for node in plan.ccms:
        cfg = node.config
        fm = [(f, m) for f in cfg.functions for m in cfg.modes]
        assert rounding_contribution(cfg.schedule) <= IK_ANGLE_LSB
        if cfg.guard > 2:
            assert rounding_contribution(cfg.replace(guard=cfg.guard - 1).schedule) > IK_ANGLE_LSB
        angle = lambda n: max(bound_components(cfg.replace(iterations=n, compensation="none").schedule,
                                               f, m)["angle"] for f, m in fm)
        assert angle(cfg.iterations) <= IK_ANGLE_LSB < angle(cfg.iterations - 1)
    fixed = build_ik_plan("puma560", arch="serial",
                          base_config=CordicConfig(width=24, iterations=24, guard=6))
    assert {(n.config.iterations, n.config.guard) for n in fixed.ccms
            if n.config.function != "hyperbolic"} == {(24, 6)}


def test_unrolled_ccm_corrections_fit_one_dsp_multiplier():
    """Every residual-angle correction of the unrolled pipeline multiplies operands of at most 18
    bits (one MULT18X18D each, with its own registers); the IK's 1-LSB budget alone would give the
    circular and linear rotation CCMs 19-bit operands at 13 micro-rotations."""
    from robocordic.gen.ik_formats import build_ik_plan
    plan = build_ik_plan(arch="unrolled")
    corrected = 0
    for node in plan.ccms:
        sched = node.config.schedule
        for op in sched.ops:
            if op.kind == "corr" and op.part == "mul":
                corrected += 1
                assert op.zbits <= 18 and sched.xw - op.t <= 18, node.name
                # one micro-rotation fewer would not fit (the rule takes the fewest)
                fewer = node.config.replace(iterations=node.config.n_iterations - 1).schedule
                mul = next(o for o in fewer.ops if o.kind == "corr" and o.part == "mul")
                assert mul.zbits > 18 or fewer.xw - mul.t > 18 or \
                    node.config.n_iterations - 1 < 13, node.name
    assert corrected >= 10
