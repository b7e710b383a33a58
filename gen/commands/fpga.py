"""``robocordic synth DESIGN``: synthesis and place-and-route reports (see :mod:`robocordic.gen.synth`).

Designs are listed once in :data:`DESIGNS`, a table ``name -> DesignBuilder(add_options, build)``: a new
design needs one entry, and every design gets the same ``--target/--freq/--no-place/--json/--seed``
(and ``--breakdown``: cells per submodule instance) options and the same report.
"""

import argparse
import dataclasses
import json
import shlex
import zlib
from dataclasses import dataclass

from robocordic.gen.commands.common import CliError
from robocordic.gen.commands.ik import add_pipeline_options, build_pipeline, plan_from_args
from robocordic.gen.commands.dataflow import add_dataflow_options, build_dataflow, describe as describe_dataflow
from robocordic.gen.floorplan import DSP_GRID, dsp_floorplan
from robocordic.gen.ne_dataflow import synth_tag
from robocordic.gen.commands.simd import add_array_options, build_array
from robocordic.gen.cordic_options import add_cordic_options, config_from_args, config_summary
from robocordic.gen.emit import write_text
from robocordic.gen.paths import output_option
from robocordic.gen.route_stall import DEFAULT_PATIENCE, FLOOR as STALL_FLOOR
from robocordic.gen.synth import (IO_MODES, TARGETS, breakdown_table, check_clock_pin, check_late, check_nextpnr_args,
                                  check_seeds, check_route_patience, check_speed, missing_tools, seed_sweep,
                                  synthesize)
from robocordic.hdl.cordic import CordicPE
from robocordic.hdl.cordic_config import CordicConfig

__all__ = ["DesignBuilder", "DESIGNS", "register", "cmd_synth"]


#: nextpnr's own timing weight of its HeAP placer (``--placer-heap-timingweight``).
HEAP_TIMING_WEIGHT = 10


@dataclass(frozen=True)
class DesignBuilder:
    """How to build one design for ``synth``.

    Attributes
    ----------
    name : str
        The DESIGN word on the command line.
    help : str
    add_options : callable
        ``add_options(parser)`` adds the design's own options.
    build : callable
        ``build(args) -> (component, tag, description)``: the Amaranth component, a short tag naming
        the configuration (used for ``build/synth/<tag>/``) and a one-line description.
    router, placer : str
        The flow's ``--router`` and ``--placer`` when the command line gives none (what routes the
        design best; nextpnr's own defaults are router1 and heap).
    timing_weight : int
        The HeAP placer's timing weight when the command line gives no ``--timing-weight``
        (nextpnr's own: :data:`HEAP_TIMING_WEIGHT`).
    timing_ripup : bool
        The router's timing-driven rip-up (nextpnr ``--tmg-ripup``, router1 and router2) when the command line gives
        neither ``--timing-ripup`` nor ``--no-timing-ripup`` (nextpnr's own: off).
    """

    name: str
    help: str
    add_options: object
    build: object
    router: str = "router1"
    placer: str = "heap"
    timing_weight: int = HEAP_TIMING_WEIGHT
    timing_ripup: bool = False


# --- cordic -------------------------------------------------------------------------------------------

def _cordic_options(parser):
    add_cordic_options(parser)


def _cordic_build(args):
    config = config_from_args(args)
    tag = f"cordic-{config.architecture}-w{config.width}"
    # every other field that differs from the default names the log directory too
    defaults = CordicConfig()
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if f.name not in ("architecture", "width") and value != getattr(defaults, f.name):
            tag += f"-{f.name.replace('_', '')}{value}"
    return CordicPE(config), tag, config_summary(config)


# --- IK pipeline --------------------------------------------------------------------------------------

def _ik_options(parser):
    # the IK area's own option set, so that ``synth ik`` builds exactly what ``verilog ik`` emits
    add_pipeline_options(parser)


def _ik_pe_types_options(parser):
    _ik_options(parser)
    parser.add_argument("--each-pe", action="store_true",
                        help="instead of the pipeline: synthesise (and place and route) each distinct "
                             "PE configuration of its CCMs alone (inside the serial I/O shell unless "
                             "--io says otherwise, as the PEs sit inside the pipeline) and tabulate "
                             "cells and Fmax per PE type")


def _ik_each_pe(args, extra):
    """``synth ik --each-pe``: every distinct CCM configuration of the plan, stand-alone
    (``extra``: the checked ``--nextpnr-args``)."""
    plan = plan_from_args(args)
    types = {}
    for node in plan.ccms:
        types.setdefault(node.config, []).append(node.name)
    io = "shell" if args.io == "auto" else args.io
    rows = []
    print(f"synth: the {len(types)} PE types of the IK pipeline ({plan.arch}, {plan.width}-bit ports, "
          f"{plan.word_width}-bit PEs) "
          f"on {args.target}, each alone (I/O {io})")
    for k, (cfg, names) in enumerate(types.items()):
        tag = f"ik-{plan.arch}-w{plan.width}{_threads_tag(plan)}-pe{k}" + _flow_tag(args)
        try:
            r = synthesize(CordicPE(cfg), tag, args.target, freq=args.freq, place=args.place,
                           seed=args.seed, progress=not args.quiet, io=io, router=args.router,
                           nextpnr_args=extra, speed=args.speed, late=args.late,
                           route_patience=args.route_patience, clock_pin=args.clock_pin)
        except RuntimeError as exc:          # a tool failed
            raise CliError(str(exc)) from None
        rows.append({"pe": k, "function": cfg.function, "mode": cfg.mode, "frac": cfg.frac,
                     "iterations": cfg.iterations, "hyperbolic_extension": cfg.hyperbolic_extension,
                     "threads": cfg.threads, "latency": cfg.latency, "period": cfg.period,
                     "ccms": names,
                     "cells": r.cells, "fmax_mhz": r.fmax_mhz, "late": r.late,
                     "log_dir": str(r.log_dir)})
    print(f"{'PE':>3} {'function':<11} {'mode':<10} {'frac':>4} {'it.':>4} {'cells':>6} {'Fmax MHz':>9}  CCMs")
    for row in rows:
        fmax = "-" if row["fmax_mhz"] is None else f"{row['fmax_mhz']:.1f}"
        print(f"{row['pe']:>3} {row['function']:<11} {row['mode']:<10} {row['frac']:>4} "
              f"{row['iterations']:>4} {row['cells']:>6} {fmax:>9}  {len(row['ccms'])}: "
              f"{', '.join(row['ccms'])}")
    placed = [row["fmax_mhz"] for row in rows if row["fmax_mhz"] is not None]
    if placed:
        print(f"slowest PE type: {min(placed):.1f} MHz (critical paths: build/synth/<tag>/nextpnr.log)")
    if args.json_path:
        path = write_text(args.json_path, json.dumps({"arch": plan.arch, "width": plan.width,
                                                      "target": args.target, "io": io,
                                                      "pe_types": rows}, indent=2) + "\n")
        print(f"wrote {path}")
    return 0


def _ik_build(args):
    component = build_pipeline(args)
    plan = component.plan
    text = (f"IK pipeline ({plan.arch}, {plan.width}-bit ports, {plan.word_width}-bit PEs"
            + (f", {plan.threads} threads" if plan.threads > 1 else "")
            + (f", {len(plan.pes)} shared PEs" if plan.shared else "")
            + f", {len(plan.ccms)} CCMs, latency {plan.latency} cycles, one pose per "
            f"{plan.period} cycles)")
    return component, f"ik-{plan.arch}-w{plan.width}{_threads_tag(plan)}", text


def _threads_tag(plan):
    """``-threads2`` for a pipeline of two-thread PEs, ``-threads2-share2`` where they are shared,
    ``-periodP`` for digit PEs (their own log directories), else empty."""
    return ((f"-threads{plan.threads}" if plan.threads > 1 else "") + ("-share2" if plan.shared else "")
            + (f"-period{plan.period}" if plan.arch == "digit" else ""))


# --- dynamics (SIMD array) ----------------------------------------------------------------------------

def _dynamics_options(parser):
    # the SIMD area's own option set, as ``verilog dynamics`` has it
    add_array_options(parser)


def _dynamics_build(args):
    component = build_array(args)
    program = component.program
    trig = args.trig
    text = (f"SIMD dynamics array: {program.lanes} PEs, {program.fmt}, {len(program.code)} "
            f"instructions, {program.cycles} cycles per torque set, trig={trig}")
    tag = f"dynamics-p{program.lanes}-w{program.fmt.width}-s{args.stages}-{trig}"
    formats = getattr(args, "formats", "uniform")
    if formats != "uniform":
        tag += f"-{formats}"
    text += f", formats={formats}"
    return component, tag, text


def _dataflow_options(parser):
    add_dataflow_options(parser)
    parser.add_argument("--floorplan", choices=("dsp", "none"), default=None,
                        help="dsp (default on the targets with a DSP grid: "
                             f"{', '.join(DSP_GRID)}): each multiplier's DSPs in a DSP block of their own, each "
                             "cluster in a strip of block columns (robocordic.gen.floorplan); none: the DSPs "
                             "where the placer puts them")


def _dataflow_build(args):
    floorplan = args.floorplan == "dsp" or args.floorplan is None and args.target in DSP_GRID
    core = build_dataflow(args, (lambda plan: dsp_floorplan(plan, args.target)) if floorplan else None)
    tag = synth_tag(core.plan, args.trig) + ("" if floorplan else "-nofp")
    return core, tag, describe_dataflow(core) + ("" if floorplan else ", DSPs not floorplanned")


#: The IK pipelines' (heavier: their clock is set by a few paths per PE, each routed over a few
#: tiles; the placer then keeps them shorter).
IK_TIMING_WEIGHT = 30
#: Largest ``--timing-weight``.
MAX_TIMING_WEIGHT = 1000

DESIGNS = {
    "cordic": DesignBuilder("cordic", "one CORDIC processing element", _cordic_options, _cordic_build),
    # router1 does not finish the IK pipelines in 20 min, router2 routes them in a few (--each-pe:
    # the PEs alone, router1; see _flow_defaults)
    "ik": DesignBuilder("ik", "the inverse-kinematics pipeline (Lee & Chang, PUMA 560)",
                        _ik_pe_types_options, _ik_build, router="router2", timing_weight=IK_TIMING_WEIGHT,
                        timing_ripup=True),
    "dynamics": DesignBuilder("dynamics", "the SIMD inverse-dynamics array", _dynamics_options,
                              _dynamics_build),
    "dynamics-dataflow": DesignBuilder("dynamics-dataflow", "the modulo-scheduled dataflow inverse-dynamics "
                                       "pipeline (link NE)", _dataflow_options, _dataflow_build,
                                       router="router2", placer="static"),
}


# --- command ------------------------------------------------------------------------------------------

def _add_flow_options(parser):
    group = parser.add_argument_group("flow options")
    group.add_argument("--target", choices=tuple(TARGETS), default="ecp5-85", metavar="|".join(TARGETS),
                       help="device (default: ecp5-85, LFE5U-85F CABGA381)")
    group.add_argument("--freq", type=float, default=None,
                       help="frequency constraint for nextpnr in MHz (default: 200 for ECP5, 100 for iCE40)")
    group.add_argument("--no-place", dest="place", action="store_false",
                       help="synthesis only: no place and route, no Fmax")
    group.add_argument("--json", type=output_option("--json"), dest="json_path", default=None, metavar="F",
                       help="write the report as JSON to F")
    group.add_argument("--seed", type=int, default=None, help="nextpnr placer seed (default: 1)")
    group.add_argument("--seeds", default=None, metavar="A-B|A,B,C",
                       help="a seed sweep: synthesise once, place and route once per seed, one after "
                            "another (e.g. 1-5 or 1,3,7), and summarise: Fmax, met or not and LUT "
                            "positions per seed, met on K of N, the best seed, the median Fmax "
                            "(build/synth/<tag>/seeds.json; --json FILE too)")
    group.add_argument("--speed", type=int, default=None, metavar="6|7|8",
                       help="ECP5 speed grade to time for (default: 6, the slowest; e.g. 8 for an "
                            "LFE5U-85F-8)")
    group.add_argument("--io", choices=IO_MODES, default="auto",
                       help="ports on package pins (direct), all registered inside a serial I/O shell "
                            "(shell: the design as part of a larger system), direct when the pins "
                            "suffice and shell otherwise (auto, default), or the shell without its "
                            "register per port bit (bare-shell: each port straight on the shell's "
                            "shift registers)")
    group.add_argument("--router", choices=("router1", "router2"), default=None,
                       help="nextpnr router (default: router2 for ik and dynamics-dataflow, router1 "
                            "for the others and for ik --each-pe; router2 routes large congested "
                            "designs, e.g. the IK pipelines, where router1 can stall for many minutes)")
    group.add_argument("--placer", choices=("heap", "static"), default=None,
                       help="nextpnr placer (default: static for dynamics-dataflow, heap for the "
                            "others; static, nextpnr's electrostatic placer, places the dataflow "
                            "dynamics pipeline in a third of the time and faster)")
    group.add_argument("--timing-weight", type=int, default=None, metavar="N",
                       help=f"timing weight of the heap placer, 1..{MAX_TIMING_WEIGHT} (nextpnr "
                            f"--placer-heap-timingweight; default: {IK_TIMING_WEIGHT} for ik, nextpnr's "
                            f"{HEAP_TIMING_WEIGHT} for the others and ik --each-pe)")
    group.add_argument("--timing-ripup", action=argparse.BooleanOptionalAction, default=None,
                       help="have the router rip up and reroute the nets of failing paths as well "
                            "as the overused ones (nextpnr --tmg-ripup; default: on for ik, off for the "
                            "others and ik --each-pe; the IK pipelines' clock is set by a few routes "
                            "per PE)")
    group.add_argument("--clock-pin", default=None, metavar="PIN|any",
                       help="ECP5: put the clock input on package pin PIN (e.g. G2, a primary clock "
                            "input, where the ULX3S has its oscillator), through an LPF the flow "
                            "writes; any (the default): wherever nextpnr places it, after its clock "
                            "buffer, which on some seeds leaves the clock unroutable")
    group.add_argument("--route-patience", type=int, default=None, metavar="N",
                       help="router2: stop nextpnr when N negotiation rounds in a row bring the "
                            f"overused wires no lower while more than {STALL_FLOOR} remain: the run is "
                            f"reported NOT ROUTED with its rounds and the placement's Fmax estimate "
                            f"(default: {DEFAULT_PATIENCE}; 0: never stop)")
    group.add_argument("--nextpnr-args", default="", metavar="ARGS",
                       help="further nextpnr options as one string, given with '=' (e.g. "
                            "--nextpnr-args='--router2-heatmap heat'); recorded in the report")
    group.add_argument("--late", type=float, default=None, metavar="NS",
                       help="after place and route, count the register inputs whose data arrives "
                            "later than NS ns after the clock edge, per register (e.g. 6.67 for 150 "
                            "MHz; nextpnr's detailed timing report, same placement); 'late' in --json")
    group.add_argument("--breakdown", action="store_true",
                       help="also report the cells of every submodule instance, from a second, "
                            "unflattened Yosys synthesis of the same RTLIL (table on stdout, "
                            "'breakdown' in --json, build/synth/<tag>/breakdown.json)")
    group.add_argument("--breakdown-depth", type=int, default=2, metavar="N",
                       help="--breakdown table: instances down to depth N (0: the top only; default: 2); "
                            "the JSON has them all")
    group.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def _flow_tag(args):
    """The log-directory suffix of the place-and-route options: ``-router2``, ``-twN``, ``-tmg``,
    ``-clkPIN``, ``-static``, ``-seedN`` and, for ``--nextpnr-args``, a short digest of its words (so that runs with other
    options keep their logs)."""
    tag = f"-{args.router}" if args.router != "router1" else ""
    weight = getattr(args, "timing_weight", None)
    if weight not in (None, HEAP_TIMING_WEIGHT):
        tag += f"-tw{weight}"
    if getattr(args, "timing_ripup", False):
        tag += "-tmg"
    if getattr(args, "clock_pin", None) is not None:
        tag += f"-clk{args.clock_pin}"
    if args.placer != "heap":
        tag += f"-{args.placer}"
    if getattr(args, "speed", None) not in (None, 6):
        tag += f"-speed{args.speed}"
    if args.seed != 1:
        tag += f"-seed{args.seed}"
    words = shlex.split(getattr(args, "nextpnr_args", "") or "")
    if words:
        tag += f"-pnr{zlib.crc32(' '.join(words).encode()) & 0xFFFF:04x}"
    return tag


def _nextpnr_args(args, placer, weight=None, ripup=False):
    """``--nextpnr-args`` split like a shell would, checked (gen.synth.check_nextpnr_args), then
    ``--placer placer``, ``--placer-heap-timingweight weight`` and ``--tmg-ripup`` (last, each
    when not nextpnr's default)."""
    try:
        extra = check_nextpnr_args(shlex.split(getattr(args, "nextpnr_args", "") or ""))
    except ValueError as exc:
        raise CliError(str(exc)) from None
    for own, option in (("--placer", "--placer"), ("--placer-heap-timingweight", "--timing-weight"),
                        ("--tmg-ripup", "--timing-ripup"), ("--router2-tmg-ripup", "--timing-ripup")):
        if any(a.split("=", 1)[0] == own for a in extra):
            raise CliError(f"--nextpnr-args may not contain {own}: use the command's own {option}")
    return (extra + (["--placer", placer] if placer != "heap" else [])
            + (["--placer-heap-timingweight", str(weight)] if weight not in (None, HEAP_TIMING_WEIGHT) else [])
            + (["--tmg-ripup"] if ripup else []))


#: Place-and-route options (argparse dest -> option, default): --no-place would ignore them.
PLACE_OPTIONS = {"freq": ("--freq", None), "seed": ("--seed", None), "seeds": ("--seeds", None),
                 "speed": ("--speed", None),
                 "router": ("--router", None), "placer": ("--placer", None),
                 "route_patience": ("--route-patience", None), "timing_weight": ("--timing-weight", None),
                 "timing_ripup": ("--timing-ripup", None), "clock_pin": ("--clock-pin", None),
                 "nextpnr_args": ("--nextpnr-args", ""),
                 "late": ("--late", None)}


def _check_ignored_options(args):
    """Options the flow would ignore: place-and-route options with ``--no-place``, a
    ``--breakdown-depth`` without ``--breakdown``."""
    if not args.place:
        for dest, (option, default) in PLACE_OPTIONS.items():
            if getattr(args, dest, default) != default:
                raise CliError(f"{option} sets up place and route, which --no-place skips; drop "
                               f"{option} or --no-place")
    if getattr(args, "breakdown_depth", 2) != 2 and not getattr(args, "breakdown", False):
        raise CliError("--breakdown-depth sets the depth of the --breakdown table; add --breakdown "
                       "or drop --breakdown-depth")


def _flow_defaults(args, builder):
    """``(router, placer, timing weight)``: the command line's, else the design's
    (:class:`DesignBuilder`; ``ik --each-pe``: router1 and nextpnr's weight, the PEs alone route
    quickly with them); nextpnr's own without place and route (``--no-place``: nothing to set, the
    log directory keeps no flow suffix).  The weight is None with the static placer, and
    ``--timing-weight`` beside it is refused (the static placer has no such weight)."""
    if not args.place:
        return "router1", "heap", None
    each_pe = getattr(args, "each_pe", False)
    router = args.router or ("router1" if each_pe else builder.router)
    placer = args.placer or builder.placer
    weight = getattr(args, "timing_weight", None)
    if weight is not None and not (isinstance(weight, int) and 1 <= weight <= MAX_TIMING_WEIGHT):
        raise CliError(f"--timing-weight must be an integer in 1..{MAX_TIMING_WEIGHT}, not {weight!r}")
    if placer != "heap":
        if weight is not None:
            raise CliError(f"--timing-weight sets the heap placer's timing weight, which --placer {placer} "
                           f"does not have; drop --timing-weight or use --placer heap")
        return router, placer, None
    if weight is None:
        weight = HEAP_TIMING_WEIGHT if each_pe else builder.timing_weight
    return router, placer, weight


def _timing_ripup(args, builder):
    """Whether the router rips up failing paths' nets too (``--timing-ripup``): the command line's,
    else the design's (:class:`DesignBuilder`; ``ik --each-pe``: off, as nextpnr's own); off
    without place and route."""
    given = getattr(args, "timing_ripup", None)
    if given is not None or not args.place:
        return bool(given)
    return False if getattr(args, "each_pe", False) else builder.timing_ripup


def _clock_pin(args):
    """The package pin of the clock input (``--clock-pin``, checked; None: nextpnr's choice, also
    for ``any``)."""
    given = getattr(args, "clock_pin", None)
    pin = None if given in (None, "any") else given
    try:
        return check_clock_pin(args.target, pin)
    except ValueError as exc:
        raise CliError(str(exc)) from None


def _route_patience(args, router):
    """``--route-patience`` checked (None without it); refused with router1, which prints no rounds."""
    patience = getattr(args, "route_patience", None)
    if patience is None:
        return None
    try:
        check_route_patience(router, patience)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    return patience


def _seeds(args):
    """``--seeds`` checked (None without it); refused beside ``--seed``."""
    spec = getattr(args, "seeds", None)
    if spec is None:
        return None
    if args.seed is not None:
        raise CliError(f"--seed {args.seed} and --seeds {spec}: give one (--seeds N runs one seed too)")
    try:
        return check_seeds(spec)
    except ValueError as exc:
        raise CliError(str(exc)) from None


def _sweep(args, component, tag, description, seeds, extra, breakdown, depth, family):
    """``synth DESIGN --seeds ...``: one synthesis, one place and route per seed, the summary."""
    try:
        sweep = seed_sweep(component, tag, args.target, seeds, freq=args.freq,
                           progress=not args.quiet, io=args.io, router=args.router,
                           breakdown=breakdown, nextpnr_args=extra, speed=args.speed, late=args.late,
                           route_patience=args.route_patience, clock_pin=args.clock_pin)
    except RuntimeError as exc:          # a tool failed
        raise CliError(str(exc)) from None
    print(sweep.summary())
    if sweep.synthesis.breakdown is not None:
        print(breakdown_table(sweep.synthesis.breakdown, depth, flattened_cells=sweep.synthesis.cells,
                              family=family))
    _write_json(args, sweep, description)
    return 0


def cmd_synth(args, builder):
    """Handler of ``synth <design>``: build, synthesise, print the report, write JSON."""
    breakdown = getattr(args, "breakdown", False)
    depth = getattr(args, "breakdown_depth", 2)
    if depth < 0:
        raise CliError(f"--breakdown-depth must be >= 0, not {depth}")
    family = TARGETS[args.target].family
    tools = missing_tools(family, args.place)
    if tools:
        raise CliError(f"{', '.join(tools)} not installed; install the fpga extra: "
                       f"pip install -e '.[fpga]'")
    router, placer, weight = _flow_defaults(args, builder)
    ripup = _timing_ripup(args, builder)
    extra = _nextpnr_args(args, placer, weight, ripup)  # (checked before anything is built)
    clock_pin = _clock_pin(args)
    try:
        check_speed(args.target, args.speed)
        check_late(args.late)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    seeds = _seeds(args)
    _check_ignored_options(args)         # (the values first, then whether they are used)
    patience = _route_patience(args, router)
    args.seed = 1 if args.seed is None else args.seed
    args.router, args.placer, args.route_patience, args.timing_weight = router, placer, patience, weight
    args.timing_ripup, args.clock_pin = ripup, clock_pin
    if getattr(args, "each_pe", False):
        if seeds is not None:
            raise CliError("--each-pe and --seeds cannot be combined (sweep one PE's seeds with "
                           "'synth cordic')")
        if breakdown:
            raise CliError("--each-pe and --breakdown cannot be combined (run --breakdown on a "
                           "PE with 'synth cordic')")
        return _ik_each_pe(args, extra)
    try:
        component, tag, description = builder.build(args)
    except RuntimeError as exc:
        raise CliError(str(exc)) from None
    if args.io != "auto":
        tag += f"-io{args.io}"
    tag += _flow_tag(args)
    print(f"synth: {description} on {args.target}")
    if seeds is not None:
        return _sweep(args, component, tag, description, seeds, extra, breakdown, depth, family)
    try:
        report = synthesize(component, tag, args.target, freq=args.freq, place=args.place,
                            seed=args.seed, progress=not args.quiet, io=args.io,
                            router=args.router, breakdown=breakdown, nextpnr_args=extra,
                            speed=args.speed, late=args.late, route_patience=args.route_patience,
                            clock_pin=args.clock_pin)
    except RuntimeError as exc:          # a tool failed
        raise CliError(str(exc)) from None
    print(report.summary())
    if report.breakdown is not None:
        print(breakdown_table(report.breakdown, depth, flattened_cells=report.cells, family=family))
        print(f"wrote {report.log_dir}/breakdown.json")
    _write_json(args, report, description)
    return 0


def register(registry):
    """Attach ``synth <design>`` for every entry of :data:`DESIGNS`."""
    for builder in DESIGNS.values():
        parser = registry.design("synth", builder.name,
                                 lambda args, b=builder: cmd_synth(args, b), help=builder.help)
        builder.add_options(parser)
        _add_flow_options(parser)


def _write_json(args, report, description):
    """``--json FILE``: the report (a synthesis or a seed sweep) with the design's description."""
    if args.json_path:
        data = report.to_json()
        data["description"] = description
        path = write_text(args.json_path, json.dumps(data, indent=2) + "\n")
        print(f"wrote {path}")
