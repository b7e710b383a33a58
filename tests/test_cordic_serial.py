"""Word-serial CORDIC PE: slot-plan hazards, cycle count, and the 24-bit PE of each fixed
function and mode (the IK pipeline's PEs) against the bit-exact model, back to back.

The small cross-product (every function x mode x compensation at 12 bits) is in
tests/test_cordic_rtl.py; here the default 24-bit PEs run with inputs offered in every cycle and
results taken at once, so that a sample is accepted exactly every ``period`` cycles.
"""

import inspect
import itertools

import numpy as np
import pytest
from amaranth.hdl import Fragment

from robocordic.gen.cordic_eval import full_range_codes, model_mismatches, runtime_codes, stimulus_rows
from robocordic.hdl.cordic import CordicPE
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.cordic_schedule import serial_slots
from robocordic.hdl.cordic_serial import SLOT_DST, SLOT_SRC, max_shift, slot_row
from robocordic.hdl.ecp5 import ECP5Tech
from robocordic.sim.bitexact.cordic import cordic_model
from robocordic.sim.testbench import run_stream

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


def _stimulus(cfg, n, seed):
    """Codes with every edge value first (the extremes, zero, +-pi and +-pi/2 in z), random
    runtime selectors (function code 3 is flagged invalid) and the payload rows:
    ``(x, y, z, sel, rows)``."""
    x, y, z = full_range_codes(cfg, n, np.random.default_rng(seed), edges_first=True, magnitudes="log")
    sel = runtime_codes(cfg, x.size, np.random.default_rng(5))
    return x, y, z, sel, stimulus_rows(x, y, z, sel)


def _assert_matches_model(cfg, run, x, y, z, sel, rows, context):
    """Every output field of ``run`` equals the bit-exact model, sample by sample, in order."""
    bad = model_mismatches(cfg, run, x, y, z, sel)
    assert bad.size == 0, (context, rows[bad[0]], run.outputs[bad[0]])


@pytest.mark.parametrize("kw", PE_CONFIGS, ids=lambda kw: "-".join(map(str, kw.values())))
def test_24bit_pe_back_to_back_matches_model(kw):
    cfg = CordicConfig(architecture="serial", **kw)
    n = 10
    x, y, z, sel, inputs = _stimulus(cfg, n, seed=len(str(kw)))
    run = run_stream(CordicPE(cfg), inputs, in_valid_prob=1.0, out_ready_prob=1.0)
    _assert_matches_model(cfg, run, x, y, z, sel, inputs, kw)
    assert set(run.latencies) == {cfg.latency}
    assert set(np.diff(run.in_cycles)) == {cfg.period}


# (config, the ECP5 structure with the direction in the adder or the portable one)
THREAD_CONFIGS = [(dict(), False), (dict(mode="vectoring"), True),
                  (dict(width=12, frac=8, iterations=12, function="runtime", mode="runtime"), True),
                  (dict(width=12, frac=8, iterations=12, function="linear"), False),
                  (dict(width=12, frac=8, iterations=12, function="hyperbolic", mode="runtime",
                        hyperbolic_extension=1, compensation="interleaved"), True)]


@pytest.mark.parametrize("kw,sub_in_adder", THREAD_CONFIGS,
                         ids=lambda v: "-".join(map(str, v.values())) or "default"
                         if isinstance(v, dict) else ("adder" if v else "shift"))
def test_two_thread_pe_matches_model(kw, sub_in_adder):
    """threads=2: the same results as the model, in input order, under random valid / ready and
    back to back; back to back two samples enter a cycle apart, then one per thread every
    ``latency`` cycles, each ``latency = 2 L`` cycles in the PE."""
    cfg = CordicConfig(architecture="serial", threads=2, **kw)
    one = cfg.replace(threads=1)
    x, y, z, sel, inputs = _stimulus(cfg, 12, seed=11)
    for probs in ((1.0, 1.0), (0.7, 0.4)):
        pe = CordicPE(cfg, sub_in_adder=sub_in_adder)
        run = run_stream(pe, inputs, in_valid_prob=probs[0], out_ready_prob=probs[1], seed=4)
        _assert_matches_model(cfg, run, x, y, z, sel, inputs, (kw, probs))
        assert min(run.latencies) == cfg.latency == 2 * one.latency
        if probs == (1.0, 1.0):
            assert set(run.latencies) == {cfg.latency}
            gaps = np.diff(run.in_cycles).tolist()
            assert gaps == [1, cfg.latency - 1] * (len(gaps) // 2) + [1] * (len(gaps) % 2)


def test_cycle_counts_of_the_default_pes():
    """Cycles per sample of the 24-bit PEs: accept 1, fold 2, [normalise 3], first operand 1, one
    per slot, drain 1, output 1 -- the figures docs/cordic.md quotes."""
    rot = CordicConfig(architecture="serial")
    vec = CordicConfig(architecture="serial", mode="vectoring")
    assert rot.period == 1 + 2 + 1 + len(_slots(rot)) + 2
    assert vec.period == 1 + 2 + 3 + 1 + len(_slots(vec)) + 2
    # 2 slots per micro-rotation and per compensation op (CSD term or scale factor), the
    # correction: load + one per radix-4 digit of zc + 2 waits + 2 terms, the output rounding of x
    # and y (rotation) or x (vectoring)
    for cfg, corr_out in ((rot, 2 + 2), (vec, 1)):
        ops = cfg.schedule.ops
        n_rot = sum(op.kind == "rot" for op in ops)
        n_comp = sum(op.kind in ("csd", "scale") for op in ops)
        corr = [op for op in ops if op.kind == "corr"]
        mul = 1 + (corr[0].zbits + 1) // 2 + 2 if corr else 0
        assert len(_slots(cfg)) == 2 * n_rot + mul + 2 * n_comp + corr_out
    assert rot.schedule.n_rot == 14 and vec.schedule.n_rot == 24


@pytest.mark.parametrize("kw", [dict(width=12, frac=8, iterations=12, function="runtime",
                                     mode="runtime"),
                                dict(width=12, frac=8, iterations=12, function="linear"),
                                dict(width=12, frac=8, iterations=12, function="linear",
                                     mode="vectoring"),
                                dict(width=12, frac=8, iterations=12, function="hyperbolic",
                                     mode="runtime", hyperbolic_extension=1,
                                     compensation="interleaved"),
                                dict(function="circular", mode="vectoring"),
                                dict(function="circular", mode="rotation")],
                         ids=lambda kw: "-".join(map(str, kw.values())))
def test_direction_in_adder_structure_matches_model(kw):
    """The ECP5 structure (direction applied in the adder, no pre-shift of the shift operand),
    simulated with the behavioural add/sub: the same values and cycles as the model / schedule."""
    cfg = CordicConfig(architecture="serial", **kw)
    pe = CordicPE(cfg, sub_in_adder=True)
    x, y, z, sel, inputs = _stimulus(cfg, 12, seed=3)
    run = run_stream(pe, inputs, in_valid_prob=0.8, out_ready_prob=0.7, seed=2)
    _assert_matches_model(cfg, run, x, y, z, sel, inputs, kw)
    # (random back-pressure: a result may wait to be taken)
    assert min(run.latencies) == cfg.latency


def test_compensation_form_of_serial_pes():
    """Fixed-function serial PEs compensate 1/K by trailing factors (1 + g 2^-k), one slot pair
    each (as the unrolled PE); a runtime-function serial PE keeps the CSD sum, whose term count is
    smaller than the union of its functions' factors.  The cycle counts docs/cordic.md quotes."""
    for kw in (dict(), dict(mode="vectoring"), dict(function="hyperbolic")):
        ops = CordicConfig(architecture="serial", **kw).schedule.ops
        assert any(op.kind == "scale" for op in ops) and not any(op.kind == "csd" for op in ops)
    rt = CordicConfig(architecture="serial", function="runtime", mode="runtime")
    assert any(op.kind == "csd" for op in rt.schedule.ops)
    assert not any(op.kind == "scale" for op in rt.schedule.ops)
    assert CordicConfig(architecture="serial").period == 64   # 8 -> 7 factors with the 1/16-LSB compensation tolerance
    assert CordicConfig(architecture="serial", mode="vectoring").period == 72
    assert rt.period == 98


@pytest.mark.parametrize("sub_in_adder", [False, True])
def test_fold_at_the_half_pi_boundaries_matches_model(sub_in_adder):
    """The serial fold decides |z| > pi/2 with one chain, (z ^ s) + s - (pi/2 + 1) >= 0 (s the
    sign), where the model compares z > pi/2 and z < -pi/2: every input code within 4 LSB of
    +-pi/2 and +-pi (rotation, runtime mode so that vectoring samples pass the same fold)."""
    cfg = CordicConfig(width=12, frac=8, iterations=10, architecture="serial", mode="runtime")
    pe = CordicPE(cfg, sub_in_adder=sub_in_adder)
    half = round(np.pi / 2 * 2 ** cfg.frac)
    full = round(np.pi * 2 ** cfg.frac)
    zs = np.array([c + d for c in (half, -half, full, -full) for d in range(-4, 5)])
    zs = np.clip(zs, -(1 << (cfg.width - 1)), (1 << (cfg.width - 1)) - 1)
    n = zs.size
    rng = np.random.default_rng(11)
    x = rng.integers(-300, 300, n)
    y = rng.integers(-300, 300, n)
    mode = np.arange(n) % 2
    inputs = [{"x": int(a), "y": int(b), "z": int(c), "mode": int(md)}
              for a, b, c, md in zip(x, y, zs, mode)]
    run = run_stream(pe, inputs, in_valid_prob=1.0, out_ready_prob=1.0)
    mx, my, mz, mi = cordic_model(cfg, x, y, zs, mode=mode)
    for name, ref in (("x", mx), ("y", my), ("z", mz), ("invalid", mi.astype(np.int64))):
        got = run.column(name)
        bad = np.nonzero(got != ref)[0]
        assert bad.size == 0, (name, inputs[bad[0]], got[bad[0]], ref[bad[0]])


@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")   # never elaborated
def test_structure_choices_are_keyword_only_constructor_arguments():
    cfg = CordicConfig(architecture="serial")
    pe = CordicPE(cfg)
    pe._MustUse__silence = True
    assert pe.sub_in_adder is False and pe.cell_instances is False
    pe = CordicPE(cfg, sub_in_adder=True, cell_instances=True)
    pe._MustUse__silence = True
    assert pe.sub_in_adder is True and pe.cell_instances is True
    params = inspect.signature(CordicPE).parameters
    assert all(params[k].kind is inspect.Parameter.KEYWORD_ONLY
               for k in ("sub_in_adder", "cell_instances"))


@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")   # the refused instance
def test_cell_instances_need_one_thread():
    pe = CordicPE(CordicConfig(architecture="serial", threads=2), cell_instances=True)
    with pytest.raises(ValueError, match="cell_instances needs threads=1"):
        Fragment.get(pe, ECP5Tech())


def test_rom_rows_of_a_micro_rotation():
    """The control ROM row of each slot of a micro-rotation: y's slot adds sigma T(x), x's slot
    subtracts m sigma T(y) (disabled for linear), both with the op's shift."""
    cfg = CordicConfig(architecture="serial", function="runtime", mode="runtime")
    s = cfg.schedule
    slots = _slots(cfg)
    k = next(i for i, sl in enumerate(slots) if sl.op >= 0 and s.ops[sl.op].kind == "rot"
             and s.ops[sl.op].shift == 3)
    for sl in slots[k:k + 2]:
        for fname in ("circular", "linear", "hyperbolic"):
            row = slot_row(s, sl, fname)
            assert row["sh"] == 3 and row["dir"] == 1
            assert row["src"] == SLOT_SRC[sl.src] and row["dst"] == SLOT_DST[sl.dst]
            if sl.dst == "x":
                assert row["en"] == int(fname != "linear")
                assert row["inv"] == int(fname != "circular")
            else:
                assert row["en"] == 1 and row["inv"] == 1
    assert slot_row(s, None, None)["en"] == 0
    assert max_shift(s) <= s.xw


def _run_with_late_ready(pe, inputs, max_cycles):
    """A source offering ``inputs`` back to back and a consumer that raises ``o.ready`` in the cycle
    after it sees ``o.valid`` (and drops it after each transfer); every cycle checks the stream
    contract on ``o`` (``o.valid`` and ``o.payload`` held until ``o.ready``).  Returns the run
    (outputs in order) and the cycles between each result's first ``o.valid`` and its transfer."""
    from amaranth.sim import Simulator
    from robocordic.sim.stream_run import StreamRun
    run = StreamRun(outputs=[], in_cycles=[], out_cycles=[], cycles=0, seconds=0.0)
    waits = []

    async def bench(ctx):
        sent, ready, waiting_since, held = 0, 0, None, None
        for cycle in range(max_cycles):
            if sent < len(inputs):
                for key, v in inputs[sent].items():
                    ctx.set(getattr(pe.i.payload, key), v)
            ctx.set(pe.i.valid, int(sent < len(inputs)))
            ctx.set(pe.o.ready, ready)
            _, _, i_ready, o_valid, payload = await ctx.tick().sample(pe.i.ready, pe.o.valid,
                                                                      pe.o.payload)
            value = {k: int(getattr(payload, k)) for k in ("x", "y", "z", "invalid")}
            if held is not None:
                assert o_valid and value == held, ("o.valid / o.payload not held", cycle)
            if sent < len(inputs) and i_ready:
                sent += 1
            if o_valid and waiting_since is None:
                waiting_since = cycle
            if o_valid and ready:
                run.outputs.append(value)
                waits.append(cycle - waiting_since)
                waiting_since, held = None, None
                if len(run.outputs) == len(inputs):
                    return
            elif o_valid:
                held = value
            ready = int(o_valid and not ready)
        raise AssertionError(f"{len(run.outputs)} of {len(inputs)} results in {max_cycles} cycles")

    sim = Simulator(pe)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    return run, waits


@pytest.mark.parametrize("kw", [dict(), dict(mode="vectoring")], ids=["rotation", "vectoring"])
def test_two_thread_pe_serves_a_consumer_that_answers_valid_a_cycle_late(kw):
    """threads=2 under a consumer whose ``o.ready`` follows ``o.valid`` by a cycle: the result
    waits with ``o.valid`` and its payload held (the ``lib.stream`` rule), is taken in the next
    cycle -- whichever thread's cycle that is -- and every result equals the bit-exact model, in
    input order."""
    cfg = CordicConfig(architecture="serial", threads=2, width=12, frac=8, iterations=10, **kw)
    x, y, z, sel, inputs = _stimulus(cfg, 8, seed=3)
    run, waits = _run_with_late_ready(CordicPE(cfg), inputs, max_cycles=8 * cfg.latency)
    _assert_matches_model(cfg, run, x, y, z, sel, inputs, kw)
    assert waits == [1] * len(inputs)
