"""Command line of the IK pipeline: ``verilog/sim/bench ik`` and the ``model``/``rtl`` backends of
``eval ik`` (registered by the kinematics area, which calls :func:`solve_ik`).

* ``robocordic verilog ik --arch serial|unrolled [--width W] [PE options] -o build/ik.v [--rtlil]``
* ``robocordic sim ik --arch ... [--poses N] --vcd build/ik.vcd`` (+ ``build/ik.gtkw``)
* ``robocordic bench ik [--poses 10000] [--widths 16-32] [--json build/bench/ik.json]``

The pipeline is generated from the task graph (:mod:`robocordic.gen.puma_ik`), its ILP schedule
(:mod:`robocordic.gen.schedule`) and per-node formats (:mod:`robocordic.gen.ik_plan`); what the commands compute with it
is :mod:`robocordic.gen.ik_eval`.  See ``docs/ik-pipeline.md``.
"""

import json
import math
import time
from pathlib import Path

import numpy as np
from amaranth.hdl import Fragment

from robocordic.gen.commands.common import CliError
from robocordic.gen.cordic_options import add_cordic_options, config_from_args
from robocordic.gen.emit import emit_rtlil, emit_verilog
from robocordic.gen.ik_coverage import coverage
from robocordic.gen.ik_eval import accuracy, pipeline_solutions, run_rtl, sample_poses
from robocordic.gen.ik_frontier import RECORDED, frontier, frontier_table, plot_frontier, require_matplotlib
from robocordic.gen.ik_plan import (DEFAULT_INTERNAL_BITS, DEFAULT_MEMORY_THRESHOLD, MAX_INTERNAL_BITS,
                                    build_ik_plan, check_period, digit_pe_period,
                                    internal_bits_limit)
from robocordic.gen.ik_workspace import NONSINGULAR_MARGIN, joint_error_bound, sample_workspace
from robocordic.gen.paths import build_dir, output_option
from robocordic.gen.robot import load_robot
from robocordic.hdl.cordic_config import MAX_WIDTH, CordicConfig
from robocordic.hdl.pipeline import IKPipeline
from robocordic.hdl.pipeline_plan import SHARED_ARCHS
from robocordic.sim.bitexact.pipeline import encode_poses, pipeline_model

__all__ = ["register", "solve_ik", "plan_from_args", "plan_options", "add_pipeline_options", "build_pipeline",
           "rate_period", "rate_clock_mhz", "rate_summary", "digit_pes", "DEFAULT_RATE_CLOCK_MHZ"]

ARCHS = ("serial", "unrolled")              # (the architectures bench ik times side by side)
PIPELINE_ARCHS = ARCHS + ("digit",)
# the pipeline sets flow control, and a digit pipeline each CCM's rotations per clock (--period)
_EXCLUDE = ("function", "mode", "arch", "frac", "flow-control", "rotations-per-clock")


def _add_common(parser, *, width_default=None):
    parser.add_argument("--robot", default="puma560",
                        help="robot preset or TOML file of PUMA geometry (default: puma560)")
    parser.add_argument("--arch", choices=PIPELINE_ARCHS, default="unrolled",
                        help="word-serial PEs (one pose per PE period), unrolled PEs (one pose per "
                             "cycle) or digit PEs (k micro-rotations per clock: one pose per "
                             "--period cycles) (default: unrolled)")
    # (--period and --rate exclude each other: rate_period)
    parser.add_argument("--period", type=int, default=None, metavar="CYCLES",
                        help="--arch digit: cycles per pose; each CCM gets the fewest "
                             "micro-rotations per clock that meet it (1: the unrolled rate)")
    parser.add_argument("--rate", type=float, default=None, metavar="POSES_PER_S",
                        help=f"--arch digit, instead of --period: poses per second at the clock "
                             f"--freq (default {DEFAULT_RATE_CLOCK_MHZ:g} MHz): the longest period "
                             f"that meets it, floor(f_clk / rate) cycles")
    parser.add_argument("--share", type=int, choices=(1, 2), default=None, metavar="1|2",
                        help="CCMs per PE: 2 puts two CCMs of one configuration on the two "
                             "threads of a PE (--arch serial|digit --threads 2; the period doubles, "
                             "about half the PEs) (default: 1; --arch digit: 2 with --threads 2 "
                             "where the period lets every PE run at most two micro-rotations per "
                             "clock)")
    parser.add_argument("--memory-threshold", type=int, default=None, metavar="N",
                        help="delay lines of at least N stages use block RAM "
                             "(default: gen.ik_formats.DEFAULT_MEMORY_THRESHOLD; 0: never)")
    parser.add_argument("--internal-bits", type=int, default=None, metavar="N",
                        help=f"extra low bits of every word inside the pipeline: CCM operands, "
                             f"results and PEs are --width + N bits, the pose fields and joint "
                             f"angles --width (0..{MAX_INTERNAL_BITS}; default {DEFAULT_INTERNAL_BITS})")
    # --threads: None is "the pipeline's choice" (plan_options: digit_pes)
    defaults = {"threads": None, **({} if width_default is None else {"width": width_default})}
    add_cordic_options(parser, exclude=_EXCLUDE, title="PE options (every CCM)", defaults=defaults)


def add_pipeline_options(parser):
    """The IK pipeline's options (robot, --arch, --memory-threshold, PE options) on ``parser``;
    used by ``verilog/sim/bench ik`` and ``synth ik``."""
    _add_common(parser)


def build_pipeline(args):
    """The :class:`robocordic.hdl.pipeline.IKPipeline` described by parsed :func:`add_pipeline_options`."""
    return IKPipeline(plan_from_args(args))


def plan_from_args(args, *, arch=None, width=None, threads=None, share=None):
    """The :class:`robocordic.hdl.pipeline_plan.PipelinePlan` described by parsed options (``arch``, ``width``,
    ``threads``, ``share``: instead of the options' values)."""
    return build_ik_plan(**plan_options(args, arch=arch, width=width, threads=threads, share=share))


def plan_options(args, *, arch=None, width=None, threads=None, share=None):
    """The keyword arguments of :func:`robocordic.gen.ik_plan.build_ik_plan` that parsed options
    describe, every option checked (:class:`CliError` naming it) without building the plan
    (but for ``--arch digit`` without ``--threads`` / ``--share``: :func:`digit_pes`)."""
    arch = arch or getattr(args, "arch", None) or "unrolled"
    if getattr(args, "cordic_hyperbolic_extension", 0) != 0:
        raise CliError("--hyperbolic-extension: the IK pipeline sets the extension of its square-root "
                       "CCMs itself (1, the others have none); drop the option")
    period = rate_period(args)            # --period, or the one --rate asks for (the options as given)
    threads = getattr(args, "cordic_threads", None) if threads is None else threads
    share = getattr(args, "share", None) if share is None else share
    chosen = arch == "digit" and threads is None and share is None
    threads, share = threads or 1, share or 1
    if hasattr(args, "cordic_width"):
        if threads != 1 and arch not in SHARED_ARCHS:
            raise CliError(f"--threads {threads} needs --arch serial or digit (an unrolled PE "
                           "takes a pose every cycle already)")
        # frac is chosen per node (gen.ik_formats); W - 3 here only passes validation; the
        # architecture is the pipeline's (pe_config sets it per node as well)
        overrides = {"frac": (width or args.cordic_width) - 3, "threads": threads,
                     "architecture": arch}
        if width is not None:
            overrides["width"] = width
        base = config_from_args(args, **overrides)
    else:
        w = width if width is not None else getattr(args, "width", None) or 24
        base = CordicConfig(width=w, frac=w - 3)
    thr = getattr(args, "memory_threshold", None)
    thr = DEFAULT_MEMORY_THRESHOLD if thr is None else (None if thr == 0 else thr)
    if thr is not None and thr < 2:
        raise CliError(f"--memory-threshold must be 0 (never) or >= 2, not {thr}")
    if share > 1 and (arch not in SHARED_ARCHS or base.threads < share):
        raise CliError(f"--share {share} needs --arch serial|digit --threads {share} (a CCM per PE "
                       f"thread), not --arch {arch} with {base.threads} thread(s)")
    internal = getattr(args, "internal_bits", None)
    default = " (the default --internal-bits)" if internal is None else ""
    internal = DEFAULT_INTERNAL_BITS if internal is None else internal
    if not 0 <= internal <= internal_bits_limit(base.width):
        raise CliError(f"--internal-bits must be in 0..{internal_bits_limit(base.width)} "
                       f"(--width {base.width} + N at most {MAX_WIDTH}), not {internal}{default}")
    robot = getattr(args, "robot", "puma560") or "puma560"
    if chosen and period is not None:
        threads, share = digit_pes(robot, base, internal, period)
        base = base.replace(threads=threads)
    return {"robot": robot, "arch": arch, "base_config": base, "memory_threshold": thr,
            "share": share, "internal_bits": internal, "period": period if arch == "digit" else None}


#: The clock ``--rate`` assumes without ``--freq``, MHz: what the serial end of the digit pipeline
#: (two-thread PEs shared by two CCMs each, 1-2 micro-rotations per clock) reaches placed on the
#: ECP5-85 on every seed of its sweep (115.5-142.8 MHz at 46 cycles per pose, docs/fpga.md); the
#: faster one-thread periods place lower (76-90 MHz at 4-8 cycles per pose): give their --freq.
DEFAULT_RATE_CLOCK_MHZ = 115.0


def rate_clock_mhz(args):
    """The clock of ``--rate``: ``--freq`` when the command has it and it is given, else
    :data:`DEFAULT_RATE_CLOCK_MHZ`."""
    freq = getattr(args, "freq", None)
    return DEFAULT_RATE_CLOCK_MHZ if freq is None else float(freq)


def rate_period(args):
    """The cycles per pose the options ask for: ``--period``, or from ``--rate R`` the longest
    period meeting R at the clock :func:`rate_clock_mhz`, ``floor(f_clk / R)``; checked (a
    :class:`CliError` naming the option and its range; ``--period`` by
    :func:`robocordic.gen.ik_plan.check_period`).  None when neither is given."""
    arch = getattr(args, "arch", None) or "unrolled"
    rate = getattr(args, "rate", None)
    if rate is not None and getattr(args, "period", None) is not None:
        raise CliError(f"--rate {rate:g} and --period {args.period} both set the cycles per pose: "
                       f"give one")
    if rate is None:
        period = getattr(args, "period", None)
        check_period(arch, period)
        return period
    if arch != "digit":
        raise CliError(f"--rate {rate:g} sets the digit PEs' rate: it needs --arch digit, not "
                       f"--arch {arch}")
    f_hz = rate_clock_mhz(args) * 1e6
    if not math.isfinite(rate) or not 0 < rate <= f_hz:
        raise CliError(f"--rate must be in (0, {f_hz:.6g}] poses/s at {f_hz / 1e6:g} MHz (at most "
                       f"one pose per cycle, the unrolled rate), not {rate:g}")
    return int(math.floor(f_hz / rate * (1 + 1e-12)))       # (a rate of f / P: P, not P - 1)


#: The most micro-rotations per clock of the PEs :func:`digit_pes` shares.
SHARED_MAX_ROTATIONS = 2


def digit_pes(robot, base, internal_bits, period):
    """``(threads, share)`` of a digit pipeline whose options leave both to it: two-thread PEs
    shared by two CCMs each (half the PEs, each unit's shifter and adder in cycles of their own)
    where ``period`` lets every one of them run at most :data:`SHARED_MAX_ROTATIONS`
    micro-rotations per clock (a period of at least ``2 ceil(n / 2)``, ``n`` the longest CCM's
    micro-rotations: 24 cycles at 24 bits; the serial end, the fewest LUT positions), else
    one-thread PEs of their own (k micro-rotations per clock each: the placed 4-8-cycle
    pipelines)."""
    twin = build_ik_plan(robot=robot, arch="unrolled", internal_bits=internal_bits,
                         base_config=base.replace(architecture="unrolled", threads=1))
    longest = max(n.config.n_loop for n in twin.ccms)
    shared = digit_pe_period(period, 2, 2) >= -(-longest // SHARED_MAX_ROTATIONS)
    return (2, 2) if shared else (1, 1)


def rate_summary(plan, args):
    """The lines ``--rate`` / ``--period`` add to a report: the period chosen, each CCM's
    micro-rotations per clock and PE period, and the rate it gives at the clock."""
    if plan.arch != "digit":
        return []
    f = rate_clock_mhz(args)
    ks = {}
    for n in plan.ccms:
        ks.setdefault(n.config.rotations_per_clock, []).append(n.config.period)
    parts = ", ".join(f"k={k}: {len(v)} (PE period {min(v)}" + (f"-{max(v)})" if max(v) > min(v) else ")")
                      for k, v in sorted(ks.items()))
    asked = (f"--rate {args.rate:g} at {f:g} MHz: --period {rate_period(args)}"
             if getattr(args, "rate", None) is not None else f"--period {args.period}")
    pes = (f"{len(plan.pes)} two-thread PEs shared by two CCMs" if plan.shared else
           f"{len(plan.pes)} {'two' if plan.threads > 1 else 'one'}-thread PEs")
    return [f"{asked}; {pes}; CCMs by micro-rotations per clock k: {parts}",
            f"one pose per {plan.period} cycles = {f * 1e6 / plan.period:,.0f} poses/s at {f:g} MHz"]


def solve_ik(args, poses, configs, *, every_pose=None):
    """``eval ik --backend model|rtl|verilator``: the pipeline's answer for each pose and configuration.

    The pipeline is the one ``args`` describe (:func:`plan_from_args`: ``arch``, ``width``, ``robot``
    and the PE options); ``args.backend`` is ``model``, ``rtl`` or ``verilator``, ``args.vcd`` (with
    ``rtl``) a waveform of the whole run.  ``poses``, ``configs``, ``every_pose`` and the returned
    ``(angles, unreachable, singular)`` are those of :func:`robocordic.gen.ik_eval.pipeline_solutions`.
    """
    plan = plan_from_args(args, width=getattr(args, "width", None))
    backend = getattr(args, "backend", "model")
    vcd = getattr(args, "vcd", None)
    rtl_kwargs = {}
    if backend == "rtl" and vcd:
        rtl_kwargs = {"vcd": vcd, "gtkw": str(Path(vcd).with_suffix(".gtkw"))}
    return pipeline_solutions(plan, poses, configs, backend, every_pose=every_pose, **rtl_kwargs)


# --- verilog / sim -----------------------------------------------------------------------------

def cmd_verilog_ik(args):
    t0 = time.perf_counter()
    plan = plan_from_args(args)
    dut = IKPipeline(plan)
    t1 = time.perf_counter()
    out = args.output or str(build_dir() / ("ik.il" if args.rtlil else "ik.v"))
    (emit_rtlil if args.rtlil else emit_verilog)(dut, name="ik", path=out)
    t2 = time.perf_counter()
    buf = plan.buffer_report()
    print(f"IK pipeline ({plan.arch}, {plan.width}-bit, {len(plan.ccms)} CCMs): latency "
          f"{plan.latency} cycles, one pose per {plan.period} cycle(s), {buf['register_bits']} "
          f"buffer register bits + {buf['memory_bits']} block-RAM bits")
    for line in rate_summary(plan, args):
        print(line)
    fmt = next(iter(plan.input_formats.values()))
    angles = ", ".join(f"{n} {plan.output_formats[n]}" for n in plan.output_names)
    print(f"ports: pose fields {fmt} (positions in units of 2**{plan.length_log2} m = "
          f"{2.0 ** plan.length_log2:g} m), angles in radians ({angles})")
    print(f"wrote {out} (plan {t1 - t0:.2f} s, emission {t2 - t1:.2f} s)")


def cmd_sim_ik(args):
    plan = plan_from_args(args)
    poses, configs = sample_poses(args.robot, args.poses, np.random.default_rng(args.seed))
    inputs = encode_poses(plan, poses, configs)
    vcd = args.vcd or str(build_dir() / "ik.vcd")
    gtkw = str(Path(vcd).with_suffix(".gtkw"))
    out, run = run_rtl(plan, inputs, vcd=vcd, gtkw=gtkw, out_ready_prob=args.ready_prob,
                       seed=args.seed)
    ref = pipeline_model(plan, inputs)
    same = all(np.array_equal(out[k], ref[k]) for k in plan.output_names) and \
        all(np.array_equal(out[f], ref[f]) for f in ("unreachable", "singular", "invalid"))
    print(f"simulated {len(run.outputs)} poses in {run.cycles} cycles "
          f"({run.cycles_per_s:.0f} cycles/s); input-to-output handshake "
          f"{sorted(set(run.latencies))} cycles (plan latency {plan.latency}, plus output stalls); "
          f"RTL {'==' if same else '!='} bit-exact model")
    for line in rate_summary(plan, args):
        print(line)
    print(f"wrote {vcd} and {gtkw}")
    return 0 if same else 1


#: Word widths an IK pipeline can be built for (the PE's ``--width`` range).
WIDTHS = (8, 40)


def _parse_widths(text):
    """``--widths LO-HI`` (LO <= HI) or ``W1,W2,...``, each in :data:`WIDTHS`."""
    try:
        bounds = [int(v) for v in text.split("-")] if "-" in text else None
        widths = None if bounds else [int(v) for v in text.split(",")]
    except ValueError:
        raise CliError(f"--widths must be LO-HI or a comma list, not {text!r}") from None
    if bounds:
        if len(bounds) != 2:
            raise CliError(f"--widths must be LO-HI or a comma list, not {text!r}")
        lo, hi = bounds
        if lo > hi:
            raise CliError(f"--widths {text}: LO-HI needs LO <= HI, not {lo} > {hi}")
        widths = list(range(lo, hi + 1))
    bad = [w for w in widths if not WIDTHS[0] <= w <= WIDTHS[1]]
    if bad:
        raise CliError(f"--widths {text}: each width must be in {WIDTHS[0]}..{WIDTHS[1]}, not {bad[0]}")
    return widths


def cmd_bench_ik(args):
    widths = _parse_widths(args.widths)
    if args.plot is not None:
        require_matplotlib("--plot")          # (before any work)
    if args.rtl_width is not None and not WIDTHS[0] <= args.rtl_width <= WIDTHS[1]:
        raise CliError(f"--rtl-width must be in {WIDTHS[0]}..{WIDTHS[1]}, not {args.rtl_width}")
    for w in widths:                       # every PE option checked before the sweep
        plan_options(args, arch="unrolled", width=w, threads=1, share=1)
    for arch in ARCHS:
        serial = arch == "serial"
        plan_options(args, arch=arch, width=args.rtl_width, threads=None if serial else 1,
                     share=None if serial else 1)
    robot = load_robot(args.robot)
    rng = np.random.default_rng(args.seed)
    q, T, configs = sample_workspace(robot, args.poses, rng, nonsingular=NONSINGULAR_MARGIN)
    report = {"robot": robot.name, "poses": args.poses, "seed": args.seed, "widths": [],
              "architectures": {}}
    print(f"{'width':>5} {'max joint rad':>14} {'rms joint rad':>14} {'max FK mm':>10} "
          f"{'rms FK mm':>10} {'flagged':>7} {'outside domain':>14} {'wrist swaps':>11}")
    for w in widths:
        plan = plan_from_args(args, arch="unrolled", width=w, threads=1, share=1)  # the same values
        acc = accuracy(plan, robot, q, T, configs)
        acc["width"] = w
        report["widths"].append(acc)
        print(f"{w:>5} {acc['max_joint_rad']:>14.3e} {acc['rms_joint_rad']:>14.3e} "
              f"{acc['max_fk_mm']:>10.4f} {acc['rms_fk_mm']:>10.4f} {acc['flagged']:>7} "
              f"{acc['outside_graph_domain']:>14} {acc['wrist_swaps']:>11}")
    report["coverage"] = _bench_coverage(args, robot, widths)

    for arch in ARCHS:
        t0 = time.perf_counter()
        # (--threads, --share: the serial pipeline's PEs; the unrolled one has one thread each)
        plan = plan_from_args(args, arch=arch, width=args.rtl_width,
                              threads=None if arch == "serial" else 1,
                              share=None if arch == "serial" else 1)
        Fragment.get(IKPipeline(plan), None)           # elaboration alone (emission repeats it)
        dut = IKPipeline(plan)
        t1, c1 = time.perf_counter(), time.process_time()
        emit_verilog(dut, name="ik", path=build_dir("bench") / f"ik_{arch}.v")
        t2, c2 = time.perf_counter(), time.process_time()
        n_rtl = args.rtl_poses
        inputs = encode_poses(plan, T[:n_rtl], configs[:n_rtl])
        out, run = run_rtl(plan, inputs)
        gaps = np.diff(run.in_cycles)
        buf = plan.buffer_report()
        entry = {"width": plan.width, "ccms": len(plan.ccms), "pes": len(plan.pes),
                 "threads": plan.threads, "latency_cycles": plan.latency,
                 "measured_latency_cycles": sorted(set(run.latencies)),
                 "period_cycles": plan.period,
                 "measured_period_cycles": sorted(set(gaps.tolist())) if len(gaps) else [],
                 "poses_per_cycle": 1.0 / plan.period, "pe_latency_cycles": plan.pe_latency,
                 "depth_ccms": plan.depth, **buf,
                 "rtl_cycles_per_s": run.cycles_per_s, "rtl_poses": n_rtl,
                 "plan_and_elaboration_s": t1 - t0, "verilog_emission_s": t2 - t1,
                 "verilog_emission_cpu_s": c2 - c1, "rtl_sim_wall_s": run.seconds}
        report["architectures"][arch] = entry
        print(f"{arch:>8}: latency {plan.latency} cycles (measured {entry['measured_latency_cycles']}), "
              f"1 pose / {plan.period} cycles (measured {entry['measured_period_cycles']}), "
              f"buffers {buf['register_bits']} register bits + {buf['memory_bits']} RAM bits, "
              f"RTL sim {run.cycles_per_s:.0f} cycles/s, elaboration {t1 - t0:.1f} s, "
              f"Verilog {t2 - t1:.1f} s")
    report["frontier"] = _bench_frontier(args.plot)
    path = Path(args.json) if args.json else build_dir("bench") / "ik.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2))
    print(f"wrote {path}")
    _plot(report, path.with_suffix(".png"))


def _bench_frontier(plot):
    """The area / rate frontier of ``bench ik`` (:mod:`robocordic.gen.ik_frontier`): the placed
    pipelines of docs/fpga.md, each checked against today's plan of its options (a plan whose
    period has changed since makes the point stale: said so); a PNG to ``plot`` if given."""
    rows = frontier(RECORDED)
    print("area / rate frontier (24-bit ports, ECP5-85 speed grade 6):")
    print(frontier_table(rows))
    for row in rows:
        o = row["options"]
        plan = build_ik_plan(arch=o["arch"], base_config=CordicConfig(architecture=o["arch"],
                                                                      threads=o["threads"]),
                             share=o["share"], internal_bits=o["internal_bits"], period=o.get("period"))
        row["plan_period_today"] = plan.period
        if plan.period != row["period"]:
            print(f"  note: {row['label']}: today's plan takes {plan.period} cycles per pose, the "
                  f"placed one {row['period']}: its point is stale until placed again")
    if plot is not None:
        print(f"wrote {plot_frontier(rows, plot)}")
    return rows


#: Joint vectors of the coverage sweep of ``bench ik`` (each pose in all 8 configurations).
COVERAGE_JOINTS = 10_000


def _bench_coverage(args, robot, widths):
    """The coverage table of ``bench ik``: per width, the share of the closed form's results on
    uniformly random joint vectors (no margins) the pipeline returns within 1e-4 rad, and where
    the rest lie (:func:`robocordic.gen.ik_coverage.coverage`)."""
    print(f"coverage: {COVERAGE_JOINTS} uniformly random joint vectors (no margins) x 8 configurations, "
          f"closed-form results answered within 1e-4 rad")
    print("  (own input: within 1e-4 rad of the closed form of the pose rounded to the input fields; "
          "input floor: results the closed form of that rounded pose itself misses by more)")
    print(f"{'width':>5} {'covered':>8} {'share':>8} {'worst config':>12} {'own input':>9} "
          f"{'input floor':>11} {'refused':>7} {'shoulder':>8} "
          f"{'elbow':>6} {'wrist':>6} {'elsewhere':>9} {'worst rad':>10} {'max FK mm':>10}")
    rows = []
    for w in widths:
        cov = coverage(plan_from_args(args, arch="unrolled", width=w, threads=1, share=1), robot,
                       COVERAGE_JOINTS, seed=args.seed)
        rows.append(cov)
        _coverage_row(str(w), cov)
    if args.coverage_backend != "model":
        # the same count on the emitted Verilog of both architectures, at the RTL width
        for arch in ARCHS:
            serial = arch == "serial"
            plan = plan_from_args(args, arch=arch, width=args.rtl_width,
                                  threads=None if serial else 1, share=None if serial else 1)
            cov = coverage(plan, robot, COVERAGE_JOINTS, seed=args.seed, backend=args.coverage_backend)
            cov["arch"] = arch
            rows.append(cov)
            _coverage_row(f"{plan.width} {arch} {args.coverage_backend}", cov)
    return rows


def _coverage_row(label, cov):
    rest = cov["inaccurate"]
    print(f"{label:>5} {cov['covered']:>8} {cov['share'] * 100:>7.2f}% {min(cov['per_config']) * 100:>11.2f}% "
          f"{cov['share_own_input'] * 100:>8.2f}% {cov['input_limited']:>11} "
          f"{sum(cov['refused'].values()):>7} "
          f"{rest['shoulder']:>8} {rest['elbow']:>6} {rest['wrist']:>6} {rest['elsewhere']:>9} "
          f"{cov['max_inaccurate_error_rad']:>10.2e} {cov['max_fk_position_mm']:>10.4f}")


def _plot(report, png):
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no plot (pip install 'robocordic[plot]')")
        return
    ws = [r["width"] for r in report["widths"]]
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].semilogy(ws, [r["max_joint_rad"] for r in report["widths"]], "o-", label="max")
    ax[0].semilogy(ws, [r["rms_joint_rad"] for r in report["widths"]], "s--", label="rms")
    ax[0].semilogy(ws, [joint_error_bound(w) for w in ws], "k:", label="documented bound")
    ax[0].set_xlabel("word width (bits)")
    ax[0].set_ylabel("joint error (rad)")
    ax[0].legend()
    ax[0].grid(True, which="both", alpha=0.3)
    ax[1].semilogy(ws, [r["max_fk_mm"] for r in report["widths"]], "o-", label="max")
    ax[1].semilogy(ws, [r["rms_fk_mm"] for r in report["widths"]], "s--", label="rms")
    ax[1].set_xlabel("word width (bits)")
    ax[1].set_ylabel("FK position error (mm)")
    ax[1].legend()
    ax[1].grid(True, which="both", alpha=0.3)
    fig.suptitle(f"IK pipeline ({report['robot']}), bit-exact model, {report['poses']} poses")
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    print(f"wrote {png}")


def register(registry):
    p = registry.design("verilog", "ik", cmd_verilog_ik,
                        help="emit Verilog (or RTLIL) of the IK pipeline")
    _add_common(p)
    p.add_argument("-o", "--output", type=output_option("-o"), default=None,
                   help="output file (default: build/ik.v)")
    p.add_argument("--rtlil", action="store_true", help="emit RTLIL instead of Verilog")

    p = registry.design("sim", "ik", cmd_sim_ik,
                        help="simulate the IK pipeline on random poses, write VCD + .gtkw")
    _add_common(p)
    p.add_argument("--poses", type=int, default=8, help="poses to simulate (default: 8)")
    p.add_argument("--vcd", type=output_option("--vcd"), default=None,
                   help="VCD file (default: build/ik.vcd; .gtkw beside)")
    p.add_argument("--ready-prob", type=float, default=1.0,
                   help="probability the output is ready in a cycle (default: 1)")
    p.add_argument("--seed", type=int, default=0)

    p = registry.design("bench", "ik", cmd_bench_ik,
                        help="accuracy vs width, latency/throughput, buffers, simulation speed")
    _add_common(p)
    p.add_argument("--poses", type=int, default=10_000,
                   help="poses for the accuracy sweep (default: 10000)")
    p.add_argument("--widths", default="16-32", help="word widths, LO-HI or a list (default 16-32)")
    p.add_argument("--rtl-width", type=int, default=None,
                   help="width of the RTL timing runs (default: --width)")
    p.add_argument("--rtl-poses", type=int, default=4, help="poses per RTL timing run (default 4)")
    p.add_argument("--coverage-backend", choices=("model", "verilator"), default="model",
                   help="verilator: the coverage count also on the emitted Verilog of both "
                        "architectures at --rtl-width (16,000 results each; minutes) (default: model)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=output_option("--json"), default=None,
                   help="output (default: build/bench/ik.json)")
    p.add_argument("--plot", type=output_option("--plot"), default=None, metavar="FILE.png",
                   help="also draw the area / rate frontier: poses/s against LUT positions of the "
                        "placed pipelines (docs/fpga.md), each point labelled, and the straight line "
                        "from serial to unrolled (needs matplotlib: the plot extra)")
