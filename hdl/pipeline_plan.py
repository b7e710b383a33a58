"""The IK pipeline's plan: a scheduled task graph resolved into nodes, formats and timing.

A :class:`PipelinePlan` is the one description of the pipeline that the hardware
(:class:`robocordic.hdl.pipeline.IKPipeline`) and the bit-exact model (:func:`robocordic.sim.bitexact.pipeline.pipeline_model`)
both read.  :func:`robocordic.gen.ik_plan.build_ik_plan` builds it from a robot (task graph :mod:`robocordic.gen.puma_ik`,
schedule :func:`robocordic.gen.schedule.assign_buffers`, formats :mod:`robocordic.gen.ik_formats`) through
:func:`make_plan`.  This module also holds the rules the schedule, the plan and the hardware share:
node latencies (:func:`node_latency`), delay-line lengths (:func:`tap_length`), the edge conversion
(:func:`convert_code`) and the switch operations (:data:`SWITCH_OPS`, :func:`apply_switch`).

Architectures
-------------
``unrolled``
    every CCM is an unrolled :class:`robocordic.hdl.cordic.CordicPE`; one pose per clock cycle; delay lines in
    clock cycles.
``serial``
    every CCM is a word-serial PE (the paper's structure, pipelined at CCM level); one pose per PE
    period ``P = CordicConfig.period``; a value is produced once per period, so a delay of ``b``
    cycles is held in ``ceil(b / P)`` registers (buffers counted in PE periods).
``serial``, two-thread PEs (``CordicConfig.threads = 2``, :mod:`robocordic.hdl.cslow`)
    each PE's loop C-slowed: thread ``t mod 2`` owns cycle ``t``.  Unshared, consecutive poses
    alternate threads (an odd period).  Shared (``build_ik_plan(share=2)``, ``PlanNode.pe``): two
    CCMs of one configuration on the two threads of one PE, so 28 CCMs need 14 PEs; each CCM
    keeps its thread (the schedule gives the two starts opposite parity, :func:`check_sharing`),
    the period is a thread's whole turn (``2 x CordicConfig.period``, even) and the PE takes the
    second CCM's registered operands through a select on that CCM's own phase flag.  Either way
    the result reaches the output FIFO through a register (:attr:`PipelinePlan.fifo_write_stages`).
``digit``
    every CCM is a digit PE (:mod:`robocordic.hdl.cordic_digit`: k micro-rotations per clock), one
    pose per longest PE period; delay lines as ``serial``.  Two-thread digit PEs (each unit's
    shifter and adder in cycles of their own) follow the serial rules above: unshared an odd
    period, shared two CCMs of opposite start parity per PE and a period of ``2 x`` the PE's.

Timing
------
Node start times and edge buffers come from the ILP in clock cycles (node latencies
:func:`node_latency`: input 0, CCM ``c + CordicConfig.latency``, switch ``c + 1`` (a digit
pipeline's square-root shifts ``c + 2``: :func:`switch_stages`), output 0, with
``c = convert_stages(arch)``: 1 unrolled, 2 serial, 3 digit).  Operands arrive at a node's start; their
edge conversions (re-scaling, angle wrap, overflow test) end in a register (after ``c`` cycles;
serial: the carry chains end in a register of their own, the select and the overflow test take
the second cycle), so no path runs from one PE's output register through a conversion into the
next PE or a switch: the conversion, the switch operation (its result registered too) and the
reachability / singularity tests (on the registered operands, each ending in the flag chain's
register) take a cycle each.  Slot ``n`` (one pose or a bubble) enters at cycle ``n P``; CCM
``k`` sees slot ``n``'s operands at cycle ``n P + start[k]``, its PE takes them at
``n P + start[k] + c`` and its output appears the PE's latency later.  An edge of ``b`` cycles
from a producer port is a tap of a :class:`robocordic.hdl.delay.TappedDelayLine` (one line per producer
port, shared by its consumers) of ``0`` (``b = 0``: a wire) or ``(b - 1) // P + 1`` stages,
shifted once per period at the producer's output phase.  The output FIFO is written at
``start[output]``; the pipeline latency is ``start[output] + 3`` cycles from the input handshake
to output valid (:data:`OUTPUT_FIFO_LATENCY`), one more through the write register of
:attr:`PipelinePlan.fifo_write_stages`.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from amaranth.hdl import unsigned
from amaranth.lib import data

from robocordic.hdl.cordic_config import ARCHITECTURES
from robocordic.hdl.credit import credits_for, fifo_latency
from robocordic.hdl.delay import register_bits
from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.normalise import SHIFT_REGISTERS, denormalise_value, normalise_value

__all__ = ["CONFIG_BITS", "SWITCH_OPS", "SWITCH_PORTS", "RAW_PORTS", "apply_switch", "CONVERT_STAGES",
           "convert_stages", "SHIFT_SWITCH_STAGES", "SHIFT_OPS", "switch_stages", "UNREACHABLE_STAGES", "OUTPUT_FIFO", "OUTPUT_FIFO_LATENCY",
           "FIFO_READ_GROUPS", "node_latency", "pe_threads", "group_pes", "tap_length",
           "angle_constants", "convert_code", "Operand", "PlanNode", "PipelinePlan", "pe_config",
           "make_plan", "SHARE_CHOICES", "SHARED_ARCHS", "check_share", "check_sharing", "check_alignment"]

#: Configuration indicator bits of a pose, in this order: bit value 1 means indicator +1 (ARM right,
#: ELBOW above, WRIST down, FLIP flip), 0 means -1.
CONFIG_BITS = ("arm", "elbow", "wrist", "flip")

#: Switch operations (routing and negation, no arithmetic) of a switch node's ``op[0]``:
#: ``("pass",)`` ``out = in``; ``("neg",)`` ``out = -in``; ``("neg_if", polarity)`` ``out = -in``
#: where the 1-bit operand ``bit`` equals ``polarity``; ``("neg_if_negative",)`` ``out = -in`` where
#: the operand ``sign`` is negative; ``("select",)`` ``out = in1`` where ``bit`` is 1, else ``in0``;
#: ``("normalise", offset)`` and ``("denormalise", scale_log2)`` the even shifts of a square root
#: (:mod:`robocordic.hdl.normalise`) by the shift of ``ref``.
SWITCH_OPS = ("pass", "neg", "neg_if", "neg_if_negative", "select", "normalise", "denormalise")
#: Operand ports of each switch operation.
SWITCH_PORTS = {"pass": ("in",), "neg": ("in",), "neg_if": ("in", "bit"),
                "neg_if_negative": ("in", "sign"), "select": ("in0", "in1", "bit"),
                "normalise": ("in", "ref"), "denormalise": ("in", "ref")}
#: Switch operand ports taken as their producer's raw code (a bit, a sign, a shift reference),
#: not converted to the switch's format.
RAW_PORTS = ("bit", "sign", "ref")


def apply_switch(op, operands, name="?", fmt=None, ref_fmt=None):
    """Value of a switch node (:data:`SWITCH_OPS`) on numpy operand arrays.

    The one definition of the switch operations for every numpy evaluator: the float graph
    evaluation (:func:`robocordic.gen.graph.evaluate`, :func:`robocordic.gen.ik_formats.float_evaluate`) and the bit-exact
    pipeline model (:func:`robocordic.sim.bitexact.pipeline.pipeline_model`, which wraps the result into the
    node's format).  The RTL (:mod:`robocordic.hdl.pipeline`) implements the same table in Amaranth.

    Parameters
    ----------
    op : tuple
        The node's operation, ``(kind, *arguments)`` with ``kind`` in :data:`SWITCH_OPS`.
    operands : dict of str to numpy.ndarray
        Operand arrays by port name (``in``; ``bit``, ``sign``; ``in0``, ``in1``), any units:
        a switch only routes and negates.
    name : str
        Node name, for the error message.
    fmt, ref_fmt : FixedFormat, optional
        For integer codes: the switch's format (of ``in`` and ``out``) and the raw ``ref``
        operand's (its producer's); only the shifts of ``normalise`` / ``denormalise`` need them.
        None: real values.

    Returns
    -------
    numpy.ndarray
        The switch's output ``out``, in the units of its ``in`` operands.
    """
    kind = op[0]
    if kind == "pass":
        return operands["in"]
    if kind == "neg":
        return -operands["in"]
    if kind == "neg_if":
        return np.where(operands["bit"] == op[1], -operands["in"], operands["in"])
    if kind == "neg_if_negative":
        return np.where(operands["sign"] < 0, -operands["in"], operands["in"])
    if kind == "select":
        return np.where(operands["bit"] != 0, operands["in1"], operands["in0"])
    if kind == "normalise":
        return normalise_value(op, operands["in"], operands["ref"], fmt, ref_fmt)
    if kind == "denormalise":
        return denormalise_value(op, operands["in"], operands["ref"], fmt, ref_fmt)
    raise ValueError(f"switch node {name!r}: unknown operation {op!r} (allowed: {', '.join(SWITCH_OPS)})")


#: Register stages of the edge conversions at a node's inputs, per architecture (see the module
#: docstring): unrolled 1 (the rounding / wrap chains, the select and the overflow test in one
#: cycle); serial 2 (the chains end in registers, the select and the overflow test take the second
#: cycle), because a PE's output register -> conversion -> the next PE in one cycle (9.0 ns on
#: ECP5) would limit the serial pipeline's clock; a serial edge costs a cycle, not a period.  Digit
#: 3: as serial, since its period is more than a cycle too, and the one-cycle conversion (a delay line's
#: register -> the rounding or wrap chain -> the select, 8.8-10.6 ns placed) would hold its clock
#: under 100 MHz; and a register before them, so that the route from the producing PE's output
#: register (a shared PE serves two places of the graph) has a cycle of its own.
CONVERT_STAGES = {"unrolled": 1, "serial": 2, "digit": 3}

#: Register stages of a switch's own operation after its converted operands, per architecture:
#: 1 (the operation, registered) but for the square roots' shifts (``normalise``,
#: ``denormalise``) in a digit pipeline: 3, the barrel shift in two parts (two bits of the shift
#: each, a 4:1 level per bit), each registered, then the rounding add
#: (:data:`robocordic.hdl.normalise.SHIFT_REGISTERS`; in one cycle 7.8-10.2 ns placed, the
#: shift alone 8.8, against the two-thread digit pipeline's 150 MHz).
SHIFT_SWITCH_STAGES = {"unrolled": 1, "serial": 1, "digit": 1 + SHIFT_REGISTERS}
#: The switch operations of :data:`SHIFT_SWITCH_STAGES`.
SHIFT_OPS = ("normalise", "denormalise")


def switch_stages(op, arch):
    """Register stages of switch operation ``op`` in a pipeline of architecture ``arch`` (after
    its operands' conversions): :data:`SHIFT_SWITCH_STAGES` for the shifts, else 1."""
    return SHIFT_SWITCH_STAGES[arch] if op is not None and op[0] in SHIFT_OPS else 1


def convert_stages(arch):
    """Register stages of an edge conversion in a pipeline of architecture ``arch``."""
    try:
        return CONVERT_STAGES[arch]
    except KeyError:
        raise ValueError(f"arch must be one of {ARCHITECTURES}, not {arch!r}") from None


#: Register stages of the ``unreachable`` test after a CCM's registered operands.
UNREACHABLE_STAGES = 1

#: The output FIFO (:class:`robocordic.hdl.credit.CreditFifo` options): registered read (block RAM when
#: large) and a fabric output register, so that the block RAM's clock-to-output (5.8 ns on ECP5)
#: ends in a flip-flop instead of running on into the consumer's logic.
OUTPUT_FIFO = {"registered_read": True, "output_register": True}
#: Cycles from the output FIFO's write to ``o.valid`` (part of :attr:`PipelinePlan.latency`).
OUTPUT_FIFO_LATENCY = fifo_latency(**OUTPUT_FIFO)

#: Column groups of the output FIFO of a two-thread pipeline, each with its own copies of the
#: pointers and the output control (``CreditFifo(read_groups=...)``), so that no pointer or load
#: enable has to reach across the whole width of the wide LUT-RAM FIFO (about 19 columns each).
FIFO_READ_GROUPS = 8



def node_latency(kind, config=None, arch=None, op=None):
    """Clock cycles from a node's operands arriving to its outputs: the one rule that the
    schedule (:func:`robocordic.gen.ik_plan.build_ik_plan`, :func:`robocordic.gen.schedule.node_latencies`), the plan
    and the hardware share.  ``kind`` is ``input``, ``ccm`` (``config`` its PE's
    :class:`~robocordic.hdl.cordic_config.CordicConfig`, whose ``architecture`` is the pipeline's),
    ``switch`` (``arch`` the pipeline's architecture, ``op`` its operation: :func:`switch_stages`)
    or ``output``."""
    if kind == "ccm":
        if config is None:
            raise ValueError("node_latency('ccm') needs the PE's CordicConfig")
        return convert_stages(config.architecture) + config.latency
    if kind == "switch":
        if arch is None:
            raise ValueError("node_latency('switch') needs the pipeline's arch (serial or unrolled)")
        return convert_stages(arch) + switch_stages(op, arch)  # the result is registered too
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
    :class:`~robocordic.hdl.cordic_config.CordicConfig` (CCM), ``op`` the CCM's ``(function, mode)`` or the
    switch operation (:data:`SWITCH_OPS`), ``outputs`` the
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
    """A fully resolved pipeline: what :class:`robocordic.hdl.pipeline.IKPipeline` builds and the bit-exact
    model evaluates.

    Attributes
    ----------
    arch : str
        ``serial`` or ``unrolled``.
    width : int
        Port width, bits: the input pose fields and the joint angles.
    period : int
        Cycles between poses (1 unrolled, ``CordicConfig.period`` serial).
    nodes : dict of str -> PlanNode
        In topological order.
    input_formats : dict of str -> FixedFormat
        Real-valued pose fields (positions in units of ``2**length_log2`` metres, unit-vector
        components) of the input payload.
    output_names : tuple of str
        Joint-angle outputs ``theta1`` .. ``theta6`` (radians, format ``output_formats``).
    output_formats : dict of str -> FixedFormat
    memory_threshold : int or None
        Delay lines at least this long (in stages) use block RAM.
    singular_log2 : int
        Singularity threshold ``2**-singular_log2`` (units of the vectoring CCM's input).
    pe_latency : int
        The longest PE latency of the CCMs, cycles.
    depth : int
        CCMs on the task graph's longest path.
    length_log2 : int
        The length unit of the positions, ``2**length_log2`` metres: the plan is built for the robot
        scaled by ``2**-length_log2`` (joint angles do not change with scale), so that arms of any
        size fit the same formats.
    word_width : int
        Width of every word inside the pipeline (CCM operands and results, switch values, every
        PE), bits: ``width`` or more (``None``: ``width``).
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
    length_log2: int = 0
    word_width: int = None

    def __post_init__(self):
        if self.word_width is None:
            self.word_width = self.width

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
        :attr:`registered_control` (so that the write enable, from a phase flag far from the
        FIFO, gets a cycle of its own), else 0."""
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
        (:func:`robocordic.hdl.credit.credits_for` its latency and period)."""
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
        (mirrors :class:`robocordic.hdl.pipeline.IKPipeline`: PE ``invalid`` at its output; the registered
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
            if node.kind == "switch" and node.flags_unreachable:
                times["unreachable"].add(t_conv + UNREACHABLE_STAGES)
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


def pe_config(base_config, op, frac, arch, overrides=None):
    """The resolved :class:`~robocordic.hdl.cordic_config.CordicConfig` of a CCM: ``base_config`` with the
    node's ``op = (function, mode)``, its z ``frac``, the PE architecture of the pipeline ``arch``
    and the node's extra fields ``overrides`` (hyperbolic PEs run a few more micro-rotations than
    circular ones, so the latency depends on all of them)."""
    function, mode = op
    # The pipeline never stalls (credit flow control at its output): an unrolled PE needs no flow
    # control of its own ("none": no output FIFO, no clock enable), nor does a digit PE (its
    # samples arrive a pipeline period apart, at least its own); a serial PE handshakes.
    flow = "stall" if arch == "serial" else "none"
    return base_config.replace(function=function, mode=mode, frac=frac, architecture=arch,
                               flow_control=flow, **(overrides or {}))


def make_plan(nodes, *, arch, base_config, start, buffer, formats, input_formats,
              output_names, memory_threshold=64, singular_log2=10, depth=0, pe_overrides=None,
              pe_groups=None, length_log2=0, port_width=None):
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
        function, mode, frac and architecture are set per node.  Its width is the plan's
        :attr:`~PipelinePlan.word_width`.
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
    memory_threshold, singular_log2, depth, length_log2
        As :class:`PipelinePlan` holds them.
    pe_overrides : dict of str -> dict, optional
        Extra :class:`~robocordic.hdl.cordic_config.CordicConfig` fields per CCM (e.g. the hyperbolic domain
        extension of the square-root CCMs).
    pe_groups : dict of str -> str, optional
        The PE of each CCM (:func:`robocordic.gen.ik_plan.share_pes`); CCMs named by the same PE share it,
        one per thread (:func:`check_sharing`).  Default: a PE per CCM.
    port_width : int, optional
        Width of the joint-angle outputs (default: the word width): each angle leaves in its
        producer's format with the low ``word width - port_width`` bits rounded off
        (:func:`convert_code`; an overflow raises ``invalid``).

    Returns
    -------
    PipelinePlan
        Checked: every operand arrives at its consumer's start (:func:`check_alignment`) and
        shared PEs fit (:func:`check_sharing`).
    """
    pe_overrides = pe_overrides or {}
    pe_groups = pe_groups or {}
    port_width = base_config.width if port_width is None else port_width
    if arch not in ARCHITECTURES:
        raise ValueError(f"arch must be one of {ARCHITECTURES}, not {arch!r}")
    resolved = {}
    out_fmt = {}
    for name, node in nodes.items():
        new = _resolve_node(node, int(start[name]), arch, base_config, formats, input_formats,
                            pe_overrides.get(name), pe_groups.get(name, name))
        new.operands = _resolve_operands(node, new, resolved, formats, buffer, output_names,
                                         out_fmt, port_width)
        resolved[name] = new
    pe_latency = max((n.config.latency for n in resolved.values() if n.kind == "ccm"),
                     default=0)
    plan = PipelinePlan(arch=arch, width=port_width, word_width=base_config.width,
                        period=_plan_period(resolved, arch),
                        nodes=resolved, input_formats=dict(input_formats),
                        output_names=tuple(output_names), output_formats=out_fmt,
                        memory_threshold=memory_threshold, singular_log2=singular_log2,
                        pe_latency=pe_latency, depth=depth, length_log2=length_log2)
    check_alignment(plan)
    check_sharing(plan)
    return plan


def _resolve_node(node, start, arch, base_config, formats, input_formats, overrides, pe):
    """The :class:`PlanNode` of graph node ``node`` without its operands: its start, latency,
    output formats and, for a CCM, its PE's configuration (:func:`pe_config`) and PE name ``pe``."""
    name = node.name
    new = PlanNode(name=name, kind=node.kind, start=start, doc=node.doc,
                   angle_used=node.angle_used, op=node.op, flags=dict(node.flags))
    if node.kind == "input":
        new.outputs = {p: (None if p in CONFIG_BITS else input_formats[p]) for p in node.outputs}
    elif node.kind == "ccm":
        fmt_xy, fmt = formats[name] if isinstance(formats[name], tuple) else \
            (formats[name], formats[name])
        for f in (fmt_xy, fmt):
            if f.width != base_config.width:
                raise ValueError(f"node {name}: format {f} is not {base_config.width} bits wide")
        new.config = pe_config(base_config, node.op, fmt.frac, arch, overrides)
        new.pe = pe
        new.xy_fmt = fmt_xy
        new.latency = node_latency("ccm", new.config)
        new.outputs = {p: (fmt if p == "z" else fmt_xy) for p in node.outputs}
    elif node.kind == "switch":
        new.outputs = {"out": formats[name]}
        new.latency = node_latency("switch", arch=arch, op=node.op)
    return new


def _resolve_operands(node, new, resolved, formats, buffer, output_names, out_fmt, port_width):
    """``{port: Operand}`` of graph node ``node`` (resolved as ``new``): constants as codes of
    the consumer's format, edges with the producer's and the consumer's format and their buffer.
    Records the formats of the output node's angles (``port_width`` bits, the same integer bits
    as their producer's) in ``out_fmt``."""
    name = node.name
    operands = {}
    for port, op in node.operands.items():
        if node.kind == "ccm":
            dst = new.config.fmt if port == "z" else new.xy_fmt
        elif node.kind == "switch" and port not in RAW_PORTS:
            dst = formats[name]
        else:
            dst = None              # a configuration bit, a sign test, an output (no change)
        if op.source is None:
            value = getattr(op, "const_value", op.const)
            code = int(dst.to_int(value, name=f"constant {name}.{port}")) if dst else int(value)
            operands[port] = Operand(port=port, const=code, fmt=dst)
            continue
        producer = resolved[op.source[0]]
        src = None if (op.source[1] in CONFIG_BITS and producer.kind == "input") else \
            producer.outputs[op.source[1]]
        if node.kind == "output":
            dst = src
            if port in output_names:
                dst = out_fmt[port] = FixedFormat(port_width, src.frac - (src.width - port_width))
        wrap = (node.kind == "ccm" and port == "z" and tuple(node.op) == ("circular", "rotation"))
        operands[port] = Operand(port=port, source=tuple(op.source), src_fmt=src,
                                 fmt=dst, buffer=int(buffer[(name, port)]), wrap_angle=wrap)
    return operands


def _plan_period(nodes, arch):
    """Cycles between poses of the resolved ``nodes``: 1 unrolled; serial and digit the longest PE
    period, a thread's whole turn with shared PEs, odd with unshared two-thread PEs."""
    if any(len(v) > 1 for v in group_pes(nodes).values()):
        # shared PEs: each thread takes one CCM a pose, so a pose takes a thread's whole turn
        # (threads x the PE's period, even: each CCM keeps its thread)
        return max(n.config.period * n.config.threads for n in nodes.values() if n.kind == "ccm")
    period = 1
    if arch in ("serial", "digit"):
        period = max([period] + [n.config.period for n in nodes.values() if n.kind == "ccm"])
    if pe_threads(nodes) > 1 and period % 2 == 0:
        # two-thread PEs (hdl.cslow): thread t mod 2 owns cycle t, so consecutive poses must
        # arrive in cycles of either parity -- an odd period
        period += 1
    return period


#: CCMs per PE that :func:`robocordic.gen.ik_plan.build_ik_plan` can build.
SHARE_CHOICES = (1, 2)
#: Pipeline architectures whose two-thread PEs can carry two CCMs (one per thread).
SHARED_ARCHS = ("serial", "digit")


def check_share(share, arch, base_config):
    """``ValueError`` unless ``share`` (CCMs per PE) fits the pipeline: 1, or 2 for a serial or
    digit pipeline of two-thread PEs (``CordicConfig.threads = 2``: a CCM per thread)."""
    if share not in SHARE_CHOICES:
        raise ValueError(f"share must be one of {SHARE_CHOICES} (CCMs per PE), not {share!r}")
    threads = getattr(base_config, "threads", 1) if base_config is not None else 1
    if share > 1 and (arch not in SHARED_ARCHS or threads < share):
        raise ValueError(f"share={share} needs arch='serial' or 'digit' and PEs of at least {share} threads "
                         f"(CordicConfig.threads), not arch={arch!r} with {threads} thread(s)")


def check_sharing(plan):
    """CCMs that share a PE fit on it (``ValueError`` otherwise): at most ``threads`` of them,
    one configuration, a serial or digit pipeline, starts of opposite parity (thread ``t mod 2`` owns cycle
    ``t``) and a period of whole thread turns (even, at least ``threads x`` the PE's period)."""
    for pe, nodes in plan.pes.items():
        if len(nodes) == 1:
            continue
        cfg = nodes[0].config
        names = ", ".join(n.name for n in nodes)
        if plan.arch not in SHARED_ARCHS or len(nodes) > cfg.threads:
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
