"""Command-line options of a CORDIC processing element, defined once.

Every command that builds a CORDIC PE (``verilog/sim/eval/bench cordic``, the IK pipeline, the SIMD array)
calls :func:`add_cordic_options` on its parser and :func:`config_from_args` on the parsed arguments, so
option names, defaults and validation are the same everywhere.  Defaults are read from
:class:`robocordic.hdl.cordic_config.CordicConfig` (the single source of truth); values are validated by
:func:`check_options` in the command line's words (the option, its range, the default that caused
it; the command line prints it and exits with status 2).
"""

import argparse
import dataclasses

import robocordic.hdl.cordic_config as cc
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.errors import RobocordicError

__all__ = ["OPTIONS", "add_cordic_options", "config_from_args", "config_summary", "check_options",
           "changed_options", "option_defaults"]


def _guard(text):
    if text == "auto":
        return None
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or an integer, not {text!r}") from None


# option -> (CordicConfig field, argparse type, has choices, help); the choices themselves are read
# from hdl.cordic_config when a parser is built.
OPTIONS = {
    "width": ("width", int, None, "total bits of x, y, z (two's complement)"),
    "frac": ("frac", int, None, "fraction bits of x, y, z (z in radians for circular)"),
    "iterations": ("iterations", int, None, "CORDIC micro-rotations"),
    "guard": ("guard", _guard, None, "extra internal bits ('auto': chosen from the error analysis)"),
    "function": ("function", str, True,
                 "coordinate system (m = 1, 0, -1), or 'runtime' for a per-sample input field"),
    "mode": ("mode", str, True, "drive z to 0 (rotation) or y to 0 (vectoring), or 'runtime'"),
    "arch": ("architecture", str, True,
             "one stage per iteration (unrolled), one shift-add datapath reused (serial), or k "
             "micro-rotation units, one sample every ceil(n / k) cycles (digit)"),
    "rotations-per-clock": ("rotations_per_clock", int, None,
                            "digit: micro-rotations per clock k = 1..n (n: the PE's micro-rotations)"),
    "stages-per-register": ("stages_per_register", int, None,
                            "unrolled: iterations per pipeline register stage"),
    "compensation": ("compensation", str, True,
                     "gain compensation: none (output scaled by K), constant multiply by 1/K, or the "
                     "paper's interleaved normalisation iterations"),
    "rounding": ("rounding", str, True, "rounding of the shifted terms"),
    "correction": ("correction", bool, None,
                   "rotation: rotate by the residual angle after the iterations (two small "
                   "multipliers, removes the 2^-(iterations-1) residual term)"),
    "hyperbolic-extension": ("hyperbolic_extension", int, None,
                             "negative-index hyperbolic iterations (0 or 1: |z| <= 2.09, "
                             "|y/x| <= 31/32)"),
    "threads": ("threads", int, None,
                "serial, digit: samples in flight per datapath, 1 or 2 (2: shift and add in "
                "separate cycles, two samples interleaved, each sample 2x the cycles, a higher "
                "clock for more flip-flops)"),
    "flow-control": ("flow_control", str, True,
                     "unrolled back-pressure: credit (output FIFO, no clock enable), stall (global "
                     "clock enable) or none (always-ready streams)"),
}


#: The namespace attribute holding the defaults of the PE options a parser has.
_DEFAULTS_DEST = "cordic_option_defaults"

_METAVARS = {"width": "BITS", "frac": "BITS", "guard": "auto|BITS", "stages-per-register": "K",
             "rotations-per-clock": "K",
             "hyperbolic-extension": "0|1"}


def _choices():
    return {"function": cc.FUNCTIONS + ("runtime",), "mode": cc.MODES + ("runtime",),
            "architecture": cc.ARCHITECTURES, "compensation": cc.COMPENSATIONS,
            "rounding": cc.ROUNDINGS, "flow_control": cc.FLOW_CONTROLS}


def _defaults():
    return {f.name: f.default for f in dataclasses.fields(CordicConfig)
            if f.default is not dataclasses.MISSING}


def add_cordic_options(parser, *, exclude=(), required=(), defaults=None, title="CORDIC PE options"):
    """Add the PE options to an argparse parser.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    exclude : iterable of str
        Option names (as in :data:`OPTIONS`, e.g. ``"function"``, ``"mode"``) not to add, for commands
        that fix them (an IK pipeline chooses each PE's function and mode from its task graph).
    required : iterable of str
        Options the user must give (``eval cordic`` requires ``function`` and ``mode``).
    defaults : dict, optional
        Override defaults by option name (otherwise :class:`~robocordic.hdl.cordic_config.CordicConfig`'s).
    title : str
        Argument group title in ``--help``.

    Returns
    -------
    argparse._ArgumentGroup
    """
    exclude = set(exclude)
    required = set(required)
    unknown = (exclude | required | set(defaults or {})) - set(OPTIONS)
    if unknown:
        raise ValueError(f"unknown CORDIC option(s) {sorted(unknown)}; known: {sorted(OPTIONS)}")
    config_defaults = _defaults()
    all_choices = _choices()
    group = parser.add_argument_group(title)
    used = {}
    for option, (field, type_, has_choices, help_) in OPTIONS.items():
        if option in exclude:
            continue
        choices = all_choices[field] if has_choices else None
        default = (defaults or {}).get(option, config_defaults.get(field))
        shown = "auto" if field in ("guard", "iterations") and default is None else default
        kwargs = dict(type=type_, dest=f"cordic_{field}", help=f"{help_} (default: {shown})")
        if type_ is bool:
            # --correction / --no-correction
            kwargs.pop("type")
            kwargs["action"] = argparse.BooleanOptionalAction
        elif choices is not None:
            kwargs["choices"] = choices
            kwargs["metavar"] = "|".join(choices)
        else:
            kwargs["metavar"] = _METAVARS.get(option, "N")
        if option in required:
            kwargs["required"] = True
            kwargs["help"] = help_ + " (required)"
        else:
            kwargs["default"] = default
        group.add_argument(f"--{option}", **kwargs)
        if option not in required:
            used[field] = default
    parser.set_defaults(**{_DEFAULTS_DEST: used})
    return group


def option_defaults(args):
    """``{field: default}`` of the PE options a parser built by :func:`add_cordic_options` added."""
    return dict(getattr(args, _DEFAULTS_DEST, {}))


def changed_options(args):
    """The PE options (``"--width"``, ...) whose parsed value differs from its default, in the order
    of :data:`OPTIONS`: the options a user gave."""
    defaults = option_defaults(args)
    return [f"--{option}" for option, (field, *_rest) in OPTIONS.items()
            if field in defaults and getattr(args, f"cordic_{field}", None) != defaults[field]]


def _range_error(option, value, lo, hi, *, context="", default=None):
    if isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi:
        return None
    why = f" (the default {option})" if default is not None and value == default else ""
    return f"{context}{option} must be in {lo}..{hi}, not {value}{why}"


def check_options(kwargs, defaults=None):
    """Check PE option values in the command line's words, before a config is built.

    Parameters
    ----------
    kwargs : dict
        :class:`~robocordic.hdl.cordic_config.CordicConfig` fields by name, as the options give them.
    defaults : dict, optional
        The options' defaults by field, to say when a default caused the error.

    Raises
    ------
    RobocordicError
        Naming the option (``--frac``), its allowed range (which may depend on another option) and,
        where the value was the default, that it was; or naming an option the PE would ignore
        together with the option that makes it ignored.
    """
    defaults = _defaults() if defaults is None else defaults
    d = {f: defaults.get(f) for f in kwargs}
    width, frac = kwargs.get("width", 24), kwargs.get("frac", 20)
    guard, iterations = kwargs.get("guard"), kwargs.get("iterations")
    g = 16 if guard is None else guard
    checks = [("--width", width, 8, 40, "", d.get("width")),
              ("--frac", frac, 1, (width if isinstance(width, int) else 24) - 3, f"--width {width}: ",
               d.get("frac"))]
    if guard is not None:
        checks.append(("--guard", guard, 1, 16, "", d.get("guard")))
    if iterations is not None and isinstance(frac, int) and isinstance(g, int):
        checks.append(("--iterations", iterations, 4, frac + g + 8,
                       f"--frac {frac}, --guard {'auto' if guard is None else guard}: ", None))
    for option, field, lo, hi in (("--stages-per-register", "stages_per_register", 1, 8),
                                  ("--hyperbolic-extension", "hyperbolic_extension", 0, 1),
                                  ("--threads", "threads", 1, 2)):
        if field in kwargs:
            checks.append((option, kwargs[field], lo, hi, "", d.get(field)))
    for option, value, lo, hi, context, default in checks:
        message = _range_error(option, value, lo, hi, context=context, default=default)
        if message:
            raise RobocordicError(message)
    _check_combinations(kwargs)


def _check_combinations(kwargs):
    """Options that need another option's value, and options the PE would ignore."""
    arch = kwargs.get("architecture", "unrolled")
    function, mode = kwargs.get("function", "circular"), kwargs.get("mode", "rotation")
    if kwargs.get("flow_control") == "none" and arch not in ("unrolled", "digit"):
        raise RobocordicError(f"--flow-control none needs --arch unrolled or digit (a serial PE cannot "
                              f"accept a sample every cycle), not --arch {arch}; use credit or stall")
    _check_digit(kwargs, arch)
    if kwargs.get("threads", 1) != 1 and arch not in ("serial", "digit"):
        raise RobocordicError(f"--threads {kwargs['threads']} needs --arch serial or digit (an unrolled PE "
                              f"takes a sample every cycle already), not --arch {arch}")
    if kwargs.get("stages_per_register", 1) != 1 and arch != "unrolled":
        raise RobocordicError(f"--stages-per-register {kwargs['stages_per_register']} applies to --arch "
                              f"unrolled; a serial PE (--arch {arch}) has no stages to group")
    if kwargs.get("hyperbolic_extension", 0) != 0 and function not in ("hyperbolic", "runtime"):
        raise RobocordicError(f"--hyperbolic-extension {kwargs['hyperbolic_extension']} applies to "
                              f"--function hyperbolic (or runtime), not --function {function}")
    if kwargs.get("correction", True) is False and mode == "vectoring":
        raise RobocordicError("--no-correction applies to --mode rotation (the residual-angle "
                              "correction is a rotation step), not --mode vectoring")


def _check_digit(kwargs, arch):
    """``--rotations-per-clock``: an integer, only with ``--arch digit``, at most the PE's
    micro-rotations; what the digit PE cannot do."""
    k = kwargs.get("rotations_per_clock", 1)
    if not isinstance(k, int) or isinstance(k, bool) or k < 1:
        raise RobocordicError(f"--rotations-per-clock must be an integer >= 1, not {k}")
    if arch != "digit":
        if k != 1:
            raise RobocordicError(f"--rotations-per-clock {k} applies to --arch digit, not --arch {arch}")
        return
    if kwargs.get("compensation") == "interleaved":
        raise RobocordicError("--compensation interleaved needs --arch unrolled or serial (the digit PE "
                              "loops over consecutive micro-rotations only); use multiply or none")
    try:
        n = CordicConfig(**{**kwargs, "rotations_per_clock": 1}).n_loop
    except RobocordicError:
        return                  # another option is wrong: the config says which
    if k > n:
        raise RobocordicError(f"--rotations-per-clock must be in 1..{n} (the micro-rotations of this "
                              f"PE), not {k}")


def config_from_args(args, **overrides):
    """Build the :class:`~robocordic.hdl.cordic_config.CordicConfig` described by parsed options.

    Options not added to the parser (``exclude``) keep the dataclass defaults unless given in
    ``overrides`` (by field name, e.g. ``function="circular"``).  Values are checked first by
    :func:`check_options`, whose :class:`~robocordic.hdl.errors.RobocordicError` names the option
    (``--width``) and its allowed range.
    """
    kwargs = {}
    for _option, (field, _type, _choices, _help) in OPTIONS.items():
        dest = f"cordic_{field}"
        if hasattr(args, dest):
            kwargs[field] = getattr(args, dest)
    kwargs.update(overrides)
    defaults = {f: v for f, v in option_defaults(args).items() if f not in overrides}
    check_options(kwargs, defaults or _defaults())
    return CordicConfig(**kwargs)


def config_summary(config):
    """One line describing a configuration, for command output."""
    guard = getattr(config, "guard_bits", config.guard)
    return (f"{config.function}/{config.mode} {config.architecture} PE, {config.width}-bit "
            f"{config.fmt} (x, y, z), {config.n_iterations} iterations, {guard} guard bits, "
            f"compensation={config.compensation}, rounding={config.rounding}"
            + (f", {config.stages_per_register} iterations/register" if
               config.architecture == "unrolled" and config.stages_per_register != 1 else "")
            + ("" if config.correction else ", no residual correction")
            + (f", hyperbolic extension {config.hyperbolic_extension}"
               if config.hyperbolic_extension else "")
            + (f", {config.threads} threads" if config.threads != 1 else "")
            + (f", {config.rotations_per_clock} micro-rotations per clock"
               if config.architecture == "digit" else ""))
