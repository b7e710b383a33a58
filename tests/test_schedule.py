"""Buffer assignment: optimality against exhaustive search, alignment, sharing, weights, the PUMA graph."""

import itertools
import time

import numpy as np
import pytest

from robocordic.gen.graph import TaskGraph
from robocordic.gen.puma_ik import puma_ik_graph
from robocordic.gen.schedule import assign_buffers, node_latencies


def random_dag(seed, n_ccm=5):
    rng = np.random.default_rng(seed)
    g = TaskGraph(f"rand{seed}")
    inp = g.add_input("in", ("a", "b"))
    refs = [inp.a, inp.b]
    for k in range(n_ccm):
        ops = [refs[int(rng.integers(len(refs)))] if rng.random() < 0.8 else 0.5 for _ in range(3)]
        node = g.add_ccm(f"c{k}", "circular", "rotation", *ops, ("x", "y"))
        refs += [node.x, node.y]
    used = {e.producer for e in g.edges}
    unused = [r for r in refs[2:] if r not in used]
    g.add_output("out", **{f"o{i}": r for i, r in enumerate(unused)})
    lat = {n: (int(rng.integers(1, 4)) if g.nodes[n].kind == "ccm" else 0) for n in g.nodes}
    return g, lat


def brute_force(graph, lat, weight=None, pairs=(), extra=0):
    """Independent reference: enumerate every start time between ASAP and ALAP (output at the depth
    plus ``extra``); ``pairs``: node pairs whose starts must differ by an odd number."""
    names = list(graph.nodes)
    preds = {n: [(op.source[0]) for op in graph.nodes[n].operands.values() if not op.is_const] for n in names}
    asap = {}
    for n in names:
        asap[n] = max((asap[p] + lat[p] for p in preds[n]), default=0)
    depth = asap[graph.output_node.name] + extra
    succ = {n: [] for n in names}
    for n in names:
        for p in preds[n]:
            succ[p].append(n)
    alap = {}
    for n in reversed(names):
        alap[n] = min((alap[s] - lat[n] for s in succ[n]), default=depth)
    alap[graph.output_node.name] = depth
    free = [n for n in names if graph.nodes[n].kind == "ccm"]
    ranges = [range(asap[n], alap[n] + 1) for n in free]
    best = None
    for times in itertools.product(*ranges):
        t = {graph.input_node.name: 0, graph.output_node.name: depth, **dict(zip(free, times))}
        lines = {}
        ok = all((t[a] - t[b]) % 2 == 1 for a, b in pairs)
        for e in graph.edges:
            b = t[e.dst] - t[e.src] - lat[e.src]
            if b < 0:
                ok = False
                break
            lines[e.producer] = max(lines.get(e.producer, 0), b)
        if ok:
            cost = sum((weight[p] if weight else 1) * v for p, v in lines.items())
            best = cost if best is None else min(best, cost)
    return best


@pytest.mark.parametrize("seed", range(12))
def test_optimal_against_exhaustive_search(seed):
    g, lat = random_dag(seed)
    sched = assign_buffers(g, lat)
    assert sched.check(g)
    assert sched.cost == brute_force(g, lat)
    # deterministic weights (hash() of a str is salted per process: the case would change per run)
    wrng = np.random.default_rng(seed)
    weight = {p: float(wrng.integers(1, 8)) for p in sorted(g.consumers())}
    sched_w = assign_buffers(g, lat, weight=weight)
    assert sched_w.cost == brute_force(g, lat, weight)


@pytest.mark.parametrize("seed", range(6))
def test_odd_pairs_against_exhaustive_search(seed):
    """Shared-PE pairs (odd start differences): the ILP's schedule has them, its latency is the
    first one at which an exhaustive search finds a schedule, and its cost is that search's
    minimum."""
    g, lat = random_dag(seed)
    ccms = [n for n in g.nodes if g.nodes[n].kind == "ccm"]
    pairs = [(ccms[0], ccms[1]), (ccms[2], ccms[3])]
    sched = assign_buffers(g, lat, odd_pairs=pairs)
    assert sched.check(g)
    assert all((sched.start[b] - sched.start[a]) % 2 == 1 for a, b in pairs)
    depth = g.depth(lambda n: lat[n.name])
    extra = next(k for k in range(5) if brute_force(g, lat, pairs=pairs, extra=k) is not None)
    assert sched.initial_delay == depth + extra
    assert sched.cost == brute_force(g, lat, pairs=pairs, extra=extra)


def test_odd_pair_on_the_critical_path_costs_a_cycle():
    # two CCMs of the input, both on the longest path: one starts a unit late (its operand
    # buffered), and so does the output
    g = TaskGraph()
    i = g.add_input("in", ("a",))
    c0 = g.add_ccm("c0", "linear", "rotation", i.a, 0.0, 1.0, ("y",))
    c1 = g.add_ccm("c1", "linear", "rotation", i.a, 0.0, 1.0, ("y",))
    g.add_output("out", p=c0.y, q=c1.y)
    assert assign_buffers(g).initial_delay == 1
    s = assign_buffers(g, odd_pairs=[("c0", "c1")])
    assert s.initial_delay == 2 and sorted([s.start["c0"], s.start["c1"]]) == [0, 1]
    assert s.buffer_stages == 2          # the late CCM's input and the early CCM's output
    with pytest.raises(ValueError, match="no node 'c9'"):
        assign_buffers(g, odd_pairs=[("c0", "c9")])
    with pytest.raises(ValueError, match="with itself"):
        assign_buffers(g, odd_pairs=[("c0", "c0")])


def test_shared_tapped_line_costs_its_longest_tap():
    # in.a feeds c0 directly and c2 after c0, c1: the line of in.a has taps 0 and 2, cost 2 (not 2 + 0).
    g = TaskGraph()
    i = g.add_input("in", ("a",))
    c0 = g.add_ccm("c0", "linear", "rotation", i.a, 0.0, 1.0, ("y",))
    c1 = g.add_ccm("c1", "linear", "rotation", c0.y, 0.0, 1.0, ("y",))
    c2 = g.add_ccm("c2", "linear", "rotation", i.a, c1.y, 1.0, ("y",))
    c3 = g.add_ccm("c3", "linear", "rotation", i.a, 0.0, 1.0, ("y",))
    g.add_output("out", p=c2.y, q=c3.y)
    s = assign_buffers(g)
    assert s.initial_delay == 3
    line = s.lines[("in", "a")]
    assert sorted(line.taps.values()) == [0, 2, 2] and line.length == 2 and line.tapped
    assert s.buffer_stages == 2 and s.unshared_buffer_stages == 4
    assert s.start["c3"] == 2          # c3 moves late: one shared line instead of a separate output buffer


def test_all_outputs_emerge_together_and_min_latency():
    g, lat = random_dag(3, n_ccm=6)
    s = assign_buffers(g, lat)
    out = g.output_node.name
    for e in g.edges:
        if e.dst == out:
            assert s.start[e.src] + lat[e.src] + s.buffer[e.consumer] == s.start[out]
    assert s.initial_delay == g.depth(lambda n: lat[n.name])
    free = assign_buffers(g, lat, min_latency=False)
    assert free.cost <= s.cost


def test_puma_schedule_stage_and_cycle_units():
    g = puma_ik_graph()
    assign_buffers(g)                                   # warm-up (scipy import)
    t0 = time.perf_counter()
    s = assign_buffers(g)
    assert time.perf_counter() - t0 < 1.0
    assert s.check(g)
    assert s.initial_delay == 11 <= 18
    assert s.buffer_stages <= 141
    cyc = assign_buffers(g, "cycle")
    assert cyc.check(g)
    lat = node_latencies(g, "cycle")
    assert cyc.initial_delay == g.depth(lambda n: lat[n.name])
    assert cyc.initial_delay > s.initial_delay
    with pytest.raises(ValueError, match="unit must be one of"):
        assign_buffers(g, "fortnight")


def test_weights_turn_stages_into_bits():
    g = puma_ik_graph()
    bits = {p: (1 if p[0] == "in" and p[1] in ("arm", "elbow", "wrist", "flip") else 24)
            for p in g.consumers()}
    s = assign_buffers(g, weight=bits)
    assert s.cost == sum(bits[p] * line.length for p, line in s.lines.items())
    plain = assign_buffers(g)
    assert s.cost <= sum(bits[p] * line.length for p, line in plain.lines.items())
    with pytest.raises(ValueError, match="must be > 0"):
        assign_buffers(g, weight={p: 0 for p in g.consumers()})


def test_cli_schedule_json_and_dot(tmp_path, capsys):
    import json
    from robocordic.gen.cli import main
    out = tmp_path / "s.json"
    dot = tmp_path / "s.dot"
    assert main(["schedule", "ik", "--json", str(out), "--dot", str(dot)]) == 0
    text = capsys.readouterr().out
    assert "141" in text and "paper" in text
    doc = json.loads(out.read_text())
    assert set(doc) == {"ccms", "depth", "buffer_stages", "tapped_delay_lines", "nodes", "edges"}
    assert doc["ccms"] == 28 and doc["depth"] == 11
    node = {n["name"]: n for n in doc["nodes"]}
    assert {n["kind"] for n in doc["nodes"]} == {"input", "ccm", "switch", "output"}
    for e in doc["edges"]:
        src, dst = node[e["src"]], node[e["dst"]]
        assert src["start"] + src["latency"] + e["buffer"] == dst["start"]
    # shared lines: the total is the sum over producer ports of the longest tap
    longest = {}
    for e in doc["edges"]:
        key = (e["src"], e["port"])
        longest[key] = max(longest.get(key, 0), e["buffer"])
    assert doc["buffer_stages"] == sum(longest.values())
    assert dot.read_text().startswith("digraph")


def test_cli_svg_without_graphviz_and_ranges(tmp_path, capsys, monkeypatch):
    import json
    import shutil
    from robocordic.gen.cli import main
    monkeypatch.setattr(shutil, "which", lambda name: None)
    svg = tmp_path / "g.svg"
    ranges = tmp_path / "r.json"
    assert main(["schedule", "ik", "--svg", str(svg), "--ranges", str(ranges), "--range-samples", "50"]) == 1
    captured = capsys.readouterr()
    assert "Graphviz 'dot' is not installed" in captured.err
    assert (tmp_path / "g.dot").exists() and not svg.exists()
    doc = json.loads(ranges.read_text())
    assert doc["samples"] == 800              # 50 joint vectors and 50 boundary poses, 8 configurations
    port = {(p["node"], p["port"]): (p["min"], p["max"]) for p in doc["ports"]}
    assert -1 - 1e-12 <= port[("gh", "y")][0] and port[("gh", "y")][1] <= 1 + 1e-12
