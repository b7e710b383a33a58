"""Credit-based back-pressure for pipelines that never stall.

A pipeline without clock enables keeps moving whatever its consumer does; its results are written
into an output FIFO, and a new sample is accepted only while the samples in flight plus those
waiting in the FIFO are fewer than the FIFO can hold (the *credits*).  The FIFO can then never
overflow, nothing is lost or duplicated, and ``o.ready`` reaches only the FIFO's read side and the
credit counter -- no combinational path to ``i.ready`` and no enable fanning out to every register.
Used by :class:`robocordic.hdl.cordic.CordicPE` (``flow_control="credit"``) and :class:`robocordic.hdl.pipeline.IKPipeline`.
"""

from amaranth.hdl import Cat, Module, Mux, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

__all__ = ["CreditFifo", "credits_for", "comb_read_fits", "fifo_latency", "COMB_READ_DEPTH"]

#: Deepest output FIFO read combinationally by the unrolled PE (two 16-entry LUT RAM banks on
#: ECP5); deeper ones read through a register (block RAM), one cycle more.
COMB_READ_DEPTH = 32


def comb_read_fits(credits):
    """True when a :class:`CreditFifo` of ``credits`` is read combinationally by the unrolled PE
    (``registered_read=False``: it then needs ``credits + 1`` entries, :data:`COMB_READ_DEPTH` at
    most)."""
    return credits + 1 <= COMB_READ_DEPTH


def fifo_latency(registered_read=True, output_register=False):
    """Cycles from a :class:`CreditFifo` write (``w_en``) to ``o.valid`` when the FIFO is empty:
    1 with a combinational read, 2 with a registered read, 3 with the output register after it."""
    if output_register and not registered_read:
        raise ValueError("CreditFifo output_register needs registered_read=True")
    return 1 + int(bool(registered_read)) + int(bool(output_register))


def credits_for(latency, period=1):
    """Credits that keep a pipeline at full rate: a sample holds its credit from its input
    handshake to its output handshake, ``latency + 1`` cycles when the consumer takes every result,
    and a new sample enters every ``period`` cycles."""
    if latency < 0 or period < 1:
        raise ValueError(f"credits_for: latency must be >= 0 and period >= 1, not {latency}, {period}")
    return -(-(latency + 1) // period)


class CreditFifo(wiring.Component):
    """Output FIFO and credit counter of a pipeline that never stalls.

    Parameters
    ----------
    width : int
        Bits of one result (``w_data``, ``o.payload``).
    credits : int
        Samples that may be in flight or waiting, >= 1 (see :func:`credits_for`).
    registered_read : bool
        True (default): the memory's read is registered (block RAM when large) into an output
        register -- results appear one cycle after their write.  False: the memory is read
        combinationally (LUT RAM; small FIFOs): ``o.payload`` comes from the memory at the read
        pointer, results appear the cycle after their write with no output register, and one
        more entry is kept free (depth > credits: "empty" is "pointers equal").
    output_register : bool
        With ``registered_read``: a fabric register after the memory's read data, from which
        ``o.payload`` comes -- a block RAM's clock-to-output (5.8 ns on ECP5 speed 6, Yosys
        uses no EBR output register) then ends in a flip-flop instead of running on into the
        consumer's logic.  One cycle more (:attr:`latency`); default False.
    read_groups : int
        With ``registered_read``: the memory as this many memories of adjacent bit columns, each
        written and read at copies of the pointers of its own (a wide LUT-RAM FIFO spreads over
        many columns, and one pointer on all of them is a 6.9 ns route) and, with
        ``output_register``, with the output stages' control of its own; default 1.
    write_copies : int
        1 (default) or ``read_groups``: ``w_en`` as that many equal copies of the write enable,
        copy g writing column group g (its memory, its pointer copy, its "not empty" copy;
        copy 0 also the FIFO's own pointer), so that no write enable fans out over the whole
        width.

    Members
    -------
    w_data : In(width)
        The pipeline's result (any packing of ``width`` bits, e.g. a ``data.StructLayout`` value
        cast to bits), written into the FIFO where ``w_en`` is high.
    w_en : In(write_copies)
        Write ``w_data`` this cycle (every bit equal: the copies of ``write_copies``); never
        refused while the credits are respected.
    take_in : In(1)
        A sample was accepted at the pipeline's input this cycle (``i.valid & i.ready``).
    has_credit : Out(1)
        A sample may be accepted (drive the pipeline's ``i.ready`` from it); from a register.
    o : Out(stream.Signature(width))
        The results in write order, ``o.payload`` of ``width`` bits; :attr:`latency` cycles
        from a write into an empty FIFO to ``o.valid``.
    """

    def __init__(self, width, credits, registered_read=True, output_register=False, read_groups=1,
                 write_copies=1):
        if not isinstance(credits, int) or credits < 1:
            raise ValueError(f"CreditFifo credits must be an integer >= 1, not {credits!r}")
        if not isinstance(read_groups, int) or not 1 <= read_groups <= width:
            raise ValueError(f"CreditFifo read_groups must be an integer in 1..{width} (width), "
                             f"not {read_groups!r}")
        if read_groups > 1 and not registered_read:
            raise ValueError("CreditFifo read_groups > 1 needs registered_read=True")
        if write_copies not in (1, read_groups):
            raise ValueError(f"CreditFifo write_copies must be 1 or read_groups ({read_groups}), "
                             f"not {write_copies!r}")
        self.write_copies = write_copies
        self.read_groups = read_groups
        fifo_latency(registered_read, output_register)          # checks the combination
        self.credits = credits
        self.registered_read = bool(registered_read)
        self.output_register = bool(output_register)
        super().__init__({
            "w_data": In(width), "w_en": In(write_copies), "take_in": In(1), "has_credit": Out(1),
            "o": Out(stream.Signature(width)),
        })

    @property
    def latency(self):
        """Cycles from a write to ``o.valid`` when the FIFO is empty (:func:`fifo_latency`)."""
        return fifo_latency(self.registered_read, self.output_register)

    @property
    def depth(self):
        """Memory entries: the credits rounded up to a power of two (the memory then never holds
        as many results as it has entries -- see ``elaborate`` -- and the pointers wrap by
        themselves; LUT RAM and block RAM come in power-of-two depths anyway)."""
        held = self.credits if self.registered_read else self.credits + 1
        return 1 << max(1, (held - 1).bit_length())

    def elaborate(self, platform):
        # A ring buffer without a full check: the credits guarantee it never overflows, so the
        # write enable goes straight from the pipeline's valid register to the memory (a general
        # FIFO such as lib.fifo.SyncFIFOBuffered gates it with its level compare, a long path
        # on ECP5).  Registered read (block RAM when large), output register
        # loaded when it is empty or being taken.
        #
        # Empty is "write pointer == read pointer": the memory never holds depth results.  (The
        # output register is empty only in a cycle after one without a load, i.e. after one in
        # which the memory was empty, so then it holds at most one result; else the output
        # register holds one of the at most ``credits <= depth`` results.)  No level counter.
        m = Module()
        n, width = self.depth, len(self.w_data)
        wp = self._wp = Signal(range(n), name="write_ptr")
        mem = None
        if self.read_groups == 1:
            mem = m.submodules.storage = Memory(shape=width, depth=n, init=[])
            wr = mem.write_port()
        rp = Signal(range(n), name="read_ptr")
        # "memory not empty" as a register: no compare of the pointers in front of the pin, the
        # credit logic or the block RAM's clock enable (such a compare limits the clock of a PE
        # with a deep FIFO).  It falls only when the last word is read with no write, i.e. when the read
        # pointer + 1 (a register of its own) equals the write pointer
        nonempty = Signal(name="mem_nonempty")
        rp1 = Signal(range(n), init=1 % n, name="read_ptr_plus1")
        read = Signal(name="read")           # a word leaves the memory this cycle
        if mem is not None:
            m.d.comb += [wr.addr.eq(wp), wr.data.eq(self.w_data), wr.en.eq(self.w_en[0])]
        with m.If(self.w_en[0]):
            m.d.sync += [wp.eq(wp + 1), nonempty.eq(1)]
        with m.Elif(read):
            m.d.sync += nonempty.eq(rp1 != wp)
        with m.If(read):
            m.d.sync += [rp.eq(rp + 1), rp1.eq(rp1 + 1)]
        if not self.registered_read:
            # the result at the read pointer, combinationally (the memory holds at most credits
            # < depth results, so "pointers equal" is "empty")
            rd = mem.read_port(domain="comb")
            m.d.comb += [rd.addr.eq(rp), read.eq(nonempty & self.o.ready),
                         self.o.valid.eq(nonempty), self.o.payload.eq(rd.data)]
            self._credit_counter(m, read)
            return m
        if self.output_register and self.read_groups > 1:
            self._grouped_output(m, n, width, read, nonempty, rp1)
            return m
        if self.read_groups == 1:
            rd = mem.read_port(domain="sync", transparent_for=())
            m.d.comb += [rd.addr.eq(rp), rd.en.eq(read)]
            rd_data = rd.data
        else:
            rd_data = self._grouped_reads(m, n, width, [read] * self.read_groups)
        out_valid = Signal(name="out_valid")
        if not self.output_register:
            # o.valid from a copy of out_valid: the copy sits at the pin, the original near the
            # pointer and credit logic it feeds ("keep": gen.synth keeps the two apart)
            out_valid_pin = Signal(name="out_valid_pin", attrs={"keep": 1})
            m.d.comb += [read.eq(nonempty & (~out_valid | self.o.ready)),
                         self.o.valid.eq(out_valid_pin), self.o.payload.eq(rd_data)]
            with m.If(read):
                m.d.sync += [out_valid.eq(1), out_valid_pin.eq(1)]
            with m.Elif(self.o.ready):
                m.d.sync += [out_valid.eq(0), out_valid_pin.eq(0)]
            self._credit_counter(m, out_valid & self.o.ready)
            return m
        # Two output stages: the memory's read data (valid: out_valid) and the fabric register
        # (valid: reg_valid, with the pin copy).  The read data moves on when the register is
        # empty or being taken; the memory is read when its data stage is empty or moving on.
        reg = Signal(width, name="out_data")
        reg_valid = Signal(name="out_reg_valid")
        reg_valid_pin = Signal(name="out_reg_valid_pin", attrs={"keep": 1})
        move = Signal(name="out_move")
        m.d.comb += [move.eq(out_valid & (~reg_valid | self.o.ready)),
                     read.eq(nonempty & (~out_valid | move)),
                     self.o.valid.eq(reg_valid_pin), self.o.payload.eq(reg)]
        with m.If(read):
            m.d.sync += out_valid.eq(1)
        with m.Elif(move):
            m.d.sync += out_valid.eq(0)
        with m.If(move):
            m.d.sync += [reg.eq(rd_data), reg_valid.eq(1), reg_valid_pin.eq(1)]
        with m.Elif(self.o.ready):
            m.d.sync += [reg_valid.eq(0), reg_valid_pin.eq(0)]
        self._credit_counter(m, reg_valid & self.o.ready)
        return m

    def _group_edges(self, width):
        return [width * g // self.read_groups for g in range(self.read_groups + 1)]

    def _grouped_reads(self, m, n, width, reads):
        """The storage as :attr:`read_groups` memories of adjacent columns, each written at its
        own copy of the write pointer and read at its own copy of the read pointer (the same
        values as ``write_ptr`` / ``read_ptr``) when its ``reads[g]`` is set; returns the read data
        (all columns, in order)."""
        edges = self._group_edges(width)
        parts = []
        for g, (lo, hi) in enumerate(zip(edges, edges[1:])):
            read = reads[g]
            part = Memory(shape=hi - lo, depth=n, init=[])
            m.submodules[f"storage{g}"] = part
            wr = part.write_port()
            wp = Signal(range(n), name=f"write_ptr_g{g}", attrs={"keep": 1})
            w_en = self.w_en[g % self.write_copies]
            with m.If(w_en):
                m.d.sync += wp.eq(wp + 1)
            m.d.comb += [wr.addr.eq(wp), wr.data.eq(self.w_data[lo:hi]), wr.en.eq(w_en)]
            rp = Signal(range(n), name=f"read_ptr_g{g}", attrs={"keep": 1})
            with m.If(read):
                m.d.sync += rp.eq(rp + 1)
            rd = part.read_port(domain="sync", transparent_for=())
            m.d.comb += [rd.addr.eq(rp), rd.en.eq(read)]
            parts.append(rd.data)
        return Cat(*parts)

    def _grouped_output(self, m, n, width, read, nonempty, rp1):
        """Read groups with the output register: each group of columns has the output stages'
        control of its own -- copies of "memory not empty", "read data valid" and "register
        valid", and its own read / move enables from them -- so that no enable fans out over the
        whole width (one move / read enable on the 151 columns of the IK's FIFO is a 4 ns route
        across 20 columns).  The copies hold the same values in every cycle; group 0's read steps the
        pointers and ``mem_nonempty``, ``out_reg_valid`` counts the credits."""
        groups = self.read_groups
        ne_next = Signal(name="mem_nonempty_if_read")          # the pointers' compare, once
        m.d.comb += ne_next.eq(rp1 != self._wp)
        reads, moves, reg_valids = [], [], []
        for g in range(groups):
            # group 0's registers are the FIFO's own (nonempty, read); the others are copies
            ne = nonempty if g == 0 else Signal(name=f"mem_nonempty_g{g}", attrs={"keep": 1})
            rd_g = read if g == 0 else Signal(name=f"read_g{g}")
            ov = Signal(name=f"out_valid_g{g}", attrs={"keep": 1})
            rv = Signal(name=f"out_reg_valid_g{g}", attrs={"keep": 1})
            mv = Signal(name=f"out_move_g{g}")
            m.d.comb += [mv.eq(ov & (~rv | self.o.ready)), rd_g.eq(ne & (~ov | mv))]
            if g:
                with m.If(self.w_en[g % self.write_copies]):
                    m.d.sync += ne.eq(1)
                with m.Elif(rd_g):
                    m.d.sync += ne.eq(ne_next)
            with m.If(rd_g):
                m.d.sync += ov.eq(1)
            with m.Elif(mv):
                m.d.sync += ov.eq(0)
            with m.If(mv):
                m.d.sync += rv.eq(1)
            with m.Elif(self.o.ready):
                m.d.sync += rv.eq(0)
            reads.append(rd_g)
            moves.append(mv)
            reg_valids.append(rv)
        rd_data = self._grouped_reads(m, n, width, reads)
        edges = self._group_edges(width)
        reg = Signal(width, name="out_data")
        reg_valid_pin = Signal(name="out_reg_valid_pin", attrs={"keep": 1})
        for g, (lo, hi) in enumerate(zip(edges, edges[1:])):
            with m.If(moves[g]):
                m.d.sync += reg[lo:hi].eq(rd_data[lo:hi])
        with m.If(moves[0]):
            m.d.sync += reg_valid_pin.eq(1)
        with m.Elif(self.o.ready):
            m.d.sync += reg_valid_pin.eq(0)
        m.d.comb += [self.o.valid.eq(reg_valid_pin), self.o.payload.eq(reg)]
        self._credit_counter(m, reg_valids[0] & self.o.ready)

    def _credit_counter(self, m, taken_now):
        """``has_credit`` from the credits in use; ``taken_now``: a result leaves this cycle."""
        # The credit of a result taken in cycle t returns through a register (credit_return) at
        # t + 1: credits_used counts it until then, so no carry chain waits for
        # o.valid & o.ready (the output register sits at the pins, the counter elsewhere), and
        # has_credit is a register itself, "used - pending return != credits" of the next cycle
        # from flags of the count and the three one-bit changes: the same values, cycle for
        # cycle, as an immediate return with a combinational compare.
        n_c = self.credits
        taken = Signal(name="credit_return")
        not_taken = Signal(init=1, name="credit_no_return")
        m.d.sync += [taken.eq(taken_now), not_taken.eq(~taken_now)]
        used = Signal(range(n_c + 2), name="credits_used")
        # both next values from registers only (used + 1 - taken = used + not_taken, used - taken
        # = used + (-1 if taken)): two short carry chains without logic in front; take_in (from
        # has_credit) only selects between them
        wu = len(used)
        plus = Signal(wu, name="credits_if_take")
        same = Signal(wu, name="credits_if_none")
        m.d.comb += [plus.eq(used + not_taken), same.eq(used + taken.replicate(wu))]
        m.d.sync += used.eq(Mux(self.take_in, plus, same))
        # next "used - return" = used + take_in - taken - taken_now: equal to credits iff used is
        # credits - (take_in - taken - taken_now)
        eq = {d: Signal(name=f"credits_used_is_c{d:+d}".replace("+", "p").replace("-", "m"))
              for d in (-1, 0, 1)}
        for d, sig in eq.items():
            m.d.comb += sig.eq(used == n_c + d)
        full_next = Signal(name="credits_full_next")
        with m.Switch(Cat(self.take_in, taken, taken_now)):
            for code in range(8):
                delta = (code & 1) - ((code >> 1) & 1) - ((code >> 2) & 1)
                with m.Case(code):
                    m.d.comb += full_next.eq(eq[-delta] if -delta in eq else 0)
        has_credit = Signal(init=1, name="has_credit_r")
        m.d.sync += has_credit.eq(~full_next)
        m.d.comb += self.has_credit.eq(has_credit)
