"""A modulo-scheduled dataflow pipeline built from a :class:`~robocordic.hdl.dataflow_plan.DataflowPlan`.

The hardware is the schedule: a free-running slot counter (``cycle mod ii``), and per unit of each
class a multiplexer per operand port choosing, by slot, the value the operation of that slot reads.
Samples start every ``ii`` cycles and the pipeline never stalls (credit-based back-pressure,
:class:`robocordic.hdl.credit.CreditFifo`), so every value's place is known when the design is
elaborated:

1. **Values.** A unit's result register holds the result of the operation of the slot that just
   finished; it is read directly in its ready cycle.  For later reads every operation (and every
   input word) has a short *history*: registers shifted once every ``ii`` cycles, in the ready slot
   of that operation, holding its value for the last few samples
   (:meth:`DataflowPlan.history`: a read ``d >= 1`` cycles after the ready cycle finds its sample's
   value ``floor((d - 1) / ii)`` places back).
2. **Units.** Multiplier: operand registers, the split 18 x 18 product
   (:func:`robocordic.hdl.ecp5.split_multiply`), then the rounding shift of the operation (a
   multiplexer over the unit's few shifts, one carry chain) and the overflow test into the result
   register.  Adder: operand registers and the operation's add or subtract, overflow test, result
   register.
3. **Flags.** A one-bit line per cycle of the sample carries its valid bit and ORs in the overflow
   flag of each result in its ready cycle: in the output cycle it holds the sample's overflow.
4. **Output.** In :attr:`DataflowPlan.output_time` the output words are taken from their
   histories, registered and written into the credit FIFO.
"""

from amaranth.hdl import Cat, Const, Module, Mux, Signal, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from .credit import CreditFifo, credits_for, fifo_latency
from .dataflow_plan import DataflowPlan, LATENCY, UNIT_CLASS
from .ecp5 import split_multiply

__all__ = ["DataflowCore", "core_latency", "input_layout", "output_layout"]

#: Cycles between the output cycle of a sample and the write into the output FIFO.
OUTPUT_STAGES = 1


def core_latency(plan):
    """Cycles from a sample's input handshake to its ``o.valid`` on an idle core: the handshake
    cycle, the output cycle of the schedule, the output register and the credit FIFO."""
    return 1 + plan.output_time + OUTPUT_STAGES + fifo_latency(registered_read=True)


# named fields, not arrays: Yosys' abc9 trips over wires named like a bit of another (``x[0]``)
def input_layout(plan):
    """The input payload: one signed word per plan input, by name."""
    return data.StructLayout({nm: signed(plan.width) for nm in plan.input_names})


def output_layout(plan):
    """The output payload: one signed word per plan output, by name, and ``overflow``."""
    return data.StructLayout({**{nm: signed(plan.width) for nm in plan.output_names}, "overflow": 1})


class DataflowCore(wiring.Component):
    """The dataflow pipeline of a plan: input words in, output words and an overflow flag out.

    Parameters
    ----------
    plan : hdl.dataflow_plan.DataflowPlan
        The schedule (operations, units, initiation interval, formats of the words).

    Members
    -------
    i : In(stream.Signature(data.StructLayout({name: signed(W) for name in plan.input_names})))
        One sample: the plan's input words, word ``k`` with ``plan.input_fracs[k]`` fraction bits
        (e.g. ``cos1, sin1, qd1, qdd1, ...``).  Accepted once every ``ii`` cycles at most.
    o : Out(stream.Signature(data.StructLayout({name: signed(W) for name in plan.output_names} | {"overflow": 1})))
        The results in input order, word ``k`` (e.g. ``tau1`` ... ``tau6``, N m or N) with
        ``plan.output_fracs[k]`` fraction bits; ``overflow`` set when any operation of the sample
        overflowed (its words are then wrapped, as the model's).
    """

    def __init__(self, plan):
        if not isinstance(plan, DataflowPlan):
            self._MustUse__silence = True          # refused: never to be elaborated
            raise TypeError(f"plan must be a DataflowPlan, not {type(plan).__name__}")
        self.plan = plan
        self.in_layout, self.out_layout = input_layout(plan), output_layout(plan)
        super().__init__({"i": In(stream.Signature(self.in_layout)),
                          "o": Out(stream.Signature(self.out_layout))})

    @property
    def initiation_interval(self):
        """Cycles between accepted samples at full rate."""
        return self.plan.ii

    @property
    def latency(self):
        """Cycles from an input handshake to its ``o.valid`` when the core is idle."""
        return core_latency(self.plan)

    @property
    def credits(self):
        """Samples in flight or waiting in the output FIFO that keep the core at full rate."""
        return credits_for(self.latency, self.plan.ii)

    def elaborate(self, platform):
        m = Module()
        plan, W, II = self.plan, self.plan.width, self.plan.ii
        m.submodules.fifo = fifo = CreditFifo(self.out_layout.size, self.credits)
        wiring.connect(m, wiring.flipped(self.o), fifo.o)

        # control: the slot counter and a one-hot copy of it (compares as single bits)
        slot = Signal(range(max(II, 2)), name="slot")
        onehot = Signal(II, init=1, name="slot_onehot")
        m.d.sync += [slot.eq(Mux(slot == II - 1, 0, slot + 1)), onehot.eq(onehot.rotate_left(1))]
        accept = Signal(name="accept")
        m.d.comb += [self.i.ready.eq(fifo.has_credit & onehot[II - 1]), accept.eq(self.i.valid & self.i.ready),
                     fifo.take_in.eq(accept)]
        inputs = Signal(self.in_layout, name="inputs")
        with m.If(accept):
            m.d.sync += inputs.eq(self.i.payload)

        results, flags, hist = self._units(m, platform, slot, onehot, inputs)
        self._output(m, fifo, accept, results, flags, hist, inputs)
        return m

    # values ------------------------------------------------------------------------------------
    def _direct(self, src, results, inputs):
        """The register holding ``src`` in its ready cycle."""
        if src[0] == "op":
            return results[UNIT_CLASS[self.plan.ops[src[1]].kind]][self.plan.ops[src[1]].unit]
        return inputs[self.plan.input_names[src[1]]]

    def _histories(self, m, onehot, results, inputs):
        """Per source, its value for the last samples (shifted in its ready slot)."""
        plan, II = self.plan, self.plan.ii
        hist = {}
        for src, depth in sorted(plan.history().items()):
            if depth == 0:
                continue
            regs = [Signal(signed(plan.width), name=f"h_{src[0]}{src[1]}_{j}", reset_less=True) for j in range(depth)]
            with m.If(onehot[plan.ready(src) % II]):
                m.d.sync += regs[0].eq(self._direct(src, results, inputs))
                m.d.sync += [regs[j].eq(regs[j - 1]) for j in range(1, depth)]
            hist[src] = regs
        return hist

    def _read(self, src, cycle, hist, results, inputs):
        """The value of ``src`` for the sample in its cycle ``cycle``."""
        if src[0] == "const":
            return Const(src[1], signed(self.plan.width))
        d = cycle - self.plan.ready(src)
        if d == 0:
            return self._direct(src, results, inputs)
        return hist[src][(d - 1) // self.plan.ii]

    # units -------------------------------------------------------------------------------------
    def _units(self, m, platform, slot, onehot, inputs):
        plan, W, II = self.plan, self.plan.width, self.plan.ii
        results = {cls: [Signal(signed(W), name=f"{cls}{u}_r", reset_less=True) for u in range(n)]
                   for cls, n in plan.units.items()}
        flags = {cls: [Signal(name=f"{cls}{u}_ovf") for u in range(n)] for cls, n in plan.units.items()}
        hist = self._histories(m, onehot, results, inputs)
        by_unit = {}
        for k, op in enumerate(plan.ops):
            by_unit.setdefault((UNIT_CLASS[op.kind], op.unit), []).append(k)
        for (cls, u), ks in sorted(by_unit.items()):
            a = Signal(signed(W), name=f"{cls}{u}_a", reset_less=True)
            b = Signal(signed(W), name=f"{cls}{u}_b", reset_less=True)
            with m.Switch(slot):
                for k in ks:
                    op = plan.ops[k]
                    with m.Case(op.time % II):
                        m.d.sync += [a.eq(self._read(op.a, op.time, hist, results, inputs)),
                                     b.eq(self._read(op.b, op.time, hist, results, inputs))]
            if cls == "mul":
                self._multiplier(m, platform, u, ks, slot, a, b, results["mul"][u], flags["mul"][u])
            else:
                self._adder(m, u, ks, slot, a, b, results["add"][u], flags["add"][u])
        return results, flags, hist

    def _select_at(self, m, name, ks, slot, value_of, delay, width):
        """A register chain carrying, ``delay`` cycles after each operation's issue slot, an index
        choosing among the distinct ``value_of(op)`` of the unit's operations; returns (index, values)."""
        plan, II = self.plan, self.plan.ii
        values = sorted({value_of(plan.ops[k]) for k in ks})
        sel = [Signal(range(max(2, len(values))), name=f"{name}_sel{j}", reset_less=True) for j in range(delay)]
        with m.Switch(slot):
            for k in ks:
                with m.Case(plan.ops[k].time % II):
                    m.d.sync += sel[0].eq(values.index(value_of(plan.ops[k])))
        m.d.sync += [sel[j].eq(sel[j - 1]) for j in range(1, delay)]
        return sel[-1], values

    def _fits(self, v):
        W = self.plan.width
        top = v[W - 1:]
        return (top == 0) | (top == (1 << len(top)) - 1)

    def _multiplier(self, m, platform, u, ks, slot, a, b, res, ovf):
        W = self.plan.width
        prod = split_multiply(m, platform, a, b, W, f"mul{u}")       # 4 cycles after a, b
        sel, shifts = self._select_at(m, f"mul{u}_sh", ks, slot, lambda op: op.shift, LATENCY["mul"] - 1, W)
        # (floor(p / 2^(s-1)) + 1) / 2: round half up with one carry chain after the shift multiplexer
        half = Signal(signed(2 * W + 1), name=f"mul{u}_half")
        with m.Switch(sel):
            for i, s in enumerate(shifts):
                with m.Case(i):
                    m.d.comb += half.eq(prod >> (s - 1) if s >= 1 else prod << 1)
        rounded = Signal(signed(2 * W + 1), name=f"mul{u}_round")
        m.d.comb += rounded.eq((half + 1) >> 1)
        m.d.sync += [res.eq(rounded[:W]), ovf.eq(~self._fits(rounded))]

    def _adder(self, m, u, ks, slot, a, b, res, ovf):
        W = self.plan.width
        sub = Signal(name=f"add{u}_sub", reset_less=True)
        with m.Switch(slot):
            for k in ks:
                with m.Case(self.plan.ops[k].time % self.plan.ii):
                    m.d.sync += sub.eq(self.plan.ops[k].kind == "sub")
        total = Signal(signed(W + 1), name=f"add{u}_sum")
        m.d.comb += total.eq(Mux(sub, a - b, a + b))
        m.d.sync += [res.eq(total[:W]), ovf.eq(~self._fits(total))]

    # flags and output ---------------------------------------------------------------------------
    def _output(self, m, fifo, accept, results, flags, hist, inputs):
        plan = self.plan
        T = plan.output_time
        valid = Signal(T + 1, name="valid_line")
        over = Signal(T + 1, name="overflow_line")
        at = {}
        for k, op in enumerate(plan.ops):
            at.setdefault(plan.ready(("op", k)), []).append(flags[UNIT_CLASS[op.kind]][op.unit])
        m.d.sync += valid.eq(Cat(accept, valid[:T]))
        m.d.sync += over.eq(Cat(Const(0, 1), Cat(*[over[t] | _any(at.get(t, [])) for t in range(T)])))
        words = [self._read(src, T, hist, results, inputs) for src in plan.outputs]
        out = Signal(self.out_layout, name="out_word")
        w_en = Signal(name="out_en")
        m.d.sync += [out[nm].eq(w) for nm, w in zip(plan.output_names, words)]
        m.d.sync += [out.overflow.eq(over[T]), w_en.eq(valid[T])]
        m.d.comb += [fifo.w_data.eq(out.as_value()), fifo.w_en.eq(w_en)]


def _any(bits):
    v = Const(0, 1)
    for b in bits:
        v = v | b
    return v
