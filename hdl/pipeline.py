"""The IK pipeline: a scheduled task graph elaborated into CORDIC PEs and balancing delay lines.

Everything here is generated from the task graph (:mod:`gen.graph`, the PUMA decomposition in
:mod:`gen.puma_ik`), its schedule (:func:`gen.schedule.assign_buffers`) and the per-edge fixed-point
formats (:mod:`gen.ik_formats`); no node is wired by hand.  The same :class:`PipelinePlan` drives the
hardware (:class:`IKPipeline`) and the bit-exact model (:func:`sim.bitexact.pipeline.pipeline_model`).

Architectures
-------------
``unrolled``
    every CCM is an unrolled :class:`hdl.cordic.CordicPE`; one pose per clock cycle; delay lines in
    clock cycles.
``serial``
    every CCM is a word-serial PE (the paper's structure, pipelined at CCM level); one pose per PE
    period ``P = CordicConfig.period``; a value is produced once per period, so a delay of ``b``
    cycles is held in ``ceil(b / P)`` registers (buffers counted in PE periods).
``serial``, two-thread PEs (``CordicConfig.threads = 2``, :mod:`hdl.cslow`)
    each PE's loop C-slowed: thread ``t mod 2`` owns cycle ``t``.  Unshared, consecutive poses
    alternate threads (an odd period).  Shared (``build_ik_plan(share=2)``, ``PlanNode.pe``): two
    CCMs of one configuration on the two threads of one PE, so 25 CCMs need 13 PEs; each CCM
    keeps its thread (the schedule gives the two starts opposite parity, :func:`check_sharing`),
    the period is a thread's whole turn (``2 x CordicConfig.period``, even) and the PE takes the
    second CCM's registered operands through a select on that CCM's own phase flag.  Either way
    the result reaches the output FIFO through a register (:attr:`PipelinePlan.fifo_write_stages`).

Timing
------
Node start times and edge buffers come from the ILP in clock cycles (node latencies
:func:`node_latency`: input 0, CCM ``c + CordicConfig.latency``, switch ``c + 1``, output 0, with
``c = convert_stages(arch)``: 1 unrolled, 2 serial).  Operands arrive at a node's start; their
edge conversions (re-scaling, angle wrap, overflow test) end in a register (after ``c`` cycles;
serial: the carry chains end in a register of their own, the select and the overflow test take
the second cycle), so no path runs from one PE's output register through a conversion into the
next PE or a switch: the conversion, the switch operation (its result registered too) and the
reachability / singularity tests (on the registered operands, each ending in the flag chain's
register) take a cycle each.  Slot ``n`` (one pose or a bubble) enters at cycle ``n P``; CCM
``k`` sees slot ``n``'s operands at cycle ``n P + start[k]``, its PE takes them at
``n P + start[k] + c`` and its
output appears the PE's latency later.  An edge of ``b`` cycles from a producer port is a tap of a
:class:`hdl.delay.TappedDelayLine` (one line per producer port, shared by its consumers) of
``0`` (``b = 0``: a wire) or ``(b - 1) // P + 1`` stages, shifted once per period at the producer's
output phase.  The output FIFO is written at ``start[output]``; the pipeline latency is
``start[output] + 3`` cycles from the input handshake to output valid (:data:`OUTPUT_FIFO_LATENCY`).

Back-pressure
-------------
Credit-based: the pipeline never stalls (no clock enable on any PE, delay line or the phase
counter; the unrolled PEs use ``flow_control="none"``).  Finished poses are written into an output
FIFO (:class:`hdl.credit.CreditFifo` with a registered read and an output register: a ring of
:attr:`PipelinePlan.credits` entries rounded up to a power of two, at least 2, block RAM when large,
and ``o.payload`` from flip-flops) and a pose is accepted
(``i.ready``, in phase 0 for ``serial``) only while fewer than :attr:`PipelinePlan.credits` poses
are in flight or waiting, so the FIFO cannot overflow: no pose is lost or duplicated, and
``o.ready`` reaches no logic but the FIFO's read port and the credit counter.

Flags (per pose, at the output)
-------------------------------
The graph annotates the CCMs that decide them (``flags`` of :class:`gen.graph.Node`); the rule per
annotation is the same for every robot and decomposition:

``unreachable``
    a square root of a negative number: a hyperbolic-vectoring CCM marked ``unreachable_*``
    (``sqrt(x^2 - y^2)``) with ``|y0| >= x0`` at its input (``r < d2``, or
    ``|K| > sqrt(a3^2 + d4^2)``: out of reach).
``singular``
    an angle of a vector too short to have one: a circular-vectoring CCM marked ``singular_*``
    with ``|x0|`` and ``|y0|`` both below ``2**-singular_log2`` (the wrist singularity
    ``theta5 = 0``: the vector (M4 g, M4 f13a) has length ``|sin theta5|``).
``invalid``
    any PE raised ``invalid`` (out of its domain or an overflow) or a format conversion between two
    PEs overflowed: the angles of that pose are not trustworthy.  ``unreachable`` and ``singular``
    poses usually raise it too.
"""

from dataclasses import dataclass, field

from amaranth.hdl import Cat, Const, Module, Mux, Shape, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from robocordic.hdl.credit import CreditFifo, credits_for, fifo_latency
from robocordic.hdl.delay import TappedDelayLine, register_bits
from robocordic.hdl.ecp5 import register_copies
from robocordic.hdl.fixed import FixedFormat

__all__ = ["ARCHITECTURES", "CONFIG_BITS", "CONVERT_STAGES", "SHARE_CHOICES", "convert_stages",
           "Operand", "PlanNode", "PipelinePlan", "check_share", "check_sharing",
           "IKPipeline", "convert_code", "node_latency", "group_pes", "pe_threads", "tap_length"]

ARCHITECTURES = ("serial", "unrolled")
#: Configuration indicator bits of a pose, in this order: bit value 1 means indicator +1 (ARM right,
#: ELBOW above, WRIST down, FLIP flip), 0 means -1.
CONFIG_BITS = ("arm", "elbow", "wrist", "flip")


#: Register stages of the edge conversions at a node's inputs, per architecture (see the module
#: docstring): unrolled 1 (the rounding / wrap chains, the select and the overflow test in one
#: cycle); serial 2 (the chains end in registers, the select and the overflow test take the second
#: cycle: in one cycle, a PE's output register -> conversion -> the next PE was the serial
#: pipeline's critical path, 9.0 ns, at 111 MHz; a serial edge costs the cycle, not the period).
CONVERT_STAGES = {"unrolled": 1, "serial": 2}


def convert_stages(arch):
    """Register stages of an edge conversion in a pipeline of architecture ``arch``."""
    try:
        return CONVERT_STAGES[arch]
    except KeyError:
        raise ValueError(f"arch must be one of {ARCHITECTURES}, not {arch!r}") from None

#: Register stages of the ``unreachable`` test after a CCM's registered operands.
UNREACHABLE_STAGES = 1

#: The output FIFO (:class:`hdl.credit.CreditFifo` options): registered read (block RAM when
#: large) and a fabric output register -- the EBR's 5.8 ns clock-to-output ran on into the
#: consumer's logic (the unrolled IK's critical path at 105.7 MHz, into the I/O shell).
OUTPUT_FIFO = {"registered_read": True, "output_register": True}
#: Cycles from the output FIFO's write to ``o.valid`` (part of :attr:`PipelinePlan.latency`).
OUTPUT_FIFO_LATENCY = fifo_latency(**OUTPUT_FIFO)

#: Column groups of the output FIFO of a two-thread pipeline, each with its own copies of the
#: pointers and the output control (``CreditFifo(read_groups=...)``: one read pointer on the
#: 151-bit LUT RAM ran 6.9 ns; with 4 groups the output register's load enable on 38 columns
#: still ran 6.9 ns, session 10).
FIFO_READ_GROUPS = 8

#: Copies of each phase flag of a serial pipeline (its users take them in turn; fan-out / copies).
PHASE_FLAG_COPIES = 8

#: Flip-flops per phase-flag copy of a serial pipeline's delay line: a longer line gets
#: ``ceil(register bits / ENABLE_FANOUT)`` enable copies of its own (``TappedDelayLine``
#: ``enable_copies``; one flag on 216 clock enables was a long route).
ENABLE_FANOUT = 64


def node_latency(kind, config=None, arch=None):
    """Clock cycles from a node's operands arriving to its outputs: the one rule that the
    schedule (:func:`gen.ik_formats.ik_plan`, :func:`gen.schedule.node_latencies`), the plan
    and the hardware share.  ``kind`` is ``input``, ``ccm`` (``config`` its PE's
    :class:`~hdl.cordic_config.CordicConfig`, whose ``architecture`` is the pipeline's),
    ``switch`` (``arch`` the pipeline's architecture) or ``output``."""
    if kind == "ccm":
        if config is None:
            raise ValueError("node_latency('ccm') needs the PE's CordicConfig")
        return convert_stages(config.architecture) + config.latency
    if kind == "switch":
        if arch is None:
            raise ValueError("node_latency('switch') needs the pipeline's arch (serial or unrolled)")
        return convert_stages(arch) + 1    # the operation's result is registered too
    if kind in ("input", "output"):
        return 0
    raise ValueError(f"node kind must be input, ccm, switch or output, not {kind!r}")


def pe_threads(nodes):
    """Samples in flight per PE of the plan nodes ``nodes`` (name -> PlanNode): the largest
    ``CordicConfig.threads`` of their CCMs, 1 without any."""
    return max((n.config.threads for n in nodes.values() if n.kind == "ccm"), default=1)


def group_pes(nodes):
    """``{PE name: [CCM PlanNodes]}`` of the plan nodes ``nodes`` (name -> PlanNode): one entry per
    PE, two CCMs where they share one (``PlanNode.pe``; a CCM without one has a PE of its own)."""
    out = {}
    for n in nodes.values():
        if n.kind == "ccm":
            out.setdefault(n.pe or n.name, []).append(n)
    return out


def tap_length(buffer_cycles, period):
    """Delay-line stages holding a value ``buffer_cycles`` cycles when values come once a period."""
    if buffer_cycles < 0:
        raise ValueError(f"buffer must be >= 0 cycles, not {buffer_cycles}")
    return 0 if buffer_cycles == 0 else (buffer_cycles - 1) // period + 1


def angle_constants(fmt):
    """``(pi, 2 pi)`` as integer codes of ``fmt`` (rounded to nearest)."""
    import math
    return round(math.pi * (1 << fmt.frac)), round(2 * math.pi * (1 << fmt.frac))


def convert_code(code, src, dst, wrap_angle=False):
    """Re-scale integer code(s) from format ``src`` to ``dst`` (numpy or int): the edge conversion.

    A left shift is exact; a right shift rounds to nearest (ties up: ``(v + 2**(s-1)) >> s``).
    With ``wrap_angle`` (the z operand of a circular rotation: only the angle modulo 2 pi
    matters) the re-scaled value is brought into [-pi, pi] by adding or subtracting 2 pi once
    (codes of :func:`angle_constants`; inputs within +-3 pi).
    Returns ``(code, overflow)``; overflow is True where the result does not fit ``dst.width``
    (the code is then wrapped, as the hardware does).
    """
    import numpy as np
    shift = dst.frac - src.frac
    v = np.asarray(code, dtype=np.int64)
    if shift >= 0:
        v = v << shift
    else:
        s = -shift
        v = (v + (1 << (s - 1))) >> s
    if wrap_angle:
        pi_q, two_pi_q = angle_constants(dst)
        v = np.where(v > pi_q, v - two_pi_q, np.where(v < -pi_q, v + two_pi_q, v))
    overflow = ~dst.fits(v)
    return dst.wrap(v), overflow


@dataclass(frozen=True)
class Operand:
    """One operand of a node as the hardware sees it.

    Attributes
    ----------
    port : str
        Port of the consuming node (``x``, ``y``, ``z`` of a CCM; ``in``, ``bit``, ... of a switch;
        an output name of the output node).
    source : (str, str) or None
        Producer ``(node, port)``; ``None`` for a constant.
    const : int
        The constant's code in ``fmt`` (constants only).
    src_fmt, fmt : FixedFormat or None
        Format on the producer side and at the consumer (conversion by :func:`convert_code`);
        ``None`` for a 1-bit configuration indicator.
    buffer : int
        Balancing delay in clock cycles (from the schedule).
    wrap_angle : bool
        The operand is an angle of which only the value modulo 2 pi matters (the z operand of a
        circular rotation): the conversion wraps it into [-pi, pi].
    """

    port: str
    source: tuple = None
    const: int = 0
    src_fmt: FixedFormat = None
    fmt: FixedFormat = None
    buffer: int = 0
    wrap_angle: bool = False


@dataclass
class PlanNode:
    """A node of the pipeline.

    ``kind`` is ``input``, ``ccm``, ``switch`` or ``output``.  ``config`` is the PE's
    :class:`~hdl.cordic_config.CordicConfig` (CCM), ``op`` the switch operation
    (``("pass",)``, ``("neg",)``, ``("neg_if", polarity)`` negating ``in`` where the ``bit``
    operand equals ``polarity``, ``("neg_if_negative",)`` negating ``in`` where the operand ``sign``
    is negative, ``("select",)`` choosing ``in1`` where ``bit`` is 1 else ``in0``), ``outputs`` the
    used output ports and their formats (``None`` for 1-bit values), ``flags`` the graph's flag
    annotations of a CCM (``unreachable_*``, ``singular_*``), ``pe`` the name of the CCM's PE
    (the CCM's own name unless it shares a two-thread PE with another CCM).
    """

    name: str
    kind: str
    start: int = 0
    latency: int = 0
    operands: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)
    config: object = None
    op: tuple = None
    angle_used: bool = False
    doc: str = ""
    flags: dict = field(default_factory=dict)
    xy_fmt: FixedFormat = None
    pe: str = None

    @property
    def flags_unreachable(self):
        """The graph marks this CCM's square root as the reachability test."""
        return any(f.startswith("unreachable") for f in self.flags)

    @property
    def flags_singular(self):
        """The graph marks this CCM's angle as undefined at a singularity."""
        return any(f.startswith("singular") for f in self.flags)


@dataclass
class PipelinePlan:
    """A fully resolved pipeline: what :class:`IKPipeline` builds and the bit-exact model evaluates.

    Attributes
    ----------
    arch : str
        ``serial`` or ``unrolled``.
    width : int
        PE word width (every PE), bits.
    period : int
        Cycles between poses (1 unrolled, ``CordicConfig.period`` serial).
    nodes : dict of str -> PlanNode
        In topological order.
    input_formats : dict of str -> FixedFormat
        Real-valued pose fields (metres, unit-vector components) of the input payload.
    output_names : tuple of str
        Joint-angle outputs ``theta1`` .. ``theta6`` (radians, format ``output_formats``).
    output_formats : dict of str -> FixedFormat
    memory_threshold : int or None
        Delay lines at least this long (in stages) use block RAM.
    singular_log2 : int
        Singularity threshold ``2**-singular_log2`` (units of the vectoring CCM's input).
    """

    arch: str
    width: int
    period: int
    nodes: dict
    input_formats: dict
    output_names: tuple
    output_formats: dict
    memory_threshold: int = 64
    singular_log2: int = 10
    pe_latency: int = 0
    depth: int = 0

    # --------------------------------------------------------------------------------------------

    @property
    def output_node(self):
        return next(n for n in self.nodes.values() if n.kind == "output")

    @property
    def input_node(self):
        return next(n for n in self.nodes.values() if n.kind == "input")

    @property
    def latency(self):
        """Cycles from the input handshake to output valid (output ready): output start +
        :attr:`fifo_write_stages` + :data:`OUTPUT_FIFO_LATENCY` (the result is written into the
        output FIFO at ``start[output]``, or a cycle later through a register)."""
        return self.output_node.start + self.fifo_write_stages + OUTPUT_FIFO_LATENCY

    @property
    def registered_control(self):
        """The pipeline's control has the two-thread pipelines' extra registers (PEs of two
        threads, whose loops no longer limit the clock): phase flags in two register stages, the
        output FIFO read in :data:`FIFO_READ_GROUPS` column groups and written through a register
        (:attr:`fifo_write_stages`)."""
        return self.threads > 1

    @property
    def fifo_write_stages(self):
        """Registers between the result and the output FIFO's write port: 1 with
        :attr:`registered_control` (the write enable ran from a flag 41 columns away, 9.06 ns, the
        limit of the two-thread serial IK at 110.4 MHz), else 0."""
        return int(self.registered_control)

    @property
    def pes(self):
        """``{PE name: [CCM PlanNodes]}`` (:func:`group_pes`)."""
        return group_pes(self.nodes)

    @property
    def shared(self):
        """Some PE carries two CCMs (``build_ik_plan(share=2)``)."""
        return any(len(v) > 1 for v in self.pes.values())

    @property
    def convert_stages(self):
        """Register stages of every edge conversion (:func:`convert_stages` of ``arch``)."""
        return convert_stages(self.arch)

    @property
    def credits(self):
        """Poses the pipeline may hold, in flight or in its output FIFO
        (:func:`hdl.credit.credits_for` its latency and period)."""
        return credits_for(self.latency, self.period)

    @property
    def ccms(self):
        return [n for n in self.nodes.values() if n.kind == "ccm"]

    @property
    def threads(self):
        """Samples in flight per PE (``CordicConfig.threads``: 2 for two-thread serial PEs)."""
        return pe_threads(self.nodes)

    def input_layout(self):
        fields = {name: fmt.shape for name, fmt in self.input_formats.items()}
        fields["config"] = data.StructLayout({b: 1 for b in CONFIG_BITS})
        return data.StructLayout(fields)

    def output_layout(self):
        fields = {name: self.output_formats[name].shape for name in self.output_names}
        fields["config"] = data.StructLayout({b: 1 for b in CONFIG_BITS})
        fields["unreachable"] = 1
        fields["singular"] = 1
        fields["invalid"] = 1
        return data.StructLayout(fields)

    def consumers(self):
        """``{(node, port): [(consumer node, Operand), ...]}`` for every used producer port."""
        out = {}
        for node in self.nodes.values():
            for operand in node.operands.values():
                if operand.source is not None:
                    out.setdefault(tuple(operand.source), []).append((node, operand))
        return out

    def producer_time(self, key):
        """Cycle (relative to the slot's entry) at which producer port ``key`` holds its value."""
        node = self.nodes[key[0]]
        return node.start + node.latency

    def flag_times(self):
        """``{flag: sorted cycles}`` at which the hardware ORs sources into each flag chain
        (mirrors :meth:`IKPipeline.elaborate`: PE ``invalid`` at its output; the registered
        conversion overflow and the unreachable/singular tests on the registered operands
        ``convert_stages(arch)`` after the consumer's start; the output node's own conversions
        at its start)."""
        times = {"unreachable": set(), "singular": set(), "invalid": set()}
        for node in self.nodes.values():
            t_conv = node.start + (0 if node.kind == "output" else self.convert_stages)
            if node.kind == "ccm":
                times["invalid"].add(node.start + node.latency)
                if node.flags_unreachable:
                    times["unreachable"].add(t_conv + UNREACHABLE_STAGES)
                if node.flags_singular:
                    times["singular"].add(t_conv)
            if any(op.source is not None and op.fmt is not None and
                   (op.src_fmt != op.fmt or op.wrap_angle) for op in node.operands.values()):
                times["invalid"].add(t_conv)
        return {k: sorted(v) for k, v in times.items()}

    def buffer_report(self):
        """Delay-line storage: dict with lines, stages, register bits, memory bits (data and
        configuration echo), and ``flag_register_bits`` / ``flag_memory_bits`` (valid and flag
        chains)."""
        lines, stages, reg_bits, mem_bits = 0, 0, 0, 0
        for key, uses in self.consumers().items():
            taps = [tap_length(op.buffer, self.period) for _, op in uses]
            if max(taps) == 0:
                continue
            fmt = uses[0][1].src_fmt
            shape = 1 if fmt is None else fmt.width
            lines += 1
            stages += max(taps)
            r, mm = register_bits(unsigned(shape), taps, with_valid=False,
                                  memory_threshold=self.memory_threshold)
            reg_bits += r
            mem_bits += mm
        t_out = self.output_node.start
        segments = [tap_length(t_out, self.period)]                     # the valid chain
        for times in self.flag_times().values():
            points = times + [t_out] if times else []
            segments += [tap_length(b - a, self.period) for a, b in zip(points, points[1:])]
        flag_reg = flag_mem = 0
        for seg in segments:
            if seg:
                r, mm = register_bits(unsigned(1), [seg], with_valid=False,
                                      memory_threshold=self.memory_threshold)
                flag_reg += r
                flag_mem += mm
        return {"flag_register_bits": flag_reg, "flag_memory_bits": flag_mem,
                "delay_lines": lines, "tapped_delay_lines": sum(
                    1 for uses in self.consumers().values()
                    if max(op.buffer for _, op in uses) > 0
                    and len({tap_length(op.buffer, self.period) for _, op in uses}) > 1),
                "stages": stages, "register_bits": reg_bits, "memory_bits": mem_bits}


class IKPipeline(wiring.Component):
    """The IK pipeline generated from a :class:`PipelinePlan`.

    Ports
    -----
    i : In(stream.Signature(plan.input_layout()))
        Hand pose: the real-valued fields of ``plan.input_formats`` (metres for positions,
        direction cosines for the orientation vectors) plus ``config`` (bits ``arm``, ``elbow``,
        ``wrist``, ``flip``; 1 means +1).
    o : Out(stream.Signature(plan.output_layout()))
        ``theta1`` .. ``theta6`` (radians, ``plan.output_formats``), ``config`` echoed, flags
        ``unreachable``, ``singular``, ``invalid`` (see the module docstring).

    Latency ``plan.latency`` cycles, one pose per ``plan.period`` cycles.  ``pe_factory``
    (default :class:`hdl.cordic.CordicPE`) builds the PE of a CCM from its config.
    """

    def __init__(self, plan, *, pe_factory=None):
        if plan.arch not in ARCHITECTURES:
            raise ValueError(f"arch must be one of {ARCHITECTURES}, not {plan.arch!r}")
        self.plan = plan
        self._pe_factory = pe_factory
        super().__init__({
            "i": In(stream.Signature(plan.input_layout())),
            "o": Out(stream.Signature(plan.output_layout())),
        })

    @property
    def latency(self):
        return self.plan.latency

    @property
    def period(self):
        return self.plan.period

    def elaborate(self, platform):
        if self._pe_factory is None:
            from robocordic.hdl.cordic import CordicPE
        else:
            CordicPE = self._pe_factory
        plan = self.plan
        P = plan.period
        cs = plan.convert_stages
        m = Module()

        # Credit flow control: the pipeline never stalls (no clock enable anywhere in it);
        # finished poses wait in an output FIFO, and a pose is accepted only while a FIFO entry
        # is free for it -- i.ready comes from a counter register, never from o.ready.
        en = Const(1, 1)
        if P > 1:
            phase = Signal(range(P))
            m.d.sync += phase.eq(Mux(phase == P - 1, 0, phase + 1))
        else:
            phase = Const(0, 1)

        phase_flags = {}
        phase_users = {}

        def at_phase(t, own=None):
            """High in the cycles ``t mod P`` of every period: registers loaded with the decode of
            the counter's previous value (no compare between the counter and the logic it enables
            -- it ran across the device into the credit counter, 11 ns).  Each phase has up to
            ``PHASE_FLAG_COPIES`` copies, handed to its users in turn (one flag driving the clock
            enables of every input delay line of a phase was the serial pipeline's critical net,
            9.3 ns of routing); ``own`` (a name): a copy for this user alone.  The copies are
            :func:`hdl.ecp5.register_copies` flip-flops: written as registers of one decode (or,
            before, as copies decoded c cycles earlier and delayed c times, whose first registers
            are the copies of other phases), Yosys merged them -- one "copy" drove 243 loads."""
            if P == 1:
                return Const(1, 1)
            k = t % P
            if own is None:
                c = phase_users.get(k, 0) % PHASE_FLAG_COPIES
                phase_users[k] = phase_users.get(k, 0) + 1
                key, name = (k, c), f"at_phase{k}_c{c}"
            else:
                key, name = (k, own), f"at_phase{k}_{own}"
            if key not in phase_flags:
                decode = phase == (k - 1) % P
                if staged:
                    # two-thread PEs: the decode registered once per phase (beside the counter),
                    # each copy registered from that (beside its users): the counter -> decode
                    # -> copy path ran 4.7 ns of routing in the shared IK
                    if ("pre", k) not in phase_flags:
                        phase_flags[("pre", k)], = register_copies(
                            m, platform, phase == (k - 2) % P, 1, name=f"at_phase{k}_pre",
                            init=int((k - 1) % P == 0))
                    decode = phase_flags[("pre", k)]
                phase_flags[key], = register_copies(m, platform, decode, 1,
                                                    name=name, init=int(k == 0))   # phase 0 after reset
            return phase_flags[key]

        staged = plan.registered_control
        pe_members = plan.pes
        fifo = m.submodules.out_fifo = CreditFifo(
            Shape.cast(plan.output_layout()).width, plan.credits, **OUTPUT_FIFO,
            **({"read_groups": FIFO_READ_GROUPS} if staged else {}))
        accept = Signal()
        # the input handshake's own flag: a shared copy sat 18 tiles from the credit counter
        # that i.valid & i.ready drives (the serial IK's critical path, 8.1 ns)
        m.d.comb += [self.i.ready.eq(at_phase(0, own="accept") & fifo.has_credit),
                     accept.eq(self.i.valid & self.i.ready), fifo.take_in.eq(accept),
                     self.o.valid.eq(fifo.o.valid), fifo.o.ready.eq(self.o.ready),
                     self.o.payload.eq(fifo.o.payload)]

        values = {}                      # (node, port) -> Value at producer time

        def line_outputs(key, shape, producer_t, operands):
            """One tapped delay line per producer port; returns {id(operand): Value}."""
            taps = [tap_length(op.buffer, P) for op in operands]
            src = values[key]
            if max(taps) == 0:
                return {id(op): src for op in operands}
            name = f"buf_{key[0]}_{key[1]}"
            copies = 1
            if P > 1:
                reg_bits, _ = register_bits(shape, taps, with_valid=False,
                                            memory_threshold=plan.memory_threshold)
                copies = max(1, min(max(taps), -(-reg_bits // ENABLE_FANOUT)))
            line = TappedDelayLine(shape, taps, with_valid=False,
                                   memory_threshold=plan.memory_threshold, enable_copies=copies)
            m.submodules[name] = line
            if copies == 1:
                m.d.comb += line.en.eq(en & at_phase(producer_t))
            else:
                m.d.comb += line.en.eq(Cat(en & at_phase(producer_t, own=f"{name}_e{c}")
                                           for c in range(copies)))
            m.d.comb += line.i.eq(src)
            return {id(op): (src if t == 0 else line.o[k]) for k, (op, t) in
                    enumerate(zip(operands, taps))}

        consumers = plan.consumers()
        routed = {}                      # id(operand) -> delayed Value (producer format)

        def route(key):
            uses = consumers.get(key, [])
            if not uses:
                return
            fmt = uses[0][1].src_fmt
            shape = unsigned(1) if fmt is None else fmt.shape
            routed.update(line_outputs(key, shape, plan.producer_time(key), [op for _, op in uses]))

        def operand_value(node, port, overflow_terms):
            """The operand as the node's work sees it: converted and registered (every node but
            the output, whose operands need no conversion), ``cs`` cycles after its start."""
            op = node.operands[port]
            if op.source is None:
                return Const(op.const, op.fmt.shape) if op.fmt is not None else Const(op.const, 1)
            v = routed[id(op)]
            if node.kind == "output":
                return v
            if op.fmt is None:           # a configuration bit or a sign: delayed with the values
                return _registered(m, v, cs, f"cvo_{node.name}_{port}")
            return _convert(m, v, op.src_fmt, op.fmt, overflow_terms, f"{node.name}_{port}",
                            op.wrap_angle, stages=cs)

        flag_sources = {"unreachable": [], "singular": [], "invalid": []}   # (Value, time)
        pes = {}                         # PE name -> CordicPE
        pe_uses = {}                     # shared PE name -> [(valid flag, select flags, operands)]

        for node in plan.nodes.values():
            conv_overflow = []
            if node.kind == "input":
                payload = self.i.payload
                for port in node.outputs:
                    if port in CONFIG_BITS:
                        values[(node.name, port)] = payload.config[port]
                    else:
                        values[(node.name, port)] = payload[port]
            elif node.kind == "ccm":
                cfg = node.config
                pe_name = node.pe or node.name
                if pe_name not in pes:
                    pe = pes[pe_name] = CordicPE(cfg)
                    m.submodules[f"pe_{pe_name}"] = pe
                    if not isinstance(pe.o.ready, Const):
                        m.d.comb += pe.o.ready.eq(1)
                pe = pes[pe_name]
                ins = {p: operand_value(node, p, conv_overflow) for p in ("x", "y", "z")}
                if len(pe_members[pe_name]) == 1:
                    m.d.comb += [pe.i.payload.x.eq(ins["x"]), pe.i.payload.y.eq(ins["y"]),
                                 pe.i.payload.z.eq(ins["z"]),
                                 pe.i.valid.eq(at_phase(node.start + cs))]
                else:
                    # a shared PE: its thread's operands in its cycle (wired below).  The
                    # select of the second CCM: its own flag a cycle early, registered again in a
                    # copy per operand beside the select (one flag of the phase decode drove all
                    # 72 selects from 29 columns away, 7.0 ns: the shared IK's limit at 114 MHz)
                    uses = pe_uses.setdefault(pe_name, [])
                    pick = None
                    if uses:
                        early = at_phase(node.start + cs - 1, own=f"pe_{node.name}")
                        pick = dict(zip(("x", "y", "z"), register_copies(
                            m, platform, early, 3, name=f"pick_{node.name}",
                            init=int((node.start + cs) % P == 0))))     # as at_phase after reset
                    uses.append((at_phase(node.start + cs), pick, ins))
                for port in ("x", "y", "z"):
                    values[(node.name, port)] = pe.o.payload[port]
                t_out = node.start + node.latency
                flag_sources["invalid"].append((pe.o.payload.invalid, t_out))
                fmt = node.xy_fmt
                t_conv = node.start + cs
                if node.flags_unreachable:
                    x, y = ins["x"], ins["y"]
                    # |y| >= x, i.e. y - x >= 0 or x + y <= 0: one carry chain each, registered
                    # when the PE takes its operands (held for the period); sign / zero tests and
                    # the OR a cycle later (y <= -x as -x then a compare was two chains in series,
                    # the serial pipeline's critical path at 100.4 MHz)
                    ge = Signal(name=f"unreach_{node.name}_ge")
                    total = Signal(signed(max(len(x), len(y)) + 1), name=f"unreach_{node.name}_sum")
                    with m.If(at_phase(t_conv)):
                        m.d.sync += [ge.eq(y >= x), total.eq(x + y)]
                    bad = Signal(name=f"unreach_{node.name}")
                    m.d.comb += bad.eq(ge | (total <= 0))
                    flag_sources["unreachable"].append((bad, t_conv + UNREACHABLE_STAGES))
                if node.flags_singular:
                    small = Signal(name=f"sing_{node.name}")
                    limit = 1 << max(0, fmt.frac - plan.singular_log2)
                    x, y = ins["x"], ins["y"]
                    m.d.comb += small.eq((x < limit) & (x > -limit) & (y < limit) & (y > -limit))
                    flag_sources["singular"].append((small, t_conv))
            elif node.kind == "switch":
                ins = {p: operand_value(node, p, conv_overflow) for p in node.operands}
                out = Signal(node.outputs["out"].shape, name=f"sw_{node.name}")
                op = node.op
                if op[0] == "pass":
                    m.d.sync += out.eq(ins["in"])
                elif op[0] == "neg":
                    m.d.sync += out.eq(-ins["in"])
                elif op[0] == "neg_if":
                    m.d.sync += out.eq(Mux(ins["bit"] == op[1], -ins["in"], ins["in"]))
                elif op[0] == "neg_if_negative":
                    m.d.sync += out.eq(Mux(ins["sign"] < 0, -ins["in"], ins["in"]))
                elif op[0] == "select":
                    m.d.sync += out.eq(Mux(ins["bit"], ins["in1"], ins["in0"]))
                else:
                    raise ValueError(f"switch node {node.name!r}: unknown operation {op!r}")
                values[(node.name, "out")] = out
            elif node.kind == "output":
                pass
            if conv_overflow:
                ovf = Signal(name=f"ovf_{node.name}")
                m.d.comb += ovf.eq(_any(conv_overflow))
                flag_sources["invalid"].append((ovf, node.start + cs))
            for port in node.outputs:
                route((node.name, port))

        # Shared PEs (one CCM per thread): each CCM's registered operands in its own cycle, a
        # select on the later CCMs' own phase flags.
        for pe_name, uses in pe_uses.items():
            pe = pes[pe_name]
            valid, _, payload = uses[0]
            for flag, pick, ins in uses[1:]:
                payload = {p: Mux(pick[p], ins[p], payload[p]) for p in payload}
                valid = valid | flag
            m.d.comb += [pe.i.payload.x.eq(payload["x"]), pe.i.payload.y.eq(payload["y"]),
                         pe.i.payload.z.eq(payload["z"]), pe.i.valid.eq(valid)]

        # Output node: operands are theta1..6 and the config echo.
        out_node = plan.output_node
        t_out = out_node.start
        result = Signal(plan.output_layout())
        conv_overflow = []
        for name in plan.output_names:
            m.d.comb += result[name].eq(operand_value(out_node, name, conv_overflow))
        for b in CONFIG_BITS:
            m.d.comb += result.config[b].eq(operand_value(out_node, b, conv_overflow))
        if conv_overflow:
            flag_sources["invalid"].append((_any(conv_overflow), t_out))

        # Flags: one 1-bit chain per flag from its earliest source to the output, each source
        # ORed in at its own time (one chain of the pipeline's depth, not one line per PE).
        for flag, sources in flag_sources.items():
            acc, acc_t = Const(0, 1), None
            for k, t in enumerate(sorted({t for _, t in sources})):
                here = _any([bit for bit, tb in sources if tb == t])
                if acc_t is not None:
                    here = self._delay_bit(m, acc, acc_t, t, en, at_phase, f"{flag}{k}") | here
                acc = Signal(name=f"{flag}_at{t}")
                m.d.comb += acc.eq(here)
                acc_t = t
            if acc_t is not None:
                acc = self._delay_bit(m, acc, acc_t, t_out, en, at_phase, f"{flag}_out")
            m.d.comb += result[flag].eq(acc)

        # Valid of each slot: a 1-bit line from the input handshake to the output.
        slot_valid = self._delay_bit(m, accept, 0, t_out, en, at_phase, "valid")

        # (the write enable's own phase flag: a shared copy sat across the device from the FIFO,
        # 8.7 ns of routing to its write enables in the two-thread serial pipeline)
        w_en = at_phase(t_out, own="fifo_write") & slot_valid
        if plan.fifo_write_stages:
            # a register beside the FIFO's write port (plan.fifo_write_stages)
            w_en_q, w_data_q = Signal(name="fifo_w_en"), Signal(plan.output_layout(), name="fifo_w_data")
            m.d.sync += [w_en_q.eq(w_en), w_data_q.eq(result)]
            w_en, result = w_en_q, w_data_q
        m.d.comb += [fifo.w_data.eq(result), fifo.w_en.eq(w_en)]
        return m

    def _delay_bit(self, m, bit, t_from, t_to, en, at_phase, name):
        taps = tap_length(t_to - t_from, self.plan.period)
        if taps == 0:
            return bit
        line = TappedDelayLine(1, [taps], with_valid=False,
                               memory_threshold=self.plan.memory_threshold)
        m.submodules[f"flag_{name}"] = line
        m.d.comb += [line.i.eq(bit), line.en.eq(en & at_phase(t_from))]
        return line.o[0]


def _any(values):
    out = Const(0, 1)
    for v in values:
        out = out | v
    return out


def _registered(m, value, stages, name, shape=None):
    """``value`` through ``stages`` >= 0 registers (of ``shape``, default value's), the last one
    named ``name`` and the earlier ``name_0``, ``name_1``, ... (``value`` itself for 0)."""
    for k in range(stages):
        r = Signal(value.shape() if shape is None else shape,
                   name=name if k == stages - 1 else f"{name}_{k}")
        m.d.sync += r.eq(value)
        value = r
    return value


def _convert(m, value, src, dst, overflow_terms, name, wrap_angle=False, stages=1):
    """Hardware edge conversion, bit-exact with :func:`convert_code`, ending in a register.

    Returns the registered code in ``dst`` (valid ``stages`` cycles after ``value``) and
    appends its registered overflow bit to ``overflow_terms``.  One carry-chain level: the
    rounding add, the two wrapped candidates (the rounded value -+ 2 pi, as one add each on the
    unrounded value: 2 pi 2^s is a multiple of 2^s) and the range tests (constant compares on the
    unrounded value) run in parallel; a select and the overflow test (the bits above ``dst``
    are not all sign copies: LUTs only) follow.  ``stages = 2``: the chains' results (the
    candidates and the range tests) are registered, the select and the overflow test take the
    second cycle.
    """
    if stages not in (1, 2):
        raise ValueError(f"conversion stages must be 1 or 2, not {stages!r}")
    shift = dst.frac - src.frac
    if shift == 0 and src.width == dst.width and not wrap_angle:
        return _registered(m, value, stages, f"cvo_{name}", dst.shape)
    out = Signal(dst.shape, name=f"cvo_{name}")
    v = value.as_signed()
    wide_shape = signed(max(src.width, dst.width) + abs(shift) + 3)
    if shift >= 0:
        def rescale(offset):
            return (v << shift) + offset
        scaled = v << shift
        above, below = None, None
        if wrap_angle:
            pi_q, _ = angle_constants(dst)
            above, below = scaled > pi_q, scaled < -pi_q
    else:
        s = -shift
        half = 1 << (s - 1)

        def rescale(offset):
            return (v + (half + (offset << s))) >> s
        if wrap_angle:
            pi_q, _ = angle_constants(dst)
            # rounded > pi  <=>  v + half >= (pi + 1) 2^s ;  rounded < -pi  <=>  v + half < -pi 2^s
            above, below = v >= ((pi_q + 1) << s) - half, v < -(pi_q << s) - half

    def stage1(val, shape, tag):
        """``val``, registered when the conversion has two stages."""
        return _registered(m, val, stages - 1, f"cv1_{name}_{tag}", shape)

    wide = Signal(wide_shape, name=f"cv_{name}")
    if wrap_angle:
        _, two_pi_q = angle_constants(dst)
        m.d.comb += wide.eq(Mux(stage1(above, 1, "above"), stage1(rescale(-two_pi_q), wide_shape, "minus"),
                                Mux(stage1(below, 1, "below"), stage1(rescale(two_pi_q), wide_shape, "plus"),
                                    stage1(rescale(0), wide_shape, "round"))))
    else:
        m.d.comb += wide.eq(stage1(rescale(0), wide_shape, "round"))
    top = wide[dst.width - 1:]
    overflow = Signal(name=f"cvovf_{name}")
    m.d.sync += [out.eq(wide[:dst.width]), overflow.eq(~(top.all() | ~top.any()))]
    overflow_terms.append(overflow)
    return out


def pe_config(base_config, op, frac, arch, overrides=None):
    """The resolved :class:`~hdl.cordic_config.CordicConfig` of a CCM: ``base_config`` with the
    node's ``op = (function, mode)``, its z ``frac``, the PE architecture of the pipeline ``arch``
    and the node's extra fields ``overrides`` (hyperbolic PEs run a few more micro-rotations than
    circular ones, so the latency depends on all of them)."""
    function, mode = op
    # The pipeline never stalls (credit flow control at its output): an unrolled PE needs no flow
    # control of its own ("none": no output FIFO, no clock enable); a serial PE handshakes.
    flow = "stall" if arch == "serial" else "none"
    return base_config.replace(function=function, mode=mode, frac=frac,
                               architecture="serial" if arch == "serial" else "unrolled",
                               flow_control=flow, **(overrides or {}))


def make_plan(nodes, *, arch, base_config, start, buffer, formats, input_formats,
              output_names, memory_threshold=64, singular_log2=10, depth=0, pe_overrides=None,
              pe_groups=None):
    """Resolve a graph's nodes into a :class:`PipelinePlan`.

    Parameters
    ----------
    nodes : dict of str -> PlanNode
        Topologically ordered nodes whose operands carry ``source`` (or a float constant in
        ``const_value``) and whose CCMs carry ``op = (function, mode)``.
    arch : str
        ``serial`` or ``unrolled``.
    base_config : hdl.cordic_config.CordicConfig
        PE options common to every CCM (width, iterations, guard, compensation, rounding, ...);
        function, mode, frac and architecture are set per node.
    start : dict of str -> int
        Start cycle of every node (schedule).
    buffer : dict of (str, str) -> int
        Buffer in cycles of every operand ``(consumer node, consumer port)``.
    formats : dict of str -> FixedFormat or (FixedFormat, FixedFormat)
        Format of every switch node, and ``(xy, z)`` formats of every CCM (a single format means
        the same for both); see :class:`PlanNode`.
    input_formats : dict of str -> FixedFormat
        Real-valued input fields.
    output_names : sequence of str
        Operands of the output node that are joint angles, in order.
    pe_overrides : dict of str -> dict, optional
        Extra :class:`~hdl.cordic_config.CordicConfig` fields per CCM (e.g. the hyperbolic domain
        extension of the square-root CCMs).
    pe_groups : dict of str -> str, optional
        The PE of each CCM (:func:`gen.ik_formats.share_pes`); CCMs named by the same PE share it,
        one per thread (:func:`check_sharing`).  Default: a PE per CCM.
    """
    pe_overrides = pe_overrides or {}
    pe_groups = pe_groups or {}
    if arch not in ARCHITECTURES:
        raise ValueError(f"arch must be one of {ARCHITECTURES}, not {arch!r}")
    width = base_config.width
    resolved = {}
    out_fmt = {}

    def fmt_of(key):
        node = resolved[key[0]]
        if key[1] in CONFIG_BITS and node.kind == "input":
            return None
        return node.outputs[key[1]]

    pe_latency = None
    period = 1
    for name, node in nodes.items():
        new = PlanNode(name=name, kind=node.kind, start=int(start[name]), doc=node.doc,
                       angle_used=node.angle_used, op=node.op, flags=dict(node.flags))
        if node.kind == "input":
            new.outputs = {p: (None if p in CONFIG_BITS else input_formats[p])
                           for p in node.outputs}
        elif node.kind == "ccm":
            fmt_xy, fmt = formats[name] if isinstance(formats[name], tuple) else \
                (formats[name], formats[name])
            for f in (fmt_xy, fmt):
                if f.width != width:
                    raise ValueError(f"node {name}: format {f} is not {width} bits wide")
            new.config = pe_config(base_config, node.op, fmt.frac, arch, pe_overrides.get(name))
            new.pe = pe_groups.get(name, name)
            new.xy_fmt = fmt_xy
            new.latency = node_latency("ccm", new.config)
            pe_latency = max(pe_latency or 0, new.config.latency)
            if arch == "serial":
                period = max(period, new.config.period)
            new.outputs = {p: (fmt if p == "z" else fmt_xy) for p in node.outputs}
        elif node.kind == "switch":
            new.outputs = {"out": formats[name]}
            new.latency = node_latency("switch", arch=arch)
        operands = {}
        for port, op in node.operands.items():
            if node.kind == "ccm":
                dst = new.config.fmt if port == "z" else new.xy_fmt
            elif node.kind == "switch" and port not in ("bit", "sign"):
                dst = formats[name]
            else:
                dst = None              # a configuration bit, a sign test, an output (no change)
            if op.source is None:
                value = getattr(op, "const_value", op.const)
                code = int(dst.to_int(value, name=f"constant {name}.{port}")) if dst else int(value)
                operands[port] = Operand(port=port, const=code, fmt=dst)
                continue
            src = fmt_of(tuple(op.source))
            if node.kind == "output":
                dst = src
                if port in output_names:
                    out_fmt[port] = src
            wrap = (node.kind == "ccm" and port == "z" and tuple(node.op) == ("circular", "rotation"))
            operands[port] = Operand(port=port, source=tuple(op.source), src_fmt=src,
                                     fmt=dst, buffer=int(buffer[(name, port)]), wrap_angle=wrap)
        new.operands = operands
        resolved[name] = new
    if any(len(v) > 1 for v in group_pes(resolved).values()):
        # shared PEs: each thread takes one CCM a pose, so a pose takes a thread's whole turn
        # (threads x the PE's period, even: each CCM keeps its thread)
        period = max(n.config.period * n.config.threads for n in resolved.values()
                     if n.kind == "ccm")
    elif pe_threads(resolved) > 1 and period % 2 == 0:
        # two-thread PEs (hdl.cslow): thread t mod 2 owns cycle t, so consecutive poses must
        # arrive in cycles of either parity -- an odd period
        period += 1
    plan = PipelinePlan(arch=arch, width=width, period=period, nodes=resolved,
                        input_formats=dict(input_formats), output_names=tuple(output_names),
                        output_formats=out_fmt, memory_threshold=memory_threshold,
                        singular_log2=singular_log2, pe_latency=pe_latency or 0, depth=depth)
    check_alignment(plan)
    check_sharing(plan)
    return plan


#: CCMs per PE that :func:`gen.ik_formats.build_ik_plan` can build.
SHARE_CHOICES = (1, 2)


def check_share(share, arch, base_config):
    """``ValueError`` unless ``share`` (CCMs per PE) fits the pipeline: 1, or 2 for a serial
    pipeline of two-thread PEs (``CordicConfig.threads = 2``: a CCM per thread)."""
    if share not in SHARE_CHOICES:
        raise ValueError(f"share must be one of {SHARE_CHOICES} (CCMs per PE), not {share!r}")
    threads = getattr(base_config, "threads", 1) if base_config is not None else 1
    if share > 1 and (arch != "serial" or threads < share):
        raise ValueError(f"share={share} needs arch='serial' and PEs of at least {share} threads "
                         f"(CordicConfig.threads), not arch={arch!r} with {threads} thread(s)")


def check_sharing(plan):
    """CCMs that share a PE fit on it (``ValueError`` otherwise): at most ``threads`` of them,
    one configuration, a serial pipeline, starts of opposite parity (thread ``t mod 2`` owns cycle
    ``t``) and a period of whole thread turns (even, at least ``threads x`` the PE's period)."""
    for pe, nodes in plan.pes.items():
        if len(nodes) == 1:
            continue
        cfg = nodes[0].config
        names = ", ".join(n.name for n in nodes)
        if plan.arch != "serial" or len(nodes) > cfg.threads:
            raise ValueError(f"PE {pe}: {len(nodes)} CCMs ({names}) on a {plan.arch} PE of "
                             f"{cfg.threads} thread(s)")
        if any(n.config != cfg for n in nodes):
            raise ValueError(f"PE {pe}: CCMs {names} have different PE configurations")
        if len({(n.start + plan.convert_stages) % cfg.threads for n in nodes}) != len(nodes):
            raise ValueError(f"PE {pe}: CCMs {names} start in cycles of the same thread "
                             f"(starts {[n.start for n in nodes]})")
        if plan.period % cfg.threads or plan.period < cfg.period * cfg.threads:
            raise ValueError(f"PE {pe}: period {plan.period} is not a whole number of thread "
                             f"turns ({cfg.threads} x {cfg.period} cycles)")


def check_alignment(plan):
    """Every operand arrives exactly at its consumer's start (``ValueError`` otherwise)."""
    for node in plan.nodes.values():
        for op in node.operands.values():
            if op.source is None:
                continue
            t = plan.producer_time(op.source) + op.buffer
            if t != node.start:
                raise ValueError(f"operand {node.name}.{op.port} from {op.source[0]}.{op.source[1]} "
                                 f"arrives at cycle {t}, node starts at {node.start}")
