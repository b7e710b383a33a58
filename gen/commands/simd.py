"""Command line of the SIMD array (see :mod:`robocordic.gen.cli`).

* ``robocordic eval recurrence --op matsum|vecsum|matprod --direction forward|backward --in X --out Y
  --backend golden|model|rtl|verilator [--pes P] [--width W]``
* ``robocordic verilog dynamics --robot R [-o build/dynamics.v] [--pes P] [--width W]``
* ``robocordic sim dynamics --robot R [--vcd build/dynamics.vcd] [--states N]`` (+ ``.gtkw``)
* ``robocordic bench dynamics --robot R [--json F] [--synth-json F ...] [--plot F.png]`` (the
  architectures side by side: :mod:`robocordic.gen.dynamics_compare`)
* :func:`solve_dynamics` — the ``model``/``rtl``/``verilator`` backends of ``eval dynamics`` (dynamics area).

What they compute is :mod:`robocordic.gen.dynamics_eval` (and, for the comparison of ``bench dynamics``,
:mod:`robocordic.gen.dynamics_compare` and :mod:`robocordic.gen.pinocchio_ref`).
"""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

from robocordic.gen.arrayio import load_array, save_array
from robocordic.gen.commands.common import RTL_BACKENDS, CliError, cluster_arg, nan_rejected, rtl_simulator
from robocordic.gen.dynamics_compare import (DEVICE, DEVICE_MULTIPLIERS, architectures, compare, plot_compare,
                                             read_synth_report, same_design)
from robocordic.gen.dynamics_eval import (FORMATS, dynamics_bench, dynamics_for, encodable_states,
                                          golden_recurrence, recurrence_solution, relative_error,
                                          torque_codes)
from robocordic.gen.emit import emit_rtlil, emit_verilog
from robocordic.gen.ne_dataflow import DEFAULT_MULTIPLIERS as DATAFLOW_MULTIPLIERS, DEFAULT_WIDTH as DATAFLOW_WIDTH
from robocordic.gen.paths import build_dir, output_option
from robocordic.gen.pinocchio_ref import pinocchio_available, rnea_timing
from robocordic.gen.program import DEFAULT_LANES, DEFAULT_WIDTH, dynamics_outputs
from robocordic.gen.robot import load_robot
from robocordic.gen.testrobots import random_states
from robocordic.hdl.errors import RobocordicError
from robocordic.hdl.simd import SimdArray
from robocordic.hdl.simd_dynamics import SimdDynamics
from robocordic.hdl.simd_isa import PE_PIPELINES, PIPELINED_STAGES
from robocordic.sim.golden.dynamics import ne_base

__all__ = ["register", "solve_dynamics", "add_array_options", "build_array"]

OPS = ("vecsum", "matsum", "matprod", "rotprod")


#: ``bench dynamics``: Pinocchio ``rnea`` calls timed (best of :data:`PINOCCHIO_REPEATS` loops).
PINOCCHIO_CALLS = 20000
PINOCCHIO_REPEATS = 3

#: ``eval recurrence``'s word width when ``--width`` is not given.
RECURRENCE_WIDTH = 24


def _width(args):
    w = getattr(args, "width", None)
    if w is not None and not 8 <= w <= 40:
        raise CliError(f"--width (the SIMD array's word) must be in 8..40 bits, not {w}")
    return DEFAULT_WIDTH if w is None else w


def _pes(args):
    p = getattr(args, "pes", None)
    p = DEFAULT_LANES if p is None else p
    if not isinstance(p, int) or p < 1 or p > 64 or p & (p - 1):
        raise CliError(f"--pes must be a power of two in 1..64, not {p}")
    return p


def _add_array_options(p, width_default_text="32"):
    p.add_argument("--pes", type=int, default=None, help="processing elements P, a power of two (default 8)")
    p.add_argument("--width", type=int, default=None,
                   help=f"register width in bits (default {width_default_text}); the fraction bits follow "
                        "from the value range")
    p.add_argument("--stages", type=int, choices=sorted(PE_PIPELINES), default=1,
                   help="PE pipeline (MAC write latency in cycles): 1 (default: read, network, multiply, "
                        "accumulate, write in one cycle), 2 (register after the multiplier) or "
                        f"{PIPELINED_STAGES} (fully registered PE for a high clock rate: instruction register, "
                        f"registered operand read, network, DSPs, sums, accumulator, write; ADD slot 3)")


def _add_formats(p):
    p.add_argument("--formats", choices=FORMATS, default="uniform",
                   help="uniform (default): one Q format for every register; per-quantity: each quantity "
                        "its own fraction bits from its range (alignment shifts in the MAC; ~10 bits fewer "
                        "for the same accuracy)")


def _formats(args):
    return getattr(args, "formats", None) or "uniform"


def _add_trig(p):
    p.add_argument("--trig", choices=("cordic", "host"), default="cordic",
                   help="cordic (default): sin/cos of the joint angles from a CORDIC PE in front of the array; "
                        "host: computed in float and fed as inputs")


def add_array_options(parser):
    """The SIMD dynamics design's options (``--robot``, ``--pes``, ``--width``, ``--stages``,
    ``--trig``) on ``parser``; used by ``verilog/sim/bench dynamics`` and ``synth dynamics``."""
    parser.add_argument("--robot", default="puma560", help="preset name or TOML file (default puma560)")
    _add_array_options(parser)
    _add_formats(parser)
    _add_trig(parser)


def build_array(args):
    """The component described by parsed :func:`add_array_options`: :class:`robocordic.hdl.simd_dynamics.SimdDynamics`
    (``--trig cordic``, CORDIC sin/cos in front of the array) or :class:`robocordic.hdl.simd.SimdArray` (``--trig host``)."""
    robot = load_robot(args.robot)
    program = dynamics_for(robot, _pes(args), _width(args), stages=args.stages, formats=_formats(args))
    if args.trig == "cordic":
        return SimdDynamics(program, robot)
    return SimdArray(program)


def register(registry):
    r = registry.design("eval", "recurrence", cmd_eval_recurrence,
                        help="solve homogeneous linear recurrences x(i) = x(i-1) * a(i) on the SIMD array")
    r.add_argument("--op", choices=OPS, required=True,
                   help="vecsum: 3-vector sum; matsum: 3x3 matrix sum; matprod: 3x3 matrix product (order kept); "
                        "rotprod: product of rotation matrices (third column as a cross product, 24 MACs)")
    r.add_argument("--direction", choices=("forward", "backward"), default="forward",
                   help="forward: x[k] = a[0]*...*a[k]; backward: x[k] = a[k]*...*a[n-1]")
    r.add_argument("--in", dest="input", required=True,
                   help="elements: .npy (N, n, 3) or (N, n, 3, 3); .csv one sample per row, flattened")
    r.add_argument("--out", type=output_option("--out"), dest="output", required=True,
                   help="solutions, same shape as the input")
    r.add_argument("--backend", choices=("golden", "model", "rtl", "verilator"), default="model",
                   help="golden: float serial solver; model: bit-exact array model; rtl: Amaranth simulation; "
                        "verilator: Verilator simulation of the array's Verilog")
    _add_array_options(r, "24")

    v = registry.design("verilog", "dynamics", cmd_verilog_dynamics,
                        help="emit Verilog of the SIMD array running the Newton-Euler torque program")
    v.add_argument("-o", "--output", type=output_option("-o"), default=None,
                   help="output file (default build/dynamics.v; .il = RTLIL)")
    add_array_options(v)

    s = registry.design("sim", "dynamics", cmd_sim_dynamics,
                        help="simulate the SIMD torque computation and write a VCD (+ .gtkw)")
    s.add_argument("--robot", default="puma560")
    s.add_argument("--vcd", type=output_option("--vcd"), default=None,
                   help="VCD file (default build/dynamics.vcd)")
    s.add_argument("--gtkw", type=output_option("--gtkw"), default=None,
                   help="GTKWave file (default: the VCD name with .gtkw)")
    s.add_argument("--states", type=int, default=2, help="random states to push through (default 2)")
    s.add_argument("--seed", type=int, default=0)
    _add_array_options(s)
    _add_formats(s)
    _add_trig(s)

    b = registry.design("bench", "dynamics", cmd_bench_dynamics,
                        help="cycles per torque set, accuracy and simulation speed of the SIMD array")
    b.add_argument("--robot", default="puma560")
    b.add_argument("--json", type=output_option("--json"), default=None,
                   help="JSON report (default build/bench/dynamics_<robot>.json)")
    b.add_argument("--states", type=int, default=2000, help="random states for the bit-exact model (default 2000)")
    b.add_argument("--rtl-states", type=int, default=3, help="states simulated in RTL (default 3)")
    b.add_argument("--seed", type=int, default=1)
    b.add_argument("--simulator", choices=("amaranth", "verilator"), default="amaranth",
                   help="RTL simulator for the RTL states (verilator: emitted Verilog, ~150x faster)")
    b.add_argument("--synth-json", action="append", default=[], metavar="FILE",
                   help="placed figures (Fmax, LUT, DSP, EBR) of an architecture from this synth report "
                        "('robocordic synth dynamics ... --json FILE'; repeatable); default: the newest "
                        "placed build/synth/<design>*/summary.json, else the figures recorded in docs/fpga.md")
    b.add_argument("--plot", type=output_option("--plot"), default=None,
                   help="PNG of torque sets/s against device share per architecture, Pinocchio's rate as "
                        "a line (needs matplotlib: the plot extra)")
    b.add_argument("--multipliers", default=str(DATAFLOW_MULTIPLIERS), metavar="M[,M...]",
                   help=f"the link-NE dataflow pipelines compared: their multiplier units (each --dataflow-width "
                        f"bits; default {DATAFLOW_MULTIPLIERS})")
    b.add_argument("--dataflow-width", type=int, default=DATAFLOW_WIDTH,
                   help=f"the dataflow pipelines' word width, 8..32 bits (default {DATAFLOW_WIDTH})")
    b.add_argument("--dataflow-cluster", type=cluster_arg, default=None,
                   help="the dataflow pipelines' clusters: unit pairs per cluster, or 'links' (a cluster "
                        "per link; default as synth dynamics-dataflow --cluster)")
    b.add_argument("--dataflow-fuse", action="store_true",
                   help="the dataflow pipelines with multiply-adds (as synth dynamics-dataflow --fuse)")
    b.add_argument("--pinocchio-calls", type=int, default=None,
                   help=f"time Pinocchio's rnea over this many calls from Python, best of 3 (default "
                        f"{PINOCCHIO_CALLS} when the ref extra is installed; 0: do not time it)")
    _add_array_options(b)
    _add_formats(b)
    _add_trig(b)


# ------------------------------------------------------------------------------------------------

def solve_dynamics(args, robot, states, simulator=None):
    """Torques ``(N, n)`` of ``states`` ``(N, 3, n)`` on the SIMD array (``args.backend`` model, rtl or
    verilator; a ``simulator`` callable of :func:`robocordic.sim.testbench.simulate_stream` runs the
    RTL there instead: the host link).

    Overflowed states (outside the format chosen from the robot's value range) are reported on
    stderr and returned as NaN rows.
    """
    f_ext, n_ext = getattr(args, "f_ext", None), getattr(args, "n_ext", None)
    external = f_ext is not None or n_ext is not None
    states = np.asarray(states, dtype=np.float64)
    program = dynamics_for(robot, _pes(args), _width(args), external, getattr(args, "stages", 1) or 1,
                           _formats(args))
    # External loads enter as 6 more array inputs; the CORDIC front end does not carry them, so then
    # sin/cos come from the host.
    trig = "host" if external else (getattr(args, "trig", None) or "cordic")
    rtl = simulator is not None or args.backend in RTL_BACKENDS
    sim_kw = {"simulator": simulator or rtl_simulator(args.backend)} if rtl else {}
    # A state the input formats cannot hold is answered alone (NaN); the array computes the others.
    fits = encodable_states(program, robot, states[:, 0], states[:, 1], states[:, 2], trig=trig,
                            f_ext=f_ext, n_ext=n_ext)
    held = np.where(fits[:, None, None], states, 0.0)
    loads = [v if v is None or np.ndim(v) < 2 else np.where(fits[:, None], v, 0.0) for v in (f_ext, n_ext)]
    out, ovf, _ = torque_codes(program, robot, held[:, 0], held[:, 1], held[:, 2],
                               rtl=rtl, trig=trig, f_ext=loads[0], n_ext=loads[1], **sim_kw)
    return nan_rejected(dynamics_outputs(program, robot, out), fits, ovf, hardware="the array",
                        words=program.fmt, source=getattr(args, "input", "the input"))


def cmd_eval_recurrence(args):
    if args.backend == "golden":
        for option, default in (("pes", None), ("width", None), ("stages", 1)):
            if getattr(args, option) != default:
                raise CliError(f"--{option} configures the SIMD array, which --backend golden does not "
                               f"use; use it with --backend model, rtl or verilator")
    else:
        _pes(args)                           # checked before the input is read
        _width(args)
    tail = (None, 3) if args.op == "vecsum" else (None, 3, 3)
    x = load_array(args.input, name="input", shape_tail=tail)
    n = x.shape[1]
    if args.op == "rotprod" and x.size:
        ortho = np.abs(np.einsum("...ji,...jk->...ik", x, x) - np.eye(3)).max()
        if ortho > 1e-6 or (np.linalg.det(x) < 0).any():
            raise CliError(f"--op rotprod needs rotation matrices (orthonormal, det +1) in {args.input}: "
                           f"max |R^T R - I| = {ortho:.2g}; use --op matprod for general matrices")
    if args.backend == "golden":
        y = golden_recurrence(args.op, args.direction, x)
    else:
        simulator = rtl_simulator(args.backend) if args.backend in RTL_BACKENDS else None
        width = RECURRENCE_WIDTH if args.width is None else args.width
        try:
            y, ovf, program = recurrence_solution(args.op, args.direction, x, lanes=_pes(args), width=width,
                                                  stages=args.stages, simulator=simulator)
        except RobocordicError as exc:      # the format is chosen from the input's values
            default = " (the default --width)" if args.width is None else ""
            raise CliError(f"{args.input}: --width {width}{default}: {exc}") from None
        if ovf.any():
            print(f"robocordic: warning: {int(ovf.sum())} samples overflowed {program.fmt} (set to NaN)",
                  file=sys.stderr)
    save_array(args.output, y, name="output")
    print(f"{args.op} {args.direction}: {x.shape[0]} samples of {n} elements -> {args.output} ({args.backend})")


def cmd_verilog_dynamics(args):
    dut = build_array(args)
    program, robot = dut.program, load_robot(args.robot)
    path = Path(args.output) if args.output else build_dir() / "dynamics.v"
    (emit_rtlil if path.suffix == ".il" else emit_verilog)(dut, name="simd_dynamics", path=path)
    br = program.meta["cycle_breakdown"]
    fmt_text = program.fmt if program.uniform else f"{program.fmt.width}-bit words, formats per quantity"
    print(f"wrote {path}: {robot.name} (n = {robot.n}) on {program.lanes} PEs, {fmt_text}, "
          f"{len(program.code)} instructions, {program.cycles} cycles per torque set "
          f"({br['multiply']} MAC cycles + {program.cycles - br['multiply']} overhead; {br['adder']} additions "
          f"on the ADD slot)")


def cmd_sim_dynamics(args):
    robot = load_robot(args.robot)
    program = dynamics_for(robot, _pes(args), _width(args), stages=args.stages, formats=_formats(args))
    vcd = Path(args.vcd) if args.vcd else build_dir() / "dynamics.vcd"
    if vcd.suffix != ".vcd":
        raise CliError(f"--vcd {vcd}: expected a .vcd file name")
    gtkw = Path(args.gtkw) if args.gtkw else vcd.with_suffix(".gtkw")
    vcd.parent.mkdir(parents=True, exist_ok=True)
    gtkw.parent.mkdir(parents=True, exist_ok=True)
    if args.states < 1:
        raise CliError(f"--states must be >= 1, not {args.states}")
    q, qd, qdd = random_states(robot, args.states, seed=args.seed)
    out, ovf, run = torque_codes(program, robot, q, qd, qdd, rtl=True, trig=args.trig, vcd=vcd, gtkw=gtkw,
                                 traces=lambda dut: dut.waveform_traces())
    tau = dynamics_outputs(program, robot, out)
    rel = relative_error(tau, ne_base(robot, q, qd, qdd))
    print(f"{robot.name}: {args.states} torque sets in {run.cycles} cycles ({program.cycles} per set), "
          f"max relative error {rel:.2e}, overflow {bool(ovf.any())}; wrote {vcd} and {gtkw} "
          f"(groups: control, network, pe0, i, o)")


def _bench_checks(args):
    """``bench dynamics``'s option checks, before any work: counts, the plot's matplotlib, Pinocchio,
    the synth reports (read and matched to an architecture later)."""
    if args.states < 1 or args.rtl_states < 1:
        raise CliError("--states and --rtl-states must be >= 1")
    try:
        mults = [int(m) for m in args.multipliers.split(",")]
    except ValueError:
        mults = []
    if not mults or not all(1 <= m <= 512 for m in mults):
        raise CliError(f"--multipliers must be a comma-separated list of integers in 1..512, not {args.multipliers!r}")
    if not 8 <= args.dataflow_width <= 32:
        raise CliError(f"--dataflow-width must be in 8..32 bits, not {args.dataflow_width}")
    cluster = args.dataflow_cluster
    if isinstance(cluster, int) and not all(0 <= cluster <= m for m in mults):
        raise CliError(f"--dataflow-cluster must be in 0..{min(mults)} (the fewest --multipliers), not {cluster}")
    if args.plot:
        if Path(args.plot).suffix.lower() != ".png":
            raise CliError(f"--plot {args.plot}: expected a .png file name")
        if importlib.util.find_spec("matplotlib") is None:
            raise CliError("--plot needs matplotlib (pip install 'robocordic[plot]')")
    calls = args.pinocchio_calls
    if calls is not None and calls < 0:
        raise CliError(f"--pinocchio-calls must be an integer >= 0 (0: no Pinocchio timing), not {calls}")
    if calls and not pinocchio_available():
        raise CliError(f"--pinocchio-calls {calls}: Pinocchio is not installed (pip install 'robocordic[ref]', "
                       f"the PyPI package 'pin'); drop the option to skip its timing")
    return mults, [read_synth_report(path) for path in args.synth_json]


def cmd_bench_dynamics(args):
    robot = load_robot(args.robot)
    pes, width = _pes(args), _width(args)
    mults, reports = _bench_checks(args)
    formats = _formats(args)
    archs = architectures(robot, pes=pes, width=width, formats=formats, trig=args.trig, dataflow_multipliers=mults,
                          dataflow_width=args.dataflow_width, dataflow_cluster=args.dataflow_cluster,
                          dataflow_fuse=args.dataflow_fuse)
    designs = [a.synth_design for a in archs if a.synth_design]
    for design, _placed in reports:
        if not any(same_design(design, d) for d in designs):
            raise CliError(f"--synth-json: the report of {design} is none of the architectures compared "
                           f"({', '.join(designs)}; other options: --pes, --width, --formats, --trig of the array, "
                           f"--multipliers, --dataflow-width, --dataflow-cluster, --dataflow-fuse of the dataflow pipeline)")
    simulator = rtl_simulator("verilator") if args.simulator == "verilator" else "amaranth"
    report, program = dynamics_bench(robot, pes=pes, width=width, stages=args.stages, formats=formats,
                                     trig=args.trig, states=args.states, rtl_states=args.rtl_states,
                                     seed=args.seed, simulator=simulator)
    calls = PINOCCHIO_CALLS if args.pinocchio_calls is None else args.pinocchio_calls
    pin = None
    if calls and pinocchio_available():
        pin = rnea_timing(robot, calls=calls, repeats=PINOCCHIO_REPEATS, seed=args.seed)
    rows = compare(robot, archs, states=args.states, seed=args.seed, reports=reports, pinocchio=pin)
    report["architectures"] = rows
    report["multiplier_bound"] = {"device": DEVICE, "multipliers_18x18": DEVICE_MULTIPLIERS,
                                  "products": "robocordic opcount --no-external (base NE serial, link NE)"}
    report["pinocchio"] = pin or {"skipped": "--pinocchio-calls 0" if calls == 0 else
                                  "Pinocchio not installed (the ref extra)"}
    report["command"] = (f"robocordic bench dynamics --robot {args.robot} --pes {pes} --width {width} "
                         f"--stages {args.stages} --formats {formats} --trig {args.trig} "
                         f"--states {args.states} --rtl-states {args.rtl_states} --seed {args.seed} "
                         f"--simulator {args.simulator} --multipliers {args.multipliers} "
                         f"--dataflow-width {args.dataflow_width}"
                         + ("" if args.dataflow_cluster is None else f" --dataflow-cluster {args.dataflow_cluster}")
                         + (" --dataflow-fuse" if args.dataflow_fuse else "")
                         + "".join(f" --synth-json {p}" for p in args.synth_json)
                         + (f" --pinocchio-calls {args.pinocchio_calls}" if args.pinocchio_calls is not None else ""))
    path = Path(args.json) if args.json else build_dir("bench") / f"dynamics_{robot.name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    _print_bench(report, program, robot, args)
    _print_architectures(rows, pin, args)
    path.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {path}")
    if args.plot:
        plot_compare(rows, args.plot, robot.name, pin)
        print(f"wrote {args.plot}")


def _si(x, unit=""):
    """``x`` with a k / M suffix (3 significant digits), or ``-``."""
    if x is None:
        return "-"
    for scale, suffix in ((1e6, " M"), (1e3, " k")):
        if abs(x) >= scale:
            return f"{x / scale:.3g}{suffix}{unit}"
    return f"{x:.3g}{unit}"


def _print_architectures(rows, pin, args):
    """The architectures side by side, the bound beside each, Pinocchio's rate."""
    print(f"architectures (placed figures on the {DEVICE}; bound: {DEVICE_MULTIPLIERS} MULT18X18D / DSPs per "
          f"product, one product per multiplier per cycle, at the same Fmax)")
    print(f"  {'':<22} {'cycles':>6} {'latency':>16} {'Fmax':>9} {'sets/s':>8} {'LUT %':>5} {'DSP':>3} {'EBR':>3} "
          f"{'bound':>6} {'bound':>7} {'of':>6} {'max rel':>8} {'x Pin-':>6}")
    print(f"  {'architecture':<22} {'/set':>6} {'':>16} {'':>9} {'':>8} {'':>5} {'':>3} {'':>3} "
          f"{'c/set':>6} {'sets/s':>7} {'bound':>6} {'error':>8} {'occhio':>6}")
    dash = lambda v, fmt="": "-" if v is None else format(v, fmt)
    for r in rows:
        lat = f"{r['latency_cycles']}" + (f" = {r['latency_us']:.2f} us" if r["latency_us"] else "")
        fmax = f"{r['fmax_mhz']:.1f} MHz" if r["fmax_mhz"] else "-"
        lut = dash(None if r["lut_fraction"] is None else 100 * r["lut_fraction"], ".1f")
        print(f"  {r['name']:<22} {r['cycles_per_set']:>6} {lat:>16} {fmax:>9} {_si(r['sets_per_s']):>8} {lut:>5} "
              f"{dash(r['dsp']):>3} {dash(r['ebr']):>3} {r['bound_cycles_per_set']:>6.1f} "
              f"{_si(r['bound_sets_per_s']):>7} {100 * r['fraction_of_bound']:>5.1f}% {r['max_rel_error']:>8.1e} "
              f"{dash(r['times_pinocchio'], '.2f'):>6}")
    for r in rows:
        print(f"    {r['name']}: {r['formulation']}, {r['products_per_set']} products per set x "
              f"{r['dsps_per_product']} DSP ({r['width']}-bit words), {r['multipliers_available']} multipliers "
              f"({r['options']})")
        print(f"      placed figures: {r['placed_source']}")
    if pin:
        print(f"  Pinocchio {pin['version']} rnea from Python: {pin['seconds_per_call'] * 1e6:.2f} us per torque set "
              f"({_si(pin['calls_per_s'])} sets/s; {pin['calls']:,} calls, best of {pin['repeats']}, CPU time on this "
              f"machine)")
    else:
        why = "--pinocchio-calls 0" if args.pinocchio_calls == 0 else "not installed: pip install 'robocordic[ref]'"
        print(f"  Pinocchio: not timed ({why})")


def _print_bench(report, program, robot, args):
    """The ``bench dynamics`` table (the paper's figures beside the array's)."""
    formats, width = report["formats"], report["width"]
    br = report["cycle_breakdown"]
    paper, paper_adds = report["paper_multiplication_steps"], report["paper_addition_steps"]
    fmt_text = (str(program.fmt) if formats == "uniform" else
                f"{width}-bit words, formats per quantity (fraction bits {program.meta['formats']['frac_min']}.."
                f"{program.meta['formats']['frac_max']})")
    report["format"] = fmt_text
    print(f"{robot.name} (n = {robot.n}) on {report['pes']} PEs, {fmt_text} ({report['algorithm']})")
    print("                              this array   paper (p = n)")
    print(f"  cycles per torque set     {program.cycles:10d}   {paper} multiplication + {paper_adds} addition steps")
    print(f"    MAC cycles (multiply)   {br['multiply']:10d}   {paper}")
    print(f"    overhead                {program.cycles - br['multiply']:10d}   (MAC slot adding or merging "
          f"{br['mac_add_or_merge']}, idle {br['mac_idle']}, input/output {br['io']}; constant for this program)")
    print(f"  additions on the ADD slot {br['adder']:10d}   (overlapped with the MACs; without the adder: "
          f"{report['cycles_without_adder']} cycles)")
    print(f"  input to output (idle)    {program.latency:10d}   cycles")
    print(f"  max relative error        {report['max_rel_error']:.2e} over {args.states} states (model), "
          f"{report['rtl_max_rel_error']:.2e} RTL ({report['rtl_states']} states, bit-exact with model: "
          f"{report['rtl_bit_exact_with_model']})")
    print(f"  RTL: {report['rtl_cycles_between_torque_sets']} cycles between torque sets, "
          f"{report['rtl_first_latency_cycles']} from input to output (sin/cos: {args.trig})")
    for mode in FORMATS:
        w = report["widths_by_formats"][mode]
        print(f"  width for 1e-3 / 1e-5     {w['1e-3']} / {w['1e-5']} bits ({mode} formats)")
    print(f"  RTL simulation            {report['sim_cycles_per_s']:,.0f} cycles/s ({args.simulator})")
