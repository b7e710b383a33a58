"""hdl.cordic_datapath: the combinational helpers of the PE datapath, simulated exhaustively at
small widths against their integer definitions (the ops themselves are checked through the PE
against the bit-exact model in test_cordic_rtl / test_cordic_serial)."""

import pytest
from amaranth.hdl import Module, Signal, signed
from amaranth.sim import Simulator

from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.cordic_datapath import Decode, guarded, leading_zeros, nonzero_outputs, \
    shift_term, times_const
from robocordic.hdl.cordic_schedule import shifted


def _comb(inputs, outputs, cases, check):
    """Drive ``inputs`` with each of ``cases`` and call ``check(case, values of outputs)``."""
    m = Module()
    sigs = []
    for k, v in enumerate(outputs):
        o = Signal(v.shape(), name=f"out{k}")
        m.d.comb += o.eq(v)
        sigs.append(o)

    async def bench(ctx):
        for case in cases:
            for sig, val in zip(inputs, case):
                ctx.set(sig, val)
            check(case, [ctx.get(o) for o in sigs])

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()


def test_leading_zeros_exhaustive():
    for width in (1, 5, 8):
        v = Signal(width)
        cnt, zero = leading_zeros(v)

        def check(case, got, width=width):
            (val,), (c, z) = case, got
            assert z == int(val == 0)
            if val:
                assert c == width - val.bit_length()
        _comb([v], [cnt, zero], [(i,) for i in range(1 << width)], check)


@pytest.mark.parametrize("rounding", ["nearest", "truncate"])
def test_shift_term_is_the_schedule_rounding(rounding):
    v = Signal(signed(7))
    for s in (0, 1, 3, 6, 7, 9):
        t, r = shift_term(v, s, rounding)

        def check(case, got, s=s):
            (val,), (tv, rv) = case, got
            assert tv + rv == shifted(val, s, rounding)
        _comb([v], [t, r], [(i,) for i in range(-64, 64)], check)


@pytest.mark.parametrize("c", [3, 5, 7, 31, 32, 4])
def test_times_const(c):
    v = Signal(signed(6))
    out = times_const(v, c)
    _comb([v], [out], [(i,) for i in range(-32, 32)],
          lambda case, got: got[0] == case[0] * c or pytest.fail(f"{case} * {c} != {got}"))


def test_guarded_shifts_left():
    v = Signal(signed(5))
    _comb([v], [guarded(v, 3)], [(i,) for i in range(-16, 16)],
          lambda case, got: got[0] == case[0] * 8 or pytest.fail(f"{case}: {got}"))


def test_decode_fixed_is_constant_and_runtime_follows_the_codes():
    fixed = Decode(CordicConfig(function="linear", mode="vectoring"), None, None)
    assert fixed.f is None and fixed.m is None
    assert fixed.is_f["linear"].value == 1 and fixed.is_f["circular"].value == 0
    assert fixed.vec.value == 1 and fixed.code3.value == 0
    f, md = Signal(2), Signal(1)
    dec = Decode(CordicConfig(function="runtime", mode="runtime"), f, md)
    flags = [dec.is_f["circular"], dec.is_f["linear"], dec.is_f["hyperbolic"], dec.code3, dec.vec]

    def check(case, got):
        code, mode = case
        assert got == [int(code == 0), int(code == 1), int(code >= 2), int(code == 3), mode]
    _comb([f, md], flags, [(c, k) for c in range(4) for k in range(2)], check)


def test_nonzero_outputs():
    assert nonzero_outputs(CordicConfig()) == ["x", "y"]
    assert nonzero_outputs(CordicConfig(mode="vectoring")) == ["x", "z"]
    assert nonzero_outputs(CordicConfig(mode="runtime")) == ["x", "y", "z"]
