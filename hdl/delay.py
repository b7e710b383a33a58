"""Delay buffers: the balancing delay lines of a pipelined task graph.

Two components, both with an optional valid bit travelling with the data and a clock-enable input
``en`` so that a whole pipeline can freeze under back-pressure:

* :class:`TappedDelayLine` — one chain of storage, several taps (the paper's *tapped delay line
  buffer*: one producer feeding several consumers at different delays; its cost is its longest tap);
* :class:`DelayLine` — one tap.

Timing model (both implementations, cycle-exact)
------------------------------------------------
Let ``x[n]`` be the input (``i``, ``i_valid``) presented during the ``n``-th clock cycle in which
``en`` is high ("enabled cycle").  During enabled cycle ``n`` a tap of length ``L`` presents
``x[n - L]`` on its output; ``L = 0`` is a wire (the input itself, combinationally).  While ``en``
is low nothing moves and every output holds its value.  Before ``L`` enabled cycles have passed
since reset the tap's valid output is 0 (its data output is then unspecified: 0 for registers,
stale block-RAM contents for memories).  A reference model is a ``collections.deque`` of ``L``
entries that is shifted on every enabled clock edge (see ``tests/test_delay.py``).

Implementation
--------------
A tap of length ``L`` is served by registers when ``L < memory_threshold`` (or the threshold is
``None``) and otherwise from one :class:`amaranth.lib.memory.Memory` shared by all memory taps
of the line: depth ``D = max(L) - 2`` words of ``data (+ valid)`` bits, one write port, one
synchronous (registered, non-transparent) read port per tap, a circular write pointer ``w`` and
tap address ``(w + 2 - L) mod D`` (a register stepping with ``w``, not an adder); the read
port's output register and a fabric register after it provide the last two cycles of delay,
which is why the depth is ``L - 2``.  (The fabric register keeps the block RAM's clock-to-output
time, 5.6 ns on ECP5 with the EBR's own output register unused, out of the consumer's path, where
it would limit the clock of a large pipeline.)  A small saturating fill counter masks
the valid of words read before they were ever written after a reset (block RAM is not reset).
Taps of length 0, 1 and 2 of a memory line are a wire and one or two registers.  Registers are cheap in FPGA fabric only
for short lines; for the long balancing buffers of a 24-bit unrolled pipeline block RAM (or
LUT RAM) is what fits an ECP5.
"""

from amaranth.hdl import Module, Mux, Signal, Shape, unsigned
from amaranth.lib import data, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

__all__ = ["DelayLine", "TappedDelayLine", "register_bits"]


def _check_shape(shape):
    try:
        Shape.cast(shape)
    except TypeError as exc:
        raise TypeError(f"shape must be shape-castable (an Amaranth Shape, int width, "
                        f"lib.data layout, enum), not {shape!r}") from exc
    return shape


def _check_length(value, name):
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0 (clock cycles / enabled cycles), "
                         f"not {value!r}")
    return value


def _check_threshold(value):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 2:
        raise ValueError(f"memory_threshold must be None (registers only) or an integer >= 2 "
                         f"(taps at least this long come from block RAM), not {value!r}")
    return value


def register_bits(shape, length, *, with_valid=True, memory_threshold=None):
    """Flip-flop bits of a delay line (its storage outside block RAM).

    Parameters
    ----------
    shape : shape-castable
        Data shape.
    length : int or sequence of int
        Tap length(s) in enabled cycles.
    with_valid, memory_threshold
        As for :class:`TappedDelayLine`.

    Returns
    -------
    (int, int)
        ``(register_bits, memory_bits)``: flip-flops holding words (register stages, the tap-1
        and tap-2 registers, and the two output registers of each block-RAM read port -- the
        port's own and the fabric register after it; the address and fill counters excluded)
        and block-RAM bits.
    """
    taps = [length] if isinstance(length, int) else list(length)
    word = Shape.cast(shape).width + (1 if with_valid else 0)
    longest = max(taps, default=0)
    if _uses_memory(taps, memory_threshold):
        short = 2 if 2 in taps else (1 if 1 in taps else 0)
        regs = word * short + 2 * word * sum(1 for t in taps if t >= 3)
        return regs, (word * (longest - 2) if longest >= 3 else 0)
    return word * longest, 0


def _uses_memory(taps, threshold):
    return threshold is not None and max(taps, default=0) >= threshold


class TappedDelayLine(wiring.Component):
    """One delay chain with several taps, valid propagation and clock enable.

    Parameters
    ----------
    shape : shape-castable
        Shape of the data (any Amaranth shape or ``lib.data`` layout; a fixed-point word of a
        :class:`robocordic.hdl.fixed.FixedFormat` is ``fmt.shape``).
    taps : sequence of int
        Tap lengths in enabled cycles, each >= 0 (duplicates allowed).  At least one tap.
    with_valid : bool
        Carry a valid bit along with the data (``i_valid`` -> ``o_valid``).  A pipeline that
        tracks validity elsewhere can leave it out to save one bit per stage.
    memory_threshold : int >= 2 or None
        When the longest tap is at least this long, the line is built from one block-RAM
        :class:`~amaranth.lib.memory.Memory` (see the module docstring); ``None`` means always
        registers.
    enable_copies : int >= 1
        Width of ``en``: copies of the one clock enable, each driving a contiguous group of the
        register stages (copy 0 also the block-RAM ports and pointers), so that each copy can be
        a flip-flop placed next to its group -- a line of a few hundred flip-flops on one enable
        net is a long route in a large pipeline.  At most the longest tap.

    Members
    -------
    i : In(shape)
        Input data ``x[n]``, in the caller's format (e.g. a signed word of a ``FixedFormat``).
    i_valid : In(1)
        Input valid (only with ``with_valid``).
    en : In(enable_copies), init all ones
        Clock enable: the line advances only on clock edges where it is high.  With several
        copies every bit must carry the same value (bit ``c`` enables the stages of group ``c``).
    o : Out(data.ArrayLayout(shape, len(taps)))
        ``o[k]`` is tap ``k``: ``x[n - taps[k]]``, in the format of ``i``.
    o_valid : Out(len(taps))
        Bit ``k`` is the valid of tap ``k`` (only with ``with_valid``).

    Latency: tap ``k`` delays by exactly ``taps[k]`` enabled cycles (0: combinational).
    """

    def __init__(self, shape, taps, *, with_valid=True, memory_threshold=None, enable_copies=1):
        self.shape = _check_shape(shape)
        if isinstance(taps, int) or not hasattr(taps, "__iter__"):
            raise ValueError(f"taps must be a sequence of tap lengths, not {taps!r}")
        taps = tuple(taps)
        if not taps:
            raise ValueError("taps must contain at least one tap length")
        for k, t in enumerate(taps):
            _check_length(t, f"taps[{k}]")
        self.taps = taps
        self.with_valid = bool(with_valid)
        self.memory_threshold = _check_threshold(memory_threshold)
        longest = max(taps)
        if (not isinstance(enable_copies, int) or isinstance(enable_copies, bool)
                or not 1 <= enable_copies <= max(1, longest)):
            raise ValueError(f"enable_copies must be an integer in 1..{max(1, longest)} (the "
                             f"longest tap), not {enable_copies!r}")
        self.enable_copies = enable_copies
        members = {
            "i": In(shape),
            "en": In(enable_copies, init=(1 << enable_copies) - 1),
            "o": Out(data.ArrayLayout(shape, len(taps))),
        }
        if self.with_valid:
            members["i_valid"] = In(1)
            members["o_valid"] = Out(len(taps))
        super().__init__(members)

    @property
    def length(self):
        """Longest tap (the cost of the line in stages)."""
        return max(self.taps)

    @property
    def uses_memory(self):
        """True when the line is built from block RAM."""
        return _uses_memory(self.taps, self.memory_threshold)

    @property
    def latency(self):
        """Tap lengths in enabled cycles (tuple, same order as ``taps``)."""
        return self.taps

    def storage_bits(self):
        """``(register_bits, memory_bits)``, see :func:`register_bits`."""
        return register_bits(self.shape, self.taps, with_valid=self.with_valid,
                             memory_threshold=self.memory_threshold)

    # ------------------------------------------------------------------------------------------

    def _word_layout(self):
        fields = {"data": self.shape}
        if self.with_valid:
            fields["valid"] = 1
        return data.StructLayout(fields)

    def elaborate(self, platform):
        m = Module()
        layout = self._word_layout()
        word_in = Signal(layout)
        m.d.comb += word_in.data.eq(self.i)
        if self.with_valid:
            m.d.comb += word_in.valid.eq(self.i_valid)

        if self.uses_memory:
            tap_words = self._elaborate_memory(m, layout, word_in)
        else:
            tap_words = self._elaborate_registers(m, layout, word_in)

        for k, word in enumerate(tap_words):
            m.d.comb += self.o[k].eq(word.data)
            if self.with_valid:
                m.d.comb += self.o_valid[k].eq(word.valid)
        return m

    def _stage_enable(self, j):
        """The enable copy of register stage ``j`` (1 .. length): contiguous groups."""
        return self.en[(j - 1) * self.enable_copies // self.length]

    def _register_stages(self, m, layout, word_in, count):
        """``[x[n], x[n - 1], ..., x[n - count]]``: the input and ``count`` enabled registers."""
        stages = [word_in]
        for j in range(1, count + 1):
            reg = Signal(layout, name=f"stage{j}")
            with m.If(self._stage_enable(j)):
                m.d.sync += reg.eq(stages[-1])
            stages.append(reg)
        return stages

    def _elaborate_registers(self, m, layout, word_in):
        stages = self._register_stages(m, layout, word_in, self.length)
        return [stages[t] for t in self.taps]

    def _elaborate_memory(self, m, layout, word_in):
        # taps 0, 1 and 2 from the input and two registers
        stages = self._register_stages(m, layout, word_in, min(self.length, 2))
        en0 = self.en[0]                     # pointers, ports and the read registers
        if self.length < 3:
            return [stages[t] for t in self.taps]
        depth = self.length - 2              # >= 1 since length >= 3
        m.submodules.memory = memory = Memory(shape=layout, depth=depth, init=[])
        wr = memory.write_port()
        addr_shape = unsigned(max(1, (depth - 1).bit_length()))
        wptr = Signal(addr_shape)
        with m.If(en0):
            m.d.sync += wptr.eq(Mux(wptr == depth - 1, 0, wptr + 1))
        m.d.comb += [wr.addr.eq(wptr), wr.data.eq(word_in), wr.en.eq(en0)]

        # fill counts enabled cycles since reset, saturating at depth: a read of tap L at cycle n
        # returns x[n + 2 - L] at cycle n + 1 (and from the fabric register at n + 2), written
        # after reset only once n >= L - 2.
        fill = Signal(range(depth + 1))
        with m.If(en0 & (fill != depth)):
            m.d.sync += fill.eq(fill + 1)

        rptrs = {}                           # tap address register per address offset
        words = []
        for k, tap in enumerate(self.taps):
            if tap < 3:
                words.append(stages[tap])
                continue
            rd = memory.read_port()          # synchronous, non-transparent: reads the old word
            # the tap address (w + 2 - L) mod D is a register of its own, stepping with w, so
            # that no computed address (adder, wrap test) runs in front of a LUT-RAM read and
            # its bank multiplexer
            offset = (2 - tap) % depth
            if offset not in rptrs:
                rptr = Signal(addr_shape, init=offset, name=f"rd{len(rptrs)}_addr")
                with m.If(en0):
                    m.d.sync += rptr.eq(Mux(rptr == depth - 1, 0, rptr + 1))
                rptrs[offset] = rptr
            m.d.comb += [rd.addr.eq(rptrs[offset]), rd.en.eq(en0)]
            word = Signal(layout, name=f"tap{k}")
            read = Signal(layout, name=f"tap{k}_read")     # the fabric register after the port
            with m.If(en0):
                m.d.sync += read.eq(rd.data)
            m.d.comb += word.data.eq(read.data)
            if self.with_valid:
                # (fill >= L - 2) a cycle late is "n >= L - 1", two cycles late "n >= L"
                written = Signal(name=f"tap{k}_written")
                written2 = Signal(name=f"tap{k}_written2")
                with m.If(en0):
                    m.d.sync += [written.eq(fill >= tap - 2), written2.eq(written)]
                m.d.comb += word.valid.eq(read.valid & written2)
            words.append(word)
        return words


class DelayLine(wiring.Component):
    """A delay line of ``length`` enabled cycles with valid propagation and clock enable.

    Parameters
    ----------
    shape : shape-castable
        Data shape.
    length : int
        Delay in enabled cycles, >= 0 (0: a wire).
    with_valid, memory_threshold
        As for :class:`TappedDelayLine`.

    Members
    -------
    i : In(shape)
        Input data ``x[n]``, in the caller's format.
    i_valid : In(1)
        Input valid (only with ``with_valid``).
    en : In(1), init 1
        Clock enable: the line advances only on clock edges where it is high.
    o : Out(shape)
        ``x[n - length]``, in the format of ``i``.
    o_valid : Out(1)
        Valid of ``o`` (only with ``with_valid``).

    Latency: exactly ``length`` enabled cycles.
    """

    def __init__(self, shape, length, *, with_valid=True, memory_threshold=None):
        self.shape = _check_shape(shape)
        self.length = _check_length(length, "length")
        self.with_valid = bool(with_valid)
        self.memory_threshold = _check_threshold(memory_threshold)
        members = {"i": In(shape), "en": In(1, init=1), "o": Out(shape)}
        if self.with_valid:
            members["i_valid"] = In(1)
            members["o_valid"] = Out(1)
        super().__init__(members)

    @property
    def latency(self):
        """Delay in enabled cycles."""
        return self.length

    @property
    def uses_memory(self):
        return _uses_memory([self.length], self.memory_threshold)

    def storage_bits(self):
        """``(register_bits, memory_bits)``, see :func:`register_bits`."""
        return register_bits(self.shape, self.length, with_valid=self.with_valid,
                             memory_threshold=self.memory_threshold)

    def elaborate(self, platform):
        m = Module()
        m.submodules.line = line = TappedDelayLine(
            self.shape, [self.length], with_valid=self.with_valid,
            memory_threshold=self.memory_threshold)
        m.d.comb += [line.i.eq(self.i), line.en.eq(self.en), self.o.eq(line.o[0])]
        if self.with_valid:
            m.d.comb += [line.i_valid.eq(self.i_valid), self.o_valid.eq(line.o_valid[0])]
        return m
