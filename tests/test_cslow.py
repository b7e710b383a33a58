"""C-slow wrapper (hdl.cslow): each thread of a C-slowed circuit behaves as the original machine.

The machine under test is a small sequential circuit with every assignment form the serial PE
uses (conditional and unconditional, If / Elif, a slice, a signed register, a register that is
only read); its reference is a Python model of the same machine, stepped once per thread cycle.
"""

import numpy as np
import pytest
from amaranth.back import rtlil
from amaranth.hdl import Cat, Module, Mux, Signal, signed
from amaranth.sim import Simulator

from robocordic.hdl.cslow import CSlowModule


def _unused_module():
    """A module that is never elaborated (no UnusedElaboratable warning)."""
    m = Module()
    m._MustUse__silence = True
    return m


def _machine(m, a, en, clr):
    """acc: clear / add a (8 bits, wrapping); low: bits 1..2 of acc, one step behind; neg: -a
    registered signed; cnt: counts the steps where en is low; hold: never assigned."""
    acc = Signal(8, name="acc")
    low = Signal(4, name="low", init=0b1001)
    neg = Signal(signed(6), name="neg")
    cnt = Signal(4, name="cnt")
    hold = Signal(3, name="hold", init=5)
    with m.If(clr):
        m.d.sync += acc.eq(0)
    with m.Elif(en):
        m.d.sync += acc.eq(acc + a)
    with m.Else():
        m.d.sync += cnt.eq(cnt + 1)
    m.d.sync += [low[1:3].eq(acc[1:3]), neg.eq(-a)]
    return {"acc": acc, "low": low, "neg": neg, "cnt": cnt, "hold": hold}


def _reference_step(state, a, en, clr):
    nxt = dict(state)
    if clr:
        nxt["acc"] = 0
    elif en:
        nxt["acc"] = (state["acc"] + a) & 0xff
    else:
        nxt["cnt"] = (state["cnt"] + 1) & 0xf
    nxt["low"] = (state["low"] & ~0b0110) | (state["acc"] & 0b0110)
    nxt["neg"] = ((-a + 32) % 64) - 32
    return nxt


@pytest.mark.parametrize("threads", [1, 2])
def test_each_thread_is_the_original_machine(threads):
    m = Module()
    a, en, clr = Signal(5), Signal(), Signal()
    cs = CSlowModule(m, threads)
    regs = _machine(cs, a, en, clr)
    cs.close()
    rng = np.random.default_rng(threads)
    n = 60
    stim = list(zip(rng.integers(0, 32, n).tolist(), (rng.random(n) < 0.6).tolist(),
                    (rng.random(n) < 0.15).tolist()))
    init = {"acc": 0, "low": 0b1001, "neg": 0, "cnt": 0, "hold": 5}
    model = [dict(init) for _ in range(threads)]
    seen = []

    async def tb(ctx):
        for t, (av, ev, cv) in enumerate(stim):
            ctx.set(a, av)
            ctx.set(en, ev)
            ctx.set(clr, cv)
            seen.append({k: ctx.get(r) for k, r in regs.items()})
            await ctx.tick()

    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(tb)
    sim.run()
    for t, (av, ev, cv) in enumerate(stim):
        th = t % threads
        assert seen[t] == model[th], (t, th)
        model[th] = _reference_step(model[th], av, ev, cv)


def test_early_and_retimed_values():
    """early(r) is the value r holds a cycle later; retimed(fn, r) equals fn(r) in every cycle
    (from a register: one cycle of start-up aside, when the retiming register holds its reset)."""
    m = Module()
    a, en = Signal(5), Signal()
    cs = CSlowModule(m, 2)
    r = Signal(8, name="r")
    with cs.If(en):
        cs.d.sync += r.eq(r + a)
    early = cs.early(r)
    plus3 = cs.retimed(lambda v: v + 3, r, name="r_plus3")
    cs.close()
    rng = np.random.default_rng(7)
    trace = []

    async def tb(ctx):
        for t in range(40):
            ctx.set(a, int(rng.integers(0, 32)))
            ctx.set(en, int(rng.random() < 0.7))
            trace.append((ctx.get(r), ctx.get(early), ctx.get(plus3)))
            await ctx.tick()

    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(tb)
    sim.run()
    for t in range(1, len(trace)):
        assert trace[t - 1][1] == trace[t][0]           # early = next cycle's value
        assert trace[t][2] == trace[t][0] + 3           # retimed = fn of the value now


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_register_equals_the_ring(threads):
    """register(target, fn, *inputs) gives in every cycle the value of a C-slowed
    ``target.eq(fn(*inputs))`` (the ring), here fn a select of a register and an input."""
    m = Module()
    a, sel = Signal(6), Signal()
    cs = CSlowModule(m, threads)
    acc = Signal(6, name="acc")
    cs.d.sync += acc.eq(acc + a)
    fn = lambda s, p, q: Mux(s, p + 1, q ^ 0b101010)
    ring, split = Signal(7, name="ring"), Signal(7, name="split")
    cs.d.sync += ring.eq(fn(sel, acc, a))
    cs.register(split, fn, sel, acc, a, name="split_sel")
    cs.close()
    rng = np.random.default_rng(threads)
    seen = []

    async def tb(ctx):
        for t in range(40):
            ctx.set(a, int(rng.integers(0, 64)))
            ctx.set(sel, int(rng.random() < 0.5))
            seen.append((ctx.get(ring), ctx.get(split)))
            await ctx.tick()

    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(tb)
    sim.run()
    # (after the first `threads` cycles, when the registers on the inputs still hold their reset)
    assert all(r == s for r, s in seen[threads:]) and len({r for r, _ in seen}) > 5


def test_one_thread_retimed_is_the_expression():
    cs = CSlowModule(_unused_module(), 1)
    r = Signal(4)
    v = cs.retimed(lambda x: x + 1, r, name="unused")
    assert not isinstance(v, Signal)                      # no register: the expression itself
    with pytest.raises(ValueError, match="threads >= 2"):
        cs.early(r)


def test_bad_use_is_refused():
    with pytest.raises(ValueError, match="threads must be an integer >= 1"):
        CSlowModule(_unused_module(), 0)
    cs = CSlowModule(_unused_module(), 2)
    r = Signal(4)
    with pytest.raises(TypeError, match="cannot C-slow an assignment"):
        cs.d.sync += (r + 1)[0:2].eq(1)
    with pytest.raises(TypeError, match="needs a register"):
        cs.early(r + 1)
    cs.close()
    with pytest.raises(RuntimeError, match="assigned after close"):
        cs.d.sync += r.eq(1)


def test_kept_copies_stay_apart_all_round_the_ring():
    """Two copies of one register (``keep``, as the serial PE's flag copies): every ring stage
    carries the attribute, so that Yosys (robocordic's flow keeps flip-flops of kept wires) merges
    no stage of one copy into the other's."""
    m = Module()
    cs = CSlowModule(m, 3)
    src = Signal()
    copies = [Signal(name=f"copy{k}", attrs={"keep": 1}) for k in range(2)]
    out = Signal(2)
    for c in copies:
        cs.d.sync += c.eq(src)
    cs.close()
    m.d.comb += out.eq(Cat(*copies))
    text = rtlil.convert(m, ports=[src, out])
    for k in range(2):
        for name in (f"copy{k}", f"copy{k}_t1", f"copy{k}_t2"):
            i = text.index(f"wire width 1 \\{name}\n")
            assert "attribute \\keep 1" in text[text.rfind("\n", 0, i - 1) - 40:i], name


@pytest.mark.parametrize("keep", [False, True])
def test_register_keep_marks_the_input_registers(keep):
    """``register(..., keep=True)``: a second register of the same inputs (the serial PE's
    negative-index term beside its shift operand) gets input registers that carry ``keep``, so
    that the flow keeps them apart from the first one's; without it they are plain."""
    m = Module()
    cs = CSlowModule(m, 2)
    a, b = Signal(4), Signal(4)
    first, second = Signal(4), Signal(4)
    cs.register(first, lambda x, y: x + y, a, b, name="first")
    cs.register(second, lambda x, y: x - y, a, b, name="second", keep=keep)
    cs.close()
    text = rtlil.convert(m, ports=[a, b, first, second])
    for name, kept in (("first_in0", False), ("first_in1", False),
                       ("second_in0", keep), ("second_in1", keep)):
        i = text.index(f"wire width 4 \\{name}\n")
        head = text[text.rfind("\n", 0, i - 1) - 40:i]
        assert ("attribute \\keep 1" in head) == kept, name
