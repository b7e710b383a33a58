"""gen.cordic_eval: the stimulus, the golden contract with the PE's invalid rule, RTL against model."""

import numpy as np

from robocordic.gen.cordic_eval import (FIXED_PAIRS, full_range_codes, golden_eval, is_runtime, mismatches,
                                        model_outputs, pairs_of, quantise, run_rtl, runtime_selection,
                                        sample_inputs)
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.sim.bitexact.cordic import in_domain

SMALL = dict(width=16, frac=12, iterations=14)


def test_pairs_and_selection():
    fixed = CordicConfig(function="linear", mode="vectoring")
    assert pairs_of(fixed) == [("linear", "vectoring")] and not is_runtime(fixed)
    runtime = fixed.replace(function="runtime", mode="runtime")
    assert pairs_of(runtime) == list(FIXED_PAIRS) and is_runtime(runtime)
    assert runtime_selection(fixed, ["x"], ["y"]) == (None, None)
    assert runtime_selection(runtime, ["x"], ["y"]) == (["x"], ["y"])


def test_sample_inputs_even_over_pairs_and_in_domain():
    config = CordicConfig(**SMALL, function="runtime", mode="runtime")
    x, y, z, fs, ms = sample_inputs(config, 62, np.random.default_rng(1))
    counts = {p: sum(1 for f, m in zip(fs, ms) if (f, m) == p) for p in FIXED_PAIRS}
    assert sorted(counts.values()) == [10, 10, 10, 10, 11, 11]
    for f, m in FIXED_PAIRS:
        sel = np.array([(a, b) == (f, m) for a, b in zip(fs, ms)])
        assert np.all(in_domain(config, f, m, x[sel], y[sel], z[sel]))
    again = sample_inputs(config, 62, np.random.default_rng(1))
    assert np.array_equal(again[0], x) and again[3] == fs                # seeded: reproducible


def test_full_range_codes_cover_the_port_range():
    config = CordicConfig(**SMALL)
    codes = full_range_codes(config, 3000, np.random.default_rng(2))
    fmt = config.fmt
    for c in codes:
        assert c.min() == fmt.min_int and c.max() == fmt.max_int and (c == 0).any()


def test_golden_eval_flags_unrepresentable_results():
    config = CordicConfig(**SMALL, function="circular", mode="vectoring")
    big = config.fmt.max_value * 0.99
    xi, yi, zi = quantise(config, np.array([1.0, big]), np.array([0.5, big]), np.array([0.0, 0.0]))
    gx, _gy, gz, invalid = golden_eval(config, xi, yi, zi)
    assert not invalid[0] and invalid[1]                  # |(x, y)| beyond the format
    assert abs(gx[0] - np.hypot(1.0, 0.5)) < 1e-3 and abs(gz[0] - np.arctan2(0.5, 1.0)) < 1e-3


def test_run_rtl_equals_model_and_mismatches():
    config = CordicConfig(**SMALL, function="runtime", mode="runtime")
    x, y, z, fs, ms = sample_inputs(config, 40, np.random.default_rng(3))
    xi, yi, zi = quantise(config, x, y, z)
    rtl, run = run_rtl(config, xi, yi, zi, fs, ms, in_valid_prob=0.8, out_ready_prob=0.7, seed=4)
    model = model_outputs(config, xi, yi, zi, fs, ms)
    assert len(run.outputs) == 40 and len(mismatches(rtl, model)) == 0
    broken = (rtl[0].copy(), *rtl[1:])
    broken[0][7] += 1
    assert list(mismatches(broken, model)) == [7]
