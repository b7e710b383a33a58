# amaranth: UnusedElaboratable=no
"""Delay lines against a Python deque reference, cycle by cycle, registers and block RAM alike."""

import collections
import random
import re

import pytest
from amaranth.hdl import ClockDomain, Module, signed, unsigned
from amaranth.lib import data
from amaranth.sim import Simulator

from robocordic.hdl.delay import DelayLine, TappedDelayLine, register_bits


class DequeReference:
    """The timing model of ``hdl.delay``: a deque shifted on every enabled clock edge.

    ``outputs(x)`` gives what each tap shows during a cycle whose input is ``x``; ``clock(x, en)``
    is the clock edge at the end of that cycle.  Entries are ``(data, valid)``; a slot never
    written since reset holds ``None`` for data (unspecified) and valid 0.
    """

    def __init__(self, taps):
        self.taps = taps
        self.chain = collections.deque([(None, 0)] * max(taps), maxlen=max(taps) or None)

    def outputs(self, x):
        return [x if t == 0 else self.chain[t - 1] for t in self.taps]

    def clock(self, x, en):
        if en and self.chain.maxlen:
            self.chain.appendleft(x)


def run_tapped(dut, taps, n_cycles, *, seed, en_prob=1.0, width=12, signed_data=True,
               with_valid=True):
    """Drive random data/valid/en into ``dut`` and compare every tap, every cycle."""
    rng = random.Random(seed)
    ref = DequeReference(taps)
    lo, hi = (-(1 << (width - 1)), (1 << (width - 1)) - 1) if signed_data else (0, (1 << width) - 1)
    mismatches = []
    trace = []

    async def bench(ctx):
        for cycle in range(n_cycles):
            x = (rng.randint(lo, hi), rng.randint(0, 1) if with_valid else 1)
            en = int(rng.random() < en_prob)
            ctx.set(dut.i, x[0])
            if with_valid:
                ctx.set(dut.i_valid, x[1])
            ctx.set(dut.en, (1 << len(dut.en)) - 1 if en else 0)     # every enable copy
            expected = ref.outputs(x)
            got_valid = ctx.get(dut.o_valid) if with_valid else None
            row = []
            for k, (exp_data, exp_valid) in enumerate(expected):
                got = ctx.get(dut.o[k])
                v = (got_valid >> k) & 1 if with_valid else None
                row.append((got, v))
                if with_valid and v != exp_valid:
                    mismatches.append((cycle, k, "valid", v, exp_valid))
                if exp_data is not None and (not with_valid or exp_valid) and got != exp_data:
                    mismatches.append((cycle, k, "data", got, exp_data))
            trace.append(row)
            ref.clock(x, en)
            await ctx.tick()

    simulate(dut, bench)
    assert not mismatches, mismatches[:10]
    return trace


def simulate(dut, bench):
    """Run ``bench`` on ``dut`` with a sync clock (declared, so purely combinational lines work)."""
    top = Module()
    top.domains.sync = ClockDomain()
    top.submodules.dut = dut
    sim = Simulator(top)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()


TAP_SETS = [
    [0],
    [1],
    [2],
    [3],
    [7],
    [0, 1],
    [0, 1, 2, 5, 5, 9],
    [9, 3, 1, 0, 17],
]


@pytest.mark.parametrize("taps", TAP_SETS, ids=lambda t: "-".join(map(str, t)))
@pytest.mark.parametrize("threshold", [None, 2], ids=["regs", "mem"])
def test_tapped_vs_deque_full_rate(taps, threshold):
    dut = TappedDelayLine(signed(12), taps, memory_threshold=threshold)
    run_tapped(dut, taps, 60, seed=hash(tuple(taps)) & 0xFFFF)


@pytest.mark.parametrize("taps", [[0, 1, 2, 5, 9], [4], [2, 2]], ids=lambda t: "-".join(map(str, t)))
@pytest.mark.parametrize("threshold", [None, 2], ids=["regs", "mem"])
def test_tapped_vs_deque_with_stalls(taps, threshold):
    """``en`` low freezes the line: every output holds; cycle-exact with the deque."""
    dut = TappedDelayLine(signed(12), taps, memory_threshold=threshold)
    run_tapped(dut, taps, 120, seed=7, en_prob=0.6)


@pytest.mark.parametrize("taps,copies", [([0, 1, 2, 5, 9], 3), ([4], 4), ([9, 3, 17], 5)])
@pytest.mark.parametrize("threshold", [None, 2], ids=["regs", "mem"])
def test_enable_copies_vs_deque_with_stalls(taps, copies, threshold):
    """Several copies of the clock enable (all driven alike): the same line, cycle for cycle."""
    dut = TappedDelayLine(signed(12), taps, memory_threshold=threshold, enable_copies=copies)
    assert len(dut.en) == copies
    run_tapped(dut, taps, 120, seed=copies, en_prob=0.6)


def test_enable_copies_drive_their_own_stages():
    """Copy 1 alone enables the last stages: with it held low the tap never leaves its reset
    value, while with every copy high the input arrives after exactly the tap length."""
    dut = TappedDelayLine(unsigned(8), [6], with_valid=False, enable_copies=2)
    seen = []

    async def bench(ctx):
        for en in [0b01] * 12 + [0b11] * 7:
            ctx.set(dut.i, 0x5A)
            ctx.set(dut.en, en)
            seen.append(ctx.get(dut.o[0]))
            await ctx.tick()

    simulate(dut, bench)
    assert seen[:13] == [0] * 13
    # groups: stages 1-3 (copy 0, full since cycle 3), 4-6 (copy 1, from cycle 12 on)
    assert seen[13:15] == [0, 0] and seen[15] == 0x5A


def test_memory_and_registers_identical():
    """Both implementations give the same outputs on every cycle, data included."""
    taps = [0, 1, 2, 3, 6, 11]
    traces = []
    for threshold in (None, 2, 11):
        dut = TappedDelayLine(unsigned(9), taps, memory_threshold=threshold)
        traces.append(run_tapped(dut, taps, 100, seed=3, en_prob=0.8, width=9, signed_data=False))
    assert traces[0] == traces[1] == traces[2]


def test_threshold_selects_implementation():
    assert not TappedDelayLine(signed(8), [5], memory_threshold=6).uses_memory
    assert TappedDelayLine(signed(8), [6], memory_threshold=6).uses_memory
    assert not TappedDelayLine(signed(8), [100]).uses_memory
    assert DelayLine(signed(8), 6, memory_threshold=6).uses_memory


def test_without_valid():
    taps = [0, 3, 4]
    for threshold in (None, 3):
        dut = TappedDelayLine(signed(10), taps, with_valid=False, memory_threshold=threshold)
        assert "o_valid" not in dict(dut.signature.members)
        run_tapped(dut, taps, 50, seed=11, en_prob=0.7, width=10, with_valid=False)


def test_struct_layout_payload():
    """Any shape works, including a lib.data layout (a whole stream payload)."""
    layout = data.StructLayout({"a": signed(5), "b": unsigned(3)})
    dut = DelayLine(layout, 4, memory_threshold=2)
    rng = random.Random(5)
    sent, got = [], []

    async def bench(ctx):
        for cycle in range(20):
            a, b = rng.randint(-16, 15), rng.randint(0, 7)
            ctx.set(dut.i, {"a": a, "b": b})
            ctx.set(dut.i_valid, 1)
            sent.append((a, b))
            if ctx.get(dut.o_valid):
                v = ctx.get(dut.o)
                got.append((v.a, v.b))
            await ctx.tick()

    simulate(dut, bench)
    assert got == sent[:len(got)] and len(got) == 16


@pytest.mark.parametrize("length,threshold", [(0, None), (1, None), (1, 2), (5, None), (5, 2), (5, 5)])
def test_delay_line_latency(length, threshold):
    """A single impulse comes out exactly ``length`` cycles later, once."""
    dut = DelayLine(signed(8), length, memory_threshold=threshold)
    seen = []

    async def bench(ctx):
        for cycle in range(length + 6):
            ctx.set(dut.i, 42 if cycle == 2 else 0)
            ctx.set(dut.i_valid, int(cycle == 2))
            if ctx.get(dut.o_valid):
                seen.append((cycle, ctx.get(dut.o)))
            await ctx.tick()

    simulate(dut, bench)
    assert seen == [(2 + length, 42)]


@pytest.mark.parametrize("threshold", [None, 2])
def test_reset_empties_line(threshold):
    """After a synchronous reset no stale word is reported valid (block RAM keeps its contents)."""
    from amaranth.hdl import ResetInserter, Signal
    rst = Signal()
    inner = TappedDelayLine(signed(8), [0, 1, 3, 6], memory_threshold=threshold)
    dut = ResetInserter(rst)(inner)
    valids = []

    async def bench(ctx):
        for cycle in range(12):                      # fill the line with valid words
            ctx.set(inner.i, cycle)
            ctx.set(inner.i_valid, 1)
            await ctx.tick()
        ctx.set(rst, 1)
        await ctx.tick()
        ctx.set(rst, 0)
        ctx.set(inner.i_valid, 0)
        for cycle in range(8):
            valids.append(ctx.get(inner.o_valid))
            await ctx.tick()

    simulate(dut, bench)
    assert valids == [0] * 8


def test_register_bits():
    assert register_bits(signed(24), 10) == (25 * 10, 0)
    assert register_bits(signed(24), [3, 10], with_valid=False) == (24 * 10, 0)
    # memory: depth max-2, two output registers per tap >= 3 (the read port's and the fabric
    # register after it), the registers of taps 1 and 2
    assert register_bits(signed(24), [0, 1, 3, 10], memory_threshold=4) == (25 * 5, 25 * 8)
    assert register_bits(signed(24), [2, 10], memory_threshold=4) == (25 * 4, 25 * 8)
    dut = TappedDelayLine(signed(24), [1, 10], memory_threshold=4)
    assert dut.storage_bits() == (75, 25 * 8)
    assert register_bits(signed(24), [2], memory_threshold=2) == (50, 0)


@pytest.mark.parametrize("kwargs,match", [
    (dict(shape=signed(8), taps=[]), "at least one"),
    (dict(shape=signed(8), taps=[3, -1]), r"taps\[1\]"),
    (dict(shape=signed(8), taps=[2.5]), r"taps\[0\]"),
    (dict(shape=signed(8), taps=5), "sequence"),
    (dict(shape=signed(8), taps=[3], memory_threshold=1), "memory_threshold"),
    (dict(shape=signed(8), taps=[3], memory_threshold=True), "memory_threshold"),
    (dict(shape=signed(8), taps=[3], enable_copies=4), r"enable_copies.*1\.\.3"),
    (dict(shape=signed(8), taps=[3], enable_copies=0), "enable_copies"),
    (dict(shape=signed(8), taps=[3], enable_copies=True), "enable_copies"),
])
def test_tapped_rejects_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TappedDelayLine(**kwargs)


def test_rejects_bad_shape_and_length():
    with pytest.raises(TypeError, match="shape"):
        DelayLine("wide", 3)
    with pytest.raises(ValueError, match="length"):
        DelayLine(signed(8), -2)
    with pytest.raises(ValueError, match="memory_threshold"):
        DelayLine(signed(8), 4, memory_threshold=0)


def test_verilog_emits_memory():
    from amaranth.back import verilog
    dut = TappedDelayLine(signed(16), [0, 1, 5, 40], memory_threshold=8)
    text = verilog.convert(dut, name="tdl", emit_src=False)
    # one 17-bit (data + valid) array of depth 38 = longest tap - 2, no 40-stage register chain
    assert re.search(r"reg \[16:0\] \w*memory\w* \[37:0\]", text), text[:2000]
    assert "stage40" not in text
