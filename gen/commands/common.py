"""What the command modules share: the verbs, :class:`CommandRegistry`, :class:`CliError` and the
``--backend`` checks of the ``eval`` commands.

:mod:`robocordic.gen.cli` builds the parser from the command modules; each of them (one per area) imports this
module, never :mod:`robocordic.gen.cli`.
"""

from robocordic.hdl.errors import RobocordicError
from robocordic.sim.verilator import require_verilator

__all__ = ["VERBS", "CliError", "CommandRegistry", "RTL_BACKENDS", "rtl_simulator",
           "check_waveform_backend"]

VERBS = {
    "demo": "emit, simulate and report the default CORDIC PE (the quick start)",
    "verilog": "emit Verilog (or RTLIL) for a design",
    "sim": "simulate a design and write a VCD waveform (+ .gtkw)",
    "eval": "evaluate a design on input vectors from a .npy/.csv file",
    "bench": "run a benchmark and write JSON to build/bench/",
    "schedule": "schedule a task graph (buffer assignment by ILP)",
    "opcount": "count the operations of the inverse-dynamics algorithms",
    "synth": "synthesise (and place and route) a design with yowasp tools",
}


class CliError(RobocordicError):
    """A user error found by a command (bad option, option combination, file): the message is printed,
    no traceback."""


#: The ``--backend`` values of the ``eval`` commands that simulate the RTL, and their simulator
#: (:func:`robocordic.sim.testbench.simulate_stream`).
RTL_BACKENDS = {"rtl": "amaranth", "verilator": "verilator"}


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
