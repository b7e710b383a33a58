"""The ``robocordic`` command: ``robocordic VERB [DESIGN] [options]``.

Each area registers its designs in its own module under :mod:`robocordic.gen.commands` (one per concept), so the
dispatcher here knows only the verbs.  A handler returns an exit code (or ``None`` for 0).  The shared
numeric options (:func:`robocordic.gen.commands.common.check_numbers`) and every output option
(:func:`robocordic.gen.paths.check_outputs`) are checked before the handler runs; a user error,
:class:`~robocordic.hdl.errors.RobocordicError` (:class:`CliError` is one), prints
``robocordic: error: <message>`` and exits with 2.  Any other exception is a bug and keeps its
traceback.
"""

import argparse
import re
import sys

from robocordic.gen.commands import cordic, dataflow, dynamics, fpga, host, ik, kinematics, simd, verify
from robocordic.gen.commands.common import CliError, CommandRegistry, check_numbers
from robocordic.gen.paths import check_outputs
from robocordic.hdl.errors import RobocordicError

__all__ = ["CliError", "CommandRegistry", "main"]

#: One module per area, each with ``register(registry)``, in the order of ``--help``.
COMMAND_MODULES = (cordic, kinematics, ik, dynamics, simd, dataflow, fpga, host, verify)


def build_parser():
    parser = argparse.ArgumentParser(
        prog="robocordic",
        description="CORDIC hardware generator for robotic computations (Lee & Chang).")
    registry = CommandRegistry(parser)
    for module in COMMAND_MODULES:
        module.register(registry)
    return parser


#: Options whose value may begin with '-' followed by a digit (``--config -1,1,1,-1``): argparse
#: would read such a value as an option.
NEGATIVE_VALUE_OPTIONS = ("--config",)
_NEGATIVE = re.compile(r"-[0-9]")


def join_negative_values(argv):
    """``[..., "--config", "-1,1,1,-1"]`` -> ``[..., "--config=-1,1,1,-1"]`` for the options of
    :data:`NEGATIVE_VALUE_OPTIONS`, so that the documented +1/-1 form can be typed with a space."""
    out, i = [], 0
    while i < len(argv):
        word = argv[i]
        if word in NEGATIVE_VALUE_OPTIONS and i + 1 < len(argv) and _NEGATIVE.match(argv[i + 1]):
            out.append(f"{word}={argv[i + 1]}")
            i += 2
        else:
            out.append(word)
            i += 1
    return out


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(join_negative_values(sys.argv[1:] if argv is None else list(argv)))
    try:
        check_numbers(args)
        check_outputs(args)
        code = args.handler(args)
    except RobocordicError as exc:
        print(f"robocordic: error: {exc}", file=sys.stderr)
        return 2
    return 0 if code is None else code


if __name__ == "__main__":
    sys.exit(main())
