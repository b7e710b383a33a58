"""Every class of bad command-line input: refused before any work, in the user's words.

One table row per class (a representative case of it): the command exits with status 2, prints one
``robocordic: error:`` line naming the option or file field, no traceback and no numpy repr, writes no
file and finishes within seconds.  Then: a library bug's ``ValueError`` is not turned into a user error,
the documented ``--config -1,...`` form parses, and the help says what a None default means.
"""

import time

import numpy as np
import pytest

from robocordic.gen import cli as cli_module
from robocordic.gen.cli import build_parser, join_negative_values, main
from robocordic.gen.commands import cordic as cordic_commands
from robocordic.gen.commands.common import N_MAX
from robocordic.gen.robot import dumps_robot, load_robot
from robocordic.hdl.errors import RobocordicError
from robocordic.sim.golden import kinematics as kin

#: Seconds a refused command may take (it does no work; the machine is shared).
REFUSAL_SECONDS = 10.0


def _inputs(tmp):
    """The input files the table's commands read, in ``tmp``."""
    robot = load_robot("puma560")
    np.savetxt(tmp / "in.csv", [[0.5, 0.25, 0.1], [0.3, 0.2, 0.4]], delimiter=",")
    np.save(tmp / "T.npy", kin.fkine(robot, np.array([[0.3, -0.5, 0.4, 0.2, 0.7, 0.1]])))
    np.save(tmp / "s.npy", np.zeros((2, 3, 6)))
    np.save(tmp / "m.npy", np.tile(np.eye(3), (2, 4, 1, 1)))
    np.save(tmp / "big.npy", np.full((2, 4, 3), 1e9))
    (tmp / "file").write_text("a file, not a directory\n")
    (tmp / "underscore.csv").write_text("0.5,0.25,0.1\n1_0,0.2,0.4\n")
    np.save(tmp / "flags.npy", np.ones((2, 3), dtype=bool))
    text = dumps_robot(robot)
    first = text.index("inertia = ")
    (tmp / "noinertia.toml").write_text(text[:first] + text[text.index("\n", first) + 1:])
    (tmp / "notpuma.toml").write_text(dumps_robot(load_robot("stanford")))


EVAL_CORDIC = ["eval", "cordic", "--function", "circular", "--mode", "rotation", "--backend", "model",
               "--in", "in.csv"]
EVAL_IK = ["eval", "ik", "--in", "T.npy", "--out", "q.npy"]
EVAL_DYN = ["eval", "dynamics", "--in", "s.npy", "--out", "t.npy"]
SYNTH = ["synth", "cordic", "--no-place", "--quiet"]

# (class of bad input, argv, fragments the one error line must contain)
CASES = [
    # counts that must be positive, seeds that must not be negative
    ("count", ["sim", "ik", "--poses", "0"], ["--poses", ">= 1", "not 0"]),
    ("count", ["sim", "ik", "--poses", "-1"], ["--poses", "not -1"]),
    ("count", ["bench", "ik", "--poses", "-5"], ["--poses", "not -5"]),
    ("count", ["sim", "cordic", "--samples", "0"], ["--samples", "not 0"]),
    ("count", ["bench", "dynamics", "--states", "0"], ["--states", "not 0"]),
    ("count", ["eval", "cordic", "--function", "circular", "--mode", "rotation", "--backend", "rtl",
               "--in", "in.csv", "--out", "o.csv", "--seed", "-1"], ["--seed", ">= 0", "not -1"]),
    # values with a stated range
    ("range", ["opcount", "--n-max", "100000"], ["--n-max", f"1..{N_MAX}", "not 100000"]),
    ("range", ["verilog", "cordic", "--width", "60"], ["--width", "8..40", "not 60"]),
    ("range", ["bench", "ik", "--widths", "32-16"], ["--widths", "LO <= HI"]),
    ("range", ["bench", "ik", "--widths", "16-48"], ["--widths", "8..40", "not 41"]),
    ("range", ["eval", "dynamics", "--backend", "model", "--width", "60", "--in", "s.npy",
               "--out", "t.npy"], ["--width", "8..40", "not 60"]),
    ("range", ["verilog", "dynamics", "--width", "8"], ["width 8", "no fraction bits", "above 12"]),
    ("range", ["eval", "recurrence", "--op", "vecsum", "--in", "big.npy", "--out", "y.npy"],
     ["big.npy", "--width 24 (the default --width)", "no fraction bits"]),
    ("range", ["sim", "cordic", "--in-valid", "0"], ["--in-valid", "(0, 1]", "not 0"]),
    ("range", ["eval", "dynamics", "--f-ext", "nan", "0", "0", "--in", "s.npy", "--out", "t.npy"],
     ["--f-ext", "finite"]),
    # a range that another option's default sets: the default is named
    ("default", ["verilog", "cordic", "--width", "16"],
     ["--width 16", "--frac must be in 1..13, not 20", "the default --frac"]),
    ("default", ["verilog", "cordic", "--iterations", "99"], ["--iterations", "4..44", "not 99"]),
    ("range", ["verilog", "ik", "--internal-bits", "9"], ["--internal-bits", "0..8", "not 9"]),
    ("default", ["verilog", "ik", "--width", "39"],
     ["--internal-bits must be in 0..1", "--width 39", "not 3 (the default --internal-bits)"]),
    # an option the design would ignore: both options named
    ("ignored", ["verilog", "cordic", "--arch", "serial", "--stages-per-register", "2"],
     ["--stages-per-register", "--arch serial"]),
    ("ignored", ["verilog", "cordic", "--function", "linear", "--hyperbolic-extension", "1"],
     ["--hyperbolic-extension", "--function linear"]),
    ("ignored", ["verilog", "cordic", "--mode", "vectoring", "--no-correction"],
     ["--no-correction", "--mode vectoring"]),
    ("ignored", [*EVAL_IK, "--backend", "model", "--hyperbolic-extension", "1"],
     ["--hyperbolic-extension", "IK pipeline"]),
    ("ignored", [*EVAL_IK, "--width", "16"], ["--width", "--backend golden"]),
    ("ignored", [*EVAL_CORDIC, "--out", "o.csv", "--seed", "3"], ["--seed", "--backend model"]),
    ("ignored", [*EVAL_DYN, "--pes", "8"], ["--pes", "--backend golden"]),
    ("ignored", [*EVAL_DYN, "--backend", "model", "--algorithm", "doubling"],
     ["--algorithm", "--backend model"]),
    ("ignored", [*EVAL_DYN, "--blocks", "balanced"], ["--blocks", "--algorithm serial"]),
    ("ignored", ["eval", "recurrence", "--op", "matprod", "--backend", "golden", "--pes", "4",
                 "--in", "m.npy", "--out", "y.npy"], ["--pes", "--backend golden"]),
    ("ignored", [*SYNTH, "--nextpnr-args=--placer-heap-beta 0.7"], ["--nextpnr-args", "--no-place"]),
    ("ignored", [*SYNTH, "--router", "router2"], ["--router", "--no-place"]),
    ("ignored", [*SYNTH, "--breakdown-depth", "3"], ["--breakdown-depth", "--breakdown"]),
    ("ignored", ["schedule", "ik", "--width", "16"], ["--width", "--unit cycle"]),
    # output paths: under a file, in a directory that does not exist, a directory
    ("output", ["bench", "cordic", "--quick", "--samples", "10", "--json", "file/d.json"],
     ["--json file/d.json", "file is a file"]),
    ("output", ["verilog", "cordic", "-o", "file/c.v"], ["-o file/c.v", "file is a file"]),
    ("output", ["opcount", "--plot", "file/p.png"], ["--plot", "file is a file"]),
    ("output", [*EVAL_DYN[:-1], "t.npy", "--trace", "file/t.json"], ["--trace", "file is a file"]),
    ("output", ["sim", "cordic", "--vcd", "file/w.vcd"], ["--vcd", "file is a file"]),
    ("output", [*EVAL_IK, "--status", "file/s.npy"], ["--status", "file is a file"]),
    ("output", [*EVAL_CORDIC, "--out", "nodir/o.csv"], ["--out nodir/o.csv", "does not exist"]),
    ("output", [*EVAL_CORDIC, "--out", "."], ["--out", "file name"]),
    ("output", ["bench", "dynamics", "--json", "file/b.json"], ["--json", "file is a file"]),
    # input files: the file and what is wrong with it
    ("input", [*EVAL_CORDIC[:-1], "underscore.csv", "--out", "o.csv"],
     ["underscore.csv", "line 2, column 0", "'1_0' is not a number"]),
    ("input", [*EVAL_CORDIC[:-1], "flags.npy", "--out", "o.csv"], ["flags.npy", "bool"]),
    ("input", [*EVAL_CORDIC[:-1], "missing.csv", "--out", "o.csv"], ["missing.csv", "does not exist"]),
    ("input", ["eval", "recurrence", "--op", "matprod", "--in", "s.npy", "--out", "y.npy"],
     ["s.npy", "(N, n, 3, 3)"]),
    # robot files: the file, the link and the field
    ("robot", [*EVAL_DYN, "--robot", "noinertia.toml"], ["noinertia.toml", "link 1", "'inertia'"]),
    ("robot", [*EVAL_IK, "--robot", "notpuma.toml"], ["--robot notpuma.toml"]),
    ("robot", ["schedule", "ik", "--robot", "stanford"], ["--robot stanford", "PUMA geometry"]),
    # option values argparse accepts as text
    ("value", [*EVAL_IK, "--config", "1,1,1"], ["--config", "ARM,ELBOW,WRIST,FLIP"]),
    ("value", ["bench", "ik", "--widths", "a-b"], ["--widths", "LO-HI"]),
]


@pytest.mark.parametrize("kind, argv, fragments", CASES,
                         ids=[f"{kind}-{'_'.join(argv[:2])}-{k}" for k, (kind, argv, _f) in enumerate(CASES)])
def test_bad_input_is_one_error_line_before_any_work(in_tmp, kind, argv, fragments, cli):
    _inputs(in_tmp)
    before = {p for p in in_tmp.rglob("*")}
    started = time.perf_counter()
    err = cli.error(argv)
    seconds = time.perf_counter() - started
    lines = err.splitlines()
    assert len(lines) == 1, err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, err)
    assert "np." not in err and "Traceback" not in err
    assert {p for p in in_tmp.rglob("*")} == before          # nothing written, no build/ tree
    assert seconds < REFUSAL_SECONDS, f"refused after {seconds:.1f} s"


def test_a_library_bug_keeps_its_traceback(in_tmp, monkeypatch):
    """A ValueError from inside the library is a bug: it propagates, it is not a user error."""
    def broken(*_args, **_kwargs):
        raise ValueError("an internal inconsistency")
    monkeypatch.setattr(cordic_commands, "check_module_name", broken)   # before any PE is built
    with pytest.raises(ValueError, match="an internal inconsistency") as exc:
        main(["verilog", "cordic"])
    assert not isinstance(exc.value, RobocordicError)


def test_user_errors_are_robocordic_errors(in_tmp):
    """The user errors a command raises are RobocordicError (also ValueError for library callers)."""
    assert issubclass(cli_module.CliError, RobocordicError) and issubclass(RobocordicError, ValueError)
    with pytest.raises(RobocordicError, match="--frac"):
        cordic_commands.config_from_args(build_parser().parse_args(["verilog", "cordic", "--frac", "30"]))


def test_config_takes_the_plus_minus_one_form_after_a_space(in_tmp, cli):
    _inputs(in_tmp)
    assert join_negative_values(["eval", "ik", "--config", "-1,1,1,-1", "--in", "T.npy"]) == \
        ["eval", "ik", "--config=-1,1,1,-1", "--in", "T.npy"]
    cli.ok([*EVAL_IK[:-1], "spaced.npy", "--config", "-1,1,1,-1"])
    cli.ok([*EVAL_IK[:-1], "joined.npy", "--config=-1,1,1,-1"])
    np.testing.assert_array_equal(np.load(in_tmp / "spaced.npy"), np.load(in_tmp / "joined.npy"))
    robot = load_robot("puma560")
    T = np.load(in_tmp / "T.npy")
    np.testing.assert_allclose(np.load(in_tmp / "spaced.npy"),
                               kin.ikine_puma(robot, T, (-1, 1, 1, -1)), equal_nan=True)


def test_help_says_what_a_none_default_means(capsys):
    with pytest.raises(SystemExit):
        main(["verilog", "cordic", "--help"])
    out = capsys.readouterr().out
    assert "(default: None)" not in out
    assert "CORDIC micro-rotations (default: auto)" in " ".join(out.split())
