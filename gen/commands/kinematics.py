"""Command line of the kinematics area: ``schedule ik``, ``eval ik``, ``eval fk``.

* ``robocordic schedule ik [--robot R] [--unit stage|cycle] [--sqrt centred|direct] [--json F] [--dot F]
  [--svg F]``: the PUMA IK task graph balanced by the buffer-assignment ILP, beside the paper's figures.
* ``robocordic eval ik --robot R --backend golden|graph|model|rtl|verilator --config A,E,W,F|all --in P --out Q``
* ``robocordic eval fk --robot R --in Q --out P``

See ``docs/kinematics.md``.
"""

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from robocordic.gen.cli import RTL_BACKENDS, CliError, check_waveform_backend, rtl_simulator

__all__ = ["register", "parse_config", "PAPER", "schedule_json", "schedule_dot"]

#: Lee & Chang's figures for their PUMA IK architecture (section 2.2).
PAPER = {"ccms": 25, "buffer_stages": 141, "tapped_delay_lines": 4, "initial_delay": 18,
         "pipelined_time": 1}

_WORDS = {0: {"right": 1, "left": -1}, 1: {"above": 1, "below": -1}, 2: {"down": 1, "up": -1},
          3: {"flip": 1, "noflip": -1, "no-flip": -1}}


def parse_config(text):
    """``"ARM,ELBOW,WRIST,FLIP"`` (each +1/-1 or Lee's words) -> tuple, or ``"all"`` -> None."""
    if text.strip().lower() == "all":
        return None
    parts = [p.strip().lower() for p in text.split(",")]
    names = ("ARM", "ELBOW", "WRIST", "FLIP")
    if len(parts) != 4:
        raise CliError(f"--config must be 'all' or four indicators ARM,ELBOW,WRIST,FLIP "
                       f"(e.g. 1,1,1,-1 or right,above,down,noflip), not {text!r}")
    out = []
    for k, p in enumerate(parts):
        if p in _WORDS[k]:
            out.append(_WORDS[k][p])
        elif p in ("1", "+1", "-1"):
            out.append(int(p))
        else:
            words = "/".join(_WORDS[k])
            raise CliError(f"--config {names[k]} must be +1, -1 or {words}, not {p!r}")
    return tuple(out)


# ------------------------------------------------------------------------------------------------
# schedule ik


def _pe_config(args):
    from robocordic.gen.cordic_options import config_from_args
    return config_from_args(args, frac=args.cordic_width - 3,
                            architecture=args.arch)


def schedule_json(graph, sched):
    """The ``--json`` document (format of issue 3)."""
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


def _cmd_schedule(args):
    from robocordic.gen.puma_ik import puma_ik_graph
    from robocordic.gen.robot import load_robot
    from robocordic.gen.schedule import assign_buffers, node_latencies
    robot = load_robot(args.robot)
    graph = puma_ik_graph(robot, sqrt=args.sqrt)
    period = 1
    if args.unit == "cycle":
        config = _pe_config(args)
        period = max(config.replace(function=n.op[0], mode=n.op[1]).period for n in graph.ccms)
        latency = node_latencies(graph, "cycle", config)
        unit_text = f"clock cycles ({config.architecture} {config.width}-bit PE, {config.n_iterations if config.iterations is not None else 'auto'} iterations)"
    else:
        latency = node_latencies(graph, "stage")
        unit_text = "stages (one CCM = 1)"
    assign_buffers(graph, latency)                 # warm-up: the first HiGHS call pays the imports
    t0 = time.perf_counter()
    sched = assign_buffers(graph, latency)
    t_ilp = time.perf_counter() - t0
    sched.check(graph)
    config_ports = ("arm", "elbow", "wrist", "flip")
    width = args.cordic_width
    bits = {p: (1 if p[0] == graph.input_node.name and p[1] in config_ports else width)
            for p in graph.consumers()}
    sched_bits = assign_buffers(graph, latency, weight=bits)
    word_stages = sum(line.length for p, line in sched.lines.items()
                      if not (p[0] == graph.input_node.name and p[1] in config_ports))
    print(f"PUMA IK task graph for {robot.name} ({args.sqrt} elbow square root), latency unit: {unit_text}")
    print(f"{'':34s}{'robocordic':>12s}{'paper':>8s}")
    rows = [("CORDIC processors (CCMs)", len(graph.ccms), PAPER["ccms"]),
            ("depth (CCM stages)", graph.depth(), PAPER["initial_delay"]),
            (f"initial delay ({args.unit}s)", sched.initial_delay,
             PAPER["initial_delay"] if args.unit == "stage" else "-"),
            (f"pipelined time ({args.unit}s)", period, PAPER["pipelined_time"]),
            (f"buffer {args.unit}s (shared lines)", sched.buffer_stages,
             PAPER["buffer_stages"] if args.unit == "stage" else "-"),
            ("  of which data words", word_stages, "-"),
            ("  of which 1-bit configuration", sched.buffer_stages - word_stages, "-"),
            (f"register bits ({width}-bit words)", int(sched_bits.cost), "-"),
            ("tapped delay lines", sched.tapped_delay_lines, PAPER["tapped_delay_lines"]),
            ("delay lines of length > 0", sched.delay_lines, "-"),
            (f"buffer {args.unit}s if unshared", sched.unshared_buffer_stages, "-"),
            ("switching nodes", len(graph.switches), "-")]
    for name, ours, paper in rows:
        print(f"  {name:32s}{str(ours):>12s}{str(paper):>8s}")
    print(f"ILP: {len(graph.nodes)} start times + {len(bits)} line lengths, solved by HiGHS in "
          f"{t_ilp * 1000:.1f} ms ({sched.solver['status']})")
    if args.ranges:
        from robocordic.gen.puma_ik import workspace_ranges
        wr = workspace_ranges(robot, graph, n=args.range_samples, seed=0)
        doc = {"samples": wr["samples"],
               "ports": [{"node": k[0], "port": k[1], "min": v[0], "max": v[1]} for k, v in wr["ranges"].items()],
               "operands": [{"node": k[0], "port": k[1][3:], "min": v[0], "max": v[1]}
                            for k, v in wr["operands"].items()],
               "outside_domain": wr["domain_violations"]}
        Path(args.ranges).parent.mkdir(parents=True, exist_ok=True)
        Path(args.ranges).write_text(json.dumps(doc, indent=1) + "\n")
        bad = ", ".join(f"{k} {v * 100:.1f} %" for k, v in wr["domain_violations"].items() if v) or "none"
        print(f"wrote {args.ranges} (value ranges over {wr['samples']} workspace evaluations; "
              f"outside the PE domain: {bad})")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(schedule_json(graph, sched), indent=1) + "\n")
        print(f"wrote {args.json}")
    dot_path = args.dot
    if args.svg and not dot_path:
        dot_path = str(Path(args.svg).with_suffix(".dot"))
    if dot_path:
        Path(dot_path).parent.mkdir(parents=True, exist_ok=True)
        Path(dot_path).write_text(schedule_dot(graph, sched))
        print(f"wrote {dot_path}")
    if args.svg:
        exe = shutil.which("dot")
        if exe is None:
            print(f"Graphviz 'dot' is not installed: {args.svg} not rendered (render {dot_path} with "
                  f"'dot -Tsvg {dot_path} -o {args.svg}')", file=sys.stderr)
            return 1
        subprocess.run([exe, "-Tsvg", dot_path, "-o", args.svg], check=True)
        print(f"wrote {args.svg}")
    return 0


# ------------------------------------------------------------------------------------------------
# eval ik / eval fk


def _report_rows(q, configs, labels):
    """NaN rows and their reasons on stderr."""
    for idx in zip(*np.nonzero(np.isnan(q).any(axis=-1))):
        where = f"pose {idx[0]}" + (f" config {configs[idx[1]]}" if len(idx) > 1 else "")
        print(f"robocordic: {where}: {labels(idx)}", file=sys.stderr)


def _cmd_eval_ik(args):
    from robocordic.gen.arrayio import load_array, save_array
    from robocordic.gen.robot import load_robot
    from robocordic.sim.golden import kinematics as kin
    check_waveform_backend(args.backend, args.vcd)
    if args.backend in RTL_BACKENDS:
        rtl_simulator(args.backend)             # Verilator installed? (before the plan is built)
    robot = load_robot(args.robot)
    kin.puma_geometry(robot)
    config = parse_config(args.config)
    poses = load_array(args.inp, name="poses", shape_tail=(4, 4))
    try:
        poses = kin.check_poses(poses)
    except ValueError as exc:
        raise CliError(f"{args.inp}: {exc}") from None
    configs = kin.CONFIGS if config is None else (config,)
    t0 = time.perf_counter()
    if args.backend == "golden":
        sol = kin.ikine_puma(robot, poses, config, full=True)
        q = sol.q

        def why(idx):
            return kin.reason_text(sol.reason[idx])
    elif args.backend == "graph":
        from robocordic.gen.puma_ik import graph_ikine, puma_ik_graph
        q, flags = graph_ikine(puma_ik_graph(robot), poses, config, full=True)

        def why(idx):
            return "unreachable (a square root of a negative number in the graph)" \
                if flags["unreachable"][idx] else "?"
    else:
        try:
            from robocordic.gen.commands.ik import solve_ik
        except ImportError as exc:
            raise CliError(f"--backend {args.backend} needs the IK pipeline (gen.commands.ik.solve_ik), "
                           f"which is not available: {exc}") from None
        # one simulation for every configuration (the pipeline reads the configuration bits per
        # pose), so the RTL is built once and one --vcd holds all of them
        angles, unr, _singular = solve_ik(args, poses, np.array(configs), every_pose=True)
        q = angles if config is None else angles[:, 0]
        unr = unr if config is None else unr[:, 0]

        def why(idx):
            return "flagged unreachable or invalid by the pipeline (out of reach or out of a PE's domain)"
        q = np.where(unr[..., None], np.nan, q)
    elapsed = time.perf_counter() - t0
    _report_rows(q, configs, why)
    if config is None:
        columns = [f"c{k}_theta{j}" for k in range(8) for j in range(1, 7)]
    else:
        columns = [f"theta{j}" for j in range(1, 7)]
    save_array(args.out, q, name="joint angles", columns=columns)
    bad = int(np.isnan(q).any(axis=-1).sum())
    print(f"{len(poses)} poses x {len(configs)} configuration(s) by the {args.backend} backend in "
          f"{elapsed * 1000:.1f} ms; {bad} without a solution; wrote {args.out}", file=sys.stderr)
    return 0


def _cmd_eval_fk(args):
    from robocordic.gen.arrayio import load_array, save_array
    from robocordic.gen.robot import load_robot
    from robocordic.sim.golden import kinematics as kin
    robot = load_robot(args.robot)
    q = load_array(args.inp, name="joint vectors", shape_tail=(robot.n,), allow_nonfinite=True)
    bad = ~np.isfinite(q).all(axis=1)
    T = np.full((len(q), 4, 4), np.nan)
    if (~bad).any():
        T[~bad] = kin.fkine(robot, q[~bad])
    for i in np.nonzero(bad)[0]:
        print(f"robocordic: row {i}: joint vector has NaN/inf, pose set to NaN", file=sys.stderr)
    save_array(args.out, T, name="poses", columns=[f"T[{i},{j}]" for i in range(4) for j in range(4)])
    print(f"{len(q)} joint vectors -> poses; wrote {args.out}", file=sys.stderr)
    return 0


def register(registry):
    from robocordic.gen.cordic_options import add_cordic_options
    p = registry.design("schedule", "ik", _cmd_schedule,
                        help="balance the PUMA IK task graph by the buffer-assignment ILP")
    p.add_argument("--robot", default="puma560", help="robot preset or TOML file (default: puma560)")
    p.add_argument("--unit", choices=("stage", "cycle"), default="stage",
                   help="latency unit: CCM stages (the paper's) or clock cycles of the PE (default: stage)")
    p.add_argument("--sqrt", choices=("centred", "direct"), default="centred",
                   help="elbow square root: centred (25 CCMs, wide domain) or direct (22 CCMs) "
                        "(default: centred)")
    p.add_argument("--arch", choices=("serial", "unrolled"), default="unrolled",
                   help="PE architecture for --unit cycle (default: unrolled)")
    add_cordic_options(p, exclude=("function", "mode", "arch", "frac", "flow-control"), title="PE options (--unit cycle)")
    p.add_argument("--json", default=None, help="write the schedule as JSON")
    p.add_argument("--dot", default=None, help="write the balanced graph for Graphviz")
    p.add_argument("--ranges", default=None,
                   help="write the value range of every port and operand over the workspace (JSON)")
    p.add_argument("--range-samples", type=int, default=2000, metavar="N",
                   help="joint vectors for --ranges (each pose in all 8 configurations; default 2000)")
    p.add_argument("--svg", default=None, help="render the graph to SVG (needs Graphviz 'dot')")

    p = registry.design("eval", "ik", _cmd_eval_ik, help="inverse kinematics of hand poses")
    p.add_argument("--robot", default="puma560", help="robot preset or TOML file of PUMA geometry")
    p.add_argument("--backend", choices=("golden", "graph", "model", "rtl", "verilator"), default="golden",
                   help="closed form, task-graph evaluation, bit-exact pipeline model, RTL simulation "
                        "(Amaranth), or Verilator simulation of the pipeline's Verilog (no waveform; "
                        "much faster on many poses)")
    p.add_argument("--config", default="all",
                   help="ARM,ELBOW,WRIST,FLIP (each +1/-1 or right|left,above|below,down|up,flip|noflip) "
                        "or 'all' (N x 8 x 6 in the order of sim.golden.kinematics.CONFIGS) (default: all)")
    p.add_argument("--in", dest="inp", required=True, help="poses, N x 4 x 4 (.npy, or .csv of 16 columns)")
    p.add_argument("--out", required=True, help="joint angles (.npy or .csv), radians")
    p.add_argument("--arch", choices=("serial", "unrolled"), default="unrolled",
                   help="model/rtl: PE architecture (default: unrolled)")
    p.add_argument("--vcd", default=None, help="rtl: write a VCD waveform (--backend rtl only)")
    add_cordic_options(p, exclude=("function", "mode", "arch", "frac", "flow-control"), title="PE options (model/rtl)")

    p = registry.design("eval", "fk", _cmd_eval_fk, help="forward kinematics of joint vectors")
    p.add_argument("--robot", default="puma560", help="robot preset or TOML file")
    p.add_argument("--in", dest="inp", required=True, help="joint vectors, N x n (.npy or .csv)")
    p.add_argument("--out", required=True, help="poses, N x 4 x 4 (.npy, or .csv of 16 columns)")
