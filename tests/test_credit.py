"""hdl.credit: the credit rule and the FIFO's own contract (the PE and IK pipeline tests exercise it
in place: tests/test_cordic_flow.py, tests/test_pipeline.py)."""

import gc
import random

import pytest
from amaranth.sim import Simulator

from robocordic.hdl.credit import CreditFifo, credits_for, fifo_latency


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


#: (registered_read, output_register): the three forms of the FIFO
FIFO_FORMS = [(False, False), (True, False), (True, True)]
# (registered_read, output_register, read_groups, write_copies): the column-grouped read with
# both forms, and with a write enable per group
STALL_FORMS = [(*f, 1, 1) for f in FIFO_FORMS] + [(True, False, 3, 1), (True, True, 3, 1),
                                                  (True, True, 3, 3)]


@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")   # the refused instances
def test_read_groups_refusals():
    with pytest.raises(ValueError, match=r"read_groups must be an integer in 1\.\.8 \(width\)"):
        CreditFifo(8, 4, read_groups=9)
    with pytest.raises(ValueError, match="read_groups > 1 needs registered_read=True"):
        CreditFifo(8, 4, registered_read=False, read_groups=2)
    with pytest.raises(ValueError, match=r"write_copies must be 1 or read_groups \(2\), not 3"):
        CreditFifo(8, 4, read_groups=2, write_copies=3)
    gc.collect()


@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")   # the refused instance
def test_output_register_needs_registered_read():
    with pytest.raises(ValueError, match="output_register needs registered_read=True") as refused:
        CreditFifo(8, 4, registered_read=False, output_register=True)
    del refused
    gc.collect()


@pytest.mark.parametrize("registered_read, output_register, read_groups, write_copies", STALL_FORMS)
def test_fifo_behind_a_pipeline_under_random_stalls(registered_read, output_register, read_groups,
                                                    write_copies):
    """A never-stalling pipeline of ``delay`` cycles in front of the FIFO, random input valid and
    output ready: every accepted sample comes out once, in order, and the FIFO never has to
    refuse a write (the model counts what it holds: at most ``credits``, the memory's depth);
    with source and sink never stalling the credits keep the pipeline at full rate."""
    delay = 6
    # the credit rule for this pipeline's latency: the full rate at the end needs all of them
    credits = credits_for(delay + fifo_latency(registered_read, output_register))
    dut = CreditFifo(8, credits=credits, registered_read=registered_read,
                     output_register=output_register, read_groups=read_groups,
                     write_copies=write_copies)
    rng = random.Random(7)
    got, got_cycles, sent, held_max = [], [], [], [0]

    async def bench(ctx):
        pipe = [None] * delay                   # pipe[0]: written into the FIFO this cycle
        held = 0                                # results written and not yet taken
        for cyc in range(600):
            full_rate = cyc >= 400              # the last part: source and sink never stall
            valid = 1 if full_rate else rng.random() < 0.7
            ready = 1 if full_rate else (rng.random() < 0.5 if cyc > 20 else 0)
            ctx.set(dut.o.ready, ready)
            take = valid and ctx.get(dut.has_credit)
            ctx.set(dut.take_in, take)
            w = pipe[0]
            ctx.set(dut.w_en, (1 << write_copies) - 1 if w is not None else 0)   # all copies
            ctx.set(dut.w_data, 0 if w is None else w)
            if w is not None:
                held += 1
            if ctx.get(dut.o.valid) and ready:
                got.append(ctx.get(dut.o.payload))
                got_cycles.append(cyc)
                held -= 1
            held_max[0] = max(held_max[0], held)
            pipe = pipe[1:] + [len(sent) & 0xff if take else None]
            if take:
                sent.append(len(sent) & 0xff)
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    in_flight = len(sent) - len(got)
    assert got == sent[:len(got)] and in_flight <= credits + delay
    assert held_max[0] <= credits
    # full rate at the end: one result per cycle once the credits circulate
    tail = got_cycles[-50:]
    assert tail == list(range(tail[0], tail[0] + 50))


@pytest.mark.parametrize("registered_read, output_register", FIFO_FORMS)
def test_latency_on_an_idle_fifo(registered_read, output_register):
    dut = CreditFifo(8, credits=3, registered_read=registered_read, output_register=output_register)
    seen = []

    async def bench(ctx):
        ctx.set(dut.o.ready, 1)
        ctx.set(dut.take_in, 1)
        ctx.set(dut.w_en, 1)
        ctx.set(dut.w_data, 0x5a)
        await ctx.tick()
        ctx.set(dut.take_in, 0)
        ctx.set(dut.w_en, 0)
        for k in range(1, 6):
            if ctx.get(dut.o.valid):
                seen.append((k, ctx.get(dut.o.payload)))
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    # valid in exactly one cycle, `latency` cycles after the write's
    assert seen == [(1 + int(registered_read) + int(output_register), 0x5a)]
    assert dut.latency == seen[0][0]
