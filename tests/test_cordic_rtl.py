"""RTL (Amaranth simulation) == bit-exact model, bit for bit; flow control; VCD.

The big cross-product (function x mode x architecture x compensation, runtime selection included)
runs at a reduced 12-bit / 8-fraction / 12-iteration PE with a few dozen vectors each; the default
24-bit PE is checked on fewer vectors.
"""

import zlib

import numpy as np
import pytest

from robocordic.gen.emit import emit_verilog
from robocordic.gen.cordic_eval import full_range_codes, model_mismatches, runtime_codes, stimulus_rows
from robocordic.hdl.cordic import CordicPE
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.sim.bitexact.cordic import cordic_model, error_bound
from robocordic.sim.testbench import run_stream

SMALL = dict(width=12, frac=8, iterations=12)


def _vectors(cfg, n, seed):
    """Random codes (full range, small magnitudes, edge values) + runtime selections."""
    rng = np.random.default_rng(seed)
    x, y, z = full_range_codes(cfg, n, rng, edge_fraction=0.25, magnitudes="log")
    sel = runtime_codes(cfg, n, rng)
    return x, y, z, sel, stimulus_rows(x, y, z, sel)


def _check(cfg, n, seed=0, **kw):
    x, y, z, sel, inputs = _vectors(cfg, n, seed)
    run = run_stream(CordicPE(cfg), inputs, seed=seed, **kw)
    assert len(run.outputs) == n
    bad = model_mismatches(cfg, run, x, y, z, sel)
    assert bad.size == 0, (cfg, inputs[bad[0]], run.outputs[bad[0]])
    return run


FUNCS = ["circular", "linear", "hyperbolic", "runtime"]
MODES = ["rotation", "vectoring", "runtime"]
COMPS = ["none", "multiply", "interleaved"]


@pytest.mark.parametrize("comp", COMPS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("function", FUNCS)
def test_unrolled_matches_model(function, mode, comp):
    cfg = CordicConfig(**SMALL, function=function, mode=mode, compensation=comp)
    run = _check(cfg, 24, seed=zlib.crc32(f"{function}{mode}{comp}".encode()) % 97)
    assert set(run.latencies) == {cfg.latency}
    assert run.in_cycles == list(range(len(run.in_cycles)))      # one sample per cycle


@pytest.mark.parametrize("comp", COMPS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("function", FUNCS)
def test_serial_matches_model(function, mode, comp):
    cfg = CordicConfig(**SMALL, function=function, mode=mode, compensation=comp,
                       architecture="serial")
    run = _check(cfg, 8, seed=zlib.crc32(f"{function}{mode}{comp}".encode()) % 89)
    assert set(run.latencies) == {cfg.latency}
    assert set(np.diff(run.in_cycles)) == {cfg.period}


@pytest.mark.parametrize("extra", [dict(rounding="truncate"), dict(stages_per_register=3),
                                   dict(stages_per_register=2, compensation="interleaved",
                                        function="runtime", mode="runtime"),
                                   dict(guard=2, rounding="truncate", mode="vectoring"),
                                   dict(correction=False, function="runtime", mode="runtime"),
                                   dict(correction=False, architecture="serial", mode="runtime"),
                                   dict(hyperbolic_extension=1, function="runtime", mode="runtime"),
                                   dict(hyperbolic_extension=1, function="hyperbolic",
                                        mode="runtime", architecture="serial",
                                        compensation="interleaved"),
                                   # serial, correction products wider than x/y (pre-shifted)
                                   dict(width=16, frac=13, iterations=8, architecture="serial"),
                                   dict(width=16, frac=13, iterations=8, architecture="serial",
                                        function="linear")])
def test_variants_match_model(extra):
    cfg = CordicConfig(**{**SMALL, **extra})
    run = _check(cfg, 30, seed=4)
    assert set(run.latencies) == {cfg.latency}


@pytest.mark.parametrize("arch", ["unrolled", "serial"])
def test_default_width_matches_model(arch):
    cfg = CordicConfig(architecture=arch, function="runtime", mode="runtime")
    _check(cfg, 16 if arch == "unrolled" else 6, seed=7)


@pytest.mark.parametrize("arch", ["unrolled", "serial"])
def test_backpressure_loses_and_duplicates_nothing(arch):
    cfg = CordicConfig(**SMALL, architecture=arch, function="runtime", mode="runtime",
                       compensation="interleaved")
    # outputs are compared in order with the model: a lost or duplicated sample shifts them
    run = _check(cfg, 60 if arch == "unrolled" else 16, seed=9, in_valid_prob=0.6,
                 out_ready_prob=0.4)
    assert len(run.in_cycles) == len(run.out_cycles)
    assert all(o - i >= cfg.latency for i, o in zip(run.in_cycles, run.out_cycles))


def test_vcd_written(tmp_path):
    cfg = CordicConfig(**SMALL, mode="vectoring")
    vcd = tmp_path / "cordic.vcd"
    gtkw = tmp_path / "cordic.gtkw"
    _check(cfg, 8, seed=1, vcd=vcd, gtkw=gtkw)
    assert vcd.exists() and vcd.stat().st_size > 1000
    text = vcd.read_text()
    assert "$enddefinitions" in text and "valid" in text


def test_verilog_converts():
    dut = CordicPE(CordicConfig(**SMALL, function="runtime", mode="runtime", architecture="serial"))
    text = emit_verilog(dut, name="cordic")
    assert "module cordic" in text and "i__payload" in text


def test_output_overflow_boundary_rtl_equals_model():
    """Results a few LSB either side of the port range (linear rotation y + x z near +-8): the
    output stage's overflow test (top bits of the rounded value) flags exactly as the model does,
    and flags every result beyond the range by more than the bound, none inside it."""
    cfg = CordicConfig(function="linear", mode="rotation", **SMALL)
    one = 1 << cfg.frac
    ks = np.arange(-6, 7)
    x = np.concatenate([np.full(ks.size, 4 * one), np.full(ks.size, -4 * one)])
    y = np.concatenate([4 * one + ks, -4 * one + ks])
    z = np.full(x.size, one)
    inputs = [{"x": int(a), "y": int(b), "z": int(c)} for a, b, c in zip(x, y, z)]
    run = run_stream(CordicPE(cfg), inputs)
    mx, my, mz, mi = cordic_model(cfg, x, y, z)
    for name, ref in (("x", mx), ("y", my), ("z", mz), ("invalid", mi.astype(np.int64))):
        assert list(run.column(name)) == list(ref), name
    exact = y + x                                   # y + x z in LSB (z = 1)
    hi, lo = (1 << (cfg.width - 1)) - 1, -(1 << (cfg.width - 1))
    b = error_bound(cfg)
    assert mi[(exact > hi + b) | (exact < lo - b)].all()
    assert not mi[(exact < hi - b) & (exact > lo + b)].any()
    assert mi.any() and not mi.all()


@pytest.mark.parametrize("function", ["hyperbolic", "linear"])
@pytest.mark.parametrize("arch", ["unrolled", "serial"])
def test_ratio_boundary_rtl_equals_model(arch, function):
    """Vectoring on and either side of its domain edge b |y| = a |x| (hyperbolic: (a, b) the
    schedule's ``hyp_ratio``; linear: |y| = 2 |x|), both signs of x and y, so that each of the
    ratio test's differences ax - by, ax + by is 0 for some vector: the RTL flags exactly as the
    model does, and both flag exactly x = 0 or b |y| > a |x|."""
    cfg = CordicConfig(function=function, mode="vectoring", architecture=arch, **SMALL)
    a, b = cfg.schedule.hyp_ratio if function == "hyperbolic" else (2, 1)
    ks = [1, 5, 17, 40]
    x, y = [], []
    for k in ks:
        for sx in (1, -1):
            for sy in (1, -1):
                for d in (-1, 0, 1):
                    x.append(sx * b * k)
                    y.append(sy * (a * k + d))
    x.append(0), y.append(0)
    x, y = np.array(x), np.array(y)
    z = np.zeros_like(x)
    inputs = [{"x": int(p), "y": int(q), "z": 0} for p, q in zip(x, y)]
    run = run_stream(CordicPE(cfg), inputs)
    mx, my, mz, mi = cordic_model(cfg, x, y, z)
    for name, ref in (("x", mx), ("y", my), ("z", mz), ("invalid", mi.astype(np.int64))):
        assert list(run.column(name)) == list(ref), name
    assert list(mi.astype(bool)) == list((x == 0) | (b * np.abs(y) > a * np.abs(x)))
