"""The command outputs quoted in README.md and docs/*.md, re-run and compared (or rewritten in place).

A quoted output is a fenced block right after an HTML comment naming what produced it:

* ``<!-- output: CMD -->`` then a fenced block: the block is what the shell command ``CMD`` prints
  (stdout, then stderr), run in a fresh empty directory.
* ``<!-- transcript -->`` then a fenced block of ``$ CMD`` lines, each followed by what it prints: the
  commands run in order in one fresh empty directory (so a ``printf ... > in.csv`` can feed the next).
* ``output, slow:`` instead of ``output:`` marks a command that takes minutes; it is only re-run with
  ``slow=True`` (``--slow`` on the command line), not by the test suite.

A command that starts with ``robocordic`` (and has no shell syntax) runs in this process
(``robocordic.gen.cli.main``), anything else through ``bash``, ``python`` being this interpreter;
``COLUMNS`` is 100 for both, so that help texts wrap alike.

Timings and speeds vary from run to run and are not compared: a number directly followed by a unit
of time or speed (``ms``, ``s``, ``min``, ``cycles/s``, ``samples/s``), and the numbers of a table
column headed ``... cycles/s`` (right-aligned under it), are replaced by ``#`` on both sides; runs of
spaces are compared as one space (a changed number then does not fail on its column's width).

    python -m robocordic.gen.docfigures            # compare every quoted output, list the differences
    python -m robocordic.gen.docfigures --write    # rewrite the blocks with today's outputs
"""

import argparse
import contextlib
import difflib
import io
import os
import re
import shlex
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from robocordic.gen.cli import main as cli_main

COLUMNS = "100"
_MARKER = re.compile(r"^<!-- (output(?P<slow>, slow)?: (?P<cmd>.+?)|(?P<transcript>transcript)) -->\s*$")
_VARYING = re.compile(r"\d[\d,]*(?:\.\d+)?(?=\s?(?:ms|s|min|cycles/s|samples/s)\b)")


@dataclass(eq=False)
class Block:
    """One quoted output: the file, the line range of its body, its commands and the text it quotes."""
    path: Path
    first: int            # index of the first body line (after the opening fence)
    last: int             # index of the closing fence
    commands: list        # [command] for an output block, every "$ " command for a transcript
    expected: str         # the body as written
    transcript: bool
    slow: bool

    def where(self):
        return f"{self.path.name}:{self.first}"


def repository_root():
    """The checkout this module lives in (the parent of gen/)."""
    return Path(__file__).resolve().parents[1]


def documents(root=None):
    """README.md and every docs/*.md of the checkout."""
    root = Path(root) if root else repository_root()
    return [root / "README.md"] + sorted((root / "docs").glob("*.md"))


def find_blocks(path):
    """Every marked block of one Markdown file, in file order."""
    lines = Path(path).read_text().splitlines()
    blocks = []
    for i, line in enumerate(lines):
        m = _MARKER.match(line)
        if not m:
            continue
        if i + 1 >= len(lines) or not lines[i + 1].startswith("```"):
            raise ValueError(f"{path}:{i + 1}: a marker must be followed by a fenced block")
        end = next((j for j in range(i + 2, len(lines)) if lines[j].startswith("```")), None)
        if end is None:
            raise ValueError(f"{path}:{i + 1}: fenced block not closed")
        body = "\n".join(lines[i + 2:end])
        if m["transcript"]:
            commands = [ln[2:] for ln in lines[i + 2:end] if ln.startswith("$ ")]
        else:
            commands = [m["cmd"]]
        blocks.append(Block(Path(path), i + 2, end, commands, body, bool(m["transcript"]), bool(m["slow"])))
    return blocks


def run_command(command, cwd):
    """What one command prints (stdout then stderr), run in ``cwd``."""
    if command.startswith("robocordic ") and not any(c in command for c in "|><;&"):
        out, err = io.StringIO(), io.StringIO()
        here, columns = os.getcwd(), os.environ.get("COLUMNS")
        os.chdir(cwd)
        os.environ["COLUMNS"] = COLUMNS
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                try:
                    cli_main(shlex.split(command)[1:])
                except SystemExit:        # --help, argparse errors
                    pass
        finally:
            os.chdir(here)
            if columns is None:
                os.environ.pop("COLUMNS", None)
            else:
                os.environ["COLUMNS"] = columns
        return out.getvalue() + err.getvalue()
    env = dict(os.environ, COLUMNS=COLUMNS)
    if command.startswith("python "):            # this interpreter, whatever PATH says
        command = shlex.quote(sys.executable) + command[len("python"):]
    done = subprocess.run(["bash", "-c", command], cwd=cwd, env=env, capture_output=True, text=True)
    return done.stdout + done.stderr


def produce(block):
    """The text the block should hold today."""
    with tempfile.TemporaryDirectory(prefix="docfigures-") as cwd:
        if not block.transcript:
            return run_command(block.commands[0], cwd).rstrip("\n")
        parts = []
        for command in block.commands:
            parts.append(f"$ {command}")
            printed = run_command(command, cwd).rstrip("\n")
            if printed:
                parts.append(printed)
        return "\n".join(parts)


def _speed_columns(lines):
    """Lines with the numbers of a right-aligned table column headed '... cycles/s' replaced by '#'."""
    out, end = [], None
    for line in lines:
        if not line.strip():
            end = None
        elif end is not None:
            line = re.sub(r"\d[\d,]*(?:\.\d+)?", lambda m: "#" if m.end() == end else m.group(), line)
        header = re.search(r"[A-Za-z] cycles/s", line)
        if header:
            end = header.end()
        out.append(line)
    return out


def normalise(text):
    """The comparison rule of the module docstring: varying figures -> '#', space runs -> one space."""
    lines = _speed_columns(text.splitlines())
    lines = (re.sub(r" +", " ", _VARYING.sub("#", line)).rstrip() for line in lines)
    return "\n".join(lines).strip("\n")


def differences(block, actual):
    """Unified diff lines between the quoted and today's output (empty if they agree)."""
    if normalise(block.expected) == normalise(actual):
        return []
    return list(difflib.unified_diff(block.expected.splitlines(), actual.splitlines(),
                                     f"{block.where()} (quoted)", "today", lineterm=""))


def rewrite(path, replacements):
    """Replace the bodies of the given blocks of one file: ``{Block: new text}``."""
    lines = Path(path).read_text().splitlines()
    for block in sorted(replacements, key=lambda b: b.first, reverse=True):
        lines[block.first:block.last] = replacements[block].splitlines()
    Path(path).write_text("\n".join(lines) + "\n")


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m robocordic.gen.docfigures", description=__doc__.split("\n")[0])
    parser.add_argument("--write", action="store_true", help="rewrite the quoted outputs in place")
    parser.add_argument("--slow", action="store_true", help="also re-run the blocks marked 'output, slow'")
    parser.add_argument("files", nargs="*", help="Markdown files (default: README.md and docs/*.md)")
    args = parser.parse_args(argv)
    stale = 0
    for path in [Path(f) for f in args.files] or documents():
        replacements = {}
        for block in find_blocks(path):
            if block.slow and not args.slow:
                continue
            actual = produce(block)
            diff = differences(block, actual)
            if diff:
                stale += 1
                replacements[block] = actual
                print("\n".join(diff))
        if args.write and replacements:
            rewrite(path, replacements)
            print(f"rewrote {len(replacements)} block(s) in {path}")
    print(f"{stale} quoted output(s) differ" + (" (rewritten)" if args.write and stale else ""))
    return 1 if stale and not args.write else 0


if __name__ == "__main__":
    sys.exit(main())
