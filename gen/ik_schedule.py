"""The PUMA IK task graph balanced by the buffer-assignment ILP, beside Lee & Chang's figures.

What ``schedule ik`` computes: :func:`schedule_ik` schedules the graph (:mod:`robocordic.gen.puma_ik`) in CCM
stages or clock cycles of a PE (:mod:`robocordic.gen.schedule`) and counts its buffers; :func:`schedule_rows`
sets the counts beside the paper's (:data:`PAPER`); :func:`schedule_json`, :func:`schedule_dot`
and :func:`ranges_json` are the documents the command writes.
"""

import time
from dataclasses import dataclass

from robocordic.gen.puma_ik import puma_ik_graph, workspace_ranges
from robocordic.gen.schedule import assign_buffers, node_latencies

__all__ = ["PAPER", "IKSchedule", "schedule_ik", "schedule_rows", "schedule_json", "schedule_dot",
           "ranges_json", "domain_lines", "node_lines"]

#: Lee & Chang's figures for their PUMA IK architecture (section 2.2).
PAPER = {"ccms": 25, "buffer_stages": 141, "tapped_delay_lines": 4, "initial_delay": 18,
         "pipelined_time": 1}

#: Input ports of the graph that carry a 1-bit configuration indicator (not a data word).
CONFIG_PORTS = ("arm", "elbow", "wrist", "flip")


@dataclass
class IKSchedule:
    """A scheduled PUMA IK task graph (:func:`schedule_ik`).

    Attributes
    ----------
    graph : gen.graph.TaskGraph
    sched : gen.schedule.Schedule
        The schedule minimising buffer stages.
    sched_bits : gen.schedule.Schedule
        The schedule minimising register bits (data words ``width`` bits, indicators 1 bit).
    unit : str
        ``stage`` (one CCM = 1) or ``cycle`` (clock cycles of the PE).
    unit_text : str
        The unit in words, for the report.
    period : int
        Pipelined time in ``unit``s (the slowest CCM's period in cycles; 1 in stages).
    width : int
        Word width of the register-bit count.
    line_weights : dict
        Register bits of each line (by consumer port).
    word_stages : int
        Buffer stages on data words (the rest are on configuration indicators).
    seconds : float
        Time of the ILP (HiGHS) solve.
    """

    graph: object
    sched: object
    sched_bits: object
    unit: str
    unit_text: str
    period: int
    width: int
    line_weights: dict
    word_stages: int
    seconds: float


def schedule_ik(robot, *, sqrt="normalised", unit="stage", config=None, width=24):
    """Schedule the PUMA IK graph of ``robot`` (elbow square root ``sqrt``) in ``unit``s; for
    ``unit="cycle"`` the latencies are those of PEs of ``config`` (an
    :class:`robocordic.hdl.cordic_config.CordicConfig`, function and mode set per CCM).  ``width``: bits of a
    data word in the register-bit count."""
    graph = puma_ik_graph(robot, sqrt=sqrt)
    period = 1
    if unit == "cycle":
        period = max(config.replace(function=n.op[0], mode=n.op[1]).period for n in graph.ccms)
        latency = node_latencies(graph, "cycle", config)
        iterations = config.n_iterations if config.iterations is not None else "auto"
        unit_text = f"clock cycles ({config.architecture} {config.width}-bit PE, {iterations} iterations)"
    else:
        latency = node_latencies(graph, "stage")
        unit_text = "stages (one CCM = 1)"
    assign_buffers(graph, latency)                 # warm-up: the first HiGHS call pays the imports
    t0 = time.perf_counter()
    sched = assign_buffers(graph, latency)
    seconds = time.perf_counter() - t0
    sched.check(graph)
    source = graph.input_node.name
    bits = {p: (1 if p[0] == source and p[1] in CONFIG_PORTS else width) for p in graph.consumers()}
    sched_bits = assign_buffers(graph, latency, weight=bits)
    word_stages = sum(line.length for p, line in sched.lines.items()
                      if not (p[0] == source and p[1] in CONFIG_PORTS))
    return IKSchedule(graph, sched, sched_bits, unit, unit_text, period, width, bits, word_stages,
                      seconds)


def schedule_rows(s):
    """``(name, ours, paper)`` rows of the ``schedule ik`` table (``"-"`` where the paper has no
    figure in this unit)."""
    graph, sched, unit = s.graph, s.sched, s.unit
    stage = unit == "stage"
    return [("CORDIC processors (CCMs)", len(graph.ccms), PAPER["ccms"]),
            ("depth (CCM stages)", graph.depth(), PAPER["initial_delay"]),
            (f"initial delay ({unit}s)", sched.initial_delay, PAPER["initial_delay"] if stage else "-"),
            (f"pipelined time ({unit}s)", s.period, PAPER["pipelined_time"]),
            (f"buffer {unit}s (shared lines)", sched.buffer_stages,
             PAPER["buffer_stages"] if stage else "-"),
            ("  of which data words", s.word_stages, "-"),
            ("  of which 1-bit configuration", sched.buffer_stages - s.word_stages, "-"),
            (f"register bits ({s.width}-bit words)", int(s.sched_bits.cost), "-"),
            ("tapped delay lines", sched.tapped_delay_lines, PAPER["tapped_delay_lines"]),
            ("delay lines of length > 0", sched.delay_lines, "-"),
            (f"buffer {unit}s if unshared", sched.unshared_buffer_stages, "-"),
            ("switching nodes", len(graph.switches), "-")]


def schedule_json(graph, sched):
    """The ``--json`` document: counts, every node's start and latency, every edge's buffer."""
    return {
        "ccms": len(graph.ccms),
        "depth": graph.depth(),
        "buffer_stages": sched.buffer_stages,
        "tapped_delay_lines": sched.tapped_delay_lines,
        "nodes": [{"name": n.name, "kind": n.kind, "start": sched.start[n.name],
                   "latency": sched.latency[n.name]} for n in graph.nodes.values()],
        "edges": [{"src": e.src, "port": e.port, "dst": e.dst, "dst_port": e.dst_port,
                   "buffer": sched.buffer[e.consumer]} for e in graph.edges],
    }


def _label(node):
    if node.kind == "ccm":
        f, m = node.op
        return f"{node.name}\\n{f[:4]} {m[:3]}"
    if node.kind == "switch":
        return f"{node.name}\\n{node.op[0]}"
    return node.name


def schedule_dot(graph, sched):
    """Graphviz text of the balanced graph: nodes with start times, edges with their buffers."""
    lines = [f'digraph "{graph.name}" {{', "  rankdir=TB; node [fontname=Helvetica, fontsize=10];"]
    shapes = {"input": "box", "output": "box", "ccm": "circle", "switch": "point"}
    for n in graph.nodes.values():
        attrs = f'shape={shapes[n.kind]}'
        if n.kind == "switch":
            attrs += f', xlabel="{n.op[0]}", width=0.12'
        else:
            attrs += f', label="{_label(n)}\\nt={sched.start[n.name]}"'
        lines.append(f'  "{n.name}" [{attrs}];')
    for e in graph.edges:
        b = sched.buffer[e.consumer]
        style = f'label="{b}", color=red, fontcolor=red' if b else 'color=gray40'
        lines.append(f'  "{e.src}" -> "{e.dst}" [{style}, taillabel="{e.port}", headlabel="{e.dst_port}", '
                     f'labelfontsize=7];')
    lines.append("}")
    return "\n".join(lines) + "\n"


def ranges_json(robot, graph, n):
    """The ``--ranges`` document: the value range of every port and operand of ``graph`` over
    ``n`` workspace joint vectors and as many boundary poses
    (:func:`robocordic.gen.puma_ik.workspace_ranges`), the fraction of evaluations outside each PE's
    domain and each CCM's largest use of it."""
    wr = workspace_ranges(robot, graph, n=n, seed=0)
    return {"samples": wr["samples"],
            "ports": [{"node": k[0], "port": k[1], "min": v[0], "max": v[1]} for k, v in wr["ranges"].items()],
            "operands": [{"node": k[0], "port": k[1][3:], "min": v[0], "max": v[1]}
                         for k, v in wr["operands"].items()],
            "outside_domain": wr["domain_violations"],
            "domain_use": [{"ccm": k, "quantity": q, "used": used, "limit": limit}
                           for k, (q, used, limit) in wr["domain_use"].items()]}


def _operand_text(op):
    return f"{op.const:g}" if op.is_const else f"{op.source[0]}.{op.source[1]}"


def node_lines(graph, sched, doc):
    """The decomposition, node by node (``schedule ik --nodes``): each CCM with its operands, start
    stage, used outputs and their ranges over the workspace (``doc``: :func:`ranges_json`) and what
    it computes; then each switching node."""
    ranges = {(p["node"], p["port"]): (p["min"], p["max"]) for p in doc["ports"]}
    lines = [f"{'#':>2} {'CCM':10s} {'function, mode':22s} {'x0':12s} {'y0':12s} {'z0':14s} {'start':>5}  "
             f"outputs over the workspace; computes"]
    for k, n in enumerate(graph.ccms, 1):
        x0, y0, z0 = (_operand_text(n.operands[p]) for p in ("x", "y", "z"))
        outs = "; ".join(f"{p}: [{ranges[(n.name, p)][0]:.3f}, {ranges[(n.name, p)][1]:.3f}]"
                         for p in n.outputs)
        lines.append(f"{k:>2} {n.name:10s} {n.op[0] + ' ' + n.op[1]:22s} {x0:12s} {y0:12s} {z0:14s} "
                     f"{sched.start[n.name]:>5}  {outs}; {n.doc}")
    lines.append("switching nodes:")
    for n in graph.switches:
        ops = ", ".join(f"{p} = {_operand_text(o)}" for p, o in n.operands.items())
        lo, hi = ranges[(n.name, "out")]
        lines.append(f"   {n.name:10s} {' '.join(str(a) for a in n.op):22s} {ops}: {n.doc} [{lo:.3f}, {hi:.3f}]")
    return lines


def domain_lines(doc):
    """The domain report of ``schedule ik``: for each CCM whose PE has a bounded domain, the largest
    use over the workspace against the limit, then the CCMs that leave their domain (or that none
    does)."""
    graph_use = [u for u in doc["domain_use"] if u["limit"] is not None]
    lines = [f"CCM domains over the workspace ({doc['samples']} evaluations: uniform joint vectors and "
             f"boundary poses, 8 configurations):"]
    lines += [f"  {u['ccm']:10s} {u['quantity']:10s} up to {u['used']:8.4f} of {u['limit']:.4f}"
              for u in graph_use]
    out = {k: v for k, v in doc["outside_domain"].items() if v}
    if out:
        lines += [f"warning: {k} leaves its PE's domain in {v * 100:.2f} % of the evaluations "
                  f"(those poses are flagged invalid)" for k, v in out.items()]
    else:
        lines.append("every CCM stays inside its PE's domain")
    return lines
