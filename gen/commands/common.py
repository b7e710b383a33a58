"""What the command modules share: the verbs, :class:`CommandRegistry`, :class:`CliError`, the checks
of the numeric options every command has in common (:func:`check_numbers`) and the ``--backend``
checks of the ``eval`` commands.

:mod:`robocordic.gen.cli` builds the parser from the command modules; each of them (one per area) imports this
module, never :mod:`robocordic.gen.cli`.
"""

import argparse
import math
import sys

import numpy as np

from robocordic.hdl.errors import RobocordicError
from robocordic.sim.verilator import require_verilator

__all__ = ["VERBS", "CliError", "CommandRegistry", "RTL_BACKENDS", "rtl_simulator",
           "check_waveform_backend", "N_MAX", "COUNTS", "PROBABILITIES", "check_numbers", "nan_rejected",
           "cluster_arg"]

VERBS = {
    "demo": "emit, simulate and report the default CORDIC PE (the quick start)",
    "verilog": "emit Verilog (or RTLIL) for a design",
    "sim": "simulate a design and write a VCD waveform (+ .gtkw)",
    "eval": "evaluate a design on input vectors from a .npy/.csv file",
    "bench": "run a benchmark and write JSON to build/bench/",
    "schedule": "schedule a task graph (buffer assignment by ILP)",
    "opcount": "count the operations of the inverse-dynamics algorithms",
    "synth": "synthesise (and place and route) a design with yowasp tools",
    "host": "run a design on a board (or simulated: --port sim) over the serial host link",
    "build": "build a bitstream for an ECP5 board: the design behind the serial host link",
    "prove": "prove a design's stream and flow-control properties (SymbiYosys)",
    "verify": "check a design on every input (exhaustive, small widths)",
}


class CliError(RobocordicError):
    """A user error found by a command (bad option, option combination, file): the message is printed,
    no traceback."""


#: Largest ``opcount --n-max``: the chains up to 64 links are counted in about 4 s.
N_MAX = 64

#: Count options (argparse dest -> option, smallest and largest value; None: no upper bound).  The
#: same name means the same thing in every command that has it.
COUNTS = {
    "samples": ("--samples", 1, None),
    "rtl_samples": ("--rtl-samples", 2, None),
    "accuracy_samples": ("--accuracy-samples", 1, None),
    "poses": ("--poses", 1, None),
    "rtl_poses": ("--rtl-poses", 1, None),
    "states": ("--states", 1, None),
    "rtl_states": ("--rtl-states", 1, None),
    "range_samples": ("--range-samples", 1, None),
    "seed": ("--seed", 0, None),
    "n_max": ("--n-max", 1, N_MAX),
}

#: Probability options (argparse dest -> option), each in (0, 1].
PROBABILITIES = {"in_valid": "--in-valid", "out_ready": "--out-ready", "ready_prob": "--ready-prob"}


def check_numbers(args):
    """Check the count, seed and probability options of a parsed command line (:data:`COUNTS`,
    :data:`PROBABILITIES`) and that the float vectors (``--f-ext``, ``--n-ext``) are finite.

    Raises
    ------
    CliError
        Naming the option, its allowed range and the value given.
    """
    for dest, (option, lo, hi) in COUNTS.items():
        value = getattr(args, dest, None)
        if value is None:
            continue
        if value < lo or (hi is not None and value > hi):
            allowed = f"an integer >= {lo}" if hi is None else f"in {lo}..{hi}"
            raise CliError(f"{option} must be {allowed}, not {value}")
    for dest, option in PROBABILITIES.items():
        value = getattr(args, dest, None)
        if value is not None and not 0 < value <= 1:
            raise CliError(f"{option} must be in (0, 1] (a probability), not {value:g}")
    for dest in ("f_ext", "n_ext"):
        value = getattr(args, dest, None)
        if value is not None and not all(math.isfinite(v) for v in value):
            raise CliError(f"--{dest.replace('_', '-')} must be three finite numbers, not "
                           f"{' '.join(f'{v:g}' for v in value)}")


#: The ``--backend`` values of the ``eval`` commands that simulate the RTL, and their simulator
#: (:func:`robocordic.sim.testbench.simulate_stream`).
RTL_BACKENDS = {"rtl": "amaranth", "verilator": "verilator"}


def nan_rejected(tau, fits, overflow, *, hardware, words, source="the input"):
    """``tau`` with NaN rows for the states the ports could not hold (``~fits``) and those that
    overflowed inside (``overflow``), each reported once on stderr: ``hardware`` names the design,
    ``words`` its words (e.g. ``Q12.20``), ``source`` the state file."""
    overflow = np.asarray(overflow, dtype=bool) & fits
    if (~fits).any():
        tau[~fits] = np.nan
        print(f"robocordic: warning: {int((~fits).sum())} of {len(fits)} states outside the input range "
              f"of {hardware} (torques set to NaN; first: row {int(np.argmax(~fits))} of {source}); "
              f"try a larger --width", file=sys.stderr)
    if overflow.any():
        tau[overflow] = np.nan
        print(f"robocordic: warning: {int(overflow.sum())} of {len(overflow)} states overflowed {words} "
              f"(torques set to NaN); try a larger --width", file=sys.stderr)
    return tau


def rtl_simulator(backend):
    """The simulator of an RTL ``--backend`` (``rtl``: Amaranth, ``verilator``: Verilator on the
    emitted Verilog); for ``verilator`` checks that Verilator and a C++ compiler are installed
    (:class:`CliError` naming what to install, before any work is done)."""
    if backend not in RTL_BACKENDS:
        raise CliError(f"--backend {backend} does not simulate the RTL (use one of "
                       f"{', '.join(RTL_BACKENDS)})")
    if backend == "verilator":
        try:
            require_verilator()
        except RuntimeError as exc:
            raise CliError(f"--backend verilator: {exc}") from None
    return RTL_BACKENDS[backend]


def check_waveform_backend(backend, vcd):
    """``--vcd`` only with ``--backend rtl``: the Amaranth simulation is the one that writes waveforms."""
    if vcd and backend != "rtl":
        raise CliError(f"--vcd needs --backend rtl (only the Amaranth RTL simulation has waveforms), "
                       f"not --backend {backend}")


class CommandRegistry:
    """Lets command modules attach parsers to verbs without knowing about each other."""

    def __init__(self, parser):
        self._verbs = parser.add_subparsers(dest="verb", metavar="VERB")
        self._verbs.required = True
        self._verb_parsers = {}
        self._design_actions = {}

    def _verb_parser(self, verb):
        if verb not in VERBS:
            raise KeyError(f"unknown verb {verb!r}")
        if verb not in self._verb_parsers:
            self._verb_parsers[verb] = self._verbs.add_parser(verb, help=VERBS[verb],
                                                              description=VERBS[verb])
        return self._verb_parsers[verb]

    def command(self, verb, handler):
        """A verb without a design (``demo``, ``opcount``): returns its parser."""
        parser = self._verb_parser(verb)
        parser.set_defaults(handler=handler)
        return parser

    def design(self, verb, name, handler, help=None):
        """``robocordic VERB NAME``: returns the parser for that pair."""
        vp = self._verb_parser(verb)
        if verb not in self._design_actions:
            action = vp.add_subparsers(dest="design", metavar="DESIGN")
            action.required = True
            self._design_actions[verb] = action
        parser = self._design_actions[verb].add_parser(name, help=help, description=help)
        parser.set_defaults(handler=handler)
        return parser


def cluster_arg(text):
    """The dataflow pipeline's ``--cluster`` (``--dataflow-cluster``): an integer (unit pairs per
    cluster) or ``links``."""
    if text == "links":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer (unit pairs per cluster) or 'links', not {text!r}")
