"""CLI round trips of ``verilog/sim/eval/bench cordic`` and ``demo`` through :func:`robocordic.gen.cli.main`.

Each test runs in its own temporary directory (``build/`` is created there).  ``eval`` results are
checked against the library functions called directly (golden model, bit-exact model), not against
anything the command computes; every user error must exit with status 2 and name the problem.
Simulations use few samples and a small PE where the test is about plumbing, to keep the module fast.
"""

import argparse
import json

import numpy as np
import pytest

from robocordic.gen.cli import main
from robocordic.gen.cordic_options import add_cordic_options, config_from_args
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.sim import verilator as sim_verilator
from robocordic.sim.bitexact.cordic import cordic_model, sample_domain
from robocordic.sim.golden.cordic import cordic_golden

# A small PE for plumbing tests: fast to elaborate and simulate.
SMALL = ["--width", "16", "--frac", "12", "--iterations", "14"]


pytestmark = pytest.mark.usefixtures("in_tmp")       # each test in its own directory (conftest)


# --- verilog -------------------------------------------------------------------------------------

def test_verilog_default_pe(in_tmp, cli):
    out = cli.ok(["verilog", "cordic"])
    text = (in_tmp / "build" / "cordic.v").read_text()
    assert "module cordic(" in text.replace(" (", "(") and "endmodule" in text
    for port in ("i__payload", "i__valid", "i__ready", "o__payload", "o__valid", "o__ready"):
        assert port in text
    assert "wrote build/cordic.v" in out
    config = CordicConfig()
    assert f"latency {config.latency} cycles" in out


def test_verilog_rtlil_and_options(in_tmp, cli):
    (in_tmp / "out").mkdir()                 # outside build/ the directory must exist
    cli.ok(["verilog", "cordic", *SMALL, "--arch", "serial", "--rtlil", "-o", "out/pe.il",
                    "--name", "pe"])
    text = (in_tmp / "out" / "pe.il").read_text()
    assert "module \\pe" in text


@pytest.mark.parametrize("argv, message", [
    (["--width", "1"], "width"),
    (["--frac", "30"], "frac"),
    (["--iterations", "0"], "iterations"),
    (["-o", "build/x.txt"], "expected a .v file"),
    (["--rtlil", "-o", "build/x.v"], "expected a .il file"),
    (["--name", "9lives"], "Verilog identifier"),
])
def test_verilog_errors(argv, message, cli):
    err = cli.error(["verilog", "cordic", *argv])
    assert message in err


def test_bad_choice_is_argparse_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["verilog", "cordic", "--function", "elliptic"])
    assert exc.value.code == 2
    assert "--function" in capsys.readouterr().err


# --- sim -----------------------------------------------------------------------------------------

def test_sim_writes_vcd_and_grouped_gtkw(in_tmp, cli):
    out = cli.ok(["sim", "cordic", *SMALL, "--samples", "20", "--out-ready", "0.7",
                          "--vcd", "build/cordic.vcd"])
    vcd = (in_tmp / "build" / "cordic.vcd").read_text()
    gtkw = (in_tmp / "build" / "cordic.gtkw").read_text()
    assert "i__valid" in vcd and "o__payload" in vcd
    # The save file groups each stream port: a '-i' and a '-o' group marker, the signals inside.
    assert "\n-i\n" in gtkw and "\n-o\n" in gtkw and "o__ready" in gtkw
    assert "matches the bit-exact model on all 20 samples" in out
    config = CordicConfig(width=16, frac=12, iterations=14)
    assert f"(documented {config.latency})" in out


def test_sim_runtime_serial_full_range(in_tmp, cli):
    out = cli.ok(["sim", "cordic", *SMALL, "--function", "runtime", "--mode", "runtime",
                          "--arch", "serial", "--samples", "24", "--stimulus", "full",
                          "--in-valid", "0.6"])
    assert "matches the bit-exact model on all 24 samples" in out
    config = CordicConfig(width=16, frac=12, iterations=14, function="runtime", mode="runtime",
                          architecture="serial")
    # The sink is always ready: the measured latency is the documented one.
    assert f"latency: {config.latency} cycles measured (documented {config.latency})" in out


@pytest.mark.parametrize("argv, message", [
    (["--samples", "0"], "--samples"),
    (["--vcd", "build/x.txt"], "expected a .vcd"),
    (["--in-valid", "0"], "--in-valid must be in (0, 1]"),
    (["--out-ready", "1.5"], "--out-ready must be in (0, 1]"),
])
def test_sim_errors(argv, message, cli):
    assert message in cli.error(["sim", "cordic", *SMALL, *argv])


# --- eval ----------------------------------------------------------------------------------------

PAIRS = [(f, m) for f in ("circular", "linear", "hyperbolic") for m in ("rotation", "vectoring")]


def _inputs(config, function, mode, n, seed=3):
    x, y, z = sample_domain(config, function, mode, n, np.random.default_rng(seed))
    return np.stack([np.asarray(x), np.asarray(y), np.asarray(z)], axis=1).astype(np.float64)


def _read_out(path):
    if str(path).endswith(".npy"):
        return np.load(path)
    return np.loadtxt(path, delimiter=",", comments="#", ndmin=2)


@pytest.mark.parametrize("function, mode", PAIRS)
def test_eval_golden_and_model_match_library(in_tmp, function, mode, cli):
    config = CordicConfig(function=function, mode=mode)
    fmt = config.fmt
    inp = _inputs(config, function, mode, 200)
    np.save("in.npy", inp)
    common = ["eval", "cordic", "--function", function, "--mode", mode, "--in", "in.npy"]
    cli.ok([*common, "--backend", "golden", "--out", "g.csv"])
    cli.ok([*common, "--backend", "model", "--out", "m.npy"])
    golden = _read_out("g.csv")
    model = _read_out("m.npy")
    assert golden.shape == model.shape == (200, 4)
    codes = [fmt.to_int(inp[:, k]) for k in range(3)]
    # Golden: the contract on the inputs rounded to the format.
    expect = cordic_golden(function, mode, *(fmt.to_float(c) for c in codes))
    for k in range(3):
        np.testing.assert_array_equal(golden[:, k], np.asarray(expect[k], dtype=np.float64))
    # Model: the bit-exact model's integer outputs, converted back exactly.
    mx, my, mz, minv = cordic_model(config, *codes)
    for k, v in enumerate((mx, my, mz)):
        np.testing.assert_array_equal(model[:, k], np.asarray(v) * fmt.lsb)
    np.testing.assert_array_equal(model[:, 3], np.asarray(minv, dtype=np.float64))
    # sample_domain draws inside the documented domain, where neither path may flag a sample.
    assert not golden[:, 3].any() and not model[:, 3].any()


def test_eval_rtl_equals_model(in_tmp, cli):
    config = CordicConfig(width=16, frac=12, iterations=14, function="circular", mode="vectoring")
    inp = _inputs(config, "circular", "vectoring", 15)
    np.savetxt("in.csv", inp, delimiter=",", header="x,y,z")
    common = ["eval", "cordic", *SMALL, "--function", "circular", "--mode", "vectoring",
              "--in", "in.csv"]
    (in_tmp / "w").mkdir()                   # outside build/ the directory must exist
    out = cli.ok([*common, "--backend", "rtl", "--out", "r.csv", "--vcd", "w/e.vcd"])
    assert "cycles/s" in out
    assert "o__payload" in (in_tmp / "w" / "e.vcd").read_text()
    assert "-o" in (in_tmp / "w" / "e.gtkw").read_text().splitlines()
    rtl = _read_out("r.csv")
    fmt = config.fmt
    codes = [fmt.to_int(inp[:, k]) for k in range(3)]
    expect = cordic_model(config, *codes)
    np.testing.assert_array_equal(rtl[:, :3], np.stack([np.asarray(v) for v in expect[:3]], 1) * fmt.lsb)
    np.testing.assert_array_equal(rtl[:, 3], np.asarray(expect[3], dtype=np.float64))



def test_eval_verilator_without_verilator_names_the_install(in_tmp, monkeypatch, cli):
    monkeypatch.setattr(sim_verilator, "_verilator", lambda: None)
    np.savetxt("in.csv", np.zeros((2, 3)), delimiter=",")
    err = cli.error(["eval", "cordic", "--function", "circular", "--mode", "rotation",
                             "--backend", "verilator", "--in", "in.csv", "--out", "o.csv"])
    assert "--backend verilator: verilator not found on PATH: apt-get install verilator" in err
    assert not (in_tmp / "o.csv").exists()


def test_eval_vcd_only_with_the_amaranth_backend(in_tmp, cli):
    np.savetxt("in.csv", np.zeros((2, 3)), delimiter=",")
    err = cli.error(["eval", "cordic", "--function", "circular", "--mode", "rotation",
                             "--backend", "verilator", "--vcd", "w.vcd", "--in", "in.csv", "--out", "o.csv"])
    assert "--vcd needs --backend rtl" in err

EVAL = ["eval", "cordic", "--function", "circular", "--mode", "rotation", "--backend", "model"]


@pytest.mark.parametrize("setup, argv, message", [
    (None, ["--in", "missing.npy", "--out", "o.npy"], "missing.npy does not exist"),
    ("np.save('a.npy', np.zeros((4, 2)))", ["--in", "a.npy", "--out", "o.npy"],
     "expected shape (N, 3), got (4, 2)"),
    ("open('a.csv', 'w').write('1,2\\n')", ["--in", "a.csv", "--out", "o.npy"],
     "expected 3 columns per row"),
    ("open('a.csv', 'w').write('0.1,0.2,0.3\\n0.1,nan,0.3\\n')", ["--in", "a.csv", "--out", "o.npy"],
     "row 1 (line 2), column 1 is nan"),
    ("open('a.csv', 'w').write('x,y,z\\n')", ["--in", "a.csv", "--out", "o.npy"],
     "'x' is not a number"),
    ("open('a.txt', 'w').write('1,2,3\\n')", ["--in", "a.txt", "--out", "o.npy"],
     "unsupported extension '.txt'"),
    ("np.save('a.npy', np.zeros((4, 3)))", ["--in", "a.npy", "--out", "o.json"],
     "output file o.json: unsupported extension"),
    ("np.save('a.npy', np.zeros((4, 3)))", ["--in", "a.npy", "--out", "o.npy", "--vcd", "w.vcd"],
     "--vcd needs --backend rtl"),
])
def test_eval_errors(in_tmp, setup, argv, message, cli):
    if setup:
        exec(setup, {"np": np})
    err = cli.error([*EVAL, *argv])
    assert message in err, err
    assert not (in_tmp / "o.npy").exists()


@pytest.mark.parametrize("backend", ["golden", "model", "rtl"])
def test_eval_row_outside_the_format_is_answered_alone(in_tmp, backend, cli):
    """A row the format cannot hold comes back NaN and flagged invalid, named in the summary; the
    other rows are what the bit-exact model gives for them alone."""
    config = CordicConfig(width=16, frac=12, iterations=14, function="circular", mode="rotation")
    inp = _inputs(config, "circular", "rotation", 5)
    inp[2, 2] = 12.5                          # Q4.12 holds [-8, 8)
    inp[4, 0] = -9.0
    np.savetxt("in.csv", inp, delimiter=",")
    out = cli.ok(["eval", "cordic", *SMALL, "--function", "circular", "--mode", "rotation",
                  "--backend", backend, "--in", "in.csv", "--out", "o.csv"])
    assert "2 outside the range of Q4.12" in out and "first row 2, column 2 (z) = 12.5 in in.csv" in out
    got = _read_out("o.csv")
    assert np.isnan(got[[2, 4], :3]).all() and (got[[2, 4], 3] == 1).all()
    keep = [0, 1, 3]
    fmt = config.fmt
    mx, my, mz, minv = cordic_model(config, *(fmt.to_int(inp[keep, k]) for k in range(3)))
    if backend == "golden":
        gx, gy, gz = cordic_golden("circular", "rotation", *(fmt.to_float(fmt.to_int(inp[keep, k]))
                                                             for k in range(3)))[:3]
        np.testing.assert_allclose(got[keep, :2], np.stack([gx, gy], 1), atol=1e-12)
    else:
        np.testing.assert_array_equal(got[keep, :3], np.stack([mx, my, mz], 1) * fmt.lsb)
        np.testing.assert_array_equal(got[keep, 3], np.asarray(minv, dtype=np.float64))


def test_eval_runtime_function_rejected(in_tmp, cli):
    np.save("a.npy", np.zeros((2, 3)))
    err = cli.error(["eval", "cordic", "--function", "runtime", "--mode", "rotation",
                             "--backend", "model", "--in", "a.npy", "--out", "o.npy"])
    assert "fixed --function" in err


def test_eval_requires_function_and_mode(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["eval", "cordic", "--backend", "model", "--in", "a.npy", "--out", "o.npy"])
    assert exc.value.code == 2
    assert "--function" in capsys.readouterr().err


# --- bench and demo ------------------------------------------------------------------------------

def test_bench_quick_json(in_tmp, cli):
    out = cli.ok(["bench", "cordic", *SMALL, "--quick", "--samples", "3000",
                          "--rtl-samples", "8"])
    report = json.loads((in_tmp / "build" / "bench" / "cordic.json").read_text())
    assert [(r["function"], r["mode"]) for r in report["accuracy"]] == PAIRS
    for row in report["accuracy"]:
        assert row["samples"] == 3000
        assert 0 <= row["rms_lsb"] <= row["max_lsb"] <= row["bound_lsb"]
    archs = {(a["architecture"], a["function"]) for a in report["architectures"]}
    assert archs == {("unrolled", "circular"), ("unrolled", "runtime"), ("serial", "circular"),
                     ("serial", "runtime")}
    for a in report["architectures"]:
        assert a["rtl_matches_model"] and a["rtl_cycles_per_s"] > 0
        assert a["measured_latency_cycles"] == a["latency_cycles"]
    assert report["command"].startswith("robocordic bench cordic --samples 3000")
    assert "--width 16" in report["command"]
    assert "bound LSB" in out


def test_bench_needs_100k_samples_unless_quick(cli):
    assert "at least 100000" in cli.error(["bench", "cordic", "--samples", "1000"])


def test_demo_small(in_tmp, cli):
    out = cli.ok(["demo", *SMALL, "--samples", "24", "--accuracy-samples", "500"])
    for name in ("cordic.v", "demo.vcd", "demo.gtkw"):
        assert (in_tmp / "build" / name).stat().st_size > 0, name
    assert "identical on every sample" in out
    assert out.count("\n") > 10 and "hyperbolic vectoring" in out.replace("  ", " ").replace("  ", " ")


# --- the shared option definitions ---------------------------------------------------------------

def test_options_defaults_are_the_config_defaults():
    parser = argparse.ArgumentParser()
    add_cordic_options(parser)
    assert config_from_args(parser.parse_args([])) == CordicConfig()
    args = parser.parse_args(["--width", "18", "--frac", "14", "--guard", "3", "--arch", "serial",
                              "--threads", "2", "--compensation", "interleaved",
                              "--rounding", "truncate", "--function", "runtime", "--mode", "vectoring"])
    assert config_from_args(args) == CordicConfig(
        width=18, frac=14, guard=3, architecture="serial", threads=2,
        compensation="interleaved", rounding="truncate", function="runtime", mode="vectoring")


def test_options_exclude_and_overrides():
    parser = argparse.ArgumentParser()
    add_cordic_options(parser, exclude=("function", "mode"), defaults={"width": 16, "frac": 12})
    with pytest.raises(SystemExit):
        parser.parse_args(["--function", "linear"])
    args = parser.parse_args([])
    assert config_from_args(args, function="hyperbolic") == CordicConfig(width=16, frac=12,
                                                                        function="hyperbolic")
    with pytest.raises(ValueError, match="unknown CORDIC option"):
        add_cordic_options(argparse.ArgumentParser(), exclude=("colour",))
