"""Inverse dynamics on the dataflow pipeline: joint states in, torques out.

A CORDIC front end in front of a :class:`robocordic.hdl.dataflow.DataflowCore` running a link-NE
plan (``gen.ne_dataflow.dataflow_plan``), in three stages that overlap from sample to sample:

1. **Angles.** A joint state is latched; for every revolute joint whose cos/sin the core reads
   (:attr:`DataflowDynamics.trig_joints`; in base coordinates not joint 1, whose rotation about the
   base z axis leaves the torques unchanged) ``theta = theta0 + q`` is formed
   and folded once into ``[-pi, pi]`` (two registered steps; valid for ``|theta0 + q| < 3 pi``); the
   other words (``qd``, ``qdd``, prismatic ``q``) go into a side FIFO.
2. **CORDIC.** One of these joints per cycle into one unrolled :class:`robocordic.hdl.cordic.CordicPE`
   (circular rotation of ``(1 / K, 0)``: the gain ``K`` of the micro-rotations is in the start
   vector): ``(cos theta, sin theta)`` come out in the plan's cos/sin format.  The state register
   is free again after its last angle has entered.
3. **Assembly.** The cosines and sines of a sample and its side words are offered to the core, which
   takes a sample in the last slot of its interval; a CORDIC ``invalid`` of the sample is carried
   beside the core (a one-bit FIFO) and ORed into its ``overflow``.

:func:`robocordic.sim.bitexact.dataflow.front_end` is the integer model of stages 1-2.
"""

import math

from amaranth.hdl import Array, Cat, Module, Mux, Signal, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.wiring import In, Out

from .cordic import CordicPE
from .cordic_config import CordicConfig
from .dataflow import DataflowCore, check_dsp_sites, core_latency, output_layout
from .fixed import FixedFormat
from .simd_dynamics import fold_half_turn

__all__ = ["DataflowDynamics", "trig_frac", "trig_joints", "state_fracs", "angle_codes", "front_end_config", "front_end_start",
           "ANGLE_STAGES"]

#: Registers between the latched state and the CORDIC input (``theta0 + q``, the fold).
ANGLE_STAGES = 2
#: Micro-rotations between two registers of the front end's CORDIC: three short carry chains
#: (at most ``W + 4`` bits) per cycle are about as long as the core's multiplexer and carry chain
#: of an addition, and cut the front end's share of the latency to a third.
FRONT_END_STAGES_PER_REGISTER = 3


def _trig_names(plan):
    return [nm for nm in plan.input_names if nm.startswith(("cos", "sin"))]


def trig_frac(plan):
    """Fraction bits of the plan's cos/sin inputs (one format for all of them, checked)."""
    fracs = {plan.input_fracs[plan.input_names.index(nm)] for nm in _trig_names(plan)}
    if len(fracs) != 1:
        raise ValueError(f"the CORDIC front end needs one format for every cos/sin input, not fractions {sorted(fracs)}")
    return fracs.pop()


def state_fracs(plan, robot):
    """``{name: fraction bits}`` of the state words ``q<j>, qd<j>, qdd<j>``: revolute ``q`` in the
    cos/sin fraction (the CORDIC's angle format), the others in their plan inputs' formats."""
    frac = dict(zip(plan.input_names, plan.input_fracs))
    out = {}
    for i, lk in enumerate(robot.links):
        j = i + 1
        out[f"q{j}"] = trig_frac(plan) if lk.joint == "revolute" else frac[f"q{j}"]
        out[f"qd{j}"], out[f"qdd{j}"] = frac[f"qd{j}"], frac[f"qdd{j}"]
    return out


def angle_codes(plan, robot):
    """``(theta0 codes of the revolute joints, pi)`` in the angle format (``W + 2`` bits)."""
    F = trig_frac(plan)
    angle = FixedFormat(plan.width + 2, F)
    theta0 = [int(angle.to_int(lk.theta, name=f"link {i + 1} theta"))
              for i, lk in enumerate(robot.links) if lk.joint == "revolute"]
    return theta0, int(round(math.pi * (1 << F)))


def front_end_config(plan):
    """The CORDIC PE matching the plan's cos/sin format ``Q4.F``: unrolled, the fewest iterations
    its error bound allows (:class:`CordicConfig`'s default: about ``F / 2 + 4``, the residual angle
    rotated away by the first-order correction), :data:`FRONT_END_STAGES_PER_REGISTER`
    micro-rotations per register, no gain compensation (the start vector is prescaled:
    :func:`front_end_start`)."""
    F = trig_frac(plan)
    return CordicConfig(width=F + 4, frac=F, function="circular", mode="rotation",
                        compensation="none", architecture="unrolled",
                        stages_per_register=FRONT_END_STAGES_PER_REGISTER)


def trig_joints(plan, robot):
    """Indices of the revolute joints whose angles go through the CORDIC: those whose cos or sin
    the plan reads (in base coordinates not joint 1, whose rotation about the base z axis leaves
    the torques unchanged), else the first revolute joint (a robot whose torques read no angle)."""
    read = plan.read_inputs
    revolute = [i for i, lk in enumerate(robot.links) if lk.joint == "revolute"]
    used = [e for e in revolute if {f"cos{e + 1}", f"sin{e + 1}"} & read]
    return used or revolute[:1]


def front_end_start(plan):
    """The x code of the front end's start vector ``(1 / K, 0)``: rotated by theta it leaves as
    ``(cos theta, sin theta)``, so the gain ``K`` needs no multiplier after the rotation."""
    return int(round((1 << trig_frac(plan)) / front_end_config(plan).gain()))


class DataflowDynamics(wiring.Component):
    """CORDIC front end + :class:`~robocordic.hdl.dataflow.DataflowCore`: joint states in, torques out.

    Parameters
    ----------
    plan : hdl.dataflow_plan.DataflowPlan
        A link-NE plan (``gen.ne_dataflow.dataflow_plan``) with inputs ``cos<j>, sin<j>`` (revolute),
        ``q<j>`` (prismatic), ``qd<j>, qdd<j>``; at least one revolute joint.
    robot : gen.robot.Robot
        The robot the plan was made for (``theta0`` of the revolute joints).
    dsp_sites : dict or None
        The core's multipliers' DSP sites (:class:`~robocordic.hdl.dataflow.DataflowCore`), or None.

    Members
    -------
    i : In(stream.Signature(data.StructLayout({"q1": signed(W), "qd1": signed(W), "qdd1": signed(W), ...})))
        One joint state: ``q<j>`` in rad (revolute; fraction bits :func:`trig_frac`) or m (prismatic),
        ``qd<j>`` in rad/s or m/s, ``qdd<j>`` in rad/s^2 or m/s^2, fraction bits :func:`state_fracs`.
    o : Out(stream.Signature(data.StructLayout({"tau1": signed(W), ..., "overflow": 1})))
        The torques in input order (N m, or N for a prismatic joint; fraction bits
        ``plan.output_fracs``); ``overflow`` is the core's ORed with the CORDIC's ``invalid``.
    """

    def __init__(self, plan, robot, dsp_sites=None):
        self.plan, self.robot, self.dsp_sites = plan, robot, dsp_sites
        try:
            check_dsp_sites(plan, dsp_sites)
        except ValueError:
            self._MustUse__silence = True          # refused: never to be elaborated
            raise
        self.revolute = [i for i, lk in enumerate(robot.links) if lk.joint == "revolute"]
        if not self.revolute:
            self._MustUse__silence = True          # refused: never to be elaborated
            raise ValueError("the CORDIC front end needs at least one revolute joint")
        want = []
        for i, lk in enumerate(robot.links):
            want += [f"cos{i + 1}", f"sin{i + 1}"] if lk.joint == "revolute" else [f"q{i + 1}"]
            want += [f"qd{i + 1}", f"qdd{i + 1}"]
        if tuple(want) != tuple(plan.input_names):
            self._MustUse__silence = True
            raise ValueError(f"plan inputs {plan.input_names} are not the link-NE inputs of {robot.name} "
                             f"({tuple(want)})")
        self.trig_joints = trig_joints(plan, robot)
        self.config = front_end_config(plan)
        W = plan.width
        self.state_layout = data.StructLayout({f"{k}{i + 1}": signed(W) for i in range(robot.n)
                                               for k in ("q", "qd", "qdd")})
        self._side = [nm for nm in plan.input_names if not nm.startswith(("cos", "sin"))]
        super().__init__({"i": In(stream.Signature(self.state_layout)),
                          "o": Out(stream.Signature(output_layout(plan)))})

    @property
    def front_latency(self):
        """Cycles from a state's handshake to its offer to the core: the latch, the angles, one
        cycle per joint of :attr:`trig_joints` into the CORDIC, the CORDIC, the collection."""
        return 1 + ANGLE_STAGES + len(self.trig_joints) + self.config.latency

    @property
    def accept_slot(self):
        """The slot of the core's interval in which a state is accepted (see ``elaborate``)."""
        return (self.plan.ii - 1 - self.front_latency) % self.plan.ii

    @property
    def initiation_interval(self):
        """Cycles between accepted states at full rate: the core's interval, times the intervals the
        front end's own ``1 + ANGLE_STAGES + len(trig_joints)`` cycles per state span."""
        return self.plan.ii * -(-(1 + ANGLE_STAGES + len(self.trig_joints)) // self.plan.ii)

    @property
    def latency(self):
        """Cycles from a state's handshake to its torques' ``o.valid`` while the consumer keeps up."""
        return self.front_latency + core_latency(self.plan)

    def elaborate(self, platform):
        m = Module()
        m.submodules.core = core = DataflowCore(self.plan, self.dsp_sites)
        m.submodules.cordic = cpe = CordicPE(self.config)
        side_bits = self.plan.width * len(self._side)
        m.submodules.side = side = SyncFIFOBuffered(width=max(1, side_bits), depth=8)
        m.submodules.tags = tags = SyncFIFOBuffered(width=1, depth=core.credits + 2)
        issue_done = self._angles(m, cpe, side)
        self._assemble(m, cpe, side, core, tags, issue_done)
        m.d.comb += [self.o.valid.eq(core.o.valid), core.o.ready.eq(self.o.ready),
                     self.o.payload.eq(core.o.payload),
                     self.o.payload.overflow.eq(core.o.payload.overflow | tags.r_data[0]),
                     tags.r_en.eq(self.o.valid & self.o.ready)]
        return m

    def _angles(self, m, cpe, side):
        """Stages 1-2: latch, form and fold the angles, issue them to the CORDIC one per cycle."""
        W, CW, n_rev = self.plan.width, self.config.width, len(self.trig_joints)
        theta0, pi = angle_codes(self.plan, self.robot)
        buf = Signal(self.state_layout, name="state")
        have = Signal(name="have_state")
        settle = Signal(range(ANGLE_STAGES + 1), name="angle_settle")
        issued = Signal(range(n_rev + 1), name="issued")
        # a state is taken in the one slot of the core's interval from which its cos/sin reach the
        # core exactly when the core takes a sample (a copy of the core's slot counter, in lockstep
        # from reset): no waiting for the slot, a fixed latency, and a faster source cannot queue
        II = self.plan.ii
        slot = Signal(range(max(II, 2)), name="core_slot")
        m.d.sync += slot.eq(Mux(slot == II - 1, 0, slot + 1))
        m.d.comb += self.i.ready.eq(~have & side.w_rdy & (slot == self.accept_slot))
        accept = self.i.valid & self.i.ready
        m.d.comb += [side.w_en.eq(accept),
                     side.w_data.eq(_cat_words([self.i.payload[nm] for nm in self._side]))]
        with m.If(accept):
            m.d.sync += [buf.eq(self.i.payload), have.eq(1), settle.eq(0), issued.eq(0)]
        with m.If(~accept & (settle < ANGLE_STAGES)):
            m.d.sync += settle.eq(settle + 1)
        thetas = []
        for e in self.trig_joints:
            raw = Signal(signed(W + 2), name=f"theta_raw{e + 1}")
            m.d.sync += raw.eq(buf[f"q{e + 1}"] + theta0[self.revolute.index(e)])
            folded = fold_half_turn(m, raw, pi, name=f"theta{e + 1}")
            thetas.append(folded[:CW].as_signed())
        m.d.comb += [cpe.i.payload.x.eq(front_end_start(self.plan)), cpe.i.payload.y.eq(0),
                     cpe.i.payload.z.eq(Array(thetas)[issued]),
                     cpe.i.valid.eq(have & (settle == ANGLE_STAGES) & (issued < n_rev))]
        last = Signal(name="last_angle")
        m.d.comb += last.eq(cpe.i.valid & cpe.i.ready & (issued == n_rev - 1))
        with m.If(cpe.i.valid & cpe.i.ready):
            m.d.sync += issued.eq(issued + 1)
        with m.If(last):
            m.d.sync += have.eq(0)
        return last

    def _assemble(self, m, cpe, side, core, tags, issue_done):
        """Stage 3: collect a sample's cos/sin, offer it with its side words to the core."""
        W, n_rev = self.plan.width, len(self.trig_joints)
        cos = [Signal(signed(W), name=f"cos{e + 1}") for e in self.trig_joints]
        sin = [Signal(signed(W), name=f"sin{e + 1}") for e in self.trig_joints]
        got = Signal(range(n_rev + 1), name="collected")
        invalid = Signal(name="cordic_invalid")
        full = got == n_rev
        m.d.comb += cpe.o.ready.eq(~full)
        take = Signal(name="take_sample")
        m.d.comb += [core.i.valid.eq(full & side.r_rdy & tags.w_rdy), take.eq(core.i.valid & core.i.ready)]
        with m.If(cpe.o.valid & cpe.o.ready):
            for r in range(n_rev):
                with m.If(got == r):
                    m.d.sync += [cos[r].eq(cpe.o.payload.x), sin[r].eq(cpe.o.payload.y)]
            m.d.sync += got.eq(got + 1)
            with m.If(cpe.o.payload.invalid):
                m.d.sync += invalid.eq(1)
        with m.If(take):
            m.d.sync += [got.eq(0), invalid.eq(0)]
        words = dict(zip(self._side, _split_words(side.r_data, W, len(self._side))))
        for r, e in enumerate(self.trig_joints):
            words[f"cos{e + 1}"], words[f"sin{e + 1}"] = cos[r], sin[r]
        m.d.comb += [core.i.payload[nm].eq(words[nm]) for nm in self.plan.input_names if nm in words]
        m.d.comb += [side.r_en.eq(take), tags.w_en.eq(take), tags.w_data.eq(invalid)]


def _cat_words(words):
    return Cat(*[w.as_value() if hasattr(w, "as_value") else w for w in words])


def _split_words(bits, width, n):
    return [bits[k * width:(k + 1) * width].as_signed() for k in range(n)]
