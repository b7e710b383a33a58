"""Command line of the CORDIC processing element: ``verilog/sim/eval/bench cordic`` and ``demo``.

* ``robocordic verilog cordic [PE options] [-o build/cordic.v] [--rtlil]``
* ``robocordic sim cordic [PE options] [--samples N] [--vcd build/cordic.vcd]`` (+ ``build/cordic.gtkw``)
* ``robocordic eval cordic --function F --mode M [PE options] --backend golden|model|rtl --in X --out Y``
* ``robocordic bench cordic [--samples 100000] [--json build/bench/cordic.json] [--rotations-per-clock 1,2,4]``
* ``robocordic demo``

The PE, its bit-exact model, golden model and error bound live in :mod:`robocordic.hdl.cordic`,
:mod:`robocordic.hdl.cordic_config`, :mod:`robocordic.sim.bitexact.cordic`, :mod:`robocordic.sim.golden.cordic`; what the commands
compute with them is :mod:`robocordic.gen.cordic_eval`.
"""

import argparse
import dataclasses
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from robocordic.gen.arrayio import ArrayFileError, first_unrepresentable, load_array, representable_rows, save_array
from robocordic.gen.commands.common import RTL_BACKENDS, CliError, check_waveform_backend, rtl_simulator
from robocordic.gen.cordic_eval import (full_range_codes, golden_eval, is_runtime, measure_architectures,
                                        mismatches, model_outputs, pairs_of, quantise, run_rtl,
                                        runtime_selection, sample_inputs)
from robocordic.gen.cordic_options import (OPTIONS, add_cordic_options, check_options, config_from_args,
                                           config_summary)
from robocordic.gen.emit import check_module_name, emit_rtlil, emit_verilog
from robocordic.gen.paths import build_dir, output_option
from robocordic.gen.synth import synthesize
from robocordic.hdl.cordic import CordicPE
from robocordic.sim.bitexact.cordic import accuracy_table

__all__ = ["register"]

IO_COLUMNS_IN = ["x", "y", "z"]
IO_COLUMNS_OUT = ["x", "y", "z", "invalid"]


def _print_accuracy(rows, file=None):
    file = sys.stdout if file is None else file  # looked up at call time (tests capture stdout)
    print(f"{'function':<11}{'mode':<10}{'samples':>9}{'max LSB':>10}{'rms LSB':>10}{'bound LSB':>11}"
          f"{'flagged':>9}", file=file)
    for r in rows:
        print(f"{r['function']:<11}{r['mode']:<10}{r['samples']:>9}{r['max_lsb']:>10.3f}"
              f"{r['rms_lsb']:>10.3f}{r['bound_lsb']:>11.3f}{r.get('invalid', 0):>9}", file=file)


# --- verilog -------------------------------------------------------------------------------------

def cmd_verilog_cordic(args):
    config = config_from_args(args)
    output = args.output or ("build/cordic.il" if args.rtlil else "build/cordic.v")
    suffix = Path(output).suffix
    if suffix not in ((".il",) if args.rtlil else (".v", ".sv")):
        raise CliError(f"-o {output}: expected a {'.il' if args.rtlil else '.v'} file name "
                       f"for {'RTLIL' if args.rtlil else 'Verilog'} output")
    check_module_name(args.name)
    pe = CordicPE(config)
    emit = emit_rtlil if args.rtlil else emit_verilog
    text = emit(pe, name=args.name, path=output)
    print(f"wrote {output}: module {args.name}, {text.count(chr(10))} lines ({'RTLIL' if args.rtlil else 'Verilog'})")
    print(f"  {config_summary(config)}")
    print(f"  latency {config.latency} cycles, one sample every {config.period} cycle(s)")


# --- sim -----------------------------------------------------------------------------------------

def cmd_sim_cordic(args):
    config = config_from_args(args)
    if args.samples < 1:
        raise CliError(f"--samples must be at least 1, not {args.samples}")
    for name in ("in_valid", "out_ready"):
        value = getattr(args, name)
        if not 0 < value <= 1:
            raise CliError(f"--{name.replace('_', '-')} must be in (0, 1], not {value}")
    vcd = Path(args.vcd)
    if vcd.suffix != ".vcd":
        raise CliError(f"--vcd {vcd}: expected a .vcd file name")
    gtkw = Path(args.gtkw) if args.gtkw else vcd.with_suffix(".gtkw")
    rng = np.random.default_rng(args.seed)
    x, y, z, functions, modes = sample_inputs(config, args.samples, rng)
    xi, yi, zi = quantise(config, x, y, z)
    if args.stimulus == "full":
        xi, yi, zi = full_range_codes(config, args.samples, rng)
    sel = runtime_selection(config, functions, modes)
    rtl, run = run_rtl(config, xi, yi, zi, *sel, vcd=vcd, gtkw=gtkw, seed=args.seed,
                       in_valid_prob=args.in_valid, out_ready_prob=args.out_ready)
    model = model_outputs(config, xi, yi, zi, *sel)
    bad = mismatches(rtl, model)
    _print_run_summary(config, run, args.samples,
                       stalled=args.out_ready < 1)
    print(f"wrote {vcd} and {gtkw} (streams i and o grouped)")
    if len(bad):
        k = int(bad[0])
        print(f"RTL differs from the bit-exact model on {len(bad)} of {args.samples} samples; first: "
              f"sample {k} in=({xi[k]}, {yi[k]}, {zi[k]}) rtl={tuple(int(v[k]) for v in rtl)} "
              f"model={tuple(int(v[k]) for v in model)}", file=sys.stderr)
        return 1
    print(f"RTL matches the bit-exact model on all {args.samples} samples "
          f"({int(np.sum(rtl[3]))} flagged invalid)")


def _print_run_summary(config, run, n, stalled=False):
    latencies = run.latencies
    span = run.out_cycles[-1] - run.out_cycles[0] if n > 1 else 0
    print(config_summary(config))
    print(f"simulated {run.cycles} cycles for {n} samples in {run.seconds:.2f} s "
          f"({run.cycles_per_s:,.0f} cycles/s)")
    # Under back-pressure every sample may wait for the sink, so the shortest observed latency can
    # exceed the documented one (defined with the output ready).
    note = ", includes stalls from --out-ready" if stalled else ""
    print(f"latency: {min(latencies)} cycles measured{note} (documented {config.latency}); "
          f"throughput: {(n - 1) / span if span else float('nan'):.4f} samples/cycle measured "
          f"(documented 1/{config.period})")


# --- eval ----------------------------------------------------------------------------------------

def cmd_eval_cordic(args):
    config = config_from_args(args)
    if is_runtime(config):
        raise CliError("eval cordic needs a fixed --function (circular|linear|hyperbolic) and --mode "
                       "(rotation|vectoring): input rows carry only (x, y, z)")
    check_waveform_backend(args.backend, args.vcd)
    if args.seed != 0 and args.backend not in RTL_BACKENDS:
        raise CliError(f"--seed sets the valid/ready pattern of an RTL simulation; use it with --backend "
                       f"rtl or verilator, not --backend {args.backend}")
    if args.vcd is not None and Path(args.vcd).suffix != ".vcd":
        raise CliError(f"--vcd {args.vcd}: expected a .vcd file name")
    simulator = rtl_simulator(args.backend) if args.backend in RTL_BACKENDS else None
    inp = load_array(args.inp, name="input", shape_tail=(3,))
    # Validate the output name before spending time on the simulation.
    out_path = Path(args.out)
    if out_path.suffix.lower() not in (".npy", ".csv"):
        raise ArrayFileError(f"output file {out_path}: unsupported extension {out_path.suffix!r}; "
                             f"use one of .npy, .csv")
    fmt = config.fmt
    # A row the format cannot hold is answered alone (NaN, flagged invalid); the others are computed.
    inside = representable_rows(inp, fmt)
    first_outside = first_unrepresentable(inp, fmt, columns=IO_COLUMNS_IN)
    held = np.where(inside[:, None], inp, 0.0)
    xi, yi, zi = quantise(config, held[:, 0], held[:, 1], held[:, 2])
    start = time.perf_counter()
    if args.backend == "golden":
        # The contract evaluated on the values the hardware sees (inputs rounded to the format).
        gx, gy, gz, invalid = golden_eval(config, xi, yi, zi)
        out = np.stack([gx, gy, gz, invalid.astype(np.float64)], axis=1)
        extra = ""
    else:
        if args.backend == "model":
            ox, oy, oz, inv = model_outputs(config, xi, yi, zi)
            extra = ""
        else:
            vcd = Path(args.vcd) if args.vcd else None
            (ox, oy, oz, inv), run = run_rtl(config, xi, yi, zi, seed=args.seed, vcd=vcd,
                                             gtkw=None if vcd is None else vcd.with_suffix(".gtkw"),
                                             simulator=simulator)
            extra = f", {run.cycles} cycles at {run.cycles_per_s:,.0f} cycles/s"
            if vcd is not None:
                extra += f"; waveform {vcd} + {vcd.with_suffix('.gtkw')}"
        out = np.stack([fmt.to_float(ox), fmt.to_float(oy), fmt.to_float(oz),
                        np.asarray(inv, dtype=np.float64)], axis=1)
    seconds = time.perf_counter() - start
    out[~inside, :3] = np.nan
    out[~inside, 3] = 1.0
    save_array(out_path, out, name="output", columns=IO_COLUMNS_OUT)
    if config.compensation == "none" and args.backend != "golden" and config.function != "linear":
        print(f"note: --compensation none: x and y are scaled by the gain K = "
              f"{config.gain():.9f} (the golden contract is not)")
    n_invalid = int(out[:, 3].sum())
    outside = ""
    if first_outside is not None:
        outside = (f" ({int((~inside).sum())} outside the range of {fmt} [{fmt.min_value!r}, "
                   f"{fmt.max_value!r}]: x, y, z NaN; first {first_outside} in {args.inp})")
    print(f"{args.backend}: {len(out)} samples of {config.function} {config.mode} in {fmt} "
          f"({seconds:.2f} s{extra}); {n_invalid} flagged invalid{outside}; wrote {out_path}")


# --- bench ---------------------------------------------------------------------------------------

def cmd_bench_cordic(args):
    if args.samples < 100_000 and not args.quick:
        raise CliError(f"--samples {args.samples}: the benchmark uses at least 100000 samples per "
                       f"(function, mode); pass --quick for a smaller smoke run")
    if args.samples < 1 or args.rtl_samples < 2:
        raise CliError("--samples must be >= 1 and --rtl-samples >= 2")
    base = config_from_args(args)
    dial_configs = _dial_configs(base, args.dial or [], args.dial_threads)
    started = time.perf_counter()
    rows = accuracy_table(base, args.samples, seed=args.seed)
    print(f"accuracy of the bit-exact model against golden, {base.width}-bit {base.fmt}, "
          f"{base.n_iterations if base.iterations is not None else 'auto'} iterations, {base.guard_bits} guard bits, compensation={base.compensation}, "
          f"rounding={base.rounding}:")
    _print_accuracy(rows)
    archs = measure_architectures(base, args.rtl_samples, args.seed)
    print()
    print(f"{'architecture':<13}{'function/mode':<20}{'latency':>8}{'period':>8}{'samples/cycle':>15}"
          f"{'measured lat/thr':>18}{'RTL sim cycles/s':>18}{'RTL = model':>13}")
    for a in archs:
        measured = f"{a['measured_latency_cycles']}/{a['measured_samples_per_cycle']:.3f}"
        print(f"{a['architecture']:<13}{a['function'] + '/' + a['mode']:<20}{a['latency_cycles']:>8}"
              f"{a['period_cycles']:>8}{a['throughput_samples_per_cycle']:>15.4f}{measured:>18}"
              f"{a['rtl_cycles_per_s']:>18,.0f}{'yes' if a['rtl_matches_model'] else 'NO':>13}")
    dial = _bench_dial(base, dial_configs, args, rows) if dial_configs else []
    report = {
        "command": _bench_command(args, base),
        "config": _config_dict(base),
        "samples_per_pair": args.samples,
        "seed": args.seed,
        "accuracy": rows,
        "architectures": archs,
        "dial": dial,
        "python": platform.python_version(),
        "seconds": round(time.perf_counter() - started, 2),
    }
    path = Path(args.json) if args.json else build_dir("bench") / "cordic.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2, default=_json_default) + "\n")
    print(f"\nwrote {path}")
    if not all(a["rtl_matches_model"] for a in archs + dial):
        print("RTL differs from the bit-exact model", file=sys.stderr)
        return 1


def _bench_command(args, config):
    """The command line that reproduces a benchmark (PE options that differ from the defaults)."""
    cls = type(config)
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    words = ["robocordic", "bench", "cordic", "--samples", str(args.samples),
             "--rtl-samples", str(args.rtl_samples), "--seed", str(args.seed)]
    if args.quick:
        words.append("--quick")
    if args.dial:
        words += ["--rotations-per-clock", ",".join(map(str, args.dial))]
        if args.dial_threads != [1]:
            words += ["--dial-threads", ",".join(map(str, args.dial_threads))]
    for option, (field, *_rest) in OPTIONS.items():
        value = getattr(config, field)
        if option not in ("function", "mode", "arch") and value != defaults.get(field):
            if isinstance(value, bool):          # --correction / --no-correction
                words.append(f"--{option}" if value else f"--no-{option}")
            else:
                words += [f"--{option}", "auto" if value is None else str(value)]
    return " ".join(words)


#: ZipCPU's word-serial CORDIC (GitHub ZipCPU/cordic, commit 8ede08a1, ``sw/gen -t sp2r -x 2``,
#: 24 bits) through the same Yosys script and nextpnr options (LFE5U-85F, seed 1), one micro-rotation
#: per cycle with shifter and adder in one cycle: the dial's reference (docs/cordic.md).
SEQCORDIC = {"design": "ZipCPU seqcordic.v (-t sp2r -x 2)", "fmax_mhz": 93.0, "period_cycles": 28,
             "lut_positions": 1267, "max_lsb": 1.719}


def _dial_list(text):
    """``--rotations-per-clock 1,2,4`` (``--dial-threads 1,2``): distinct integers >= 1, in the
    order given."""
    try:
        ks = [int(word) for word in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of integers such as 1,2,4, "
                                         f"not {text!r}") from None
    if any(k < 1 for k in ks) or len(set(ks)) != len(ks):
        raise argparse.ArgumentTypeError(f"expected distinct integers >= 1 such as 1,2,4, not {text!r}")
    return ks


def _dial_row(config, placed, rtl, accuracy):
    """One k of the dial: the config's period and latency, the placed design's LUT positions and
    Fmax, samples/s, samples/s per LUT position and the ratio to :data:`SEQCORDIC`'s."""
    lut = placed.resources.get("lut", {}).get("used")
    fmax = placed.fmax_mhz
    rate = None if fmax is None else fmax * 1e6 / config.period
    per_lut = None if rate is None or not lut else rate / lut
    peer = SEQCORDIC["fmax_mhz"] * 1e6 / SEQCORDIC["period_cycles"] / SEQCORDIC["lut_positions"]
    return {"rotations_per_clock": config.rotations_per_clock, "threads": config.threads,
            "period_cycles": config.period,
            "latency_cycles": config.latency, "cells": placed.cells, "lut_positions": lut,
            "dsp": placed.cell_types.get("MULT18X18D", 0), "fmax_mhz": fmax,
            "samples_per_s": rate, "samples_per_s_per_lut": per_lut,
            "vs_seqcordic_per_lut": None if per_lut is None else per_lut / peer,
            "max_lsb": accuracy["max_lsb"], "bound_lsb": accuracy["bound_lsb"], **rtl,
            "log_dir": str(placed.log_dir)}


def _dial_configs(base, ks, threads):
    """The digit PEs of ``base`` for each thread count of ``--dial-threads`` and k of
    ``--rotations-per-clock`` (checked first)."""
    pairs = [(t, k) for t in threads for k in ks]
    for t, k in pairs:
        check_options({**dataclasses.asdict(base), "architecture": "digit", "rotations_per_clock": k,
                       "threads": t})
    return [base.replace(architecture="digit", rotations_per_clock=k, threads=t) for t, k in pairs]


def _bench_dial(base, configs, args, accuracy_rows):
    """``bench cordic --rotations-per-clock K,...``: each digit PE of ``base``'s function and mode
    simulated against the model, synthesised and placed (ECP5-85, seed 1), against seqcordic
    (its accuracy is ``base``'s row of ``accuracy_rows``: the digit PE computes the unrolled PE's
    integers)."""
    accuracy = next(r for r in accuracy_rows if (r["function"], r["mode"]) == (base.function, base.mode))
    print(f"\ndigit PE ({base.function} {base.mode}, {base.width} bits): k micro-rotations per clock, "
          f"placed on ecp5-85 (seed 1); {SEQCORDIC['design']} at 24 bits: {SEQCORDIC['fmax_mhz']} MHz, "
          f"{SEQCORDIC['period_cycles']} cycles, {SEQCORDIC['lut_positions']:,} LUT positions")
    rows = []
    for config in configs:
        rng = np.random.default_rng(args.seed)
        x, y, z, _, _ = sample_inputs(config, args.rtl_samples, rng, [(base.function, base.mode)])
        xi, yi, zi = quantise(config, x, y, z)
        out, run = run_rtl(config, xi, yi, zi, seed=args.seed)
        # the period: cycles per sample at full rate (two threads: two back to back per 2 period)
        every = np.diff(run.in_cycles[::config.threads])
        rtl = {"measured_latency_cycles": min(run.latencies),
               "measured_period_cycles": round(float(every.mean()) / config.threads, 2) if len(every) else None,
               "rtl_matches_model": len(mismatches(out, model_outputs(config, xi, yi, zi))) == 0}
        try:
            tag = (f"bench-cordic-digit-w{config.width}-k{config.rotations_per_clock}"
                   + (f"-threads{config.threads}" if config.threads != 1 else ""))
            placed = synthesize(CordicPE(config), tag, progress=not args.quiet)
        except RuntimeError as exc:          # a tool failed
            raise CliError(str(exc)) from None
        rows.append(_dial_row(config, placed, rtl, accuracy))
    _print_dial(rows)
    return rows


def _print_dial(rows):
    print(f"{'k':>3}{'threads':>8}{'period':>7}{'latency':>8}{'LUT pos.':>9}{'Fmax MHz':>9}{'M samples/s':>12}"
          f"{'samples/s/LUT':>14}{'x seqcordic':>12}{'max LSB':>8}{'RTL = model':>12}")

    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    for r in rows:
        rate = None if r["samples_per_s"] is None else r["samples_per_s"] / 1e6
        print(f"{r['rotations_per_clock']:>3}{r['threads']:>8}{r['period_cycles']:>7}{r['latency_cycles']:>8}"
              f"{num(r['lut_positions'], ','):>9}{num(r['fmax_mhz'], '.1f'):>9}{num(rate, '.2f'):>12}"
              f"{num(r['samples_per_s_per_lut'], ',.0f'):>14}{num(r['vs_seqcordic_per_lut'], '.2f'):>12}"
              f"{r['max_lsb']:>8.3f}{'yes' if r['rtl_matches_model'] else 'NO':>12}")


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def _config_dict(config):
    d = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    d["guard_bits"] = config.guard_bits
    d["format"] = str(config.fmt)
    return d


# --- demo ----------------------------------------------------------------------------------------

def cmd_demo(args):
    started = time.perf_counter()
    config = config_from_args(args)
    out_dir = build_dir()
    verilog_path = out_dir / "cordic.v"
    text = emit_verilog(CordicPE(config), name="cordic", path=verilog_path)
    print(f"[1/3] Verilog: wrote {verilog_path} ({text.count(chr(10))} lines)")
    print(f"      {config_summary(config)}")
    # Simulate every (function, mode) the PE computes; a runtime PE gets a mix of all of them.
    rng = np.random.default_rng(args.seed)
    pairs = pairs_of(config)
    x, y, z, functions, modes = sample_inputs(config, args.samples, rng, pairs)
    xi, yi, zi = quantise(config, x, y, z)
    sel = runtime_selection(config, functions, modes)
    vcd, gtkw = out_dir / "demo.vcd", out_dir / "demo.gtkw"
    rtl, run = run_rtl(config, xi, yi, zi, *sel, vcd=vcd, gtkw=gtkw, seed=args.seed,
                       in_valid_prob=0.8, out_ready_prob=0.8)
    model = model_outputs(config, xi, yi, zi, *sel)
    bad = mismatches(rtl, model)
    print(f"[2/3] simulation: {args.samples} samples with random valid/ready, {run.cycles} cycles "
          f"({run.cycles_per_s:,.0f} cycles/s); wrote {vcd} and {gtkw}")
    print("      RTL vs bit-exact model: "
          + ("identical on every sample" if not len(bad) else f"{len(bad)} MISMATCHES"))
    print(f"[3/3] accuracy of the bit-exact model against golden ({args.accuracy_samples} "
          f"random in-domain inputs per function and mode):")
    _print_accuracy(accuracy_table(config, args.accuracy_samples, seed=args.seed))
    print(f"done in {time.perf_counter() - started:.1f} s; full benchmark: robocordic bench cordic")
    return 1 if len(bad) else None


# --- registration --------------------------------------------------------------------------------

def register(registry):
    """Attach ``verilog/sim/eval/bench cordic`` and ``demo`` to the registry."""
    p = registry.design("verilog", "cordic", cmd_verilog_cordic,
                        help="emit the CORDIC PE as Verilog (or RTLIL)")
    add_cordic_options(p)
    p.add_argument("-o", "--output", type=output_option("-o"), metavar="FILE",
                   help="output file (default build/cordic.v, or build/cordic.il with --rtlil)")
    p.add_argument("--rtlil", action="store_true", help="emit Yosys RTLIL instead of Verilog")
    p.add_argument("--name", default="cordic", help="top-level module name (default: cordic)")

    p = registry.design("sim", "cordic", cmd_sim_cordic,
                        help="simulate the CORDIC PE on random in-domain inputs, check it against the "
                             "bit-exact model, write a VCD and a GTKWave save file")
    add_cordic_options(p)
    p.add_argument("--samples", type=int, default=200, help="input vectors (default 200)")
    p.add_argument("--vcd", type=output_option("--vcd"), default="build/cordic.vcd",
                   help="waveform file (default build/cordic.vcd)")
    p.add_argument("--gtkw", type=output_option("--gtkw"),
                   help="GTKWave save file (default: the VCD name with .gtkw)")
    p.add_argument("--stimulus", choices=("domain", "full"), default="domain",
                   help="domain: random inputs inside the documented domain (default); full: random "
                        "codes over the whole port range plus edge values (out-of-domain inputs are "
                        "flagged invalid)")
    p.add_argument("--seed", type=int, default=0, help="random seed of inputs and valid/ready")
    p.add_argument("--in-valid", type=float, default=1.0,
                   help="probability the source offers a sample in a cycle (default 1)")
    p.add_argument("--out-ready", type=float, default=1.0,
                   help="probability the sink accepts a sample in a cycle (default 1)")

    p = registry.design("eval", "cordic", cmd_eval_cordic,
                        help="evaluate the CORDIC PE (golden, bit-exact model or RTL simulation) on "
                             "(x, y, z) rows from a .npy/.csv file")
    add_cordic_options(p, required=("function", "mode"))
    p.add_argument("--backend", choices=("golden", "model", "rtl", "verilator"), required=True,
                   help="golden: float64 contract on the rounded inputs; model: bit-exact integer "
                        "model; rtl: Amaranth simulation of the PE; verilator: Verilator simulation "
                        "of its Verilog (no waveform; much faster on large inputs)")
    p.add_argument("--in", dest="inp", required=True, metavar="X.npy|X.csv",
                   help="input rows (x, y, z), real values")
    p.add_argument("--out", type=output_option("--out"), required=True, metavar="Y.npy|Y.csv",
                   help="output rows (x, y, z, invalid), real values")
    p.add_argument("--seed", type=int, default=0, help="rtl, verilator: seed of the valid/ready pattern")
    p.add_argument("--vcd", type=output_option("--vcd"), metavar="FILE.vcd",
                   help="rtl: write the waveform (and FILE.gtkw next to it)")

    p = registry.design("bench", "cordic", cmd_bench_cordic,
                        help="accuracy (max/rms LSB vs golden, bound) per function and mode, latency, "
                             "throughput and RTL simulation speed per architecture")
    add_cordic_options(p, exclude=("function", "mode", "arch", "rotations-per-clock"))
    p.add_argument("--rotations-per-clock", dest="dial", type=_dial_list, default=None, metavar="K,K,...",
                   help="also the digit PE for each k (e.g. 1,2,4): simulated against the model, "
                        "synthesised and placed on ecp5-85 (seed 1; about a minute each at 24 bits), "
                        "samples/s and samples/s per LUT position against ZipCPU's seqcordic")
    p.add_argument("--dial-threads", type=_dial_list, default=[1], metavar="T,T",
                   help="the digit PEs' threads: 1, 2 or 1,2 (default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress lines from the synthesis tools")
    p.add_argument("--samples", type=int, default=100_000,
                   help="random in-domain inputs per (function, mode) (default 100000)")
    p.add_argument("--rtl-samples", type=int, default=200,
                   help="inputs of the short RTL run per architecture (default 200)")
    p.add_argument("--json", type=output_option("--json"),
                   help="report file (default build/bench/cordic.json)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--quick", action="store_true", help="allow fewer than 100000 samples")

    p = registry.command("demo", cmd_demo)
    add_cordic_options(p)
    p.add_argument("--samples", type=int, default=300, help="vectors simulated (default 300)")
    p.add_argument("--accuracy-samples", type=int, default=100_000,
                   help="model inputs per function and mode for the accuracy table (default 100000)")
    p.add_argument("--seed", type=int, default=0)
