"""gen.paths: the build/ tree and the check every output option gets before a command works."""

import argparse

import pytest

from robocordic.gen.paths import OutputPath, build_dir, check_output, check_outputs, output_option
from robocordic.hdl.errors import RobocordicError


def test_build_dir_is_created_under_the_current_directory(in_tmp):
    path = build_dir("bench", "x")
    assert path.is_dir() and path.resolve() == (in_tmp / "build" / "bench" / "x").resolve()


def test_outputs_in_existing_directories_and_under_build_are_accepted(in_tmp):
    (in_tmp / "out").mkdir()
    for path in ("o.csv", "out/o.csv", "build/bench/new/o.json", str(in_tmp / "out" / "o.npy")):
        check_output(path, "--out")
    assert not (in_tmp / "build").exists()      # checking creates nothing


@pytest.mark.parametrize("setup, path, message", [
    ("file", "file/o.csv", "--out file/o.csv: file is a file, not a directory"),
    ("file", "file/deeper/o.csv", "file is a file, not a directory"),
    ("buildfile", "build/bench/o.json", "build is a file, not a directory"),
    (None, "nodir/o.csv", "--out nodir/o.csv: directory nodir does not exist (only build/ is created"),
    ("dir", "out", "--out out: is a directory; give a file name"),
    (None, ".", "an output file name is needed"),
])
def test_bad_outputs_name_the_option_and_the_problem(in_tmp, setup, path, message):
    if setup == "file":
        (in_tmp / "file").write_text("x")
    elif setup == "buildfile":
        (in_tmp / "build").write_text("x")
    elif setup == "dir":
        (in_tmp / "out").mkdir()
    with pytest.raises(RobocordicError) as exc:
        check_output(path, "--out")
    assert message in str(exc.value)


def test_output_option_marks_values_that_check_outputs_finds(in_tmp):
    parser = argparse.ArgumentParser()
    parser.add_argument("--json", type=output_option("--json"))
    parser.add_argument("--vcd", type=output_option("--vcd"), default="build/x.vcd")
    parser.add_argument("--name", default="nodir/not-an-output")
    args = parser.parse_args(["--json", "r.json"])
    assert isinstance(args.json, OutputPath) and args.json == "r.json" and args.json.option == "--json"
    assert isinstance(args.vcd, OutputPath)     # argparse converts string defaults too
    check_outputs(args)                         # --name is not an output: not checked
    with pytest.raises(RobocordicError, match="--json nodir/r.json"):
        check_outputs(parser.parse_args(["--json", "nodir/r.json"]))
