"""A modulo-scheduled dataflow pipeline built from a :class:`~robocordic.hdl.dataflow_plan.DataflowPlan`.

The hardware is the schedule: per unit of each class a free-running slot counter (``cycle mod
ii``) and a one-hot slot ring, in lockstep, and a multiplexer per operand port choosing, by slot,
the value the operation of that slot reads (its select a table of the counter's bits, registered
in a copy per :data:`SELECT_GROUP` bits of the operand; the ring's bits enable the histories).
Samples start every ``ii`` cycles and the pipeline never stalls (credit-based back-pressure,
:class:`robocordic.hdl.credit.CreditFifo`), so every value's place is known when the design is
elaborated:

1. **Values.** A unit's result register holds the result of the operation of the slot that just
   finished; it is read directly in its ready cycle.  For later reads every operation (and every
   input word) has a short *history*: registers shifted once every ``ii`` cycles, in the ready slot
   of that operation, holding its value for the last few samples
   (:meth:`DataflowPlan.history`: a read ``d >= 1`` cycles after the ready cycle finds its sample's
   value ``floor((d - 1) / ii)`` places back).  With clusters (``plan.cluster``) a unit's
   multiplexers see only the registers of its own cluster: a value from another cluster, or an
   input word, comes through an *import register* of the reading cluster, loaded every cycle
   from the register that holds the value in its ready cycle (a unit's result register, the
   input register: one import carries all its values, :meth:`DataflowPlan.delay` cycles late);
   a later read finds the value in a history of the reading cluster, shifted from the import
   (:meth:`DataflowPlan.source`, :meth:`DataflowPlan.import_history`).
2. **Units.** Multiplier: the operand multiplexers straight into the DSPs' input registers, the
   split 18 x 18 product (:func:`robocordic.hdl.ecp5.split_multiply`: the DSPs' products
   unregistered into the partial-sum registers), then its final sum, the rounding shift of the
   operation (a multiplexer over the unit's few shifts), the rounding carry chain and the overflow
   test into the result register.  A multiplier that runs multiply-adds has a fourth stage: its
   addend's multiplexer (read :data:`~robocordic.hdl.dataflow_plan.ADDEND_READ` cycles after the
   issue) and the add or subtract of the product register into a second result register.  Adder: the operand
   multiplexers, the operation's add or subtract and the overflow test into the result register
   (one cycle: at the clocks the multipliers' fabric paths allow, a multiplexer and one carry chain
   fit in a cycle).
3. **Flags.** A one-bit line per cycle of the sample carries its valid bit and ORs in the overflow
   flag of each result in its ready cycle: in the output cycle it holds the sample's overflow.
4. **Output.** In :attr:`DataflowPlan.output_time` the output words are taken from their
   histories, registered and written into the credit FIFO.
"""

from amaranth.hdl import Cat, Const, Module, Mux, Signal, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from .credit import CreditFifo, credits_for, fifo_latency
from .dataflow_plan import ADDEND_READ, FUSED, LATENCY, REMOTE_DELAY, RESULT_OF, DataflowPlan, UNIT_CLASS
from .ecp5 import MULT18_BITS, add_sub, split_multiply

__all__ = ["DataflowCore", "check_dsp_sites", "core_latency", "input_layout", "output_layout"]

#: Cycles between the output cycle of a sample and the write into the output FIFO.
OUTPUT_STAGES = 1
#: Bits of an operand per copy of its multiplexer's select register (0: one select for the
#: word): each copy drives only its group's multiplexer levels.
SELECT_GROUP = 9
#: Cycles after its issue cycle in which a multiplier applies its operation's rounding shift: the
#: operands go from their multiplexers straight into the DSPs' input registers, the DSPs' products
#: into the partial-sum registers the next cycle, and in the last cycle the final sum, the shift
#: multiplexer, the rounding carry chain and the overflow test go into the result register,
#: readable in ``LATENCY["mul"]``.  At the clocks the core's wiring allows (about 55 MHz), two
#: carry chains and a multiplexer fit in a cycle; a register between them would cost every
#: product, and the products are most of the critical path, a cycle.
MUL_SHIFT_STAGE = LATENCY["mul"] - 1


def check_dsp_sites(plan, dsp_sites):
    """Raise ``ValueError`` unless ``dsp_sites`` is None or gives each multiplier of ``plan`` its
    DSP sites (one for products of 18 bits or fewer, else four), no site twice."""
    if dsp_sites is None:
        return
    n = 1 if plan.width <= MULT18_BITS else 4
    flat = [s for v in dsp_sites.values() for s in v]
    if set(dsp_sites) != set(range(plan.multipliers)) or any(len(v) != n for v in dsp_sites.values()) \
            or len(set(flat)) != len(flat):
        raise ValueError(f"dsp_sites must give each of the {plan.multipliers} multipliers {n} DSP sites of its "
                         f"own ({plan.width}-bit products), not {dsp_sites!r}")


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
    dsp_sites : dict or None
        ``{multiplier: DSP sites}``: where each multiplier unit's DSPs go on the device (ECP5
        MULT18X18D sites, :func:`robocordic.hdl.ecp5.split_multiply`; a floorplan, e.g.
        :func:`robocordic.gen.floorplan.dsp_floorplan`), or None to leave them to the placer.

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

    def __init__(self, plan, dsp_sites=None):
        if not isinstance(plan, DataflowPlan):
            self._MustUse__silence = True          # refused: never to be elaborated
            raise TypeError(f"plan must be a DataflowPlan, not {type(plan).__name__}")
        try:
            check_dsp_sites(plan, dsp_sites)
        except ValueError:
            self._MustUse__silence = True
            raise
        self.plan, self.dsp_sites = plan, dsp_sites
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
        II = self.plan.ii
        m.submodules.fifo = fifo = CreditFifo(self.out_layout.size, self.credits)
        wiring.connect(m, wiring.flipped(self.o), fifo.o)

        # control: a one-hot slot ring (every unit has one of its own, in lockstep)
        onehot = self._ring(m, "slot")
        accept = Signal(name="accept")
        m.d.comb += [self.i.ready.eq(fifo.has_credit & onehot[II - 1]), accept.eq(self.i.valid & self.i.ready),
                     fifo.take_in.eq(accept)]
        inputs = Signal(self.in_layout, name="inputs")
        with m.If(accept):
            m.d.sync += inputs.eq(self.i.payload)

        results, flags, hist = self._units(m, platform, inputs)
        self._output(m, fifo, accept, results, flags, hist, inputs)
        return m

    # values ------------------------------------------------------------------------------------
    def _enable(self, m, name, ring, slot):
        """A register of its own, high in slot ``slot`` (loaded from ``ring``'s bit of the slot
        before): a history chain's enable beside the chain, the ring's bit one short net to it."""
        en = Signal(name=f"{name}_en", attrs={"keep": 1})
        m.d.sync += en.eq(ring[(slot - 1) % self.plan.ii])
        return en

    def _histories(self, m, rings, results, inputs):
        """Per source, its value for the last samples (shifted in its ready slot, enabled by a
        register of its own from the one-hot slot ring of the unit that makes it: no enable net
        spans the whole core)."""
        plan, II = self.plan, self.plan.ii
        hist = {}
        for src, depth in sorted(plan.history().items()):
            if depth == 0:
                continue
            regs = [Signal(signed(plan.width), name=f"h_{src[0]}{src[1]}_{j}", reset_less=True) for j in range(depth)]
            if src[0] == "op":
                op = plan.ops[src[1]]
                en = self._enable(m, f"h_{src[0]}{src[1]}", rings[(UNIT_CLASS[op.kind], op.unit)], plan.ready(src) % II)
            else:
                en = self._enable(m, f"h_{src[0]}{src[1]}", rings[("input", src[1])], 0)
            with m.If(en):
                m.d.sync += regs[0].eq(self._read(src, plan.ready(src), hist, results, inputs))
                m.d.sync += [regs[j].eq(regs[j - 1]) for j in range(1, depth)]
            hist[src] = regs
        return hist

    def _imports(self, m, rings, hist, results, inputs):
        """Per cluster, the import registers (:data:`REMOTE_DELAY` deep, loaded every cycle) of
        the places in other clusters its operations read (:meth:`DataflowPlan.imports`), and the
        histories of the values read later, shifted from their import in their slot by a ring of
        the reading cluster (:meth:`DataflowPlan.import_history`): one long wire per place and
        cluster, the later reads local."""
        plan, II = self.plan, self.plan.ii
        ring_of = {}
        for (cls, u), ring in sorted(rings.items(), key=lambda kv: str(kv[0])):
            if cls != "input":
                ring_of.setdefault(plan.home(u, cls), ring)
        regs = {}
        for n, (c, place) in enumerate(sorted(plan.imports(), key=str)):
            line = [self._value(place, hist, results, inputs)]
            for j in range(REMOTE_DELAY):
                reg = Signal(signed(plan.width), name=f"imp{c}_{n}_{j}", reset_less=True)
                m.d.sync += reg.eq(line[-1])
                line.append(reg)
            regs[("import", c, place)] = line[-1]
        for n, ((c, src), depth) in enumerate(sorted(plan.import_history().items(), key=str)):
            first = regs[("import", c, plan.place(src, plan.ready(src)))]
            back = [Signal(signed(plan.width), name=f"imh{c}_{n}_{j}", reset_less=True) for j in range(depth)]
            with m.If(self._enable(m, f"imh{c}_{n}", ring_of[c], (plan.ready(src) + REMOTE_DELAY) % II)):
                m.d.sync += [back[0].eq(first)] + [back[j].eq(back[j - 1]) for j in range(1, depth)]
            regs.update({("import", c, src, j): r for j, r in enumerate(back)})
        return regs

    def _value(self, place, hist, results, inputs):
        """The signal at a :meth:`DataflowPlan.place` (or an import of one: its register in ``hist``)."""
        kind = place[0]
        if kind == "import":
            return hist[place]
        if kind == "const":
            return Const(place[1], signed(self.plan.width))
        if kind == "result":
            return results[place[1]][place[2]]
        if kind == "input":
            return inputs[self.plan.input_names[place[1]]]
        return hist[place[1]][place[2]]

    def _read(self, src, cycle, hist, results, inputs):
        """The value of ``src`` for the sample in its cycle ``cycle``."""
        return self._value(self.plan.place(src, cycle), hist, results, inputs)

    # units -------------------------------------------------------------------------------------
    def _counter(self, m, name):
        """A slot counter of its own (0 .. ii - 1, in lockstep with the rings): the unit's
        selects are tables of its bits."""
        II = self.plan.ii
        count = Signal(range(max(2, II)), name=f"{name}_slot")
        m.d.sync += count.eq(Mux(count == II - 1, 0, count + 1))
        return count

    def _ring(self, m, name):
        """A one-hot slot ring of its own (in lockstep with every other from reset): bit ``s`` is
        high in slot ``s``."""
        II = self.plan.ii
        ring = Signal(II, init=1, name=f"{name}_ring")
        m.d.sync += ring.eq(ring.rotate_left(1))
        return ring

    def _units(self, m, platform, inputs):
        plan, W = self.plan, self.plan.width
        counts = {**plan.units, "mac": plan.units.get("mul", 0)}      # "mac": the multiply-adds' sums
        results = {cls: [Signal(signed(W), name=f"{cls}{u}_r", reset_less=True) for u in range(n)]
                   for cls, n in counts.items()}
        flags = {cls: [Signal(name=f"{cls}{u}_ovf") for u in range(n)] for cls, n in counts.items()}
        by_unit = {}
        for k, op in enumerate(plan.ops):
            by_unit.setdefault((UNIT_CLASS[op.kind], op.unit), []).append(k)
        rings = {key: self._ring(m, f"{key[0]}{key[1]}") for key in by_unit}
        slots = {key: self._counter(m, f"{key[0]}{key[1]}") for key in by_unit}
        rings.update({("input", k): self._ring(m, f"in{k}") for k in range(len(plan.input_names))})
        hist = self._histories(m, rings, results, inputs)
        hist.update(self._imports(m, rings, hist, results, inputs))     # keyed by their ("import", ...) place
        for (cls, u), ks in sorted(by_unit.items()):
            slot = slots[(cls, u)]
            a, b = (self._operand(m, f"{cls}{u}_{p}", slot, ks, p, hist, results, inputs) for p in "ab")
            if cls == "mul":
                self._multiplier(m, platform, u, ks, slot, a, b, results["mul"][u], flags["mul"][u])
                fused = [k for k in ks if plan.ops[k].kind in FUSED]
                if fused:
                    c = self._operand(m, f"mul{u}_c", slot, fused, "c", hist, results, inputs)
                    self._accumulate(m, platform, u, fused, slot, c, results, flags)
            else:
                self._adder(m, platform, u, ks, slot, a, b, results["add"][u], flags["add"][u])
        return results, flags, hist

    def _at_next_slot(self, m, name, slot, ks, value_of, values, offset=0, keep=False):
        """A register holding, in each operation's issue slot (``offset`` cycles later), the index
        of ``value_of(op)`` in ``values`` (0 in an idle slot), loaded in the slot before from the
        unit's slot counter ``slot``: each index bit one LUT of the counter's bits (a table over
        the slots).  ``keep``: a copy synthesis keeps apart from its equals."""
        II = self.plan.ii
        sel = Signal(range(max(2, len(values))), name=f"{name}_sel", reset_less=True,
                     attrs={"keep": 1} if keep else {})
        table = {(self.plan.ops[k].time + offset) % II: values.index(value_of(self.plan.ops[k])) for k in ks}
        with m.Switch(slot):
            for s in range(II):
                with m.Case(s):
                    m.d.sync += sel.eq(table.get((s + 1) % II, 0))
        return sel

    def _operand(self, m, name, slot, ks, port, hist, results, inputs):
        """Operand of one port in its read cycle (:func:`~robocordic.hdl.dataflow_plan.operand_reads`):
        the slot's source chosen by a registered index (combinational: into a multiplier's DSP
        input registers or through an adder's carry chain into its result register)."""
        plan, W = self.plan, self.plan.width
        offset = ADDEND_READ if port == "c" else 0
        place = lambda op: self.plan.source(getattr(op, port), op, op.time + offset)
        values = list(dict.fromkeys(place(plan.ops[k]) for k in ks))
        word = Signal(signed(W), name=name)
        # a select register per SELECT_GROUP bits of the word: each drives its group's levels only
        groups = [(lo, min(W, lo + SELECT_GROUP)) for lo in range(0, W, SELECT_GROUP)] \
            if SELECT_GROUP and len(values) > 1 else [(0, W)]
        for g, (lo, hi) in enumerate(groups):
            sel = self._at_next_slot(m, f"{name}{'' if len(groups) == 1 else f'_g{g}'}", slot, ks, place, values,
                                     offset, keep=len(groups) > 1)
            with m.Switch(sel):
                for i, key in enumerate(values):
                    with m.Case(i):
                        m.d.comb += word[lo:hi].eq(self._value(key, hist, results, inputs)[lo:hi])
        return word

    def _fits(self, v):
        """``v`` holds a ``width``-bit signed value: its bits from ``width - 1`` up are all equal."""
        return self._all_equal(v, self.plan.width - 1)

    def _multiplier(self, m, platform, u, ks, slot, a, b, res, ovf):
        W = self.plan.width
        # 2 cycles after a, b (DSP input registers, the products unregistered into the partial sums)
        # the final sum is there to shift
        prod = split_multiply(m, platform, a, b, W, f"mul{u}", final_register=False, dsp_output_register=False,
                              sites=None if self.dsp_sites is None else self.dsp_sites[u])
        shifts = sorted({self.plan.ops[k].shift for k in ks})
        sel = self._at_next_slot(m, f"mul{u}_sh", slot, ks, lambda op: op.shift, shifts)
        line = [sel]
        for j in range(1, MUL_SHIFT_STAGE + 1):
            nxt = Signal.like(sel, name=f"mul{u}_sh{j}")
            m.d.sync += nxt.eq(line[-1])
            line.append(nxt)
        # (floor(p / 2^(s-1)) + 1) / 2: round half up.  Only the W + 2 low bits of
        # h = floor(p / 2^(s-1)) go through the shift multiplexer, with one bit per shift saying
        # that h has no more (its bits W + 1 up, p's bits W + s up, are all equal); then one carry
        # chain and the overflow test into the result register
        half = Signal(signed(W + 2), name=f"mul{u}_half")
        whole = Signal(name=f"mul{u}_whole")
        with m.Switch(line[-1]):
            for i, s in enumerate(shifts):
                with m.Case(i):
                    m.d.comb += [half.eq((prod >> (s - 1) if s >= 1 else prod << 1)[:W + 2]),
                                 whole.eq(self._all_equal(prod, W + s))]
        rounded = Signal(signed(W + 2), name=f"mul{u}_round")
        m.d.comb += rounded.eq((half + 1) >> 1)
        m.d.sync += [res.eq(rounded[:W]), ovf.eq(~whole | ~self._fits(rounded))]

    def _accumulate(self, m, platform, u, ks, slot, c, results, flags):
        """The multiply-adds' stage: in the cycle after the product register is loaded, its value
        plus or minus the addend into the unit's second result register, with the product's
        overflow flag ORed into the sum's."""
        W = self.plan.width
        sub = self._at_next_slot(m, f"mul{u}_acc_sub", slot, ks, lambda op: op.kind, list(FUSED), ADDEND_READ)
        total = add_sub(m, platform, results["mul"][u], c.as_signed(), sub=sub, width=W + 1, name=f"mul{u}_acc")
        m.d.sync += [results["mac"][u].eq(total[:W]),
                     flags["mac"][u].eq(flags["mul"][u] | ~self._fits(total.as_signed()))]

    @staticmethod
    def _all_equal(v, lsb):
        """``v``'s bits from ``lsb`` to its sign bit are all equal (true when there are none
        above the sign bit)."""
        if lsb >= len(v) - 1:
            return Const(1, 1)
        top = v[lsb:]
        return (top == 0) | (top == (1 << len(top)) - 1)

    def _adder(self, m, platform, u, ks, slot, a, b, res, ovf):
        W = self.plan.width
        sub = self._at_next_slot(m, f"add{u}_sub", slot, ks, lambda op: op.kind, ["add", "sub"])
        total = add_sub(m, platform, a.as_signed(), b.as_signed(), sub=sub, width=W + 1, name=f"add{u}_sum")
        m.d.sync += [res.eq(total[:W]), ovf.eq(~self._fits(total.as_signed()))]

    # flags and output ---------------------------------------------------------------------------
    def _output(self, m, fifo, accept, results, flags, hist, inputs):
        plan = self.plan
        T = plan.output_time
        valid = Signal(T + 1, name="valid_line")
        over = Signal(T + 1, name="overflow_line")
        at = {}
        for k, op in enumerate(plan.ops):
            at.setdefault(plan.ready(("op", k)), []).append(flags[RESULT_OF[op.kind]][op.unit])
        m.d.sync += valid.eq(Cat(accept, valid[:T]))
        m.d.sync += over.eq(Cat(Const(0, 1), Cat(*[over[t] | _any(at.get(t, [])) for t in range(T)])))
        words = [self._read(src, T, hist, results, inputs) for src in plan.outputs]
        out = Signal(self.out_layout, name="out_word")
        w_en = Signal(name="out_en")
        m.d.sync += [out[nm].eq(w) for nm, w in zip(plan.output_names, words)]
        m.d.sync += [out.overflow.eq(over[T]), w_en.eq(valid[T])]
        m.d.comb += [fifo.w_data.eq(out.as_value()), fifo.w_en.eq(w_en)]


def _any(bits):
    """The OR of ``bits`` (one reduction, mapped as a tree); 0 for none."""
    return Cat(*bits).any() if bits else Const(0, 1)
