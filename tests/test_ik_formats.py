"""Formats and float evaluation of the IK pipeline (gen.ik_formats)."""

import math

import numpy as np
import pytest

from robocordic.gen.ik_formats import (choose_formats, float_evaluate, input_format, length_log2,
                                       node_int_bits, pose_inputs_float)
from robocordic.hdl.fixed import FixedFormat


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


def test_length_unit_puts_the_reach_in_half_to_one_units():
    for reach in (0.93, 0.5, 2.8, 0.2, 1.0, 7.9):
        assert 0.5 <= reach * 2.0 ** -length_log2(reach) < 1
    assert length_log2(0.93) == 0 and length_log2(2.8) == 2 and length_log2(0.2) == -2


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
