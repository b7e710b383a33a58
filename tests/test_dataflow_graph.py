"""Tracing models into scalar graphs: folding, signs, shared operations, formats."""

import numpy as np
import pytest

from robocordic.gen.dataflow_graph import Graph, choose_formats, const_code, link_stages, reassociate


def _ops(g):
    return [nd[0] for nd in g.nodes if nd[0] in ("mul", "add", "sub")]


def test_folding_and_signs_evaluate_like_floats():
    g = Graph()
    x, y, z = g.input("x"), g.input("y"), g.input("z")
    outs = [0.0 * x + 1.0 * y,           # y: no operation
            -x + y,                      # y - x: one subtraction
            -x - y,                      # -(x + y): an addition, negative reference
            (x * y) - (y * x) * 2.0,     # x*y shared; times a constant
            -(x * -z) + 3.0]             # signs through a product, a constant term
    vals = {"x": np.array([0.5, -1.25]), "y": np.array([2.0, 0.75]), "z": np.array([-3.0, 1.5])}
    ev = g.evaluate(vals)
    ref = [vals["y"], vals["y"] - vals["x"], -vals["x"] - vals["y"],
           -vals["x"] * vals["y"], vals["x"] * vals["z"] + 3.0]
    for r, want in zip(outs, ref):
        np.testing.assert_allclose(r.sign * ev[r.node], want, rtol=0, atol=1e-15)
    assert _ops(g).count("mul") == 3            # x*y once, (x*y)*2, x*z
    assert outs[0].node == g.input("y").node and outs[2].sign == -1


def test_constants_fold_at_generation_time():
    g = Graph()
    c = g.const(2.0) * 3.0 + 1.0
    assert c.is_const and c.value == 7.0 and not g.nodes


@pytest.mark.parametrize("value", [0.7071, -0.3, 1.0, 17.9, -2.0, 1e-4, 1000.5])
def test_const_code_uses_the_most_fraction_bits(value):
    code, frac = const_code(value, 18)
    assert abs(code) <= (1 << 17) - 1
    assert abs(code * 2.0 ** -frac - value) <= 2.0 ** (-frac - 1)
    assert abs(round(value * 2.0 ** (frac + 1))) > (1 << 17) - 1      # one bit more would not fit


def test_formats_share_a_group_through_additions():
    g = Graph()
    x, y = g.input("x"), g.input("y")
    s = x * y + x          # x, the product and the sum: one group
    p = y * 0.001          # a product used by nothing else: its own group
    used = g.used([s.node, p.node])
    vals = g.evaluate({"x": np.array([3.0, -1.0]), "y": np.array([0.5, 2.0])})
    f = choose_formats(g, used, vals, 16, headroom=4.0)
    xn = g.input("x").node
    assert f.frac[s.node] == f.frac[xn]
    # group peak: |x| 3, |x*y| 2, |sum| 4.5 -> 1 + ceil(log2(4 * 4.5)) = 6 integer bits
    assert f.frac[s.node] == 16 - 6
    # y alone: peak 2 -> 1 + ceil(log2 8) = 4; the tiny product: at least 2 integer bits
    assert f.frac[g.input("y").node] == 12 and f.frac[p.node] == 14
    with pytest.raises(ValueError, match="width 8 leaves no fraction bits"):
        choose_formats(g, used, g.evaluate({"x": np.array([300.0]), "y": np.array([1.0])}), 8)


def test_reassociation_keeps_values_and_adds_the_late_term_last():
    from robocordic.gen.dataflow_graph import reassociate
    lat = {"mul": 6, "add": 2, "sub": 2}          # any latencies: the figures below are for these
    g = Graph()
    x, y, z, w = (g.input(n) for n in "xyzw")
    late = ((x * y) * z) * w                    # ready at 18
    s = ((late + x) - y) + (z - w)              # traced: late enters first, three additions after it
    shared = x + y
    outs = [s.node, (shared * shared).node, (shared - z).node]
    g2, outs2 = reassociate(g, outs, lat)
    rng = np.random.default_rng(1)
    vals = {n: rng.normal(size=50) for n in "xyzw"}
    ev1, ev2 = g.evaluate(vals), g2.evaluate(vals)
    for a, b in zip(outs, outs2):
        np.testing.assert_allclose(ev2[b], ev1[a], rtol=1e-13, atol=1e-13)

    def finish(graph, k):
        kind, a, b = graph.nodes[k]
        if kind in ("input", "const"):
            return 0
        return max(finish(graph, a), finish(graph, b)) + lat[kind]
    assert finish(g, outs[0]) == 18 + 3 * 2
    assert finish(g2, outs2[0]) == 18 + 2            # the other terms summed while it was computed
    # a sum used twice is kept as one node (not flattened into its users)
    assert sum(1 for nd in g2.nodes if nd[0] == "add" and set(nd[1:]) == {g2.nodes.index(("input", "x", None)),
                                                                          g2.nodes.index(("input", "y", None))}) == 1


def test_link_stages_follow_the_recursions():
    from robocordic.gen.ne_dataflow import input_joints, torque_graph
    from robocordic.gen.testrobots import chain
    from robocordic.hdl.dataflow_plan import LATENCY
    robot = chain(7, seed=1)
    g, tau = reassociate(*torque_graph(robot), LATENCY)
    used = g.used(tau)
    stage = link_stages(g, used, tau, input_joints(robot).__getitem__)
    # joint i's torque is the last value of link i's backward step
    assert [stage[t] for t in tau] == list(range(1, robot.n + 1))
    # almost every operand comes from its own link or a neighbour: the recursions carry vectors
    # from one link to the next
    near = far = 0
    for k in used:
        kind, a, b = g.nodes[k]
        if kind not in ("mul", "add", "sub"):
            continue
        for x in (a, b):
            if g.nodes[x][0] in ("mul", "add", "sub"):
                near, far = (near + 1, far) if abs(stage[k] - stage[x]) <= 1 else (near, far + 1)
    assert far < 0.02 * (near + far)
