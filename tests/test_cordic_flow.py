"""Flow control of the unrolled CORDIC PE (``CordicConfig.flow_control``): credit, stall, none.

Every run compares the outputs, in order, with the bit-exact model: a lost, duplicated or
corrupted sample fails the comparison.
"""

import numpy as np
import pytest
from amaranth.hdl import Const
from amaranth.sim import Simulator

from robocordic.gen.cordic_eval import full_range_codes, model_mismatches, runtime_codes, stimulus_rows
from robocordic.hdl.cordic import CordicPE
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.credit import comb_read_fits, credits_for
from robocordic.sim.bitexact.cordic import cordic_model
from robocordic.sim.testbench import run_stream

SMALL = dict(width=12, frac=8, iterations=12)


def _inputs(cfg, n, seed):
    rng = np.random.default_rng(seed)
    x, y, z = full_range_codes(cfg, n, rng)
    sel = runtime_codes(cfg, n, rng)
    return x, y, z, sel, stimulus_rows(x, y, z, sel)


def _check_against_model(cfg, run, x, y, z, sel):
    bad = model_mismatches(cfg, run, x, y, z, sel)
    assert bad.size == 0, (cfg, bad[:5])


@pytest.mark.parametrize("flow", ["credit", "stall"])
@pytest.mark.parametrize("in_p,out_p", [(1.0, 1.0), (0.7, 0.5), (1.0, 0.2)])
def test_backpressure_matches_model(flow, in_p, out_p):
    cfg = CordicConfig(**SMALL, mode="runtime", flow_control=flow)
    x, y, z, sel, rows = _inputs(cfg, 70, seed=5)
    run = run_stream(CordicPE(cfg), rows, in_valid_prob=in_p, out_ready_prob=out_p, seed=11)
    _check_against_model(cfg, run, x, y, z, sel)
    assert min(run.latencies) >= cfg.latency
    if in_p == out_p == 1.0:            # full rate: one sample per cycle, constant latency
        assert run.in_cycles == list(range(len(rows)))
        assert set(run.latencies) == {cfg.latency}


def test_credit_latency_is_stall_latency_when_its_fifo_is_small():
    # the output FIFO is read combinationally up to COMB_READ_DEPTH entries (its memory is the
    # output register), through a register beyond (one cycle more)
    stall = CordicConfig(**SMALL, flow_control="stall")
    credit = stall.replace(flow_control="credit")
    assert comb_read_fits(credits_for(credit.latency))
    assert credit.latency == stall.latency
    big = CordicConfig(function="runtime", mode="runtime", flow_control="stall")
    assert not comb_read_fits(credits_for(big.latency))
    assert big.replace(flow_control="credit").latency == big.latency + 1


def test_credit_fills_exactly_its_credits_then_drains_in_order():
    """With the sink stalled the PE accepts exactly ``credits`` samples (its FIFO never
    overflows), then ``i.ready`` stays low; released, the results leave in order."""
    cfg = CordicConfig(**SMALL)
    pe = CordicPE(cfg)
    x, y, z, sel, rows = _inputs(cfg, pe.credits + 5, seed=3)
    ref = cordic_model(cfg, x, y, z)
    accepted, got = [], []

    async def bench(ctx):
        ctx.set(pe.o.ready, 0)
        sent = 0
        for cycle in range(3 * cfg.latency):
            ctx.set(pe.i.valid, 1)
            for k, v in rows[sent].items():
                ctx.set(pe.i.payload[k], v)
            _, _, ready = await ctx.tick().sample(pe.i.ready)
            if ready:
                accepted.append(cycle)
                sent += 1
        assert ctx.get(pe.i.ready) == 0
        ctx.set(pe.i.valid, 0)
        ctx.set(pe.o.ready, 1)
        for _ in range(2 * pe.credits):
            _, _, valid, px = await ctx.tick().sample(pe.o.valid, pe.o.payload.x)
            if valid:
                got.append(px)

    sim = Simulator(pe)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    assert len(accepted) == pe.credits == cfg.latency + 1
    assert accepted == list(range(pe.credits))
    assert got == [int(v) for v in ref[0][:pe.credits]]


def test_none_has_always_ready_streams_and_matches_model():
    cfg = CordicConfig(**SMALL, flow_control="none")
    pe = CordicPE(cfg)
    assert isinstance(pe.i.ready, Const) and isinstance(pe.o.ready, Const)
    x, y, z, sel, rows = _inputs(cfg, 40, seed=8)
    run = run_stream(pe, rows, in_valid_prob=0.6, seed=2)
    _check_against_model(cfg, run, x, y, z, sel)
    assert set(run.latencies) == {cfg.latency}
    with pytest.raises(ValueError, match="out_ready_prob must be 1"):
        run_stream(pe, rows, out_ready_prob=0.5)     # refused before it elaborates


def test_default_width_credit_matches_model_under_backpressure():
    cfg = CordicConfig()
    x, y, z, sel, rows = _inputs(cfg, 30, seed=4)
    run = run_stream(CordicPE(cfg), rows, in_valid_prob=0.8, out_ready_prob=0.6, seed=4)
    _check_against_model(cfg, run, x, y, z, sel)
