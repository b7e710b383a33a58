"""Exhaustive PE checks (gen.exhaustive, ``verify cordic --exhaustive``) on reduced cases: a slice of the
8-bit inputs through Verilator against the bit-exact model, and the counts shown to fail on wrong
outputs and on a bound that is too tight.  The full 2^24-input runs are in docs/verification.md."""

import json
import os

import numpy as np
import pytest

from robocordic.gen.exhaustive import PassReport, check_chunk, exhaustive_pass, input_codes
from robocordic.hdl.cordic import input_layout
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.sim.bitexact.cordic import cordic_model, error_bound
from robocordic.sim import verilator as vl

CFG = CordicConfig(width=8, frac=4, function="circular", mode="vectoring")


def _need_verilator():
    if not vl.verilator_available():
        if os.environ.get("ROBOCORDIC_REQUIRE_VERILATOR") == "1":
            pytest.fail("ROBOCORDIC_REQUIRE_VERILATOR=1 but verilator is not on PATH")
        pytest.skip("verilator not installed")


def test_input_codes_are_the_raw_payload():
    """Input n is the raw input payload: its fields, read through the PE's input layout, are the
    codes."""
    layout = input_layout(CFG)
    n = [0, 1, 255, 256, 0x123456, (1 << 24) - 1]
    x, y, z = (np.concatenate([a]) for a in zip(*[input_codes(8, k, 1) for k in n]))
    for k, xi, yi, zi in zip(n, x, y, z):
        view = layout.from_bits(k)
        assert (view.x, view.y, view.z) == (xi, yi, zi)
    xs, ys, zs = input_codes(8, 0, 1 << 16, z_step=16)
    assert zs.min() == -128 and set(np.unique(zs)) == {-128}
    assert len(set(zip(xs.tolist(), ys.tolist()))) == 1 << 16


def test_rtl_slice_equals_model():
    """2^17 consecutive inputs (z from -128, every x, y): RTL == model, within the bound."""
    _need_verilator()
    r = exhaustive_pass(CFG, "circular", "vectoring", start=0, count=1 << 17)
    assert r.inputs == 1 << 17 and r.ok, r.first_failures
    assert r.in_domain > 0 and 0 < r.max_error_lsb <= r.bound_lsb


def _model_runner(corrupt=None):
    def run(start, count, fixed=0):
        x, y, z = input_codes(8, start, count)
        out = [np.array(v) for v in cordic_model(CFG, x, y, z)]
        if corrupt is not None and start <= corrupt < start + count:
            out[0][corrupt - start] += 1
        return tuple(out)
    return run


def test_a_wrong_rtl_output_is_counted():
    r = exhaustive_pass(CFG, "circular", "vectoring", start=1000, count=3000,
                        runner=_model_runner(corrupt=2500))
    assert r.mismatches == 1 and not r.ok
    assert r.first_failures[0]["input"] == 2500
    assert r.first_failures[0]["rtl"][0] == r.first_failures[0]["model"][0] + 1


def test_a_bound_too_tight_is_caught():
    """The model's errors exceed a bound of half the analytic one somewhere in the domain."""
    x, y, z = input_codes(8, 0, 1 << 16)
    report = PassReport("circular", "vectoring", 8, 4, "unrolled", False,
                        bound_lsb=0.5 * float(error_bound(CFG)))
    check_chunk(CFG, "circular", "vectoring", x, y, z, report)
    assert report.bound_violations > 0
    exact = PassReport("circular", "vectoring", 8, 4, "unrolled", False, bound_lsb=float(error_bound(CFG)))
    check_chunk(CFG, "circular", "vectoring", x, y, z, exact)
    assert exact.ok and exact.max_error_lsb > report.bound_lsb


def test_verify_command_model_only(cli, in_tmp):
    out = cli.ok(["verify", "cordic", "--exhaustive", "--model-only", "--function", "circular",
                  "--mode", "vectoring", "--z-step", "64", "--json", "r.json"])
    assert "all pass" in out and "262,144 inputs" in out
    doc = json.loads((in_tmp / "r.json").read_text())
    p, = doc["passes"]
    assert (p["inputs"], p["mismatches"], p["bound_violations"], p["unflagged_out_of_domain"]) == (262144, 0, 0, 0)
    assert 0 < p["max_error_lsb"] <= p["bound_lsb"] and "seconds" in p


@pytest.mark.parametrize("argv, message", [
    (["verify", "cordic"], "needs --exhaustive"),
    (["verify", "cordic", "--exhaustive", "--z-step", "4"], "--z-step 4 needs --model-only"),
    (["verify", "cordic", "--exhaustive", "--width", "13"], "--width must be in 8..12"),
    (["verify", "cordic", "--exhaustive", "--model-only", "--function", "linear"], "together"),
])
def test_verify_command_errors(cli, in_tmp, argv, message):
    assert message in cli.error(argv)
