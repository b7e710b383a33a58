"""The IK pipeline: a :class:`~robocordic.hdl.pipeline_plan.PipelinePlan` elaborated into CORDIC PEs and
balancing delay lines.

Everything here is generated from the plan (:mod:`robocordic.hdl.pipeline_plan`: the scheduled task graph,
its per-edge fixed-point formats and its timing rules, built by :func:`robocordic.gen.ik_plan.build_ik_plan`);
no node is wired by hand.  The same plan drives the bit-exact model
(:func:`robocordic.sim.bitexact.pipeline.pipeline_model`).  :class:`IKPipeline` elaborates it in stages:
the phase control of a serial pipeline, the output FIFO and credit flow control, then node by
node the input fields, the PE instances (shared PEs through a select), the switch operations and
the reachability / singularity tests, each operand through its edge conversion from the producer's
tapped delay line; then the output node, the flag chains and the FIFO write.

Back-pressure
-------------
Credit-based: the pipeline never stalls (no clock enable on any PE, delay line or the phase
counter; the unrolled PEs use ``flow_control="none"``).  Finished poses are written into an output
FIFO (:class:`robocordic.hdl.credit.CreditFifo` with a registered read and an output register: a ring of
:attr:`PipelinePlan.credits` entries rounded up to a power of two, at least 2, block RAM when large,
and ``o.payload`` from flip-flops) and a pose is accepted (``i.ready``, in phase 0 for ``serial``)
only while fewer than :attr:`PipelinePlan.credits` poses are in flight or waiting, so the FIFO
cannot overflow: no pose is lost or duplicated, and ``o.ready`` reaches no logic but the FIFO's
read port and the credit counter.

Flags (per pose, at the output)
-------------------------------
The graph annotates the CCMs that decide them (``flags`` of :class:`robocordic.gen.graph.Node`); the rule per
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

from amaranth.hdl import Cat, Const, Module, Mux, Shape, Signal, Value, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from robocordic.hdl.cordic import CordicPE
from robocordic.hdl.cordic_config import ARCHITECTURES
from robocordic.hdl.credit import CreditFifo
from robocordic.hdl.delay import TappedDelayLine, register_bits
from robocordic.hdl.ecp5 import greater_than, less_than, register_copies
from robocordic.hdl.normalise import denormalise_hdl, normalise_hdl, shift_code_hdl, shift_code_layout
from robocordic.hdl.pipeline_plan import (CONFIG_BITS, FIFO_READ_GROUPS, OUTPUT_FIFO,
                                          UNREACHABLE_STAGES, angle_constants, switch_stages,
                                          tap_length)

__all__ = ["IKPipeline", "PHASE_FLAG_COPIES", "ENABLE_FANOUT", "SELECT_COPIES"]

#: Copies of each phase flag of a serial pipeline (its users take them in turn), so that no flag
#: drives the clock enables of every delay line of its phase.
PHASE_FLAG_COPIES = 8

#: Phase-flag copies per register they load from (``registered_control``): the copies of a
#: phase are spread over the die, and one register driving them all is a long net.
PHASE_PRE_FANOUT = 8

#: Flip-flops per phase-flag copy of a serial pipeline's delay line: a longer line gets
#: ``ceil(register bits / ENABLE_FANOUT)`` enable copies of its own (``TappedDelayLine``
#: ``enable_copies``), so that no enable net has to reach a few hundred flip-flops.
ENABLE_FANOUT = 64

#: Copies of a shared PE's operand select, per operand (each selects a group of its bits).
SELECT_COPIES = 3


class IKPipeline(wiring.Component):
    """The IK pipeline generated from a :class:`~robocordic.hdl.pipeline_plan.PipelinePlan`.

    Parameters
    ----------
    plan : hdl.pipeline_plan.PipelinePlan
        The resolved pipeline (:func:`robocordic.gen.ik_plan.build_ik_plan`): nodes, start times, buffers
        and fixed-point formats.
    pe_factory : callable, optional
        ``pe_factory(config)`` builds the PE of a CCM from its
        :class:`~robocordic.hdl.cordic_config.CordicConfig` (a component with the
        :class:`robocordic.hdl.cordic.CordicPE` ports); default :class:`robocordic.hdl.cordic.CordicPE`.  Tests use a
        stand-in PE.

    Members
    -------
    i : In(stream.Signature(plan.input_layout()))
        Hand pose, a ``data.StructLayout``: the real-valued fields of ``plan.input_formats``
        (``nx`` .. ``pz``: metres for positions, direction cosines for the orientation vectors;
        each a signed word of its :class:`~robocordic.hdl.fixed.FixedFormat`, ``Q2.(W-2)``) and ``config``
        (``StructLayout`` of the 1-bit fields ``arm``, ``elbow``, ``wrist``, ``flip``; 1 means
        indicator +1).  Accepted (``i.ready``) only while the output FIFO has a credit and, for
        ``serial``, in phase 0 of a period.
    o : Out(stream.Signature(plan.output_layout()))
        Joint angles, a ``data.StructLayout``: ``theta1`` .. ``theta6`` (radians, signed words of
        ``plan.output_formats``), ``config`` echoed, and the 1-bit flags ``unreachable``,
        ``singular``, ``invalid`` (see the module docstring).  In input order,
        ``plan.latency`` cycles after the input handshake when ``o.ready`` is held high.

    One pose per ``plan.period`` cycles.
    """

    def __init__(self, plan, *, pe_factory=None):
        if plan.arch not in ARCHITECTURES:
            raise ValueError(f"arch must be one of {ARCHITECTURES}, not {plan.arch!r}")
        self.plan = plan
        self._pe_factory = pe_factory or CordicPE
        super().__init__({
            "i": In(stream.Signature(plan.input_layout())),
            "o": Out(stream.Signature(plan.output_layout())),
        })

    @property
    def latency(self):
        """Cycles from the input handshake to output valid (:attr:`PipelinePlan.latency`)."""
        return self.plan.latency

    @property
    def period(self):
        """Cycles between poses (:attr:`PipelinePlan.period`)."""
        return self.plan.period

    def elaborate(self, platform):
        m = Module()
        b = _Elaboration(m, platform, self.plan, self._pe_factory)
        fifo, accept = b.credit_flow_control(self.i, self.o)
        for node in self.plan.nodes.values():
            overflow = []
            if node.kind == "input":
                b.input_fields(node, self.i.payload)
            elif node.kind == "ccm":
                b.ccm(node, overflow)
            elif node.kind == "switch":
                b.switch(node, overflow)
            b.conversion_overflow(node, overflow)
            for port in node.outputs:
                b.delay_lines((node.name, port))
        b.shared_pe_inputs()
        result = b.output_node()
        b.flag_chains(result)
        b.fifo_write(fifo, accept, result)
        return m


class _PhaseFlags:
    """The phase control of a pipeline of period ``P``: a counter and, per phase ``k``, flag
    registers high in the cycles ``t mod P = k``.

    Each flag is a register loaded with the decode of the counter's previous value, so that no
    compare runs between the counter and the logic it enables.  Each phase has up to
    :data:`PHASE_FLAG_COPIES` copies, handed to its users in turn (one flag on the clock enables
    of every delay line of a phase is a long net); a user may also ask for a copy of its own.  The
    copies are :func:`robocordic.hdl.ecp5.register_copies` flip-flops, which synthesis keeps apart.  With
    ``staged`` (:attr:`PipelinePlan.registered_control`) the decode is registered once per phase
    beside the counter, then in a copy per :data:`PHASE_PRE_FANOUT` flag copies, and each flag
    copy registered from its group's beside its users.
    """

    def __init__(self, m, platform, period, staged):
        self.m, self.platform, self.period, self.staged = m, platform, period, staged
        if period > 1:
            self.phase = Signal(range(period))
            m.d.sync += self.phase.eq(Mux(self.phase == period - 1, 0, self.phase + 1))
        else:
            self.phase = Const(0, 1)
        self._flags = {}
        self._users = {}
        self._pre_users = {}            # (_pre: the flag copies made so far per phase)

    def __call__(self, t, own=None):
        """High in the cycles ``t mod P`` of every period (constant 1 when ``P = 1``); ``own``
        (a name): a copy for this user alone."""
        P = self.period
        if P == 1:
            return Const(1, 1)
        k = t % P
        if own is None:
            c = self._users.get(k, 0) % PHASE_FLAG_COPIES
            self._users[k] = self._users.get(k, 0) + 1
            key, name = (k, c), f"at_phase{k}_c{c}"
        else:
            key, name = (k, own), f"at_phase{k}_{own}"
        if key not in self._flags:
            decode = self.phase == (k - 1) % P
            if self.staged:
                decode = self._pre(k)
            self._flags[key], = register_copies(self.m, self.platform, decode, 1,
                                                name=name, init=int(k == 0))   # phase 0 after reset
        return self._flags[key]

    def _pre(self, k):
        """With ``staged``: the register a new copy of phase ``k``'s flag loads from (high in the
        cycles ``t mod P = k - 1``): one per PHASE_PRE_FANOUT copies, each loaded from the one
        decode register of the phase (high in ``k - 2``), so that no register drives the copies
        of a phase spread over the die."""
        P = self.period
        made = self._pre_users.get(k, 0)
        self._pre_users[k] = made + 1
        if ("decode", k) not in self._flags:
            self._flags[("decode", k)], = register_copies(
                self.m, self.platform, self.phase == (k - 3) % P, 1,
                name=f"at_phase{k}_dec", init=int((k - 2) % P == 0))
        group = made // PHASE_PRE_FANOUT
        if ("pre", k, group) not in self._flags:
            self._flags[("pre", k, group)], = register_copies(
                self.m, self.platform, self._flags[("decode", k)], 1,
                name=f"at_phase{k}_pre{'' if group == 0 else group}", init=int((k - 1) % P == 0))
        return self._flags[("pre", k, group)]


class _Elaboration:
    """The state of one :meth:`IKPipeline.elaborate`: the module, the plan, the phase flags, the
    value of every producer port and of every delayed operand, the flag sources and the PEs.
    Each method is one stage of the pipeline's construction."""

    def __init__(self, m, platform, plan, pe_factory):
        self.m, self.platform, self.plan, self.pe_factory = m, platform, plan, pe_factory
        self.cs = plan.convert_stages
        self.en = Const(1, 1)           # the pipeline never stalls: every enable is a phase flag
        self.at_phase = _PhaseFlags(m, platform, plan.period, plan.registered_control)
        self.consumers = plan.consumers()
        self.pe_members = plan.pes
        self.values = {}                # (node, port) -> Value at producer time
        self.routed = {}                # id(operand) -> delayed Value (producer format)
        self.flag_sources = {"unreachable": [], "singular": [], "invalid": []}   # (Value, time)
        self.pes = {}                   # PE name -> PE component
        self.pe_uses = {}               # shared PE name -> [(valid flag, select flags, operands)]

    # --- flow control ---------------------------------------------------------------------------

    def credit_flow_control(self, i, o):
        """The output FIFO and the input handshake: a pose is accepted only while a FIFO entry is
        free for it, so ``i.ready`` comes from a counter register, never from ``o.ready``.
        Returns ``(fifo, accept)``."""
        m, plan = self.m, self.plan
        fifo = m.submodules.out_fifo = CreditFifo(
            Shape.cast(plan.output_layout()).width, plan.credits, **OUTPUT_FIFO,
            **({"read_groups": FIFO_READ_GROUPS, "write_copies": FIFO_READ_GROUPS}
               if plan.registered_control else {}))
        accept = Signal()
        # the input handshake has a phase flag of its own, next to the credit counter it drives
        m.d.comb += [i.ready.eq(self.at_phase(0, own="accept") & fifo.has_credit),
                     accept.eq(i.valid & i.ready), fifo.take_in.eq(accept),
                     o.valid.eq(fifo.o.valid), fifo.o.ready.eq(o.ready),
                     o.payload.eq(fifo.o.payload)]
        return fifo, accept

    # --- buffers and edge conversions -------------------------------------------------------------

    def delay_lines(self, key):
        """The tapped delay line of producer port ``key`` (one per port, shared by its
        consumers, advanced at the producer's output phase); records each consumer's tap."""
        uses = self.consumers.get(key, [])
        if not uses:
            return
        fmt = uses[0][1].src_fmt
        shape = unsigned(1) if fmt is None else fmt.shape
        self.routed.update(self._tapped_line(key, shape, self.plan.producer_time(key),
                                             [op for _, op in uses]))

    def _tapped_line(self, key, shape, producer_t, operands):
        """``{id(operand): Value}``: the taps of one line (the value itself for a 0 tap)."""
        m, plan, P = self.m, self.plan, self.plan.period
        taps = [tap_length(op.buffer, P) for op in operands]
        src = self.values[key]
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
            # (a phase-flag copy of the line's own, next to it: the input node's lines share
            # phase 0, whose shared copies would each drive several lines across the die)
            m.d.comb += line.en.eq(self.en & self.at_phase(producer_t, own=f"{name}_e"))
        else:
            m.d.comb += line.en.eq(Cat(self.en & self.at_phase(producer_t, own=f"{name}_e{c}")
                                       for c in range(copies)))
        m.d.comb += line.i.eq(src)
        return {id(op): (src if t == 0 else line.o[k]) for k, (op, t) in
                enumerate(zip(operands, taps))}

    def operand(self, node, port, overflow_terms, last=None):
        """The operand as the node's work sees it: converted and registered (every node but
        the output, whose operands need no conversion), ``convert_stages`` cycles after its
        start; conversion overflow bits are appended to ``overflow_terms``.  ``last`` (a dict,
        CCM operands): ``last[port]`` is set to the input of the conversion's last register
        (the operand a cycle early), for a shared PE's select in front of a register of its
        own (:meth:`shared_pe_inputs`)."""
        op = node.operands[port]
        if op.source is None:
            value = Const(op.const, op.fmt.shape) if op.fmt is not None else Const(op.const, 1)
            if last is not None:
                last[port] = value
            return value
        v = self.routed[id(op)]
        if node.kind == "output":
            if op.fmt is None or op.fmt == op.src_fmt:
                return v
            # a joint angle rounded to the port width in the output's own cycle (no register)
            return _convert(self.m, v, op.src_fmt, op.fmt, overflow_terms, f"out_{port}", stages=0)
        if node.kind == "switch" and port == "ref":
            # a square root's shift reference: its comparisons and count in the conversion's
            # cycles (two: the comparisons' bits registered before the count), so that the
            # switch's own cycle is one barrel shift and one add
            def register(value, tag):
                return _registered(self.m, value, self.cs - 1, f"cvo_{node.name}_ref_{tag}")
            code = shift_code_hdl(v, op.src_fmt, register)
            return _registered(self.m, code, 1, f"cvo_{node.name}_{port}")
        if op.fmt is None:               # a configuration bit or a sign: delayed with the values
            early = _registered(self.m, v, self.cs - 1, f"cvo_{node.name}_{port}_0")
            if last is not None:
                last[port] = early
            return _registered(self.m, early, 1, f"cvo_{node.name}_{port}")
        return _convert(self.m, v, op.src_fmt, op.fmt, overflow_terms, f"{node.name}_{port}",
                        op.wrap_angle, stages=self.cs, last=last, key=port, platform=self.platform)

    def conversion_overflow(self, node, overflow):
        """The node's conversion overflow bits, ORed, as a source of its ``invalid`` flag."""
        if overflow:
            ovf = Signal(name=f"ovf_{node.name}")
            self.m.d.comb += ovf.eq(_any(overflow))
            self.flag_sources["invalid"].append((ovf, node.start + self.cs))

    # --- nodes ----------------------------------------------------------------------------------

    def input_fields(self, node, payload):
        """The input node's ports: the fields of the input payload."""
        for port in node.outputs:
            if port in CONFIG_BITS:
                self.values[(node.name, port)] = payload.config[port]
            else:
                self.values[(node.name, port)] = payload[port]

    def _pe(self, node):
        """The PE instance of a CCM (created for the first of the CCMs that share it)."""
        pe_name = node.pe or node.name
        if pe_name not in self.pes:
            pe = self.pes[pe_name] = self.pe_factory(node.config)
            self.m.submodules[f"pe_{pe_name}"] = pe
            if not isinstance(pe.o.ready, Const):
                self.m.d.comb += pe.o.ready.eq(1)
        return pe_name, self.pes[pe_name]

    def ccm(self, node, overflow):
        """A CCM: its converted operands into its PE (in the phase of its start), the PE's
        outputs as the node's ports, the PE's ``invalid`` and the node's flag tests."""
        m, cs, at_phase = self.m, self.cs, self.at_phase
        pe_name, pe = self._pe(node)
        shared = len(self.pe_members[pe_name]) > 1
        early_ins = {} if shared else None
        ins = {p: self.operand(node, p, overflow, last=early_ins) for p in ("x", "y", "z")}
        if not shared:
            m.d.comb += [pe.i.payload.x.eq(ins["x"]), pe.i.payload.y.eq(ins["y"]),
                         pe.i.payload.z.eq(ins["z"]),
                         pe.i.valid.eq(at_phase(node.start + cs))]
        else:
            # a shared PE: its thread's operands in its cycle (wired in shared_pe_inputs), the
            # select in front of the PE's own input register (the operands a cycle early: the
            # inputs of the conversions' last registers).  The select of the second CCM is its
            # own flag two cycles early, registered again in SELECT_COPIES copies per operand
            # beside the select, so that no flag drives all the selects from afar
            uses = self.pe_uses.setdefault(pe_name, [])
            pick = None
            if uses:
                t_sel = node.start + cs - 1          # the select's cycle: a cycle before the PE's
                early = at_phase(t_sel - 1, own=f"pe_{node.name}")
                pick = {p: register_copies(m, self.platform, early, SELECT_COPIES,
                                           name=f"pick_{node.name}_{p}",
                                           init=int(t_sel % self.plan.period == 0))  # as at_phase
                        for p in ("x", "y", "z")}
            uses.append((at_phase(node.start + cs), pick, early_ins))
        for port in ("x", "y", "z"):
            self.values[(node.name, port)] = pe.o.payload[port]
        self.flag_sources["invalid"].append((pe.o.payload.invalid, node.start + node.latency))
        if node.flags_unreachable:
            self._unreachable_test(node, ins)
        if node.flags_singular:
            self._singular_test(node, ins)

    def _unreachable_test(self, node, ins):
        """``|y| >= x`` on a square-root CCM's registered operands: the pose is out of reach."""
        m, t_conv = self.m, node.start + self.cs
        x, y = ins["x"], ins["y"]
        # |y| >= x, i.e. y - x >= 0 or x + y <= 0: one carry chain each, registered when the PE
        # takes its operands (held for the period); the sign / zero tests and the OR a cycle
        # later, so that no two carry chains run in series
        ge = Signal(name=f"unreach_{node.name}_ge")
        total = Signal(signed(max(len(x), len(y)) + 1), name=f"unreach_{node.name}_sum")
        with m.If(self.at_phase(t_conv)):
            m.d.sync += [ge.eq(y >= x), total.eq(x + y)]
        bad = Signal(name=f"unreach_{node.name}")
        m.d.comb += bad.eq(ge | (total <= 0))
        self.flag_sources["unreachable"].append((bad, t_conv + UNREACHABLE_STAGES))

    def _singular_test(self, node, ins):
        """``|x|, |y| < 2**-singular_log2`` on a vectoring CCM's registered operands: its angle
        is undefined."""
        small = Signal(name=f"sing_{node.name}")
        limit = 1 << max(0, node.xy_fmt.frac - self.plan.singular_log2)
        x, y = ins["x"], ins["y"]
        # the four compares registered, their AND a cycle later (into the flag's chain), so that
        # no compare chain runs on into a LUT and no AND into the chain's OR
        parts = [Signal(name=f"sing_{node.name}_{k}") for k in range(4)]
        self.m.d.sync += [p.eq(c) for p, c in zip(parts, (x < limit, x > -limit, y < limit, y > -limit))]
        self.m.d.sync += small.eq(parts[0] & parts[1] & parts[2] & parts[3])
        self.flag_sources["singular"].append((small, node.start + self.cs + 2))

    def switch(self, node, overflow):
        """A switch node: routing and negation of its converted operands
        (:data:`~robocordic.hdl.pipeline_plan.SWITCH_OPS`), the result registered."""
        ins = {p: self.operand(node, p, overflow) for p in node.operands}
        out = Signal(node.outputs["out"].shape, name=f"sw_{node.name}")
        # a shift of more than one stage: its barrel shift's parts registered (hdl.normalise)
        staged = 1 if switch_stages(node.op, self.plan.arch) > 1 else 0

        def register(value, tag):
            return _registered(self.m, value, staged, f"sw_{node.name}_{tag}")
        self.m.d.sync += out.eq(_switch_value(node, ins, register))
        self.values[(node.name, "out")] = out
        if node.flags_unreachable:
            # the square root's argument out of reach: one comparison, registered as the CCM
            # tests are, so that it adds no carry chain after the operand's conversion
            bad = Signal(name=f"unreach_{node.name}")
            code = data.View(shift_code_layout(node.operands["ref"].src_fmt), ins["ref"])
            with self.m.If(self.at_phase(node.start + self.cs)):
                self.m.d.sync += bad.eq(code.out_of_reach)
            self.flag_sources["unreachable"].append((bad, node.start + self.cs + UNREACHABLE_STAGES))

    def shared_pe_inputs(self):
        """Shared PEs (one CCM per thread): each CCM's operands a cycle before its own cycle
        through a select on the later CCMs' phase flags (a cycle early too) into the PE's input
        register (``pein_*``), so that the PE's first stage reads a register, not the select:
        the same values in the same cycles as the CCMs' registered operands."""
        m = self.m
        for pe_name, uses in self.pe_uses.items():
            pe = self.pes[pe_name]
            valid, _, payload = uses[0]
            for flag, pick, ins in uses[1:]:
                payload = {p: _select_copies(pick[p], ins[p], payload[p], pe.i.payload[p].shape())
                           for p in payload}
                valid = valid | flag
            regs = {p: Signal(pe.i.payload[p].shape(), name=f"pein_{pe_name}_{p}") for p in payload}
            m.d.sync += [regs[p].eq(payload[p]) for p in regs]
            m.d.comb += [pe.i.payload.x.eq(regs["x"]), pe.i.payload.y.eq(regs["y"]),
                         pe.i.payload.z.eq(regs["z"]), pe.i.valid.eq(valid)]

    def output_node(self):
        """The output node's operands (``theta1`` .. ``theta6`` and the configuration echo) as
        the result word (its flags are filled in by :meth:`flag_chains`)."""
        m, plan = self.m, self.plan
        out_node = plan.output_node
        result = Signal(plan.output_layout())
        overflow = []
        for name in plan.output_names:
            m.d.comb += result[name].eq(self.operand(out_node, name, overflow))
        for b in CONFIG_BITS:
            m.d.comb += result.config[b].eq(self.operand(out_node, b, overflow))
        # each conversion's overflow bit a source of its own: registered apart before the FIFO
        # (fifo_write), so that no OR of the outputs' compare chains ends in one register
        self.flag_sources["invalid"] += [(bit, out_node.start) for bit in overflow]
        return result

    # --- flags, valid and the output FIFO -------------------------------------------------------

    def flag_chains(self, result):
        """One 1-bit chain per flag from its earliest source to the output, each source ORed in
        at its own time (one chain of the pipeline's depth, not one line per PE)."""
        t_out = self.plan.output_node.start
        self.flag_parts = {}             # flag -> the bits ORed at the output (fifo_write)
        for flag, sources in self.flag_sources.items():
            acc, acc_t = Const(0, 1), None
            for k, t in enumerate(sorted({t for _, t in sources})):
                here = [bit for bit, tb in sources if tb == t]
                if acc_t is not None:
                    here = [self._delay_bit(acc, acc_t, t, f"{flag}{k}")] + here
                if t == t_out:
                    self.flag_parts[flag] = here
                acc = Signal(name=f"{flag}_at{t}")
                self.m.d.comb += acc.eq(_any(here))
                acc_t = t
            if acc_t is not None:
                acc = self._delay_bit(acc, acc_t, t_out, f"{flag}_out")
            self.flag_parts.setdefault(flag, [acc])
            self.m.d.comb += result[flag].eq(acc)

    def fifo_write(self, fifo, accept, result):
        """The valid of each slot (a 1-bit line from the input handshake to the output) and the
        FIFO write of the result, through a register with :attr:`PipelinePlan.fifo_write_stages`."""
        m, plan = self.m, self.plan
        t_out = plan.output_node.start
        slot_valid = self._delay_bit(accept, 0, t_out, "valid")
        # the write enable has a phase flag of its own, placed next to the FIFO's write enables
        w_en = self.at_phase(t_out, own="fifo_write") & slot_valid
        if plan.fifo_write_stages:
            # the write enable in a copy per column group of the FIFO (CreditFifo write_copies),
            # each next to its group
            w_data_q = Signal(plan.output_layout(), name="fifo_w_data")
            m.d.sync += w_data_q.eq(result)
            w_en = Cat(register_copies(m, self.platform, w_en, fifo.write_copies, name="fifo_w_en"))
            # each flag's last sources registered apart and ORed after the register (the
            # FIFO's data input), so that no OR of bits from across the device ends in it
            flags = {}
            for flag, parts in self.flag_parts.items():
                regs = [_registered(m, Value.cast(bit), 1, f"fifo_w_{flag}{k}") for k, bit in enumerate(parts)]
                flags[flag] = _any(regs)
            result = Signal(plan.output_layout(), name="fifo_w_word")
            m.d.comb += result.eq(w_data_q)
            m.d.comb += [result[flag].eq(bit) for flag, bit in flags.items()]
        m.d.comb += [fifo.w_data.eq(result), fifo.w_en.eq(w_en)]

    def _delay_bit(self, bit, t_from, t_to, name):
        """``bit`` (valid at cycle ``t_from`` of a slot) delayed to ``t_to``: a 1-bit line."""
        taps = tap_length(t_to - t_from, self.plan.period)
        if taps == 0:
            return bit
        line = TappedDelayLine(1, [taps], with_valid=False,
                               memory_threshold=self.plan.memory_threshold)
        self.m.submodules[f"flag_{name}"] = line
        self.m.d.comb += [line.i.eq(bit), line.en.eq(self.en & self.at_phase(t_from))]
        return line.o[0]


def _switch_value(node, ins, register):
    """The value of switch ``node`` on its operands ``ins`` (Amaranth values): the table of
    :data:`~robocordic.hdl.pipeline_plan.SWITCH_OPS`, as :func:`~robocordic.hdl.pipeline_plan.apply_switch` computes it
    in numpy (``register``: the shifts' registers between barrel shift and add,
    :func:`robocordic.hdl.normalise.normalise_hdl`)."""
    op = node.op
    if op[0] == "pass":
        return ins["in"]
    if op[0] == "neg":
        return -ins["in"]
    if op[0] == "neg_if":
        return Mux(ins["bit"] == op[1], -ins["in"], ins["in"])
    if op[0] == "neg_if_negative":
        return Mux(ins["sign"] < 0, -ins["in"], ins["in"])
    if op[0] == "select":
        return Mux(ins["bit"], ins["in1"], ins["in0"])
    if op[0] in ("normalise", "denormalise"):
        shift = normalise_hdl if op[0] == "normalise" else denormalise_hdl
        return shift(op, ins["in"], ins["ref"], node.outputs["out"], node.operands["ref"].src_fmt,
                     register=register)
    raise ValueError(f"switch node {node.name!r}: unknown operation {op!r}")


def _select_copies(picks, one, other, shape):
    """``pick ? one : other`` as a value of ``shape`` (both as wide), its bits in ``len(picks)``
    groups, each selected by its own of the equal copies ``picks`` of the select."""
    width = Shape.cast(shape).width
    a, b = Value.cast(one), Value.cast(other)
    if len(a) != width or len(b) != width:
        raise ValueError(f"shared PE operands of {len(a)} and {len(b)} bits for a {width}-bit input")
    edges = [width * c // len(picks) for c in range(len(picks) + 1)]
    return Cat(*(Mux(pick, a[lo:hi], b[lo:hi]) for pick, lo, hi in zip(picks, edges, edges[1:])
                 if hi > lo))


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


#: Bits of a two-stage angle conversion's wrapped result per copy of its registered range flags.
WRAP_GROUP = 8
#: The same for a three-stage conversion, whose every copy has its input register and compare
#: chains of its own (fewer, larger groups: each copy costs two chains).
WRAP_FLAG_GROUP = 16


def _wrap_flag_copies(m, platform, value, limits, copies, name):
    """The range flags of a three-stage angle conversion (:func:`_convert`) in ``copies``
    copies each, ``([above], [below])``, two cycles after ``value``: copy ``c`` registers
    ``value`` (``cvi_{name}_f{c}``), compares it in two chains of its own (above:
    ``v > limits[0] - 1``; below: ``v < limits[1]``) and registers their signs.  A chain and its
    flag registers sit next to the selects they drive; one compare's result routed to every
    copy was the conversion's slowest path."""
    above, below = [], []
    for c in range(copies):
        u, = register_copies(m, platform, value.as_signed(), 1, name=f"cvi_{name}_f{c}")
        u = u.as_signed()
        a = greater_than(m, platform, u, limits[0] - 1, name=f"cv1_{name}_above_ch{c}")
        b = less_than(m, platform, u, limits[1], name=f"cv1_{name}_below_ch{c}")
        above += register_copies(m, platform, a, 1, name=f"cv1_{name}_above_{c}")
        below += register_copies(m, platform, b, 1, name=f"cv1_{name}_below_{c}")
    return above, below


def _convert(m, value, src, dst, overflow_terms, name, wrap_angle=False, stages=1, last=None,
             key=None, platform=None, flag_input=None):
    """Hardware edge conversion, bit-exact with :func:`~robocordic.hdl.pipeline_plan.convert_code`, ending in
    a register.

    Returns the registered code in ``dst`` (valid ``stages`` cycles after ``value``) and
    appends its registered overflow bit to ``overflow_terms``; ``stages = 0``: the same logic
    without registers (code and overflow in ``value``'s cycle).  One carry-chain level: the
    rounding add, the two wrapped candidates (the rounded value -+ 2 pi, as one add each on the
    unrounded value: 2 pi 2^s is a multiple of 2^s) and the range tests (constant compares on the
    unrounded value) run in parallel; a select and the overflow test (the bits above ``dst``
    are not all sign copies: LUTs only) follow.  ``stages = 2``: the chains' results (the
    candidates and the range tests) are registered, the select and the overflow test take the
    second cycle; ``stages = 3``: a register of ``value`` before those two, and each copy of
    an angle's range flags computed from a register of ``value`` of its own by compare chains of
    its own (:func:`robocordic.hdl.ecp5.less_than` on the ``platform``), next to the selects it
    drives.  ``last`` (a dict, ``stages >= 1``): ``last[key]`` is set to the input of the code's
    last register (the code a cycle early).  ``flag_input``: ``value`` one cycle earlier, where
    the range flags' copies come from (``stages = 3``, internal).
    """
    if stages not in (0, 1, 2, 3):
        raise ValueError(f"conversion stages must be 0, 1, 2 or 3, not {stages!r}")
    if stages == 3:
        # a register for the route from the producer, then the two stages
        return _convert(m, _registered(m, value, 1, f"cvi_{name}"), src, dst, overflow_terms, name,
                        wrap_angle, stages=2, last=last, key=key, platform=platform,
                        flag_input=value)
    shift = dst.frac - src.frac
    if shift == 0 and src.width == dst.width and not wrap_angle:
        if last is not None:
            last[key] = _registered(m, value, stages - 1, f"cvo_{name}_0", dst.shape)
            return _registered(m, last[key], 1, f"cvo_{name}", dst.shape)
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
            # the same on v: above iff not v < limits[0], below iff v < limits[1]
            limits = (pi_q >> shift) + 1, -(pi_q >> shift)
    else:
        s = -shift
        half = 1 << (s - 1)

        def rescale(offset):
            return (v + (half + (offset << s))) >> s
        if wrap_angle:
            pi_q, _ = angle_constants(dst)
            # rounded > pi  <=>  v + half >= (pi + 1) 2^s ;  rounded < -pi  <=>  v + half < -pi 2^s
            limits = ((pi_q + 1) << s) - half, -(pi_q << s) - half
            above, below = v >= limits[0], v < limits[1]

    def stage1(val, shape, tag):
        """``val``, registered when the conversion has two stages."""
        return _registered(m, val, max(0, stages - 1), f"cv1_{name}_{tag}", shape)

    wide = Signal(wide_shape, name=f"cv_{name}")
    if wrap_angle:
        _, two_pi_q = angle_constants(dst)
        minus, plus = stage1(rescale(-two_pi_q), wide_shape, "minus"), stage1(rescale(two_pi_q), wide_shape, "plus")
        rounded = stage1(rescale(0), wide_shape, "round")
        if stages == 2:
            # the registered range flags in a copy per WRAP_GROUP bits, each driving its bits'
            # selects (a flag of the whole word routes to every bit of the PE's input)
            n = wide_shape.width
            if flag_input is None:
                group = WRAP_GROUP
                above, below = (register_copies(m, None, val, -(-n // group), name=f"cv1_{name}_{tag}")
                                for tag, val in (("above", above), ("below", below)))
            else:
                group = WRAP_FLAG_GROUP
                above, below = _wrap_flag_copies(m, platform, flag_input, limits, -(-n // group), name)
            for c, (a, b) in enumerate(zip(above, below)):
                bits = slice(c * group, min(n, (c + 1) * group))
                m.d.comb += wide[bits].eq(Mux(a, minus[bits], Mux(b, plus[bits], rounded[bits])))
        else:
            m.d.comb += wide.eq(Mux(stage1(above, 1, "above"), minus, Mux(stage1(below, 1, "below"), plus, rounded)))
    else:
        m.d.comb += wide.eq(stage1(rescale(0), wide_shape, "round"))
    top = wide[dst.width - 1:]
    if last is not None:
        last[key] = wide[:dst.width].as_signed()
    overflow = Signal(name=f"cvovf_{name}")
    fits = top.all() | ~top.any()
    if stages == 0 and shift < 0 and not wrap_angle:
        # (the output's conversion, no register): the rounded value fits iff the unrounded one
        # lies in [-2^(w-1) 2^s - half, 2^(w-1) 2^s - half): two compares beside the rounding
        # add instead of a test of its result's top bits after it
        lim = 1 << (dst.width - 1 + s)
        fits = (v >= -lim - half) & (v < lim - half)
    m.d["sync" if stages else "comb"] += [out.eq(wide[:dst.width]), overflow.eq(~fits)]
    overflow_terms.append(overflow)
    return out
