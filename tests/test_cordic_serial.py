"""Word-serial CORDIC PE: slot-plan hazards, cycle count, and the 24-bit PE of each fixed
function and mode (the IK pipeline's PEs) against the bit-exact model, back to back.

The small cross-product (every function x mode x compensation at 12 bits) is in
tests/test_cordic_rtl.py; here the default 24-bit PEs run with inputs offered in every cycle and
results taken at once, so that a sample is accepted exactly every ``period`` cycles.
"""

import itertools

import numpy as np
import pytest

from hdl.cordic import CordicPE
from hdl.cordic_config import CordicConfig
from hdl.cordic_schedule import serial_slots
from sim.bitexact.cordic import cordic_model
from sim.testbench import run_stream

PLAN_CONFIGS = [dict(function=f, mode=md, compensation=c)
                for f, md, c in itertools.product(
                    ["circular", "linear", "hyperbolic", "runtime"],
                    ["rotation", "vectoring", "runtime"],
                    ["none", "multiply", "interleaved"])]
PLAN_CONFIGS += [dict(function="hyperbolic", mode="runtime", hyperbolic_extension=1),
                 dict(function="runtime", mode="runtime", hyperbolic_extension=1),
                 dict(width=16, frac=13, iterations=8)]


def _slots(cfg):
    s = cfg.schedule
    return serial_slots(s.ops, s.functions, s.normalise, "rotation" in s.modes)


@pytest.mark.parametrize("kw", PLAN_CONFIGS, ids=lambda kw: "-".join(map(str, kw.values())))
def test_slot_plan_has_no_read_after_write_hazard(kw):
    """The adder of slot k runs in the shift cycle of slot k + 1: that slot must not read the
    register being written -- unless both belong to one op, whose terms both come from the state
    before it (what the op means)."""
    cfg = CordicConfig(architecture="serial", **kw)
    slots = _slots(cfg)
    for prev, cur in zip(slots, slots[1:]):
        if cur.src is None or prev.dst is None or prev.op == cur.op >= 0:
            continue
        assert cur.src != prev.dst, (kw, prev, cur)
        # xs / ys are copies of x / y made by the slot that reads them (first compensation term)
        assert not (cur.src in ("xs", "ys") and cur.src[0] == prev.dst), (kw, prev, cur)


@pytest.mark.parametrize("kw", PLAN_CONFIGS[:12], ids=lambda kw: "-".join(map(str, kw.values())))
def test_slot_plan_z_update_slots(kw):
    """Each micro-rotation updates z exactly once per sample: in its first slot for rotation (the
    next op's direction reads the new z), in its last for vectoring (its direction is registered
    by then); every op's terms are one slot each."""
    cfg = CordicConfig(architecture="serial", **kw)
    s = cfg.schedule
    slots = _slots(cfg)
    for i, op in enumerate(s.ops):
        own = [sl for sl in slots if sl.op == i]
        if op.kind != "rot":
            assert not any(sl.zupd or sl.zupd_vec for sl in own)
            continue
        assert sum(sl.zupd for sl in own) == 1 and own[0].zupd and own[0].first
        assert sum(sl.zupd_vec for sl in own) == 1 and own[-1].zupd_vec
        assert len(own) == (1 if all(f == "linear" for f in op.angle) else 2)


PE_CONFIGS = [dict(function="circular", mode="rotation"),
              dict(function="circular", mode="vectoring"),
              dict(function="linear", mode="rotation"),
              dict(function="linear", mode="vectoring"),
              dict(function="hyperbolic", mode="rotation"),
              dict(function="hyperbolic", mode="vectoring", hyperbolic_extension=1)]


def _inputs(cfg, n, seed):
    rng = np.random.default_rng(seed)
    w = cfg.width
    lo, hi = -(1 << (w - 1)), (1 << (w - 1)) - 1
    cols = [rng.integers(lo, hi + 1, n) >> rng.integers(0, w - 1, n) for _ in range(3)]
    # edge values: the extremes, zero, +-pi and +-pi/2 in z
    pi_code = round(np.pi * 2 ** cfg.frac)
    edge = np.array([lo, hi, 0, 1, -1, pi_code, -pi_code, pi_code // 2, -(pi_code // 2)])
    for c in cols:
        c[:len(edge)] = rng.permutation(edge)
    return cols


@pytest.mark.parametrize("kw", PE_CONFIGS, ids=lambda kw: "-".join(map(str, kw.values())))
def test_24bit_pe_back_to_back_matches_model(kw):
    cfg = CordicConfig(architecture="serial", **kw)
    n = 10
    x, y, z = _inputs(cfg, n, seed=len(str(kw)))
    inputs = [{"x": int(a), "y": int(b), "z": int(c)} for a, b, c in zip(x, y, z)]
    run = run_stream(CordicPE(cfg), inputs, in_valid_prob=1.0, out_ready_prob=1.0)
    mx, my, mz, mi = cordic_model(cfg, x, y, z)
    for name, ref in (("x", mx), ("y", my), ("z", mz), ("invalid", mi.astype(np.int64))):
        got = run.column(name)
        bad = np.nonzero(got != ref)[0]
        assert bad.size == 0, (kw, name, inputs[bad[0]], got[bad[0]], ref[bad[0]])
    assert set(run.latencies) == {cfg.latency}
    assert set(np.diff(run.in_cycles)) == {cfg.period}


def test_cycle_counts_of_the_default_pes():
    """Cycles per sample of the 24-bit PEs: accept 1, fold 2, [normalise 3], first operand 1, one
    per slot, drain 1, output 1 -- the figures docs/cordic.md quotes."""
    rot = CordicConfig(architecture="serial")
    vec = CordicConfig(architecture="serial", mode="vectoring")
    assert rot.period == 1 + 2 + 1 + len(_slots(rot)) + 2
    assert vec.period == 1 + 2 + 3 + 1 + len(_slots(vec)) + 2
    # 14 micro-rotations (2 slots each), correction: load + 9 digits + 2 waits + 2 terms, 11
    # compensation terms (2 slots each), output rounding of x and y
    assert len(_slots(rot)) == 2 * 14 + (1 + 9 + 2) + 2 + 2 * 11 + 2
    assert rot.period == 72
