"""hdl.credit: the credit rule and the FIFO's own contract (the PE and IK pipeline tests exercise it
in place: tests/test_cordic_flow.py, tests/test_pipeline.py)."""

import gc

import pytest
from amaranth.sim import Simulator

from hdl.credit import CreditFifo, credits_for


def test_credits_for():
    # a sample holds its credit latency + 1 cycles; one enters every period cycles
    assert credits_for(0) == 1 and credits_for(31) == 32
    assert credits_for(709, 85) == 9 and credits_for(710, 85) == 9 and credits_for(764, 85) == 9
    assert credits_for(765, 85) == 10
    with pytest.raises(ValueError, match="period >= 1"):
        credits_for(10, 0)


@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")   # the refused instance
def test_bad_credits_name_the_parameter():
    with pytest.raises(ValueError, match="credits must be an integer >= 1") as refused:
        CreditFifo(8, 0)
    del refused                  # collect the refused instance here, under this test's filter
    gc.collect()


def test_holds_every_credited_result_in_order():
    """With the sink stalled, every credited write is kept (the +1 entry), then read in order."""
    dut = CreditFifo(8, credits=5)
    got, credit = [], []

    async def bench(ctx):
        for k in range(5):                       # five accepted samples, written back to back
            ctx.set(dut.take_in, 1)
            ctx.set(dut.w_en, 1)
            ctx.set(dut.w_data, 10 + k)
            await ctx.tick()
        ctx.set(dut.take_in, 0)
        ctx.set(dut.w_en, 0)
        credit.append(ctx.get(dut.has_credit))
        ctx.set(dut.o.ready, 1)
        for _ in range(10):
            _, _, valid, data = await ctx.tick().sample(dut.o.valid, dut.o.payload)
            if valid:
                got.append(data)
        credit.append(ctx.get(dut.has_credit))

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    assert credit == [0, 1]
    assert got == [10, 11, 12, 13, 14]
