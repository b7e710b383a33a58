"""Bit-exact model vs the float64 golden contract: bound, domain edges, invalid flags."""

import math
import zlib

import numpy as np
import pytest

from robocordic.hdl.cordic_config import CordicConfig, FUNCTIONS, MODES
from robocordic.sim.bitexact.cordic import (cordic_model, error_bound, in_domain, measure_accuracy,
                                 sample_domain)
from robocordic.sim.golden.cordic import cordic_golden

PAIRS = [(f, m) for f in FUNCTIONS for m in MODES]
LSB = 2.0 ** -20


def _run(cfg, f, m, x, y, z):
    """Model on real inputs (quantised), golden on the same codes: (errors per output, invalid)."""
    fmt = cfg.fmt
    xi, yi, zi = (fmt.to_int(v) for v in (x, y, z))
    kw = {}
    if cfg.function == "runtime":
        kw["function"] = [f] * len(xi)
    if cfg.mode == "runtime":
        kw["mode"] = [m] * len(xi)
    mx, my, mz, inv = cordic_model(cfg, xi, yi, zi, **kw)
    with np.errstate(all="ignore"):
        gx, gy, gz = cordic_golden(f, m, xi * fmt.lsb, yi * fmt.lsb, zi * fmt.lsb)
    sc = cfg.output_scale(f)
    err = np.maximum.reduce([np.abs(mx * fmt.lsb - gx * sc), np.abs(my * fmt.lsb - gy * sc),
                             np.abs(mz * fmt.lsb - gz)]) / fmt.lsb
    return err, inv


# The golden contract itself, against textbook values ---------------------------------------------
def test_golden_known_values():
    x, y, z = cordic_golden("circular", "vectoring", 3.0, 4.0, 0.5)
    assert (x, y, z) == (5.0, 0.0, 0.5 + math.atan2(4, 3))
    x, y, _ = cordic_golden("circular", "rotation", 1.0, 0.0, math.pi / 6)
    assert x == pytest.approx(math.sqrt(3) / 2) and y == pytest.approx(0.5)
    assert cordic_golden("linear", "rotation", 2.0, 1.0, 1.5)[1] == 4.0
    assert cordic_golden("linear", "vectoring", 4.0, 2.0, 1.0)[2] == 1.5
    x, _, z = cordic_golden("hyperbolic", "vectoring", 5.0, 3.0, 0.0)
    assert x == 4.0 and z == pytest.approx(math.atanh(0.6))
    x, y, _ = cordic_golden("hyperbolic", "rotation", 1.0, 0.0, 0.5)
    assert (x, y) == (pytest.approx(math.cosh(0.5)), pytest.approx(math.sinh(0.5)))
    assert np.isnan(cordic_golden("hyperbolic", "vectoring", 1.0, 2.0, 0.0)[0])
    with pytest.raises(ValueError, match="function"):
        cordic_golden("elliptic", "rotation", 1, 1, 1)


# The bound meets the target ---------------------------------------------------------------------
@pytest.mark.parametrize("comp", ["none", "multiply", "interleaved"])
@pytest.mark.parametrize("f,m", PAIRS)
def test_bound_meets_target(f, m, comp):
    b = error_bound(CordicConfig(function=f, mode=m, compensation=comp))
    assert 0.5 <= b <= 1.0                         # target 2 LSB, aim 1 LSB
    # without the residual correction rotation keeps the ~1 LSB residual term, still <= 2
    b = error_bound(CordicConfig(function=f, mode=m, compensation=comp, correction=False))
    assert 0.5 <= b <= 2.0


# Model vs golden over the domain ----------------------------------------------------------------
@pytest.mark.parametrize("comp,rounding,corr", [
    ("multiply", "nearest", True), ("interleaved", "nearest", True), ("none", "nearest", True),
    ("multiply", "truncate", True), ("interleaved", "nearest", False)])
@pytest.mark.parametrize("f,m", PAIRS)
def test_model_within_bound_over_domain(f, m, comp, rounding, corr):
    cfg = CordicConfig(function=f, mode=m, compensation=comp, rounding=rounding, correction=corr)
    r = measure_accuracy(cfg, n=20_000, seed=zlib.crc32(f"{f}{m}{comp}{rounding}{corr}".encode()) % 1000)
    assert r["invalid"] == 0
    assert r["max_lsb"] <= r["bound_lsb"]
    if rounding == "nearest":
        assert r["max_lsb"] <= 2.0 and r["rms_lsb"] <= 0.5


@pytest.mark.parametrize("f,m", PAIRS)
def test_runtime_selection_matches_fixed(f, m):
    """A runtime-selected PE computes, per sample, what the fixed PE computes (same bound)."""
    rt = CordicConfig(function="runtime", mode="runtime")
    fixed = CordicConfig(function=f, mode=m)
    x, y, z = sample_domain(fixed, f, m, 3000, np.random.default_rng(5))
    err, inv = _run(rt, f, m, x, y, z)
    assert not inv.any() and err.max() <= error_bound(rt, f, m)


def test_valid_outputs_are_within_bound_for_any_representable_input():
    """No silently wrong result: over the whole input range, unflagged outputs meet the bound."""
    rng = np.random.default_rng(11)
    cfg = CordicConfig(function="runtime", mode="runtime")
    fmt = cfg.fmt
    n = 40_000
    codes = [rng.integers(fmt.min_int, fmt.max_int + 1, n) >> rng.integers(0, 23, n)
             for _ in range(3)]
    f = rng.integers(0, 3, n)
    m = rng.integers(0, 2, n)
    mx, my, mz, inv = cordic_model(cfg, *codes, function=f, mode=m)
    for fi, fn in enumerate(FUNCTIONS):
        for mi, mn in enumerate(MODES):
            sel = (f == fi) & (m == mi) & ~inv
            with np.errstate(all="ignore"):
                g = cordic_golden(fn, mn, *(c[sel] * fmt.lsb for c in codes))
            err = max(np.abs(o[sel] * fmt.lsb - gv).max() for o, gv in zip((mx, my, mz), g))
            assert err / fmt.lsb <= error_bound(cfg, fn, mn), (fn, mn)
            assert sel.sum() > 500


def test_function_code_3_is_invalid():
    cfg = CordicConfig(function="runtime")
    *_, inv = cordic_model(cfg, [1000] * 2, [0] * 2, [0] * 2, function=[3, 0])
    assert inv.tolist() == [True, False]


# Edge cases --------------------------------------------------------------------------------------
def test_circular_rotation_angles_near_pi():
    cfg = CordicConfig()
    z = np.concatenate([math.pi - np.arange(50) * LSB, -math.pi + np.arange(50) * LSB,
                        math.pi / 2 + np.arange(-25, 25) * LSB, -math.pi / 2 + np.arange(-25, 25) * LSB])
    x = np.full(z.size, 3.0)
    y = np.full(z.size, -2.5)
    err, inv = _run(cfg, "circular", "rotation", x, y, np.round(z / LSB) * LSB)
    assert not inv.any() and err.max() <= error_bound(cfg)


def test_circular_vectoring_all_quadrants_and_negative_x():
    cfg = CordicConfig(mode="vectoring")
    phi = np.linspace(-math.pi, math.pi, 2001)
    x, y = 5 * np.cos(phi), 5 * np.sin(phi)
    x, y = np.round(x / LSB) * LSB, np.round(y / LSB) * LSB + 0.0
    err, inv = _run(cfg, "circular", "vectoring", x, y, np.zeros_like(x))
    assert not inv.any() and err.max() <= error_bound(cfg)
    # exactly on the negative x axis: +pi (y = +0)
    *_, z, inv = cordic_model(cfg, [-(1 << 20)], [0], [0])
    assert not inv[0] and abs(z[0] * LSB - math.pi) <= error_bound(cfg) * LSB


@pytest.mark.parametrize("f", ["circular", "hyperbolic", "linear"])
def test_vectoring_tiny_vectors_keep_full_angle_accuracy(f):
    """Vectors of 1..64 LSB: angle error <= 2 LSB thanks to the input normalisation."""
    cfg = CordicConfig(function=f, mode="vectoring")
    rng = np.random.default_rng(3)
    xi = rng.integers(1, 65, 4000) * rng.choice([-1, 1], 4000)
    a, b = cfg.schedule.hyp_ratio
    ratio = {"circular": 4.0, "linear": 2.0, "hyperbolic": a / b}[f]
    yi = np.round(np.abs(xi) * rng.uniform(-ratio, ratio, 4000)).astype(np.int64)
    if f == "hyperbolic":
        yi = np.clip(yi, -((a * np.abs(xi)) // b), (a * np.abs(xi)) // b)
    mx, my, mz, inv = cordic_model(cfg, xi, yi, np.zeros_like(xi))
    assert not inv.any()
    _, _, gz = cordic_golden(f, "vectoring", xi * LSB, yi * LSB, 0.0)
    assert np.abs(mz * LSB - gz).max() / LSB <= min(2.0, error_bound(cfg))
    # the smallest vectors: (1, 0), (1, 1), (-1, 1) LSB
    _, _, z, inv = cordic_model(CordicConfig(mode="vectoring"), [1, 1, -1], [0, 1, 1], [0, 0, 0])
    assert not inv.any()
    assert np.abs(z * LSB - np.array([0, math.pi / 4, 3 * math.pi / 4])).max() <= 1 * LSB


def test_zero_vector_is_invalid():
    for f in FUNCTIONS:
        *_, inv = cordic_model(CordicConfig(function=f, mode="vectoring"), [0], [0], [0])
        assert inv[0], f


def test_hyperbolic_domain_edges_flagged():
    cfg = CordicConfig(function="hyperbolic")
    zlim = cfg.schedule.zlim["hyperbolic"] / 2 ** cfg.schedule.Fz
    assert 1.1 < zlim < 1.13                      # published ~1.118
    z = np.array([zlim - 2 * LSB, -(zlim - 2 * LSB), zlim + 2 * LSB, -(zlim + 2 * LSB), 2.0, -3.0])
    err, inv = _run(cfg, "hyperbolic", "rotation", np.full(6, 1.0), np.full(6, 0.25), z)
    assert inv.tolist() == [False, False, True, True, True, True]
    assert err[:2].max() <= error_bound(cfg)
    v = CordicConfig(function="hyperbolic", mode="vectoring")
    assert v.schedule.hyp_ratio == (4, 5)           # |y/x| <= 0.8 (limit tanh(1.118) = 0.807)
    xi = np.array([5 << 18, 5 << 18, 5 << 18, -(5 << 18), 1 << 20])
    yi = np.array([4 << 18, (4 << 18) + 1, -(4 << 18) - 1, -(4 << 18), 1 << 20])
    *_, inv = cordic_model(v, xi, yi, np.zeros(5, dtype=np.int64))
    assert inv.tolist() == [False, True, True, False, True]


def test_linear_domain_edges_flagged():
    r = CordicConfig(function="linear")
    err, inv = _run(r, "linear", "rotation", np.full(4, 1.5), np.full(4, 0.5),
                    np.array([2.0, -2.0, 2.0 + LSB, -2.0 - LSB]))
    assert inv.tolist() == [False, False, True, True] and err[:2].max() <= error_bound(r)
    v = CordicConfig(function="linear", mode="vectoring")
    *_, inv = cordic_model(v, [1000, 1000, -1000, 0], [2000, 2001, 2000, 5], [0, 0, 0, 0])
    assert inv.tolist() == [False, True, False, True]


def test_overflow_raises_invalid_never_wraps():
    cfg = CordicConfig()
    fmt = cfg.fmt
    # rotating (7, 7) by 0 fits; by pi/4 gives x' = 0, y' = 9.9 > 8: flagged
    xi, yi, zi = fmt.to_int([7, 7]), fmt.to_int([7, 7]), fmt.to_int([0, math.pi / 4])
    *_, inv = cordic_model(cfg, xi, yi, zi)
    assert inv.tolist() == [False, True]
    v = CordicConfig(mode="vectoring")
    # magnitude 9.9 > 8: flagged; z + pi beyond 8: flagged
    *_, inv = cordic_model(v, fmt.to_int([7, -1, 1]), fmt.to_int([7, 0.1, 0]),
                           fmt.to_int([0, 6.0, 6.0]))
    assert inv.tolist() == [True, True, False]


def test_in_domain_and_sample_domain_agree():
    for f, m in PAIRS:
        cfg = CordicConfig(function=f, mode=m)
        x, y, z = sample_domain(cfg, f, m, 500, np.random.default_rng(1))
        assert in_domain(cfg, f, m, x, y, z).all()
        assert np.all(np.round(x / LSB) * LSB == x)
    assert not in_domain(CordicConfig(), "circular", "rotation", 1.0, 0.0, 3.2)


def test_model_rejects_bad_inputs():
    cfg = CordicConfig()
    with pytest.raises(ValueError, match="x"):
        cordic_model(cfg, [1 << 23], [0], [0])
    with pytest.raises(ValueError, match="function"):
        cordic_model(cfg, [1], [0], [0], function=["circular"])
    with pytest.raises(ValueError, match="mode"):
        cordic_model(CordicConfig(mode="runtime"), [1], [0], [0])
    with pytest.raises(ValueError, match="integer"):
        cordic_model(cfg, [0.5], [0], [0])


@pytest.mark.parametrize("m", MODES)
@pytest.mark.parametrize("comp", ["multiply", "interleaved", "none"])
def test_hyperbolic_extension_widens_domain_within_bound(m, comp):
    cfg = CordicConfig(function="hyperbolic", mode=m, hyperbolic_extension=1, compensation=comp)
    r = measure_accuracy(cfg, n=20_000, seed=8)
    assert r["invalid"] == 0 and r["max_lsb"] <= r["bound_lsb"] <= 1.0
    if m == "rotation":
        # |z| up to 2.09 (standard schedule: 1.118), flagged just beyond
        zl = cfg.schedule.zlim["hyperbolic"] / 2 ** cfg.schedule.Fz
        z = np.array([2.0, -2.0, zl - 2 * LSB, zl + 2 * LSB, -zl - 2 * LSB])
        err, inv = _run(cfg, "hyperbolic", m, np.full(5, 0.5), np.full(5, -0.25), z)
        assert inv.tolist() == [False, False, False, True, True]
        assert err[:3].max() <= error_bound(cfg)
    else:
        a, b = cfg.schedule.hyp_ratio
        xi = np.array([b << 10, b << 10, b << 10])
        yi = np.array([a << 10, -(a << 10), (a << 10) + 1])
        _, _, z, inv = cordic_model(cfg, xi, yi, np.zeros(3, dtype=np.int64))
        assert inv.tolist() == [False, False, True]
        assert abs(z[0] * LSB - math.atanh(a / b)) <= error_bound(cfg) * LSB
