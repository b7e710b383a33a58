"""Property harnesses for the formal proofs: each design inside a module of Amaranth ``Assert`` /
``Assume`` / ``Cover`` statements, its inputs free (the solver picks them in every cycle).

What every stream harness checks (:class:`StreamChecks`), with ``count`` the samples accepted at the
input and not yet taken at the output:

* the environment keeps the ``lib.stream`` contract (assumed): once ``i.valid`` is high it stays
  high, with the same payload, until ``i.ready``;
* the design keeps it (asserted) on ``o``: ``o.valid`` stays high, ``o.payload`` unchanged, until
  ``o.ready``;
* nothing is emitted that was not accepted (a result is taken only with ``count > 0``), results
  come in input order, none lost, none duplicated (a sample the environment marks, any one, leaves
  with its tag when the samples ahead of it have left: :meth:`StreamChecks.conservation`);
* ``count <= capacity``, and ``i.ready`` low only at capacity (the rule of each design: see its
  harness);
* covers: back-pressure (``o.valid & ~o.ready``) and full capacity (``count == capacity``).

The tag of a sample is a payload field that the design passes through unchanged (the FIFO's
data, the delay line's word; for the CORDIC PE the ``x`` of linear rotation, which the
bit-exact model passes through: its flow control is the same for every function).  The harnesses
are built by :func:`harness` from a design name and its options (:data:`DESIGNS`), and run by
:mod:`robocordic.gen.formal`.  The SIMD array runs :func:`simd_tag_program`, whose outputs are its
input.

Helper invariants (``inv_...`` properties, ``helpers`` of :class:`Harness`) tie the harness's counts to the
design's registers (named through :class:`Observed`), so that k-induction can close: the delay
lines' stages, the FIFO's pointers and credits, the unrolled PE's valid chain.
"""

import inspect
import re

from amaranth.hdl import (Assert, Assume, Cat, ClockDomain, Const, Cover, Elaboratable, Module, Mux,
                          Signal, Value)
from amaranth.lib import stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from robocordic.hdl.cordic import CordicPE
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.credit import CreditFifo, credits_for
from robocordic.hdl.delay import DelayLine, TappedDelayLine
from robocordic.hdl.errors import RobocordicError
from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.pipeline_plan import FIFO_READ_GROUPS, OUTPUT_FIFO, OUTPUT_FIFO_LATENCY, tap_length
from robocordic.hdl.shuffle import route
from robocordic.hdl.simd import SimdArray
from robocordic.hdl.simd_isa import PE_PIPELINES, Instruction, SimdProgram, add_stages_for

__all__ = ["Harness", "StreamChecks", "DESIGNS", "harness", "DroppingFifo", "IKFlowSkeleton",
           "simd_tag_program", "PROPERTY_PREFIX", "COVER_PREFIX"]

#: Signal name prefixes of the asserted and covered conditions (the runner finds them in traces).
PROPERTY_PREFIX = "prop_"
COVER_PREFIX = "cover_"


class Harness(Elaboratable):
    """A design under its properties.

    Attributes
    ----------
    name : str
        The design and its configuration, for reports.
    ports : list of Signal
        The clock, the reset (assumed low) and the free inputs.
    properties, covers : list of str
        Names of the asserted and covered conditions (signals ``prop_<name>``, ``cover_<name>``).
    helpers : list of str
        The properties that are helper invariants (``inv_...``): each k-induction asserts them too.
    depth : int
        Steps for the bounded check and for k-induction: at least the design's latency plus its
        capacity's fill and drain.
    """

    def __init__(self, name, build, depth):
        self.name = name
        self._build = build
        self.depth = depth
        self.domain = ClockDomain("sync")
        self.ports = [self.domain.clk, self.domain.rst]
        self.properties, self.covers, self.helpers = [], [], []
        self.only = None             # property names to assert (None: all)

    def free(self, shape, name):
        """A free input: any value in every cycle."""
        sig = Signal(shape, name=f"free_{name}")
        self.ports.append(sig)
        return sig

    def prop(self, m, name, cond, helper=False):
        """``Assert(cond)`` through a signal ``prop_<name>`` (its value names a failure);
        ``helper``: an invariant that ties the harness's reference state to the design's, asserted
        beside every property in its k-induction (:attr:`helpers`)."""
        sig = Signal(name=PROPERTY_PREFIX + name)
        m.d.comb += sig.eq(cond)
        self.properties.append(name)
        if helper:
            self.helpers.append(name)
        if self.only is None or name in self.only:
            m.d.comb += Assert(sig, name)

    def cover(self, m, name, cond):
        sig = Signal(name=COVER_PREFIX + name)
        m.d.comb += [sig.eq(cond), Cover(sig, name)]
        self.covers.append(name)

    def elaborate(self, platform):
        # elaborated once per run (a run may assert a subset, :attr:`only`): the free inputs and
        # the names are made again, in place (the emitter holds the list of ports)
        del self.ports[2:]
        for names in (self.properties, self.covers, self.helpers):
            names.clear()
        m = Module()
        m.domains.sync = self.domain
        m.d.comb += Assume(~self.domain.rst)
        self._build(self, m)
        return m


class Observed(Elaboratable):
    """A design elaborated once, ahead of its harness, so that helper invariants can name its
    internal registers (:meth:`signal`): k-induction closes only when the harness's reference state
    is tied to the design's.  Named submodules that are components are elaborated in place too
    (``"line.stage1"`` names ``stage1`` of submodule ``line``).  It reads the elaborated
    :class:`~amaranth.hdl.Module`'s private tables of driven signals and submodules: a view for
    the proofs only, which changes nothing in the design."""

    def __init__(self, dut):
        self.dut = dut
        self._module, self._signals = None, {}
        self.parts = {"": dut}                     # the design and its submodules by path

    def _elaborate(self, obj, prefix):
        obj._MustUse__used = True                  # elaborated here, not by Fragment.get
        mod = obj.elaborate(None)
        for sig in mod._driving.keys():
            self._signals.setdefault(prefix + sig.name, sig)
        for name, (sub, loc) in list(mod._named_submodules.items()):
            if isinstance(sub, wiring.Component) and not isinstance(sub, Memory):
                self.parts[prefix + name] = sub
                mod._named_submodules[name] = (self._elaborate(sub, f"{prefix}{name}."), loc)
        return mod

    def names(self):
        """The names of the signals the design drives (``"sub.name"`` inside submodules)."""
        self.elaborate(None)
        return list(self._signals)

    def signal(self, name):
        self.elaborate(None)
        if name not in self._signals:
            raise KeyError(f"{type(self.dut).__name__} drives no signal {name!r}")
        return self._signals[name]

    def elaborate(self, platform):
        if self._module is None:
            self._module = self._elaborate(self.dut, "")
        return self._module


class StreamChecks:
    """The stream contract and conservation on one design (see the module docstring)."""

    @staticmethod
    def conservation(h, m, capacity, tag_width, accept, take, tag_in, tag_out):
        """The counts and the tracked sample; ``accept`` / ``take``: the input and output
        handshakes this cycle, ``tag_in`` / ``tag_out``: the tag of the sample accepted / taken,
        ``capacity``: the samples the design may hold.  Returns ``count`` (accepted, not taken).

        The environment marks one accepted sample of its choice (a free input); the harness keeps
        its tag and the number of samples ahead of it, counted down at each output: when it
        reaches the front, the result taken must carry its tag.  A sample lost, duplicated or
        out of order puts some other sample there, and the solver picks tags that tell them apart.
        """
        cap = capacity
        tag_in, tag_out = Value.cast(tag_in).as_unsigned(), Value.cast(tag_out).as_unsigned()
        count = Signal(range(cap + 2), name="ref_count")
        mark = h.free(1, "mark")
        marked = Signal(name="ref_marked")          # a marked sample is in flight
        used = Signal(name="ref_mark_used")         # the one mark has been given
        ahead = Signal(range(cap + 2), name="ref_ahead")
        mtag = Signal(tag_width, name="ref_tag")
        h.prop(m, "no_phantom_output", ~take | (count > 0))
        h.prop(m, "in_order_none_lost", ~(take & marked & (ahead == 0)) | (tag_out == mtag))
        h.prop(m, "in_flight_within_capacity", count <= cap)
        h.prop(m, "accept_within_capacity", ~accept | take | (count < cap))
        m.d.sync += count.eq(count + accept - take)
        with m.If(accept & mark & ~used):
            m.d.sync += [marked.eq(1), used.eq(1), mtag.eq(tag_in), ahead.eq(count - take)]
        with m.Elif(take & marked):
            with m.If(ahead == 0):
                m.d.sync += marked.eq(0)
            with m.Else():
                m.d.sync += ahead.eq(ahead - 1)
        h.cover(m, "full_capacity", count == cap)
        return count

    @staticmethod
    def contract(h, m, valid, ready, payload, assume, prefix):
        """``valid`` held until ``ready``, payload unchanged: assumed (``assume``) or asserted."""
        past_wait = Signal(name=f"{prefix}_was_waiting")
        past = Signal(len(payload), name=f"{prefix}_past_payload")
        m.d.sync += [past_wait.eq(valid & ~ready), past.eq(payload)]
        held = ~past_wait | (valid & (payload == past))
        if assume:
            m.d.comb += Assume(held)
        else:
            h.prop(m, f"{prefix}_valid_held_until_ready", held)


# --- the designs ----------------------------------------------------------------------------------

class DroppingFifo(wiring.Component):
    """A deliberately broken :class:`~robocordic.hdl.credit.CreditFifo`: it drops a write arriving
    in a cycle in which a result waits at its output (``o.valid & ~o.ready``).  The proof of the
    FIFO's properties must fail on it with a counterexample.

    Parameters
    ----------
    width, credits : int
        As for :class:`~robocordic.hdl.credit.CreditFifo`.

    Members
    -------
    w_data : In(width)
    w_en : In(1)
    take_in : In(1)
    has_credit : Out(1)
    o : Out(stream.Signature(width))
        As for :class:`~robocordic.hdl.credit.CreditFifo`.
    """

    def __init__(self, width, credits):
        self.fifo = CreditFifo(width, credits)
        self.credits = credits
        self.latency = self.fifo.latency
        super().__init__({"w_data": In(width), "w_en": In(1), "take_in": In(1),
                          "has_credit": Out(1), "o": Out(stream.Signature(width))})

    def elaborate(self, platform):
        m = Module()
        m.submodules.fifo = f = self.fifo
        m.d.comb += [f.w_data.eq(self.w_data), f.w_en.eq(self.w_en & ~(self.o.valid & ~self.o.ready)),
                     f.take_in.eq(self.take_in), self.has_credit.eq(f.has_credit)]
        wiring.connect(m, f.o, wiring.flipped(self.o))
        return m


def _fifo_harness(credits, width, latency, registered_read, output_register, read_groups, broken):
    """The FIFO behind a model pipeline of ``latency`` cycles: a sample enters when the environment
    offers one and ``has_credit`` is high, its tag is written ``latency`` cycles later."""
    if broken:
        dut = DroppingFifo(width, credits)
    else:
        dut = CreditFifo(width, credits, registered_read=registered_read,
                         output_register=output_register, read_groups=read_groups)
    name = (f"fifo credits={credits} width={width} latency={latency}"
            f"{' registered' if registered_read else ' comb-read'}"
            f"{' +outreg' if output_register else ''}{f' groups={read_groups}' if read_groups > 1 else ''}"
            f"{' BROKEN(drops a write under back-pressure)' if broken else ''}")
    fifo_lat = dut.latency
    observed = Observed(dut) if not broken and read_groups == 1 else None

    def build(h, m):
        m.submodules.dut = observed or dut
        i_valid, i_data, o_ready = h.free(1, "i_valid"), h.free(width, "i_data"), h.free(1, "o_ready")
        accept = Signal(name="accept")
        m.d.comb += [accept.eq(i_valid & dut.has_credit), dut.take_in.eq(accept),
                     dut.o.ready.eq(o_ready)]
        StreamChecks.contract(h, m, i_valid, dut.has_credit, i_data, True, "i")
        v, d, pipe = accept, i_data, []
        for k in range(latency):
            v2, d2 = Signal(name=f"pipe{k}_valid"), Signal(width, name=f"pipe{k}_data")
            m.d.sync += [v2.eq(v), d2.eq(d)]
            v, d = v2, d2
            pipe.append(v)
        m.d.comb += [dut.w_en.eq(v), dut.w_data.eq(d)]
        take = dut.o.valid & o_ready
        StreamChecks.contract(h, m, dut.o.valid, o_ready, dut.o.payload, False, "o")
        count = StreamChecks.conservation(h, m, credits, width, accept, take, i_data, dut.o.payload)
        h.prop(m, "ready_low_only_at_capacity", dut.has_credit | (count >= credits))
        if observed is not None:
            _fifo_invariants(h, m, observed, count, pipe)
        h.cover(m, "back_pressure", dut.o.valid & ~o_ready)

    return Harness(name, build, depth=latency + fifo_lat + 2 * credits + 4)


def _fifo_invariants(h, m, observed, count, pipe, path=""):
    """Helper invariants of a :class:`~robocordic.hdl.credit.CreditFifo` (one read group; ``path``
    the submodule it is in ``observed``, "" the design itself): the samples in flight are those in
    the pipeline before it (``pipe``: their valid bits), in the memory (write pointer - read
    pointer) and in the output stages; the credits in use are those plus a credit being returned;
    the registered flags are what they stand for (``mem_nonempty``, ``read_ptr_plus1``, the pin
    copies, ``has_credit``)."""
    fifo = observed.parts[path]

    def sig(name):
        return observed.signal(f"{path}.{name}" if path else name)

    bits = (fifo.depth - 1).bit_length()
    wp, rp, rp1 = sig("write_ptr"), sig("read_ptr"), sig("read_ptr_plus1")
    held = (wp - rp)[:bits]
    stages = []
    if fifo.registered_read:
        stages.append(sig("out_valid"))
        if fifo.output_register:
            stages.append(sig("out_reg_valid"))
    in_flight = held
    for v in pipe + stages:
        in_flight = in_flight + v
    taken = sig("credit_return")
    flags = [sig("mem_nonempty") == (wp != rp), rp1 == (rp + 1)[:bits],
             sig("credit_no_return") == ~taken, sig("has_credit_r") == (count != fifo.credits)]
    pins = [("out_valid", "out_valid_pin")] if fifo.registered_read and not fifo.output_register \
        else [("out_reg_valid", "out_reg_valid_pin")] if fifo.output_register else []
    flags += [sig(a) == sig(b) for a, b in pins]
    h.prop(m, "inv_in_flight_is_pipeline_memory_output", (count == in_flight) & (count <= fifo.credits),
           helper=True)
    h.prop(m, "inv_credits_used_are_in_flight", sig("credits_used") == count + taken, helper=True)
    h.prop(m, "inv_flags", _all(flags), helper=True)


def _pe_config(arch, flow_control, threads, width):
    kw = {"architecture": arch, "threads": threads} if arch == "serial" else {"flow_control": flow_control}
    return CordicConfig(width=width, frac=width - 3, function="linear", mode="rotation",
                        iterations=4, correction=False, **kw)


def _pe_harness(arch, flow_control, threads, width):
    """The CORDIC PE (linear rotation, which passes ``x`` through: the tag)."""
    if arch == "serial" and flow_control != "credit":
        raise RobocordicError(f"flow_control {flow_control} applies to arch unrolled (the serial PE "
                              f"handshakes by its FSM)")
    if arch != "serial" and threads != 1:
        raise RobocordicError(f"threads {threads} needs arch serial, not {arch}")
    cfg = _pe_config(arch, flow_control, threads, width)
    pe = CordicPE(cfg)
    if arch == "serial":
        capacity, fc = threads, f"serial threads={threads}"
    else:
        capacity = pe.credits if flow_control == "credit" else cfg.latency
        fc = f"unrolled flow_control={flow_control}"
    name = f"cordic {fc} width={width} (latency {cfg.latency}, capacity {capacity})"

    observed = Observed(pe)

    def build(h, m):
        m.submodules.dut = observed or pe
        ready_const = isinstance(pe.i.ready, Const)
        i_valid = h.free(1, "i_valid")
        # the datapath cut to the tag: y = z = 0, x one of two values (0 and 1.0: two distinct
        # values suffice to see a sample lost, duplicated or out of order when the environment
        # chooses them, as the flow control never looks at the data)
        tag = h.free(1, "i_tag")
        payload = {"x": Cat(Const(0, cfg.frac), tag, Const(0, width - cfg.frac - 1))}
        m.d.comb += [pe.i.valid.eq(i_valid), pe.i.payload.x.eq(payload["x"])]
        if isinstance(pe.o.ready, Const):
            o_ready = Const(1, 1)
        else:
            o_ready = h.free(1, "o_ready")
            m.d.comb += pe.o.ready.eq(o_ready)
        i_ready = Const(1, 1) if ready_const else pe.i.ready
        accept, take = i_valid & i_ready, pe.o.valid & o_ready
        StreamChecks.contract(h, m, i_valid, i_ready, Cat(*payload.values()), True, "i")
        StreamChecks.contract(h, m, pe.o.valid, o_ready, pe.o.payload.as_value(), False, "o")
        count = StreamChecks.conservation(h, m, capacity, width, accept, take, payload["x"],
                                          pe.o.payload.x)
        if arch == "serial" and threads == 2:
            # a thread takes a sample in its own cycle: i.ready low in two cycles running only
            # when both threads hold one
            was_low = Signal(name="i_ready_was_low")
            was_full = Signal(name="was_full")
            m.d.sync += [was_low.eq(~i_ready), was_full.eq(count >= capacity)]
            h.prop(m, "ready_low_twice_only_at_capacity", i_ready | ~was_low | was_full)
        elif flow_control == "stall" and arch == "unrolled":
            h.prop(m, "ready_low_only_under_back_pressure", i_ready | (pe.o.valid & ~o_ready))
        else:
            h.prop(m, "ready_low_only_at_capacity", i_ready | (count >= capacity))
        if observed is not None and arch == "unrolled":
            _unrolled_invariants(h, m, observed, count, capacity)
        elif observed is not None:
            _serial_invariants(h, m, observed, count)
        if not isinstance(o_ready, Const):
            h.cover(m, "back_pressure", pe.o.valid & ~o_ready)

    return Harness(name, build, depth=cfg.latency + capacity * cfg.period + 2)


def _unrolled_invariants(h, m, observed, count, capacity):
    """Helper invariants of the unrolled PE: the samples in flight are the valid bits of its
    stages (``st<k>_valid``) and, with credits, those in the output FIFO (its own invariants),
    else the output register's valid."""
    valids = [observed.signal(n) for n in observed.names() if re.fullmatch(r"st\d+_valid", n)]
    pe = observed.dut
    if pe.config.flow_control == "credit":
        _fifo_invariants(h, m, observed, count, valids, "out_fifo")
        return
    in_flight = pe.o.valid
    for v in valids:
        in_flight = in_flight + v
    h.prop(m, "inv_in_flight_is_the_valid_chain", (count == in_flight) & (count <= capacity),
           helper=True)


def _simd_invariants(h, m, observed, count, capacity):
    """Helper invariants of the SIMD array: the samples in flight are the running program's, the
    one waiting in the input registers, the output buffer's and those whose last instruction is
    past the issue (compact PEs: in the second MAC stage with stages 2, and the outputs offered
    from the registers, ``latch``; the pipelined PE: ``valid<k> & last<k>`` in every stage, one at
    most); a sample waits only behind a running program, ``pc`` stays in the program."""
    sig, prog = observed.signal, observed.dut.program
    running, in_full, out_full = (sig(n) for n in ("running", "in_full", "out_full"))
    flags = [~in_full | running, observed.dut.pc < len(prog.code)]
    if prog.pipelined:
        names = set(observed.names())
        stages = [k for k in range(len(names)) if f"valid{k}" in names]
        lasts = [sig(f"valid{k}") & sig(f"last{k}") for k in stages]
        in_flight = running + in_full + out_full
        ahead = Const(0, 1)
        for v in lasts:
            in_flight = in_flight + v
            flags.append(~(ahead & v))
            ahead = ahead | v
    else:
        latch = sig("latch")
        in_flight = running + in_full + latch + out_full
        flags.append(~(latch & out_full))
        if prog.stages == 2:
            pend = sig("stage2_valid") & sig("stage2_last")
            in_flight = in_flight + pend
            flags.append(~(pend & (latch | out_full)))
    h.prop(m, "inv_in_flight_is_the_sequencer_state", (count == in_flight) & (count <= capacity),
           helper=True)
    h.prop(m, "inv_sequencer_flags", _all(flags), helper=True)


def _serial_invariants(h, m, observed, count):
    """Helper invariants of the serial PE: its FSM is one-hot (each thread's), and a thread holds a
    sample exactly when it is not idle, unless its result was taken in the other thread's cycle
    (``taken_early``, two threads: then it is in HOLD; ``other_waiting`` only with the other
    thread in HOLD)."""
    sig, names = observed.signal, observed.names()
    threads = observed.dut.config.threads
    rings = [""] + [f"_t{k}" for k in range(1, threads)]
    in_flight, flags = Const(0, 2), []
    for ring in rings:
        states = Cat(*(sig(n) for n in names if re.fullmatch(rf"st_[a-z0-9]+{ring}", n)
                       and not (ring == "" and re.search(r"_t\d+$", n))))
        flags.append((states != 0) & ((states & (states - 1)) == 0))
        in_flight = in_flight + ~sig(f"st_idle{ring}")
    if threads > 1:
        taken = sig("taken_early")
        in_flight = in_flight - taken
        flags += [~taken | sig("st_hold"), ~sig("other_waiting") | sig("st_hold_t1")]
    h.prop(m, "inv_fsm_one_hot", _all(flags), helper=True)
    h.prop(m, "inv_in_flight_unless_idle", count == in_flight, helper=True)


def _delay_harness(taps, width, memory_threshold, single):
    """A delay line: tap ``k`` shows the word written ``taps[k]`` enabled cycles earlier, its valid
    that word's valid, once ``taps[k]`` enabled cycles have passed since reset."""
    longest = max(taps)
    dut = (DelayLine(width, taps[0], memory_threshold=memory_threshold) if single
           else TappedDelayLine(width, taps, memory_threshold=memory_threshold))
    kind = "DelayLine" if single else "TappedDelayLine"
    name = (f"{kind} taps={','.join(map(str, taps))} width={width} "
            f"{'memory' if dut.uses_memory else 'registers'}")

    observed = Observed(dut)

    def build(h, m):
        m.submodules.dut = observed or dut
        x, xv, en = h.free(width, "i"), h.free(1, "i_valid"), h.free(1, "en")
        m.d.comb += [dut.i.eq(x), dut.i_valid.eq(xv), dut.en.eq(en)]
        # reference: the words of the last `longest` enabled cycles, and how many have passed
        ref = [Signal(width, name=f"ref{j}") for j in range(longest)]
        refv = [Signal(name=f"ref{j}_valid") for j in range(longest)]
        filled = Signal(range(longest + 1), name="ref_filled")
        with m.If(en):
            m.d.sync += [ref[0].eq(x), refv[0].eq(xv)] if longest else []
            for j in range(1, longest):
                m.d.sync += [ref[j].eq(ref[j - 1]), refv[j].eq(refv[j - 1])]
            with m.If(filled != longest):
                m.d.sync += filled.eq(filled + 1)
        for k, t in enumerate(taps):
            o = dut.o if single else dut.o[k]
            ov = dut.o_valid if single else dut.o_valid[k]
            if t == 0:
                h.prop(m, f"tap{k}_is_input", (o == x) & (ov == xv))
                continue
            written = filled >= t
            h.prop(m, f"tap{k}_word_{t}_periods_earlier", ~written | ~refv[t - 1] | (o == ref[t - 1]))
            h.prop(m, f"tap{k}_valid_{t}_periods_earlier", ov == (written & refv[t - 1]))
        _delay_invariants(h, m, observed, "line." if single else "", ref, refv, filled)
        h.cover(m, "stalled_when_full", (filled == longest) & ~en)
        h.cover(m, "all_taps_valid", (filled == longest) & _all(refv))

    return Harness(name, build, depth=2 * longest + 4)


def _delay_invariants(h, m, observed, prefix, ref, refv, filled):
    """Helper invariants of a delay line: the reference's valid word ``j`` enabled cycles back
    implies that many have passed, and each register stage ``j`` (all of them, or the first two
    of a line in memory) holds word and valid ``j`` enabled cycles back (both start at 0 and shift
    on the same enable)."""
    h.prop(m, "inv_valid_only_when_filled",
           _all([filled <= len(ref)] + [~v | (filled > j) for j, v in enumerate(refv)]), helper=True)
    names = set(observed.names())
    same = [observed.signal(f"{prefix}stage{j + 1}") == Cat(r, v)
            for j, (r, v) in enumerate(zip(ref, refv)) if f"{prefix}stage{j + 1}" in names]
    h.prop(m, "inv_stages_are_the_reference", _all(same), helper=True)


def _all(bits):
    out = Const(1, 1)
    for b in bits:
        out = out & b
    return out


class IKFlowSkeleton(wiring.Component):
    """The flow control of :class:`robocordic.hdl.pipeline.IKPipeline` with its datapath cut: the
    phase counter of period ``period``, a pose accepted in phase 0 while the output FIFO has a
    credit, its valid and a tag travelling the delay line of ``tap_length(out_start, period)``
    stages enabled in phase 0, written into the FIFO at phase ``out_start`` (through a register
    with ``write_stages``), and the FIFO of the pipeline (:data:`~robocordic.hdl.pipeline_plan.OUTPUT_FIFO`,
    :data:`~robocordic.hdl.pipeline_plan.FIFO_READ_GROUPS` column groups with ``write_stages``) with
    the plan's credits rule.  :meth:`from_plan` reads these from a plan.

    Parameters
    ----------
    period, out_start, write_stages, tag_width : int
        Cycles between poses, the output node's start, registers before the FIFO write, tag bits.

    Members
    -------
    i : In(stream.Signature(tag_width))
        The pose (its tag).
    o : Out(stream.Signature(tag_width))
        The tag of the result, in input order.
    """

    def __init__(self, period, out_start, write_stages, tag_width=4):
        self.period, self.out_start, self.write_stages = period, out_start, write_stages
        self.latency, self.credits = self.timing(period, out_start, write_stages)
        super().__init__({"i": In(stream.Signature(tag_width)), "o": Out(stream.Signature(tag_width))})
        self.at_phase0 = Signal(name="at_phase0")        # the accepting phase (for the properties)

    @staticmethod
    def plan_numbers(plan):
        """``(period, out_start, write_stages)`` of a :class:`~robocordic.hdl.pipeline_plan.PipelinePlan`."""
        return plan.period, plan.output_node.start, plan.fifo_write_stages

    @staticmethod
    def timing(period, out_start, write_stages):
        """``(latency, credits)`` of the skeleton: the plan's rule (output start + write stages +
        the FIFO's latency; :func:`~robocordic.hdl.credit.credits_for` that and the period)."""
        latency = out_start + write_stages + OUTPUT_FIFO_LATENCY
        return latency, credits_for(latency, period)

    @classmethod
    def from_plan(cls, plan, tag_width=4):
        return cls(*cls.plan_numbers(plan), tag_width)

    def elaborate(self, platform):
        m, P, w = Module(), self.period, len(self.i.payload)
        groups = {"read_groups": min(FIFO_READ_GROUPS, w)} if self.write_stages else {}
        fifo = m.submodules.fifo = CreditFifo(w, self.credits, **OUTPUT_FIFO, **groups)
        phase = Signal(range(max(P, 2)), name="phase")
        if P > 1:
            m.d.sync += phase.eq(Mux(phase == P - 1, 0, phase + 1))
        at0, at_out = self.at_phase0, phase == self.out_start % P
        m.d.comb += at0.eq(phase == 0)
        accept = Signal(name="accept")
        m.d.comb += [self.i.ready.eq(at0 & fifo.has_credit), accept.eq(self.i.valid & self.i.ready),
                     fifo.take_in.eq(accept)]
        wiring.connect(m, fifo.o, wiring.flipped(self.o))
        taps = tap_length(self.out_start, P)
        v, d = accept, self.i.payload
        if taps:
            line = m.submodules.line = TappedDelayLine(w, [taps])
            m.d.comb += [line.i.eq(self.i.payload), line.i_valid.eq(accept), line.en.eq(at0)]
            v, d = line.o_valid[0], line.o[0]
        w_en = at_out & v
        for k in range(self.write_stages):
            w_q, d_q = Signal(name=f"w_en_q{k}"), Signal(w, name=f"w_data_q{k}")
            m.d.sync += [w_q.eq(w_en), d_q.eq(d)]
            w_en, d = w_q, d_q
        m.d.comb += [fifo.w_en.eq(w_en), fifo.w_data.eq(d)]
        return m


def _ik_harness(period, out_start, write_stages, tag_width):
    dut = IKFlowSkeleton(period, out_start, write_stages, tag_width)
    # helper invariants for the unrolled plans' shape (one pose per cycle, no write register)
    observed = Observed(dut) if period == 1 and write_stages == 0 else None
    name = (f"ik flow skeleton period={period} out_start={out_start} write_stages={write_stages} "
            f"(latency {dut.latency}, credits {dut.credits}; datapath cut)")

    def build(h, m):
        m.submodules.dut = observed or dut
        i_valid, tag, o_ready = h.free(1, "i_valid"), h.free(tag_width, "i_tag"), h.free(1, "o_ready")
        m.d.comb += [dut.i.valid.eq(i_valid), dut.i.payload.eq(tag), dut.o.ready.eq(o_ready)]
        accept, take = i_valid & dut.i.ready, dut.o.valid & o_ready
        StreamChecks.contract(h, m, i_valid, dut.i.ready, tag, True, "i")
        StreamChecks.contract(h, m, dut.o.valid, o_ready, dut.o.payload, False, "o")
        count = StreamChecks.conservation(h, m, dut.credits, tag_width, accept, take, tag,
                                          dut.o.payload)
        # i.ready low in a phase-0 cycle only at capacity
        h.prop(m, "ready_low_in_phase0_only_at_capacity",
               dut.i.ready | (count >= dut.credits) | ~dut.at_phase0)
        if observed is not None:
            # the delay line's valid bits (each stage's top bit) are the pipeline before the FIFO
            names = set(observed.names())
            line = [observed.signal(f"line.stage{j}")[-1] for j in range(1, len(names))
                    if f"line.stage{j}" in names]
            _fifo_invariants(h, m, observed, count, line, "fifo")
        h.cover(m, "back_pressure", dut.o.valid & ~o_ready)

    return Harness(name, build, depth=dut.latency + (dut.credits + 1) * period + 4)


def simd_tag_program(lanes, width, stages):
    """A small program of :class:`~robocordic.hdl.simd.SimdArray` whose outputs are its input: in
    every lane, output 0 is the lane's input through both slots and both networks (the ADD slot
    sends it to the mirror lane, the MAC slot multiplies it by 1.0 on its way back) and output 1
    the input times 1.0, read one instruction later (so the next sample waits for that read).
    The MAC reads the ADD slot's result once it is written (``stages``'s ADD latency); every code
    of the format passes unchanged (``x * 1.0``, rounded, is ``x``)."""
    fmt = FixedFormat(width, 1)
    one = 1 << fmt.frac
    mirror = route(list(reversed(range(lanes))))
    inp, t_add, t_mac, t_in = 2, 3, 4, 5             # constants 0 (0.0) and 1 (1.0), the input, temps
    every = (1 << lanes) - 1
    code = [Instruction(a=0, b=0, add_x=inp, add_rd=t_add, add_route=1, add_wb=True, add_mask=every),
            Instruction(a=inp, b=1, rd=t_in, wb=True, mask=every)]
    code += [Instruction(a=0, b=0)] * max(0, add_stages_for(stages) - 2)
    code.append(Instruction(a=t_add, b=1, route=1, rd=t_mac, wb=True, mask=every))
    return SimdProgram(lanes=lanes, fmt=fmt, constants=((0, one),) * lanes, n_inputs=1, n_temps=3,
                       outputs=(t_mac, t_in), routes=(SimdProgram.identity_route(lanes), mirror),
                       code=tuple(code), stages=stages, name="formal tag program")


def _simd_harness(lanes, width, stages):
    """The SIMD array's handshake on :func:`simd_tag_program` (its datapath whole, at ``width``
    bits): lane 0's input is the tag, and each of its two outputs must carry it."""
    if stages not in PE_PIPELINES:
        raise RobocordicError(f"stages must be one of {', '.join(map(str, sorted(PE_PIPELINES)))} "
                              f"(the PE pipelines), not {stages}")
    if lanes not in (2, 4):
        raise RobocordicError(f"lanes must be 2 or 4 for a proof, not {lanes}")
    if not 3 <= width <= 8:
        raise RobocordicError(f"width must be in 3..8 for a proof, not {width}")
    prog = simd_tag_program(lanes, width, stages)
    dut = SimdArray(prog)
    observed = Observed(dut)
    capacity, kin = 3, prog.last_input_read
    name = (f"simd lanes={lanes} width={width} stages={stages} (program of {len(prog.code)} "
            f"instructions: latency {prog.latency}, period {prog.period}, capacity {capacity})")

    def build(h, m):
        m.submodules.dut = observed or dut
        i_valid, o_ready = h.free(1, "i_valid"), h.free(1, "o_ready")
        words = [h.free(width, f"i_lane{j}") for j in range(lanes)]
        m.d.comb += [dut.i.valid.eq(i_valid), dut.o.ready.eq(o_ready)]
        m.d.comb += [dut.i.payload[j][0].eq(words[j]) for j in range(lanes)]
        accept, take = i_valid & dut.i.ready, dut.o.valid & o_ready
        StreamChecks.contract(h, m, i_valid, dut.i.ready, Cat(*words), True, "i")
        StreamChecks.contract(h, m, dut.o.valid, o_ready, dut.o.payload.as_value(), False, "o")
        out = dut.o.payload.values[0]
        count = StreamChecks.conservation(h, m, capacity, 2 * width, accept, take,
                                          Cat(words[0], words[0]), Cat(out[0], out[1]))
        # the input registers are busy while a sample waits in them (one is running: count >= 2)
        # or the running program still reads them
        h.prop(m, "ready_low_only_while_inputs_in_use",
               dut.i.ready | (dut.busy & ((dut.pc <= kin) | (count >= 2))))
        h.prop(m, "no_overflow", ~dut.overflow)
        if observed is not None:
            _simd_invariants(h, m, observed, count, capacity)
        h.cover(m, "back_pressure", dut.o.valid & ~o_ready)

    return Harness(name, build, depth=prog.latency + capacity * prog.period + 2)


# --- the registry ---------------------------------------------------------------------------------

#: Design name -> (harness builder, default options, help).  Every option of a design is a keyword of
#: its builder; :func:`harness` refuses the others.
DESIGNS = {
    "fifo": (lambda credits=3, width=3, latency=1, read="comb", groups=1: _fifo_harness(
        credits, width, latency, read != "comb", read == "outreg", groups, False),
        "CreditFifo behind a model pipeline (read: comb, registered, outreg)"),
    "fifo-broken": (lambda credits=3, width=3, latency=1: _fifo_harness(
        credits, width, latency, True, False, 1, True),
        "a CreditFifo that drops a write under back-pressure: the proof must fail"),
    "cordic": (lambda arch="unrolled", flow_control="credit", threads=1, width=8: _pe_harness(
        arch, flow_control, threads, width),
        "the CORDIC PE (linear rotation, x as the tag): unrolled credit/stall/none, serial 1/2 threads"),
    "delay": (lambda length=3, width=3, memory_threshold=None: _delay_harness(
        [length], width, memory_threshold, True), "DelayLine of one tap"),
    "tapped-delay": (lambda taps=(0, 1, 2, 4), width=3, memory_threshold=None: _delay_harness(
        list(taps), width, memory_threshold, False), "TappedDelayLine (memory_threshold: block RAM)"),
    "ik": (lambda period=3, out_start=7, write_stages=1, tag_width=3: _ik_harness(
        period, out_start, write_stages, tag_width),
        "the IK pipeline's flow control on its control skeleton (datapath cut)"),
    "simd": (lambda lanes=2, width=4, stages=1: _simd_harness(lanes, width, stages),
             "the SIMD array's handshake on a program that passes its input through (stages: 1, 2, 7)"),
}


def harness(design, **options):
    """The :class:`Harness` of ``design`` (a key of :data:`DESIGNS`) with ``options`` (None: the
    default)."""
    if design not in DESIGNS:
        raise RobocordicError(f"design must be one of {', '.join(DESIGNS)}, not {design!r}")
    build, _ = DESIGNS[design]

    allowed = inspect.signature(build).parameters
    unknown = [k for k, v in options.items() if v is not None and k not in allowed]
    if unknown:
        raise RobocordicError(f"prove {design}: option(s) {', '.join(unknown)} do not apply "
                              f"(it takes {', '.join(allowed) or 'none'})")
    return build(**{k: v for k, v in options.items() if v is not None})
