"""Where generated artefacts go, and the one check of every output option.

``build/`` under the current directory is the tool's own tree: its subdirectories are created on
demand.  Any other output path must name a file in a directory that exists; :func:`check_output`
refuses the rest before a command does any work, and :func:`output_option` marks an argparse option
as an output so that :func:`check_outputs` finds it in the parsed arguments.
"""

from pathlib import Path

from robocordic.hdl.errors import RobocordicError

__all__ = ["BUILD", "build_dir", "OutputPath", "output_option", "check_output", "check_outputs"]

#: The tool's own output tree (relative to the current directory).
BUILD = Path("build")


def build_dir(*parts):
    """Return ``build/<parts...>`` (a directory), creating it if needed."""
    path = BUILD.joinpath(*parts)
    path.mkdir(parents=True, exist_ok=True)
    return path


class OutputPath(str):
    """An output file name as parsed from the command line, carrying the option that gave it."""

    option = "output"

    def __new__(cls, text, option):
        value = super().__new__(cls, text)
        value.option = option
        return value


def output_option(option):
    """An argparse ``type`` for an output option: ``add_argument("--json", type=output_option("--json"))``.

    Parameters
    ----------
    option : str
        The option as the user types it (``"--json"``, ``"-o"``), named by the error messages.
    """
    def parse(text):
        return OutputPath(text, option)
    parse.__name__ = "output file"           # argparse names the type in its own messages
    return parse


def _in_build_tree(path):
    """True when ``path`` lies under ``./build`` (the tree the tool creates)."""
    try:
        path.resolve().relative_to(BUILD.resolve())
    except ValueError:
        return False
    return True


def check_output(path, option):
    """Check that ``path`` can be written by a command, before any work is done.

    The path may not be an existing directory, and no parent of it may be an existing file.  Outside
    ``build/`` its directory must exist (a typing error there should not create a directory tree);
    under ``build/`` missing directories are created later by the writer.

    Parameters
    ----------
    path : str or pathlib.Path
        The output file.
    option : str
        The command-line option that named it (``--out``), for the message.

    Raises
    ------
    RobocordicError
        Naming the option, the path and what is wrong with it.
    """
    path = Path(path)
    if str(path) in ("", "."):
        raise RobocordicError(f"{option}: an output file name is needed, not {str(path)!r}")
    if path.is_dir():
        raise RobocordicError(f"{option} {path}: is a directory; give a file name")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise RobocordicError(f"{option} {path}: {parent} is a file, not a directory")
            break
    if not path.parent.is_dir() and not _in_build_tree(path):
        raise RobocordicError(f"{option} {path}: directory {path.parent} does not exist "
                              f"(only build/ is created on demand)")


def check_outputs(args):
    """:func:`check_output` on every :class:`OutputPath` value of a parsed ``argparse.Namespace``."""
    for value in vars(args).values():
        if isinstance(value, OutputPath):
            check_output(value, value.option)
