"""The ``robocordic`` command: ``robocordic VERB [DESIGN] [options]``.

Each area registers its designs in its own module under :mod:`robocordic.gen.commands` (one per concept), so the
dispatcher here knows only the verbs.  A handler returns an exit code (or ``None`` for 0); raising
:class:`CliError` or ``ValueError`` prints ``robocordic: error: <message>`` and exits with 2.
"""

import argparse
import sys

from robocordic.gen.commands import cordic, dynamics, fpga, ik, kinematics, simd
from robocordic.gen.commands.common import CliError, CommandRegistry

__all__ = ["CliError", "CommandRegistry", "main"]

#: One module per area, each with ``register(registry)``, in the order of ``--help``.
COMMAND_MODULES = (cordic, kinematics, ik, dynamics, simd, fpga)


def build_parser():
    parser = argparse.ArgumentParser(
        prog="robocordic",
        description="CORDIC hardware generator for robotic computations (Lee & Chang).")
    registry = CommandRegistry(parser)
    for module in COMMAND_MODULES:
        module.register(registry)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = args.handler(args)
    except (CliError, ValueError, FileNotFoundError) as exc:
        print(f"robocordic: error: {exc}", file=sys.stderr)
        return 2
    return 0 if code is None else code


if __name__ == "__main__":
    sys.exit(main())
