"""Command-line registrations for the dynamics area: ``eval dynamics`` and ``opcount`` (see :mod:`robocordic.gen.cli`).

* ``robocordic eval dynamics --robot R --backend golden|model|rtl|verilator --in S --out T``: joint
  torques by the golden Newton-Euler model (:func:`robocordic.sim.golden.dynamics.ne_base`) or the SIMD hardware
  (:func:`robocordic.gen.commands.simd.solve_dynamics`).
* ``robocordic opcount [--robot R] [--n-max N] [--json F] [--plot F]``: operation counts of the
  inverse-dynamics algorithms (:mod:`robocordic.sim.opcount`) beside the paper's.
"""

import json
from pathlib import Path

import numpy as np

from robocordic.gen.arrayio import load_array, save_array
from robocordic.gen.commands.common import N_MAX, CliError
from robocordic.gen.commands.dataflow import solve_dataflow
from robocordic.gen.commands.simd import solve_dynamics
from robocordic.gen.paths import output_option
from robocordic.gen.robot import load_robot
from robocordic.gen.testrobots import chain
from robocordic.sim.golden.dynamics import ne_base, program_traces
from robocordic.sim.opcount import count_ne_base, count_rne_link, paper_figures, summary

__all__ = ["register"]

ALGORITHMS = ("serial", "doubling", "pfp")
BACKENDS = ("golden", "model", "rtl", "verilator")


def register(registry):
    p = registry.design("eval", "dynamics", cmd_eval_dynamics,
                        help="inverse dynamics: joint torques from (q, qd, qdd) states")
    p.add_argument("--robot", default="puma560", help="preset name or TOML file (default: puma560)")
    p.add_argument("--backend", choices=BACKENDS, default="golden",
                   help="golden: float NE model; model/rtl/verilator: the SIMD hardware (bit-exact model / "
                        "Amaranth RTL simulation / Verilator simulation of its Verilog)")
    p.add_argument("--algorithm", choices=ALGORITHMS, default="serial",
                   help="recurrence solver of the golden model (default: serial)")
    p.add_argument("--processors", type=int, default=None,
                   help="processors for doubling (default n) and pfp (required, 1..n)")
    p.add_argument("--blocks", choices=("paper", "balanced"), default="paper",
                   help="pfp block sizes (default: the paper's ceil((n+1)/p))")
    p.add_argument("--arch", choices=("array", "dataflow"), default=None,
                   help="hardware of --backend model/rtl/verilator: array (default: the SIMD array, base-"
                        "coordinate NE) or dataflow (the modulo-scheduled link-NE pipeline, docs/dataflow.md)")
    p.add_argument("--multipliers", type=int, default=None,
                   help="multiplier units of --arch dataflow (default 16)")
    p.add_argument("--pes", type=int, default=None, help="processing elements of the SIMD hardware (model/rtl)")
    p.add_argument("--width", type=int, default=None,
                   help="word width of the SIMD hardware (model/rtl; default: the SIMD area's)")
    p.add_argument("--trig", choices=("cordic", "host"), default=None,
                   help="model/rtl: sin/cos from the CORDIC front end (default) or computed on the host")
    p.add_argument("--formats", choices=("uniform", "per-quantity"), default=None,
                   help="model/rtl: one fixed-point format for every register (default) or one per quantity")
    p.add_argument("--f-ext", type=float, nargs=3, metavar=("FX", "FY", "FZ"), default=None,
                   help="force the last link exerts on the environment, base coordinates, N")
    p.add_argument("--n-ext", type=float, nargs=3, metavar=("NX", "NY", "NZ"), default=None,
                   help="moment the last link exerts, about the origin of frame n, base coordinates, N m")
    p.add_argument("--wrench", default=None,
                   help="per-state external wrench, .npy (N, 6) or .csv: fx, fy, fz, nx, ny, nz "
                        "(as --f-ext/--n-ext, one row per state)")
    p.add_argument("--in", dest="input", required=True,
                   help="states, .npy (N, 3, n) or .csv (one row per state: q, qd, qdd flattened)")
    p.add_argument("--out", type=output_option("--out"), dest="output", required=True,
                   help="torques, .npy (N, n) or .csv")
    p.add_argument("--trace", type=output_option("--trace"), default=None,
                   help="also write the schedules (robocordic.trace/1) of the six recurrences to this JSON")

    o = registry.command("opcount", cmd_opcount)
    o.add_argument("--robot", default="puma560", help="preset name or TOML file (default: puma560)")
    o.add_argument("--n-max", type=int, default=32, help=f"also count general chains of 1..N links, N <= {N_MAX} (default 32)")
    o.add_argument("--no-external", action="store_true",
                   help="treat f_{n+1}, n_{n+1} as structural zeros (default: run-time inputs, as the paper)")
    o.add_argument("--generic", action="store_true",
                   help="count robot data (DH values, masses, inertias, gravity) as run-time variables, "
                        "as a program that reads any robot from a table (default: structural constants)")
    o.add_argument("--moment-form", choices=("reuse", "luh"), default="reuse",
                   help="link NE moment step: reuse R f (default) or Luh-Walker-Paul's original form")
    o.add_argument("--json", type=output_option("--json"), default=None,
                   help="write all counts to this JSON file")
    o.add_argument("--plot", type=output_option("--plot"), default=None,
                   help="write a PNG of counts against n (needs matplotlib)")
    o.add_argument("--phases", action="store_true", help="print the per-phase breakdown of the p = n algorithm")


def cmd_eval_dynamics(args):
    robot = load_robot(args.robot)
    n = robot.n
    missing = [i + 1 for i, lk in enumerate(robot.links) if not lk.has_dynamics]
    if missing:
        raise CliError(f"robot {robot.name} ({robot.source}) has no mass/com/inertia for link(s) {missing}: "
                       f"inverse dynamics needs them")
    _check_backend_options(args)
    states = load_array(args.input, name="input", shape_tail=(3, n))
    f_ext, n_ext = args.f_ext, args.n_ext
    if args.wrench is not None:
        if f_ext is not None or n_ext is not None:
            raise CliError("give the external wrench either per state (--wrench) or constant "
                           "(--f-ext/--n-ext), not both")
        wrench = load_array(args.wrench, name="wrench", shape_tail=(6,))
        if wrench.shape[0] != states.shape[0]:
            raise CliError(f"wrench file {args.wrench} has {wrench.shape[0]} rows, input {args.input} has "
                           f"{states.shape[0]} states")
        f_ext, n_ext = wrench[:, :3], wrench[:, 3:]
        args.f_ext, args.n_ext = f_ext, n_ext      # the SIMD backend sees (and rejects) it too
    if args.backend == "golden":
        if args.algorithm == "pfp":
            if args.processors is None:
                raise CliError(f"--algorithm pfp needs --processors P with 1 <= P <= {n} ({robot.name} has "
                               f"{n} joints)")
            if not 1 <= args.processors <= n:
                raise CliError(f"--processors must be in 1..{n} for {robot.name}, not {args.processors}")
        elif args.algorithm == "doubling" and args.processors is not None and args.processors < 1:
            raise CliError(f"--processors must be >= 1, not {args.processors}")
        elif args.algorithm == "serial" and args.processors not in (None, 1):
            raise CliError("--algorithm serial runs on one processor; drop --processors or choose doubling/pfp")
        tau = ne_base(robot, states[:, 0], states[:, 1], states[:, 2], f_ext, n_ext,
                      algorithm=args.algorithm, processors=args.processors, blocks=args.blocks)
    else:
        solve = solve_dataflow if args.arch == "dataflow" else solve_dynamics
        tau = np.asarray(solve(args, robot, states), dtype=np.float64)
        if tau.shape != (states.shape[0], n):
            raise CliError(f"solve_dynamics returned shape {tau.shape}, expected {(states.shape[0], n)}")
    save_array(args.output, tau, name="output", columns=[f"tau{i + 1}" for i in range(n)])
    if args.trace:
        traces = program_traces(n, args.algorithm, args.processors, args.blocks)
        Path(args.trace).parent.mkdir(parents=True, exist_ok=True)
        Path(args.trace).write_text(json.dumps({k: t.to_dict() for k, t in traces.items()}))
    how = args.algorithm if args.backend == "golden" else \
        "dataflow pipeline" if args.arch == "dataflow" else "SIMD array"
    print(f"{robot.name}: {states.shape[0]} states -> {args.output} ({args.backend}, {how})")


#: ``eval dynamics`` options of the golden solver (argparse dest -> default).
GOLDEN_OPTIONS = {"algorithm": "serial", "processors": None, "blocks": "paper", "trace": None}
#: ``eval dynamics`` options of the SIMD hardware (argparse dest -> default).
SIMD_OPTIONS = {"pes": None, "width": None, "trig": None, "formats": None, "arch": None, "multipliers": None}
#: Of those, the SIMD array's own (refused with --arch dataflow) and the dataflow pipeline's own.
ARRAY_ONLY = {"pes": None, "formats": None}
DATAFLOW_ONLY = {"multipliers": None}


def _check_backend_options(args):
    """Options the chosen ``--backend`` would ignore are errors naming both."""
    if args.backend == "golden":
        for option, default in SIMD_OPTIONS.items():
            if getattr(args, option) != default:
                raise CliError(f"--{option} configures the SIMD hardware; use it with --backend model, "
                               f"rtl or verilator, not --backend golden")
        if args.blocks != GOLDEN_OPTIONS["blocks"] and args.algorithm != "pfp":
            raise CliError(f"--blocks sets the block sizes of --algorithm pfp, not --algorithm "
                           f"{args.algorithm}")
        return
    if args.trace:
        raise CliError("--trace writes the golden solver's schedules; use it with --backend golden")
    wrong = ARRAY_ONLY if args.arch == "dataflow" else DATAFLOW_ONLY
    for option, default in wrong.items():
        if getattr(args, option) != default:
            raise CliError(f"--{option} configures the {'SIMD array' if option in ARRAY_ONLY else 'dataflow pipeline'}; "
                           f"not used with --arch {args.arch or 'array'}")
    for option, default in GOLDEN_OPTIONS.items():
        if getattr(args, option) != default:
            raise CliError(f"--{option} configures the golden solver; use it with --backend golden, "
                           f"not --backend {args.backend}")
    external = args.f_ext is not None or args.n_ext is not None or args.wrench is not None
    if external and args.trig == "cordic":
        raise CliError("--trig cordic: with an external wrench (--f-ext, --n-ext or --wrench) the "
                       "SIMD hardware takes sin/cos from the host; drop --trig")


def _row(*cells, widths):
    return "  ".join(str(c).rjust(w) for c, w in zip(cells, widths))


def cmd_opcount(args):
    if args.n_max < 1:
        raise CliError(f"--n-max must be >= 1, not {args.n_max}")
    robot = load_robot(args.robot)
    external = not args.no_external
    generic, form = args.generic, args.moment_form
    result = summary(robot, external, generic=generic, moment_form=form)
    n = robot.n
    paper = result["paper"]
    w = (34, 8, 8, 8, 8, 10, 10)
    print(f"{robot.name} (n = {n}); external force counted: {external}; generic: {generic}; "
          f"link NE moment form: {form}")
    print(_row("algorithm", "mults", "adds", "t_mult", "t_add", "paper m", "paper a", widths=w))
    print(_row("link NE, 1 proc (Luh-Walker-Paul)", result["serial"]["mults"], result["serial"]["adds"],
               result["serial"]["mults"], result["serial"]["adds"], paper["serial"]["mults"],
               paper["serial"]["adds"], widths=w))
    print(_row("base NE, serial, 1 proc", result["serial_base"]["mults"], result["serial_base"]["adds"],
               result["serial_base"]["mults"], result["serial_base"]["adds"], "", "", widths=w))
    par = result["parallel"]
    print(_row(f"base NE, doubling, p = {n}", par["total_mults"], par["total_adds"], par["mults"], par["adds"],
               paper["parallel"]["mults"], paper["parallel"]["adds"], widths=w))
    for d in result["pfp"]:
        print(_row(f"base NE, pfp, p = {d['processors']} (T_p {d['recurrence_steps']} / "
                   f"{d['paper_T_p']})", d["mults"], d["adds"], d["time_mults"], d["time_adds"], "", "",
                   widths=w))
    print(f"dataflow critical path (unlimited processors), mults + adds: link NE "
          f"{result['serial']['path_mults']} + {result['serial']['path_adds']}, base NE serial "
          f"{result['serial_base']['path_mults']} + {result['serial_base']['path_adds']}, doubling "
          f"{par['path_mults']} + {par['path_adds']}")
    if args.phases:
        dbl = count_ne_base(robot, "doubling", n, external=external, generic=generic)
        print("\nper-phase time of doubling, p = n (mults, adds on the busiest processor):")
        for name, ph in dbl.phases.items():
            print(f"  {name:16s} {ph['time_mults']:4d} {ph['time_adds']:4d}   ({ph['pes']} processors busy)")
        for g, d in dbl.groups.items():
            pg = paper["parallel"][g]
            print(f"  item {g:14s} {d['time_mults']:4d} {d['time_adds']:4d}   paper {pg['mults']} {pg['adds']}")
    chains = []
    print("\ngeneral chains (gen.testrobots.chain(n, seed=1): general twists, full inertia)")
    wc = (4, 8, 8, 8, 8, 8, 8, 8, 8)
    print(_row("n", "link m", "link a", "paper m", "paper a", "par m", "par a", "paper m", "paper a", widths=wc))
    for k in range(1, args.n_max + 1):
        rob = chain(k, 1)
        link = count_rne_link(rob, external, generic=generic, moment_form=form)
        dbl = count_ne_base(rob, "doubling", k, external=external, generic=generic)
        pf = paper_figures(k)
        chains.append({"n": k, "serial": {"mults": link.mults, "adds": link.adds},
                       "parallel": {"processors": k, "mults": dbl.time_mults, "adds": dbl.time_adds,
                                    "groups": dbl.groups},
                       "paper": pf})
        print(_row(k, link.mults, link.adds, pf["serial"]["mults"], pf["serial"]["adds"], dbl.time_mults,
                   dbl.time_adds, pf["parallel"]["mults"], pf["parallel"]["adds"], widths=wc))
    result["chains"] = chains
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(result, indent=1))
        print(f"wrote {args.json}")
    if args.plot:
        _plot(chains, args.plot, robot.name)
        print(f"wrote {args.plot}")


def _plot(chains, path, name):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise CliError("--plot needs matplotlib (pip install robocordic[plot])") from None
    ns = [c["n"] for c in chains]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for key, label, style in (("serial", "link NE, 1 processor", "-"), ("parallel", "base NE, doubling, p = n", "--")):
        ax.plot(ns, [c[key]["mults"] for c in chains], "o" + style, ms=3, label=f"{label}: mults (measured)")
        ax.plot(ns, [c["paper"][key]["mults"] for c in chains], "x" + style, ms=3, alpha=0.6,
                label=f"{label}: mults (paper)")
    ax.set_xlabel("links n")
    ax.set_ylabel("multiplications (total; parallel: time steps)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Inverse dynamics operation counts (general chains)")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
