"""Command line of the kinematics area: ``schedule ik``, ``eval ik``, ``eval fk``.

* ``robocordic schedule ik [--robot R] [--unit stage|cycle] [--sqrt normalised|centred|direct] [--nodes] [--json F] [--dot F]
  [--svg F]``: the PUMA IK task graph balanced by the buffer-assignment ILP, beside the paper's figures
  (:mod:`robocordic.gen.ik_schedule`).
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

from robocordic.gen.arrayio import load_array, save_array
from robocordic.gen.commands.common import RTL_BACKENDS, CliError, check_waveform_backend, rtl_simulator
from robocordic.gen.commands.ik import PIPELINE_ARCHS, plan_from_args, solve_ik
from robocordic.gen.cordic_options import add_cordic_options, changed_options, config_from_args
from robocordic.gen.ik_eval import graph_solutions
from robocordic.gen.ik_schedule import (domain_lines, node_lines, ranges_json, schedule_dot, schedule_ik,
                                        schedule_json, schedule_rows)
from robocordic.gen.puma_ik import SQRT_METHODS
from robocordic.gen.paths import output_option
from robocordic.gen.robot import load_robot
from robocordic.sim.bitexact.pipeline import pose_range_fields
from robocordic.sim.golden import kinematics as kin

__all__ = ["register", "parse_config"]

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
    return config_from_args(args, frac=args.cordic_width - 3,
                            architecture=args.arch)


def _check_schedule_options(args):
    """``schedule ik`` options that the chosen ``--unit`` or a missing ``--ranges`` would ignore."""
    if args.unit == "stage":
        given = changed_options(args) + (["--arch"] if args.arch != "unrolled" else [])
        if given:
            raise CliError(f"{given[0]} sets the PEs of --unit cycle; with --unit stage the latencies "
                           f"are in CCM stages (add --unit cycle or drop {given[0]})")


def _puma_robot(name):
    """The robot of ``--robot``, checked to have the PUMA geometry the closed form and the IK
    pipeline need."""
    robot = load_robot(name)
    try:
        kin.puma_geometry(robot)
    except ValueError as exc:                 # the geometry test's message names the link and field
        raise CliError(f"--robot {name}: {exc}") from None
    return robot


def cmd_schedule_ik(args):
    _check_schedule_options(args)
    robot = _puma_robot(args.robot)
    s = schedule_ik(robot, sqrt=args.sqrt, unit=args.unit,
                    config=_pe_config(args) if args.unit == "cycle" else None, width=args.cordic_width)
    graph, sched = s.graph, s.sched
    print(f"PUMA IK task graph for {robot.name} ({args.sqrt} square roots), latency unit: {s.unit_text}")
    print(f"{'':34s}{'robocordic':>12s}{'paper':>8s}")
    rows = schedule_rows(s)
    for name, ours, paper in rows:
        print(f"  {name:32s}{str(ours):>12s}{str(paper):>8s}")
    print(f"ILP: {len(graph.nodes)} start times + {len(s.line_weights)} line lengths, solved by HiGHS in "
          f"{s.seconds * 1000:.1f} ms ({sched.solver['status']})")
    doc = ranges_json(robot, graph, args.range_samples)
    for line in (node_lines(graph, sched, doc) if args.nodes else []) + domain_lines(doc):
        print(line)
    if args.ranges:
        Path(args.ranges).parent.mkdir(parents=True, exist_ok=True)
        Path(args.ranges).write_text(json.dumps(doc, indent=1) + "\n")
        bad = ", ".join(f"{k} {v * 100:.1f} %" for k, v in doc["outside_domain"].items() if v) or "none"
        print(f"wrote {args.ranges} (value ranges over {doc['samples']} workspace evaluations; "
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


def _report_rows(status, configs, detail):
    """Every answer whose status is not ok, and why, on stderr."""
    for idx in zip(*np.nonzero(status != kin.IK_OK)):
        where = f"pose {idx[0]}" + (f" config {configs[idx[1]]}" if len(idx) > 1 else "")
        print(f"robocordic: {where}: {kin.IK_STATUS[int(status[idx])]}: {detail(idx)}", file=sys.stderr)


def _check_status_path(path):
    if path is not None and Path(path).suffix.lower() not in (".npy", ".csv"):
        raise CliError(f"--status {path}: the file must end in .npy or .csv")


def _pipeline_answers(args, poses, config, configs):
    """``eval ik --backend model|rtl|verilator``: ``(q, status, detail)``."""
    # one simulation for every configuration (the pipeline reads the configuration bits per
    # pose), so the RTL is built once and one --vcd holds all of them
    q, status = solve_ik(args, poses, np.array(configs), every_pose=True)
    if config is not None:
        q, status = q[:, 0], status[:, 0]
    fields = pose_range_fields(plan_from_args(args, width=getattr(args, "width", None)), poses)
    texts = {kin.IK_WRIST_SINGULAR: "the theta4 vector |sin theta5| below the pipeline's threshold "
                                    "(only theta4 + theta6 is determined: theta6 is given for the theta4 returned)",
             kin.IK_UNREACHABLE: "flagged unreachable by the pipeline (a square root of a negative number)",
             kin.IK_PE_DOMAIN: "flagged invalid by the pipeline (a CCM input outside its PE's domain)"}

    def detail(idx):
        if status[idx] == kin.IK_OUT_OF_RANGE:
            return (f"not computed: pose field {fields[idx[0]]}, a format sized to the robot's "
                    f"reach (so the pose is out of reach)")
        return texts[int(status[idx])]
    return q, status, detail


def cmd_eval_ik(args):
    check_waveform_backend(args.backend, args.vcd)
    _check_status_path(args.status)
    if args.backend in ("golden", "graph"):
        given = (changed_options(args) + (["--arch"] if args.arch != "unrolled" else [])
                 + (["--period"] if args.period is not None else []))
        if given:
            raise CliError(f"{given[0]} configures the IK pipeline's PEs; use it with --backend model, "
                           f"rtl or verilator, not --backend {args.backend}")
    if args.backend in RTL_BACKENDS:
        rtl_simulator(args.backend)             # Verilator installed? (before the plan is built)
    robot = _puma_robot(args.robot)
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
        q, status = sol.q, sol.status

        def detail(idx):
            return kin.reason_text(sol.reason[idx])
    elif args.backend == "graph":
        q, status = graph_solutions(robot, poses, config)
        reason = kin.ikine_puma(robot, poses, config, full=True).reason

        def detail(idx):
            text = kin.reason_text(reason[idx])
            return ("the task graph's own test (a negative square root, or the theta4 vector "
                    "shorter than 1e-9)" if text == "ok" else text) + \
                ("; only theta4 + theta6 is determined: theta6 is given for the theta4 returned"
                 if status[idx] == kin.IK_WRIST_SINGULAR else "")
    else:
        q, status, detail = _pipeline_answers(args, poses, config, configs)
    elapsed = time.perf_counter() - t0
    _report_rows(status, configs, detail)
    wrote = save_ik_answers(args.out, args.status, q, status, all_configs=config is None)
    print(f"{len(poses)} poses x {len(configs)} configuration(s) by the {args.backend} backend in "
          f"{elapsed * 1000:.1f} ms: {kin.status_counts(status)}; wrote {wrote}", file=sys.stderr)
    return 0


def cmd_eval_fk(args):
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


def save_ik_answers(out, status_path, q, status, *, all_configs):
    """Write IK answers (``--out``) and, if asked, their status codes (``--status``), with the
    documented CSV columns (``c0_theta1`` ... for all 8 configurations); returns the files written,
    for the summary line."""
    columns = ([f"c{k}_theta{j}" for k in range(8) for j in range(1, 7)] if all_configs
               else [f"theta{j}" for j in range(1, 7)])
    save_array(out, q, name="joint angles", columns=columns)
    if not status_path:
        return out
    save_array(status_path, status, name="IK status", fmt="%d",
               columns=[f"c{k}_status" for k in range(8)] if all_configs else ["status"])
    return f"{out} and {status_path}"


def register(registry):
    p = registry.design("schedule", "ik", cmd_schedule_ik,
                        help="balance the PUMA IK task graph by the buffer-assignment ILP")
    p.add_argument("--robot", default="puma560", help="robot preset or TOML file (default: puma560)")
    p.add_argument("--unit", choices=("stage", "cycle"), default="stage",
                   help="latency unit: CCM stages (the paper's) or clock cycles of the PE (default: stage)")
    p.add_argument("--sqrt", choices=SQRT_METHODS, default=SQRT_METHODS[0],
                   help="square roots: normalised (every pose of the workspace), centred (a fixed "
                        "offset: the elbow within 83.5 deg of straight, the wrist centre 18.6 cm from "
                        "the joint-1 axis) or direct (the elbow within 53 deg) (default: normalised)")
    p.add_argument("--arch", choices=("serial", "unrolled"), default="unrolled",
                   help="PE architecture for --unit cycle (default: unrolled)")
    add_cordic_options(p, exclude=("function", "mode", "arch", "frac", "flow-control"), title="PE options (--unit cycle)")
    p.add_argument("--json", type=output_option("--json"), default=None, help="write the schedule as JSON")
    p.add_argument("--dot", type=output_option("--dot"), default=None,
                   help="write the balanced graph for Graphviz")
    p.add_argument("--ranges", type=output_option("--ranges"), default=None,
                   help="write the value range of every port and operand over the workspace (JSON)")
    p.add_argument("--nodes", action="store_true",
                   help="list the decomposition: every CCM (operands, start, output ranges, what it "
                        "computes) and every switching node")
    p.add_argument("--range-samples", type=int, default=2000, metavar="N",
                   help="joint vectors of the domain report and --ranges, and as many boundary poses "
                        "(each pose in all 8 configurations; default 2000)")
    p.add_argument("--svg", type=output_option("--svg"), default=None,
                   help="render the graph to SVG (needs Graphviz 'dot')")

    p = registry.design("eval", "ik", cmd_eval_ik, help="inverse kinematics of hand poses")
    p.add_argument("--robot", default="puma560", help="robot preset or TOML file of PUMA geometry")
    p.add_argument("--backend", choices=("golden", "graph", "model", "rtl", "verilator"), default="golden",
                   help="closed form, task-graph evaluation, bit-exact pipeline model, RTL simulation "
                        "(Amaranth), or Verilator simulation of the pipeline's Verilog (no waveform; "
                        "much faster on many poses)")
    p.add_argument("--config", default="all",
                   help="ARM,ELBOW,WRIST,FLIP (each +1/-1 or right|left,above|below,down|up,flip|noflip) "
                        "or 'all' (N x 8 x 6 in the order of sim.golden.kinematics.CONFIGS) (default: all)")
    p.add_argument("--in", dest="inp", required=True, help="poses, N x 4 x 4 (.npy, or .csv of 16 columns)")
    p.add_argument("--out", type=output_option("--out"), required=True,
                   help="joint angles (.npy or .csv), radians")
    p.add_argument("--status", type=output_option("--status"), default=None, metavar="FILE",
                   help="write the IK status of every answer (.npy or .csv; N, or N x 8 for --config all; "
                        "integer codes 0 ok, 1 wrist-singular, 2 shoulder-singular, 3 elbow-boundary, "
                        "4 unreachable, 5 out-of-range (pose field outside the pipeline's input format), "
                        "6 pe-domain; see docs/kinematics.md)")
    p.add_argument("--arch", choices=PIPELINE_ARCHS, default="unrolled",
                   help="model/rtl: PE architecture (default: unrolled)")
    p.add_argument("--period", type=int, default=None, metavar="CYCLES",
                   help="model/rtl, --arch digit: cycles per pose (each CCM the fewest micro-rotations "
                        "per clock that meet it)")
    p.add_argument("--vcd", type=output_option("--vcd"), default=None,
                   help="rtl: write a VCD waveform (--backend rtl only)")
    add_cordic_options(p, exclude=("function", "mode", "arch", "frac", "flow-control",
                                   "rotations-per-clock"), title="PE options (model/rtl)")

    p = registry.design("eval", "fk", cmd_eval_fk, help="forward kinematics of joint vectors")
    p.add_argument("--robot", default="puma560", help="robot preset or TOML file")
    p.add_argument("--in", dest="inp", required=True, help="joint vectors, N x n (.npy or .csv)")
    p.add_argument("--out", type=output_option("--out"), required=True,
                   help="poses, N x 4 x 4 (.npy, or .csv of 16 columns)")
