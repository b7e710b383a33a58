"""Task-graph data structure and float evaluator, against hand-computed values and the CORDIC contract."""

import math

import numpy as np
import pytest

from robocordic.gen.graph import DOMAIN, GraphError, TaskGraph, evaluate


def small_graph():
    g = TaskGraph("t")
    i = g.add_input("in", ("x", "y", "bit"))
    v = g.add_ccm("v", "circular", "vectoring", i.x, i.y, 0.25, ("x", "z"))
    n = g.add_switch("n", ("neg_if", 1), **{"in": v.x, "bit": i.bit})
    lin = g.add_ccm("lin", "linear", "rotation", n.out, 1.0, v.z, ("y",))
    s = g.add_switch("s", ("neg_if_negative",), **{"in": lin.y, "sign": i.y})
    sel = g.add_switch("sel", ("select",), **{"in0": s.out, "in1": v.z, "bit": i.bit})
    g.add_output("out", a=sel.out, b=lin.y)
    return g.validate()


def test_structure_edges_fanout_depth():
    g = small_graph()
    assert [n.name for n in g.ccms] == ["v", "lin"]
    assert g.depth() == 2
    edges = {(e.src, e.port, e.dst, e.dst_port) for e in g.edges}
    assert ("v", "z", "lin", "z") in edges and ("v", "z", "sel", "in1") in edges
    assert len(g.consumers()[("v", "z")]) == 2          # fan-out of one port
    assert g.nodes["v"].operands["z"].is_const and g.nodes["v"].operands["z"].const == 0.25
    assert g.nodes["v"].angle_used and not g.nodes["lin"].angle_used


def test_evaluator_by_hand():
    g = small_graph()
    x, y = np.array([3.0, -1.0]), np.array([4.0, -1.0])
    ev = evaluate(g, {"x": x, "y": y, "bit": np.array([0.0, 1.0])})
    mag = np.hypot(x, y)
    ang = 0.25 + np.arctan2(y, x)
    mag_n = np.where([False, True], -mag, mag)
    lin_y = 1.0 + mag_n * ang
    s = np.where(y < 0, -lin_y, lin_y)
    np.testing.assert_allclose(ev.outputs["b"], lin_y, rtol=1e-15)
    np.testing.assert_allclose(ev.outputs["a"], np.where([False, True], ang, s), rtol=1e-15)
    # domain check: linear rotation |z| <= 2
    assert ev.domain["lin"].tolist() == [False, np.abs(ang[1]) > DOMAIN["linear_rotation_z"]]


def test_hyperbolic_flags_and_domain():
    g = TaskGraph()
    i = g.add_input("in", ("x", "y"))
    h = g.add_ccm("h", "hyperbolic", "vectoring", i.x, i.y, 0.0, ("x",), flags={"unreachable": "x"})
    g.add_output("out", m=h.x)
    ev = evaluate(g, {"x": np.array([1.0, 1.0, 1.0]), "y": np.array([0.5, 0.9, 1.2])})
    np.testing.assert_allclose(ev.outputs["m"][0], math.sqrt(0.75))
    assert ev.domain["h"].tolist() == [False, True, True]
    assert ev.flags["unreachable"].tolist() == [False, False, True]
    assert ev.flags["domain"].tolist() == [False, True, True]


def test_malformed_graphs_rejected():
    g = TaskGraph()
    i = g.add_input("in", ("x",))
    with pytest.raises(GraphError, match="function must be"):
        g.add_ccm("c", "parabolic", "rotation", i.x, 0, 0, ("x",))
    with pytest.raises(GraphError, match="no output 'q'"):
        g.add_ccm("c", "linear", "rotation", ("in", "q"), 0, 0, ("x",))
    with pytest.raises(GraphError, match="unknown producer"):
        g.add_ccm("c", "linear", "rotation", ("nope", "x"), 0, 0, ("x",))
    with pytest.raises(GraphError, match="operands must be"):
        g.add_switch("s", ("neg_if", 1), **{"in": i.x})
    with pytest.raises(GraphError, match="constant must be finite"):
        g.add_ccm("c", "linear", "rotation", i.x, float("nan"), 0, ("x",))
    c = g.add_ccm("c", "linear", "rotation", i.x, 0.0, 1.0, ("x", "y"))
    with pytest.raises(GraphError, match="duplicate"):
        g.add_ccm("c", "linear", "rotation", i.x, 0.0, 1.0, ("y",))
    g.add_output("out", v=c.y)
    with pytest.raises(GraphError, match="output 'x' is declared used but has no consumer"):
        g.validate()
    with pytest.raises(GraphError, match="after the output"):
        g.add_switch("late", ("neg",), **{"in": c.y})
