"""Command line of the proofs and the exhaustive checks: ``prove DESIGN`` and ``verify cordic``.

* ``robocordic prove DESIGN [design options] [--depth K] [--no-induction] [--out-dir build/formal/...]``:
  the properties of :mod:`robocordic.gen.formal_props` proved with SymbiYosys (:mod:`robocordic.gen.formal`),
  one line per property: proved / bounded to depth k / FAILED with the counterexample's VCD.
* ``robocordic verify cordic --exhaustive [PE options] [--function F --mode M] [--model-only]
  [--json PATH]``: every input of the PE through Verilator and the bit-exact model
  (:mod:`robocordic.gen.exhaustive`), a progress line, a summary per (function, mode), a JSON report.
"""

import inspect
import json
import sys

from robocordic.gen.commands.common import CliError
from robocordic.gen.cordic_eval import pairs_of
from robocordic.gen.cordic_options import add_cordic_options, config_from_args, config_summary
from robocordic.gen.exhaustive import exhaustive_pass, rtl_runner
from robocordic.gen.formal import prove
from robocordic.gen.formal_props import DESIGNS, harness
from robocordic.gen.paths import build_dir, output_option
from robocordic.hdl.cordic_config import FUNCTIONS, MODES
from robocordic.sim.verilator import require_verilator

__all__ = ["register"]


# --- prove ---------------------------------------------------------------------------------------

def _design_options(design):
    """``{option name: default}`` of a design's harness builder."""
    build, _ = DESIGNS[design]
    return {k: p.default for k, p in inspect.signature(build).parameters.items()}


def _ints(text):
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"expected comma-separated integers, not {text!r}") from None


def cmd_prove(args):
    if args.depth is not None and args.depth < 1:
        raise CliError(f"--depth must be an integer >= 1, not {args.depth}")
    options = {k: getattr(args, k) for k in _design_options(args.design)}
    try:
        h = harness(args.design, **options)
    except (ValueError, TypeError) as exc:
        raise CliError(f"prove {args.design}: {exc}") from None
    print(f"{h.name}: bounded check to depth {args.depth or h.depth}"
          f"{', then k-induction' if args.induction else ''}")
    out_dir = args.out_dir or build_dir("formal") / args.design
    if args.induction_timeout <= 0:
        raise CliError(f"--induction-timeout must be > 0 seconds, not {args.induction_timeout:g}")
    report = prove(h, out_dir=out_dir, depth=args.depth, induction=args.induction,
                   induction_timeout=args.induction_timeout)
    for r in report.results:
        print(f"  {r.kind:<6} {r.name:<40} {r.describe()}")
    ok = report.ok
    print(f"{'all properties hold' if ok else 'NOT ALL PROPERTIES HOLD'} ({report.seconds:.1f} s; "
          f"files in {report.workdir})")
    return 0 if ok else 1


def _register_prove(registry):
    for design, (build, help_) in DESIGNS.items():
        p = registry.design("prove", design, cmd_prove, help=help_)
        for name, default in _design_options(design).items():
            kind = _ints if isinstance(default, tuple) else (str if isinstance(default, str) else int)
            shown = (",".join(map(str, default)) if isinstance(default, tuple)
                     else "registers only" if name == "memory_threshold" else default)
            p.add_argument(f"--{name.replace('_', '-')}", dest=name, type=kind, default=default,
                           metavar="N" if kind is int else "V", help=f"(default {shown})")
        p.add_argument("--depth", type=int, help="steps of the bounded check and the covers "
                       "(default: the design's latency plus its capacity's fill and drain)")
        p.add_argument("--no-induction", dest="induction", action="store_false",
                       help="the bounded check alone (no k-induction attempt)")
        p.add_argument("--induction-timeout", type=float, default=60,
                       help="seconds per k-induction attempt (default 60)")
        p.add_argument("--out-dir", help="directory of the run's files (default build/formal/<design>)")


# --- verify cordic --exhaustive --------------------------------------------------------------------

def _pairs(args, config):
    if args.cordic_function is None:
        return [(fn, md) for fn in FUNCTIONS for md in MODES]
    return pairs_of(config)


def _progress(label):
    """A progress line on stderr: rewritten in place on a terminal, else a line per quarter."""
    tty = sys.stderr.isatty()
    quarters = set()

    def show(done, total, seconds):
        rate = done / seconds if seconds else 0.0
        eta = (total - done) / rate if rate else 0.0
        text = (f"  {label}: {done:,} / {total:,} inputs ({100 * done / total:5.1f} %, {seconds:5.0f} s, "
                f"{eta:4.0f} s to go)")
        if tty:
            print("\r" + text, end="" if done < total else "\n", file=sys.stderr, flush=True)
        elif 4 * done // total not in quarters:
            quarters.add(4 * done // total)
            print(text, file=sys.stderr, flush=True)
    return show


def cmd_verify_cordic(args):
    if not args.exhaustive:
        raise CliError("verify cordic needs --exhaustive (every input: the check it runs)")
    if args.z_step != 1 and not args.model_only:
        raise CliError(f"--z-step {args.z_step} needs --model-only (the RTL run takes every input)")
    if args.z_step < 1:
        raise CliError(f"--z-step must be an integer >= 1, not {args.z_step}")
    frac = args.frac if args.frac is not None else args.cordic_width - 4
    if (args.cordic_function is None) != (args.cordic_mode is None):
        raise CliError("give --function and --mode together (or neither: every function and mode)")
    given = args.cordic_function is not None
    fm = {"function": args.cordic_function, "mode": args.cordic_mode} if given else \
        {"function": "circular", "mode": "rotation"}       # each pair replaces them below
    config = config_from_args(args, frac=frac, **fm)
    limit = 16 if args.model_only else 12
    if config.width > limit:
        raise CliError(f"--width must be in 8..{limit} for an exhaustive run"
                       f"{' with --model-only' if args.model_only else ''} (2^(3 width) inputs), "
                       f"not {config.width}")
    pairs = _pairs(args, config)
    shared = config.function == "runtime" or config.mode == "runtime"
    if not args.model_only:
        try:
            require_verilator()
        except RuntimeError as exc:
            raise CliError(f"verify cordic: {exc} (or use --model-only)") from None
    print(f"{config_summary(config)}; {'bit-exact model alone' if args.model_only else 'Verilator RTL and bit-exact model'}")
    reports, runner = [], None
    for function, mode in pairs:
        cfg = config if (given or shared) else config.replace(function=function, mode=mode)
        if not args.model_only and (runner is None or not shared):
            runner = rtl_runner(cfg)
        r = exhaustive_pass(cfg, function, mode, rtl=not args.model_only, z_step=args.z_step,
                            progress=_progress(f"{function} {mode}"), runner=runner)
        reports.append(r)
        print(f"{function:<11}{mode:<10}{r.inputs:>12,} inputs  mismatches {r.mismatches}  bound "
              f"violations {r.bound_violations}  unflagged out of domain {r.unflagged_out_of_domain}  "
              f"flagged in domain {r.flagged_in_domain}  max error {r.max_error_lsb:.3f} LSB (bound "
              f"{r.bound_lsb:.3f})  {r.seconds:.0f} s")
    path = args.json or build_dir("verify") / f"cordic_exhaustive_w{config.width}.json"
    doc = {"config": config_summary(config), "width": config.width, "frac": config.frac,
           "arch": config.architecture, "rtl": not args.model_only, "z_step": args.z_step,
           "inputs": sum(r.inputs for r in reports), "seconds": sum(r.seconds for r in reports),
           "passes": [{**vars(r)} for r in reports]}
    with open(path, "w") as f:
        json.dump(doc, f, indent=1)
    ok = all(r.ok for r in reports)
    print(f"{'every input checked: all pass' if ok else 'FAILURES (see the JSON report)'}; wrote {path}")
    return 0 if ok else 1


def _register_verify(registry):
    p = registry.design("verify", "cordic", cmd_verify_cordic,
                        help="check the CORDIC PE on every input: RTL (Verilator) == bit-exact model, "
                             "model within its error bound, invalid outside the domain")
    add_cordic_options(p, exclude=("frac", "function", "mode"), defaults={"width": 8})
    p.add_argument("--function", dest="cordic_function", choices=FUNCTIONS + ("runtime",),
                   help="one function, with --mode (default: every function and mode, a PE each)")
    p.add_argument("--mode", dest="cordic_mode", choices=MODES + ("runtime",),
                   help="one mode, with --function (runtime and runtime: the runtime-selected PE)")
    p.add_argument("--frac", type=int, help="fraction bits (default: width - 4)")
    p.add_argument("--exhaustive", action="store_true", help="every input (2^(3 width) per function and mode)")
    p.add_argument("--model-only", action="store_true",
                   help="the bit-exact model against the contract and the bound alone (no Verilator)")
    p.add_argument("--z-step", type=int, default=1,
                   help="with --model-only: every z_step-th z code, every (x, y) (default 1: all)")
    p.add_argument("--json", type=output_option("--json"),
                   help="JSON report (default build/verify/cordic_exhaustive_w<width>.json)")


def register(registry):
    """Attach ``prove DESIGN`` and ``verify cordic`` to the registry."""
    _register_prove(registry)
    _register_verify(registry)
