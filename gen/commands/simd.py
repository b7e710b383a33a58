"""Command line of the SIMD array (see :mod:`gen.cli`).

* ``robocordic eval recurrence --op matsum|vecsum|matprod --direction forward|backward --in X --out Y
  --backend golden|model|rtl|verilator [--pes P] [--width W]``
* ``robocordic verilog dynamics --robot R [-o build/dynamics.v] [--pes P] [--width W]``
* ``robocordic sim dynamics --robot R [--vcd build/dynamics.vcd] [--states N]`` (+ ``.gtkw``)
* ``robocordic bench dynamics --robot R [--json F]``
* :func:`solve_dynamics` — the ``model``/``rtl``/``verilator`` backends of ``eval dynamics`` (dynamics area).
* :func:`golden_recurrence` — the ``golden`` backend of ``eval recurrence`` (the tests' reference too).
"""

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from robocordic.gen.cli import RTL_BACKENDS, CliError, rtl_simulator
from robocordic.gen.paths import build_dir

__all__ = ["register", "solve_dynamics", "dynamics_for", "golden_recurrence", "PAPER_PUMA_MULT_STEPS"]

#: Lee & Chang: (27 ceil(log2 n) + 116) multiplication steps with p = n processors; 197 for n = 6.
PAPER_PUMA_MULT_STEPS = 197
OPS = ("vecsum", "matsum", "matprod", "rotprod")


def paper_mult_steps(n):
    return 27 * math.ceil(math.log2(n)) + 116 if n > 1 else 116


def paper_add_steps(n):
    """The paper's addition steps with p = n processors (183 for n = 6)."""
    return 24 * math.ceil(math.log2(max(n, 2))) + 9 * math.ceil(math.log2(n + 1)) + 84


def _width(args):
    from robocordic.gen.program import DEFAULT_WIDTH
    w = getattr(args, "width", None)
    return DEFAULT_WIDTH if w is None else w


def _pes(args):
    from robocordic.gen.program import DEFAULT_LANES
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
    from robocordic.hdl.simd_isa import PE_PIPELINES, PIPELINED_STAGES
    p.add_argument("--stages", type=int, choices=sorted(PE_PIPELINES), default=1,
                   help="PE pipeline (MAC write latency in cycles): 1 (default: read, network, multiply, "
                        "accumulate, write in one cycle), 2 (register after the multiplier) or "
                        f"{PIPELINED_STAGES} (fully registered PE for a high clock rate: instruction register, "
                        f"registered operand read, network, DSPs, sums, accumulator, write; ADD slot 3)")


FORMATS = ("uniform", "per-quantity")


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
    """The component described by parsed :func:`add_array_options`: :class:`hdl.simd_dynamics.SimdDynamics`
    (``--trig cordic``, CORDIC sin/cos in front of the array) or :class:`hdl.simd.SimdArray` (``--trig host``)."""
    robot = _robot(args.robot)
    program = dynamics_for(robot, _pes(args), _width(args), stages=args.stages, formats=_formats(args))
    if args.trig == "cordic":
        from robocordic.hdl.simd_dynamics import SimdDynamics
        return SimdDynamics(program, robot)
    from robocordic.hdl.simd import SimdArray
    return SimdArray(program)


def register(registry):
    r = registry.design("eval", "recurrence", eval_recurrence,
                        help="solve homogeneous linear recurrences x(i) = x(i-1) * a(i) on the SIMD array")
    r.add_argument("--op", choices=OPS, required=True,
                   help="vecsum: 3-vector sum; matsum: 3x3 matrix sum; matprod: 3x3 matrix product (order kept); "
                        "rotprod: product of rotation matrices (third column as a cross product, 24 MACs)")
    r.add_argument("--direction", choices=("forward", "backward"), default="forward",
                   help="forward: x[k] = a[0]*...*a[k]; backward: x[k] = a[k]*...*a[n-1]")
    r.add_argument("--in", dest="input", required=True,
                   help="elements: .npy (N, n, 3) or (N, n, 3, 3); .csv one sample per row, flattened")
    r.add_argument("--out", dest="output", required=True, help="solutions, same shape as the input")
    r.add_argument("--backend", choices=("golden", "model", "rtl", "verilator"), default="model",
                   help="golden: float serial solver; model: bit-exact array model; rtl: Amaranth simulation; "
                        "verilator: Verilator simulation of the array's Verilog")
    _add_array_options(r, "24")

    v = registry.design("verilog", "dynamics", verilog_dynamics,
                        help="emit Verilog of the SIMD array running the Newton-Euler torque program")
    v.add_argument("-o", "--output", default=None, help="output file (default build/dynamics.v; .il = RTLIL)")
    add_array_options(v)

    s = registry.design("sim", "dynamics", sim_dynamics,
                        help="simulate the SIMD torque computation and write a VCD (+ .gtkw)")
    s.add_argument("--robot", default="puma560")
    s.add_argument("--vcd", default=None, help="VCD file (default build/dynamics.vcd)")
    s.add_argument("--gtkw", default=None, help="GTKWave file (default: the VCD name with .gtkw)")
    s.add_argument("--states", type=int, default=2, help="random states to push through (default 2)")
    s.add_argument("--seed", type=int, default=0)
    _add_array_options(s)
    _add_formats(s)
    _add_trig(s)

    b = registry.design("bench", "dynamics", bench_dynamics,
                        help="cycles per torque set, accuracy and simulation speed of the SIMD array")
    b.add_argument("--robot", default="puma560")
    b.add_argument("--json", default=None, help="JSON report (default build/bench/dynamics_<robot>.json)")
    b.add_argument("--states", type=int, default=2000, help="random states for the bit-exact model (default 2000)")
    b.add_argument("--rtl-states", type=int, default=3, help="states simulated in RTL (default 3)")
    b.add_argument("--seed", type=int, default=1)
    b.add_argument("--simulator", choices=("amaranth", "verilator"), default="amaranth",
                   help="RTL simulator for the RTL states (verilator: emitted Verilog, ~150x faster)")
    _add_array_options(b)
    _add_formats(b)
    _add_trig(b)


# ------------------------------------------------------------------------------------------------

_CACHE = {}


def dynamics_for(robot, pes, width, external=False, stages=1, formats="uniform"):
    """The (cached) torque program of ``robot``."""
    from robocordic.gen.program import dynamics_program
    key = (id(robot), robot.name, robot.n, pes, width, external, stages, formats)
    if key not in _CACHE:
        _CACHE[key] = dynamics_program(robot, lanes=pes, width=width, external=external, stages=stages,
                                       formats=formats)
    return _CACHE[key]


def solve_dynamics(args, robot, states):
    """Torques ``(N, n)`` of ``states`` ``(N, 3, n)`` on the SIMD array (``args.backend`` model, rtl or
    verilator).

    Overflowed states (outside the format chosen from the robot's value range) are reported on
    stderr and returned as NaN rows.
    """
    from robocordic.gen.program import dynamics_outputs

    f_ext, n_ext = getattr(args, "f_ext", None), getattr(args, "n_ext", None)
    external = f_ext is not None or n_ext is not None
    states = np.asarray(states, dtype=np.float64)
    program = dynamics_for(robot, _pes(args), _width(args), external, getattr(args, "stages", 1) or 1,
                           _formats(args))
    # External loads enter as 6 more array inputs; the CORDIC front end does not carry them, so then
    # sin/cos come from the host.
    trig = "host" if external else (getattr(args, "trig", None) or "cordic")
    rtl = args.backend in RTL_BACKENDS
    sim_kw = {"simulator": rtl_simulator(args.backend)} if rtl else {}
    out, ovf = _torque_codes(program, robot, states[:, 0], states[:, 1], states[:, 2],
                             rtl=rtl, trig=trig, f_ext=f_ext, n_ext=n_ext, **sim_kw)
    tau = dynamics_outputs(program, robot, out)
    if ovf.any():
        tau[ovf] = np.nan
        print(f"robocordic: warning: {int(ovf.sum())} of {len(ovf)} states overflowed {program.fmt} "
              f"(torques set to NaN); try a larger --width", file=sys.stderr)
    return tau


def _torque_codes(program, robot, q, qd, qdd, *, rtl, trig="cordic", run_info=None, f_ext=None, n_ext=None,
                  **sim_kw):
    """Output codes and overflow flags of the array for joint states.

    ``trig="cordic"``: sin/cos from the CORDIC PE in front of the array (:mod:`hdl.simd_dynamics`,
    bit-exact model or RTL); ``"host"``: computed in float64 and rounded (array alone).
    """
    from robocordic.gen.program import dynamics_inputs
    from robocordic.sim.bitexact.simd import run
    if trig == "cordic":
        from robocordic.hdl.simd_dynamics import cordic_config_for, state_codes
        from robocordic.sim.bitexact.simd_dynamics import front_end_model
        from robocordic.sim.simd_run import simulate_dynamics
        codes = state_codes(program, robot, q, qd, qdd)
        if rtl:
            out, ovf, srun = simulate_dynamics(program, robot, codes, **sim_kw)
        else:
            arr_in, inv = front_end_model(program, robot, cordic_config_for(program), codes)
            out, ovf = run(program, arr_in)
            ovf = ovf | inv
            srun = None
    elif trig == "host":
        codes = dynamics_inputs(program, robot, q, qd, qdd, f_ext, n_ext)
        if rtl:
            from robocordic.sim.simd_run import simulate
            out, ovf, srun = simulate(program, codes, **sim_kw)
        else:
            out, ovf = run(program, codes)
            srun = None
    else:
        raise CliError(f"--trig must be 'cordic' or 'host', not {trig!r}")
    if run_info is not None:
        run_info.append(srun)
    return out, ovf


def golden_recurrence(op, direction, x):
    """Float solution of recurrence ``op`` over samples ``x`` (N, n, 3) or (N, n, 3, 3) (the golden model;
    ``matsum`` as cumulative sums of the 9 entries, which :mod:`sim.golden.recurrence` has no operator for)."""
    from robocordic.sim.golden.recurrence import Recurrence, solve
    if op == "matsum":
        flat = x.reshape(x.shape[0], x.shape[1], 9)
        acc = np.cumsum(flat, axis=1) if direction == "forward" else np.cumsum(flat[:, ::-1], axis=1)[:, ::-1]
        return acc.reshape(x.shape)
    operator = "vector_sum" if op == "vecsum" else "matrix_product"
    out = np.zeros_like(x)
    for i in range(x.shape[0]):
        elems = [tuple(map(float, e)) if op == "vecsum" else tuple(tuple(map(float, r)) for r in e) for e in x[i]]
        out[i] = np.array(solve(Recurrence("cli", operator, direction, elems), "serial"))
    return out


def eval_recurrence(args):
    from robocordic.gen.arrayio import load_array, save_array
    from robocordic.gen.program import recurrence_inputs, recurrence_outputs, recurrence_program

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
        ovf = np.zeros(x.shape[0], dtype=bool)
    else:
        width = 24 if args.width is None else args.width
        peak = float(np.abs(x).max()) if x.size else 1.0
        program = recurrence_program(args.op, args.direction, n, lanes=_pes(args), width=width, peak=max(peak, 1e-9),
                                     stages=args.stages)
        codes = recurrence_inputs(program, x)
        if args.backend in RTL_BACKENDS:
            from robocordic.sim.simd_run import simulate
            out, ovf, _ = simulate(program, codes, simulator=rtl_simulator(args.backend))
        else:
            from robocordic.sim.bitexact.simd import run
            out, ovf = run(program, codes)
        y = recurrence_outputs(program, out)
        if ovf.any():
            y[ovf] = np.nan
            print(f"robocordic: warning: {int(ovf.sum())} samples overflowed {program.fmt} (set to NaN)",
                  file=sys.stderr)
    save_array(args.output, y, name="output")
    print(f"{args.op} {args.direction}: {x.shape[0]} samples of {n} elements -> {args.output} ({args.backend})")


def _robot(name):
    from robocordic.gen.robot import load_robot
    return load_robot(name)


def verilog_dynamics(args):
    from robocordic.gen.emit import emit_rtlil, emit_verilog

    dut = build_array(args)
    program, robot = dut.program, _robot(args.robot)
    path = Path(args.output) if args.output else build_dir() / "dynamics.v"
    (emit_rtlil if path.suffix == ".il" else emit_verilog)(dut, name="simd_dynamics", path=path)
    br = program.meta["cycle_breakdown"]
    fmt_text = program.fmt if program.uniform else f"{program.fmt.width}-bit words, formats per quantity"
    print(f"wrote {path}: {robot.name} (n = {robot.n}) on {program.lanes} PEs, {fmt_text}, "
          f"{len(program.code)} instructions, {program.cycles} cycles per torque set "
          f"({br['multiply']} MAC cycles + {program.cycles - br['multiply']} overhead; {br['adder']} additions "
          f"on the ADD slot)")


def _states(robot, count, seed):
    from robocordic.gen.testrobots import random_states
    return random_states(robot, count, seed=seed)


def sim_dynamics(args):
    from robocordic.gen.program import dynamics_outputs
    from robocordic.sim.golden.dynamics import ne_base

    robot = _robot(args.robot)
    program = dynamics_for(robot, _pes(args), _width(args), stages=args.stages, formats=_formats(args))
    vcd = Path(args.vcd) if args.vcd else build_dir() / "dynamics.vcd"
    if vcd.suffix != ".vcd":
        raise CliError(f"--vcd {vcd}: expected a .vcd file name")
    gtkw = Path(args.gtkw) if args.gtkw else vcd.with_suffix(".gtkw")
    vcd.parent.mkdir(parents=True, exist_ok=True)
    gtkw.parent.mkdir(parents=True, exist_ok=True)
    if args.states < 1:
        raise CliError(f"--states must be >= 1, not {args.states}")
    q, qd, qdd = _states(robot, args.states, args.seed)
    info = []
    out, ovf = _torque_codes(program, robot, q, qd, qdd, rtl=True, trig=args.trig, run_info=info, vcd=vcd,
                             gtkw=gtkw, traces=lambda dut: dut.waveform_traces())
    run = info[0]
    tau = dynamics_outputs(program, robot, out)
    gold = ne_base(robot, q, qd, qdd)
    rel = _rel(tau, gold)
    print(f"{robot.name}: {args.states} torque sets in {run.cycles} cycles ({program.cycles} per set), "
          f"max relative error {rel:.2e}, overflow {bool(ovf.any())}; wrote {vcd} and {gtkw} "
          f"(groups: control, network, pe0, i, o)")


def _rel(tau, gold):
    return float((np.abs(tau - gold).max(axis=1) / np.abs(gold).max(axis=1)).max())


def bench_dynamics(args):
    from robocordic.gen.program import dynamics_outputs, dynamics_program
    from robocordic.sim.golden.dynamics import ne_base
    from robocordic.hdl.simd_regfile import RegisterBanks

    robot = _robot(args.robot)
    pes, width = _pes(args), _width(args)
    if args.states < 1 or args.rtl_states < 1:
        raise CliError("--states and --rtl-states must be >= 1")
    formats = _formats(args)
    program = dynamics_for(robot, pes, width, stages=args.stages, formats=formats)
    q, qd, qdd = _states(robot, args.states, args.seed)
    gold = ne_base(robot, q, qd, qdd)
    t0 = time.perf_counter()
    out, ovf = _torque_codes(program, robot, q, qd, qdd, rtl=False, trig=args.trig)
    model_s = time.perf_counter() - t0
    rel = _rel(dynamics_outputs(program, robot, out), gold)
    k = args.rtl_states
    info = []
    sim_kw = {}
    if args.simulator == "verilator":
        sim_kw["simulator"] = rtl_simulator("verilator")
    rout, rovf = _torque_codes(program, robot, q[:k], qd[:k], qdd[:k], rtl=True, trig=args.trig, run_info=info,
                               **sim_kw)
    srun = info[0]
    steady = int(np.diff(srun.out_cycles).max()) if k > 1 else program.cycles
    first_latency = int(srun.out_cycles[0] - srun.in_cycles[0] + 1)
    rtl_rel = _rel(dynamics_outputs(program, robot, rout), gold[:k])
    bit_exact = bool(np.array_equal(rout, out[:k]))
    # Width sweep with the model: smallest width reaching 1e-3 and 1e-5.
    sweeps = {}
    for mode in FORMATS:
        sweeps[mode] = {}
        for w in range(16, 41, 2):
            try:
                p = dynamics_program(robot, lanes=pes, width=w, stages=args.stages, formats=mode)
                o, _ = _torque_codes(p, robot, q[:500], qd[:500], qdd[:500], rtl=False, trig=args.trig)
            except ValueError:      # e.g. no fraction bits left, or a CORDIC wider than it supports
                continue
            sweeps[mode][w] = _rel(dynamics_outputs(p, robot, o), gold[:500])
            if sweeps[mode][w] < 1e-7:
                break
    sweep = sweeps[formats]
    first = lambda tol, mode=formats: next((w for w, e in sweeps[mode].items() if e <= tol), None)
    br = program.meta["cycle_breakdown"]
    paper = paper_mult_steps(robot.n)
    paper_adds = paper_add_steps(robot.n)
    without_adder = dynamics_program(robot, lanes=pes, width=width, stages=args.stages, adder=False).cycles
    banks = RegisterBanks(program)
    report = {
        "robot": robot.name, "n": robot.n, "pes": pes, "width": width, "stages": program.stages, "format": str(program.fmt),
        "slots_per_pe": program.meta["slots"], "algorithm": "doubling" if program.meta["slots"] == 1 else "pfp",
        "trig": args.trig, "cycles_per_torque_set": program.cycles, "instructions": len(program.code),
        "mac_cycles": br["multiply"], "overhead_cycles": program.cycles - br["multiply"],
        "overhead": {"mac_add_or_merge": br["mac_add_or_merge"], "mac_idle": br["mac_idle"], "io": br["io"]},
        "adder_ops": br["adder"], "cycles_without_adder": without_adder,
        "latency_cycles": program.latency,
        "rtl_cycles_between_torque_sets": steady, "rtl_first_latency_cycles": first_latency,
        "cycle_breakdown": br, "paper_multiplication_steps": paper, "paper_addition_steps": paper_adds,
        "max_rel_error": rel, "states": args.states, "overflowed_states": int(ovf.sum()),
        "rtl_states": k, "rtl_max_rel_error": rtl_rel, "rtl_bit_exact_with_model": bit_exact,
        "simulator": args.simulator, "sim_cycles_per_s": srun.cycles / srun.seconds, "model_torque_sets_per_s": args.states / model_s,
        "formats": formats, "rel_error_by_width": sweep, "width_for_1e-3": first(1e-3), "width_for_1e-5": first(1e-5),
        "widths_by_formats": {mode: {"1e-3": first(1e-3, mode), "1e-5": first(1e-5, mode),
                                     "rel_error_by_width": sweeps[mode]} for mode in FORMATS},
        "registers_per_pe": {"constants": program.n_const, "inputs": program.n_inputs, "working": program.n_temps},
        "register_bank_copies_per_pe": {f"{slot}:{port}": len(regs) for (port, slot), regs in banks.copies.items()},
        "register_bank_words_per_pe": banks.words,
        "command": f"robocordic bench dynamics --robot {args.robot} --pes {pes} --width {width} --stages {args.stages} "
                   f"--formats {formats} --trig {args.trig} "
                   f"--states {args.states} --rtl-states {k} --seed {args.seed} --simulator {args.simulator}",
    }
    path = Path(args.json) if args.json else build_dir("bench") / f"dynamics_{robot.name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2) + "\n")
    fmt_text = (str(program.fmt) if formats == "uniform" else
                f"{width}-bit words, formats per quantity (fraction bits {program.meta['formats']['frac_min']}.."
                f"{program.meta['formats']['frac_max']})")
    report["format"] = fmt_text
    print(f"{robot.name} (n = {robot.n}) on {pes} PEs, {fmt_text} ({report['algorithm']})")
    print("                              this array   paper (p = n)")
    print(f"  cycles per torque set     {program.cycles:10d}   {paper} multiplication + {paper_adds} addition steps")
    print(f"    MAC cycles (multiply)   {br['multiply']:10d}   {paper}")
    print(f"    overhead                {program.cycles - br['multiply']:10d}   (MAC slot adding or merging "
          f"{br['mac_add_or_merge']}, idle {br['mac_idle']}, input/output {br['io']}; constant for this program)")
    print(f"  additions on the ADD slot {br['adder']:10d}   (overlapped with the MACs; without the adder: "
          f"{without_adder} cycles)")
    print(f"  input to output (idle)    {program.latency:10d}   cycles")
    print(f"  max relative error        {rel:.2e} over {args.states} states (model), {rtl_rel:.2e} RTL "
          f"({k} states, bit-exact with model: {bit_exact})")
    print(f"  RTL: {steady} cycles between torque sets, {first_latency} from input to output "
          f"(sin/cos: {args.trig})")
    for mode in FORMATS:
        w = report["widths_by_formats"][mode]
        print(f"  width for 1e-3 / 1e-5     {w['1e-3']} / {w['1e-5']} bits ({mode} formats)")
    print(f"  RTL simulation            {report['sim_cycles_per_s']:,.0f} cycles/s ({args.simulator})")
    print(f"wrote {path}")
