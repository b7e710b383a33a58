"""Credit-based back-pressure for pipelines that never stall.

A pipeline without clock enables keeps moving whatever its consumer does; its results are written
into an output FIFO, and a new sample is accepted only while the samples in flight plus those
waiting in the FIFO are fewer than the FIFO can hold (the *credits*).  The FIFO can then never
overflow, nothing is lost or duplicated, and ``o.ready`` reaches only the FIFO's read side and the
credit counter -- no combinational path to ``i.ready`` and no enable fanning out to every register.
Used by :class:`hdl.cordic.CordicPE` (``flow_control="credit"``) and :class:`hdl.pipeline.IKPipeline`.
"""

from amaranth.hdl import Module, Mux, Signal
from amaranth.lib import stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

__all__ = ["CreditFifo", "credits_for"]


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

    Ports
    -----
    w_data, w_en : In
        The pipeline's result and its valid bit, written into the FIFO (never refused while the
        credits are respected).
    take_in : In(1)
        A sample was accepted at the pipeline's input this cycle (``i.valid & i.ready``).
    has_credit : Out(1)
        A sample may be accepted (drive the pipeline's ``i.ready`` from it); from a register.
    o : Out(stream.Signature(width))
        The results, in order.
    """

    def __init__(self, width, credits):
        if not isinstance(credits, int) or credits < 1:
            raise ValueError(f"CreditFifo credits must be an integer >= 1, not {credits!r}")
        self.credits = credits
        super().__init__({
            "w_data": In(width), "w_en": In(1), "take_in": In(1), "has_credit": Out(1),
            "o": Out(stream.Signature(width)),
        })

    @property
    def depth(self):
        """Memory entries: one per credit (results in memory + the output register never exceed
        the credits)."""
        return self.credits

    def elaborate(self, platform):
        # A ring buffer without a full check: the credits guarantee it never overflows, so the
        # write enable goes straight from the pipeline's valid register to the memory (a general
        # FIFO such as lib.fifo.SyncFIFOBuffered gates it with its level compare, which was the
        # critical path of the ECP5 PE).  Registered read (block RAM when large), output register
        # loaded when it is empty or being taken.
        m = Module()
        n, width = self.credits, len(self.w_data)
        mem = m.submodules.storage = Memory(shape=width, depth=n, init=[])
        wr = mem.write_port()
        rd = mem.read_port(domain="sync", transparent_for=())

        def step(p):
            return (p + 1)[:len(p)] if n & (n - 1) == 0 else Mux(p == n - 1, 0, p + 1)

        wp = Signal(range(n), name="write_ptr")
        rp = Signal(range(n), name="read_ptr")
        stored = Signal(range(n + 1), name="stored")     # written, not yet read from memory
        out_valid = Signal(name="out_valid")
        load = Signal(name="load")
        m.d.comb += [wr.addr.eq(wp), wr.data.eq(self.w_data), wr.en.eq(self.w_en),
                     load.eq((stored != 0) & (~out_valid | self.o.ready)),
                     rd.addr.eq(rp), rd.en.eq(load),
                     self.o.valid.eq(out_valid), self.o.payload.eq(rd.data)]
        with m.If(self.w_en):
            m.d.sync += wp.eq(step(wp))
        with m.If(load):
            m.d.sync += [rp.eq(step(rp)), out_valid.eq(1)]
        with m.Elif(self.o.ready):
            m.d.sync += out_valid.eq(0)
        m.d.sync += stored.eq(stored + self.w_en - load)

        # The credit of a result taken in cycle t returns through a register (taken) at t + 1:
        # used counts it until then and has_credit subtracts it, so the behaviour is that of an
        # immediate return, but no carry chain waits for o.valid & o.ready (the output register
        # sits at the pins, the counter wherever its users are).
        taken = Signal(name="credit_return")
        m.d.sync += taken.eq(self.o.valid & self.o.ready)
        used = Signal(range(self.credits + 2), name="credits_used")
        # both next values from registers; take_in (from has_credit) only selects between them
        m.d.sync += used.eq(Mux(self.take_in, used + 1 - taken, used - taken))
        m.d.comb += self.has_credit.eq(used != self.credits + taken)
        return m
