"""The normalising shift of the IK square roots: numpy codes against real arithmetic, the Amaranth
form against the numpy form on every shift a format holds, and the root it feeds."""

import math

import numpy as np
import pytest
from amaranth.hdl import Module, Signal
from amaranth.lib import data
from amaranth.sim import Simulator

from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.normalise import (NORMAL_RANGE, denormalise_hdl, denormalise_value, normalise_hdl,
                                      normalise_value, normalising_shift, shift_code_hdl, shift_range,
                                      out_of_reach, shift_code_layout)
from robocordic.sim.golden.cordic import cordic_golden

FORMATS = [FixedFormat(24, 22), FixedFormat(24, 23), FixedFormat(16, 14), FixedFormat(20, 15)]


@pytest.mark.parametrize("fmt", FORMATS, ids=str)
def test_shift_lands_in_the_normal_range(fmt):
    """Every positive code the format holds, shifted by ``4**k``, lies in [1/16, 1/4) -- the
    real-valued definition -- and the range of shifts is the format's (one LSB to the largest)."""
    kmin, kmax = shift_range(fmt)
    rng = np.random.default_rng(0)
    top = 1 << (fmt.width - 1)
    codes = np.unique(np.concatenate([1 << np.arange(fmt.width - 1), (1 << np.arange(fmt.width - 1)) - 1,
                                      rng.integers(1, top, 5000), [top - 1]]))
    codes = codes[codes > 0]
    k = normalising_shift(codes, fmt)
    v = codes * 2.0 ** -fmt.frac * 4.0 ** k
    assert k.min() == kmin and k.max() == kmax
    assert (v >= NORMAL_RANGE[0]).all() and (v < NORMAL_RANGE[1]).all()
    # the same k as in real arithmetic
    assert (k == normalising_shift(codes * 2.0 ** -fmt.frac)).all()
    # zero and negative values (out of reach) are not shifted
    assert (normalising_shift(np.array([0, -1, -top]), fmt) == 0).all()


def test_normalised_root_is_the_root():
    """hyp(w 4^k + 1/16, w 4^k - 1/16) shifted back by 2^(1-k) is sqrt(w) over twelve decades, and
    the vectoring ratio stays within 3/5 (inside the standard PE's 4/5)."""
    w = np.logspace(-12, 0, 200)
    hi = normalise_value(("normalise", 1 / 16), w, w)
    lo = normalise_value(("normalise", -1 / 16), w, w)
    assert (np.abs(lo) <= 0.6 * hi + 1e-15).all()
    root, _, _ = cordic_golden("hyperbolic", "vectoring", hi, lo, np.zeros_like(w))
    out = denormalise_value(("denormalise", 1), root, w)
    assert np.allclose(out, np.sqrt(w), rtol=1e-12, atol=0)


def _hdl_values(fmt, ref_fmt, codes, refs):
    """The Amaranth normalise (+1/16) and denormalise (x2) of ``codes`` with shift references
    ``refs``, simulated combinationally."""
    v, ref = Signal(fmt.shape), Signal(ref_fmt.shape)
    n_out, d_out = Signal(fmt.shape), Signal(fmt.shape)
    m = Module()
    code = shift_code_hdl(ref, ref_fmt)
    m.d.comb += [n_out.eq(normalise_hdl(("normalise", 1 / 16), v, code, fmt, ref_fmt)),
                 d_out.eq(denormalise_hdl(("denormalise", 1), v, code, fmt, ref_fmt))]
    got_n, got_d = [], []

    async def bench(ctx):
        for c, r in zip(codes.tolist(), refs.tolist()):
            ctx.set(v, c)
            ctx.set(ref, r)
            got_n.append(ctx.get(n_out))
            got_d.append(ctx.get(d_out))

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    return np.array(got_n), np.array(got_d)


@pytest.mark.parametrize("fmt, ref_fmt", [(FixedFormat(24, 22), FixedFormat(24, 22)),
                                          (FixedFormat(24, 23), FixedFormat(24, 21))], ids=str)
def test_hdl_equals_model(fmt, ref_fmt):
    """The Amaranth shifts (a barrel shift by the index of the first nonzero region of the reference) equal the numpy
    codes on every shift of the reference's format, both signs of the value, rounding included."""
    kmin, kmax = shift_range(ref_fmt)
    rng = np.random.default_rng(1)
    refs = []
    for k in range(kmin, kmax + 1):             # one reference per shift, near both ends
        lo = max(1, math.ceil(2.0 ** (ref_fmt.frac - 4 - 2 * k)))
        hi = min((1 << (ref_fmt.width - 1)) - 1, (1 << max(0, ref_fmt.frac - 2 - 2 * k)) - 1)
        refs += [lo, hi, int(rng.integers(lo, hi + 1))]
    refs = np.array(refs + [0, -5], dtype=np.int64)
    # values small enough that the normalised value fits (as the root's operands do)
    codes = np.array([int(rng.integers(-(1 << (fmt.frac - 3)), 1 << (fmt.frac - 3))) for _ in refs])
    codes[np.abs(codes) * 4.0 ** normalising_shift(refs, ref_fmt) >= 2 ** (fmt.frac - 3)] = 0
    got_n, got_d = _hdl_values(fmt, ref_fmt, codes, refs)
    want_n = fmt.wrap(normalise_value(("normalise", 1 / 16), codes, refs, fmt, ref_fmt))
    want_d = fmt.wrap(denormalise_value(("denormalise", 1), codes, refs, fmt, ref_fmt))
    assert (got_n == want_n).all() and (got_d == want_d).all()


def test_shift_code_flags_at_their_bounds():
    """The shift code's ``positive`` and ``out_of_reach`` (from grouped flags of the reference)
    are ``ref > 0`` and :func:`out_of_reach` on the codes around 0, the tolerance and the ends."""
    ref_fmt = FixedFormat(27, 24)
    top = 1 << (ref_fmt.width - 1)
    refs = [-top, -top + 1, -257, -256, -18, -17, -16, -15, -1, 0, 1, 2, 255, 256, top - 1]
    ref = Signal(ref_fmt.shape)
    code = data.View(shift_code_layout(ref_fmt), shift_code_hdl(ref, ref_fmt))
    got = []

    async def bench(ctx):
        for r in refs:
            ctx.set(ref, r)
            got.append((ctx.get(code.positive), ctx.get(code.out_of_reach)))

    sim = Simulator(Module())
    sim.add_testbench(bench)
    sim.run()
    want = list(zip((np.array(refs) > 0).astype(int).tolist(),
                    out_of_reach(np.array(refs), ref_fmt).astype(int).tolist()))
    assert got == want
