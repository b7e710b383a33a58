"""Inverse dynamics unit: a CORDIC PE computing cos/sin of the joint angles, feeding the SIMD array.

``q, qd, qdd`` in (one stream sample: ``P`` lanes x ``slots`` x 3 words in the array's format),
``tau`` out (the :class:`robocordic.hdl.simd.SimdArray` output stream).  The front end:

1. latches the sample; for each element (joint) ``e`` forms the DH angle
   ``theta_e = theta0_e + q_e`` (revolute; the constant ``theta0_e`` for prismatic joints), folded once
   into ``[-pi, pi]`` by adding or subtracting ``2 pi`` (valid for ``|theta0 + q| < 3 pi``), and the
   offset ``d_e = d0_e + q_e`` (prismatic; ``d0_e`` for revolute);
2. sends ``(x, y, z) = (1, 0, theta_e)`` into one pipelined :class:`robocordic.hdl.cordic.CordicPE` (circular
   rotation, gain compensated), one joint per cycle, and collects ``(cos theta_e, sin theta_e)``;
3. offers ``cos, sin, d, qd, qdd`` of every joint to the array as one input sample.

The CORDIC format is ``Q4.F`` with ``F`` the fraction bits of the array's cos/sin inputs, so its
outputs are array codes without conversion; the state codes are ``q`` in that angle format
(revolute) or in the format of ``d`` (prismatic), ``qd`` and ``qdd`` in the formats of their array
inputs (:func:`state_codes`; with one format for every register all of these are the array's).
While the array computes sample ``k`` the front end prepares sample ``k + 1``, so a torque set still
costs :attr:`SimdProgram.cycles` array cycles in steady state; the first one waits
``n + CORDIC latency + 2 + THETA_STAGES`` cycles more.  A CORDIC ``invalid`` flag is ORed into the
``overflow`` bit of that sample's output.  :func:`robocordic.sim.bitexact.simd_dynamics.front_end_model` is the bit-exact
model of steps 1-3.
"""

import math

import numpy as np

from amaranth.hdl import Array, Const, Module, Signal, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from .cordic import CordicPE
from .cordic_config import CordicConfig
from .fixed import FixedFormat
from .simd import SimdArray
from .simd_isa import Layout

__all__ = ["angle_constants", "cordic_config_for", "fold_half_turn", "element_places", "SimdDynamics", "state_codes", "trig_frac",
           "N_STATE", "DYN_INPUTS", "THETA_STAGES"]

N_STATE = 3   # q, qd, qdd per slot
THETA_STAGES = 2  # registers between the latched state and the CORDIC input (theta0 + q, fold)
DYN_INPUTS = 5  # cos, sin, d, qd, qdd per slot (the order of gen.newton_euler_program.DYN_INPUTS)


def fold_half_turn(m, raw, pi, *, name):
    """``raw`` folded once into ``[-pi, pi]`` (``pi`` its code), registered: ``raw -+ 2 pi`` where it
    lies beyond (range tests and both corrections side by side, one carry chain deep); valid for
    ``|raw| < 3 pi``."""
    folded = Signal(signed(len(raw)), name=name)
    with m.If(raw > pi):
        m.d.sync += folded.eq(raw - 2 * pi)
    with m.Elif(raw < -pi):
        m.d.sync += folded.eq(raw + 2 * pi)
    with m.Else():
        m.d.sync += folded.eq(raw)
    return folded


def trig_frac(program):
    """Fraction bits of the array's cos/sin inputs (one format for all of them, checked)."""
    fracs = {program.input_frac(DYN_INPUTS * t + k) for t in range(program.n_inputs // DYN_INPUTS)
             for k in (0, 1)}
    if len(fracs) != 1:
        raise ValueError(f"the CORDIC front end needs one format for every cos/sin input, not fractions {sorted(fracs)}")
    return fracs.pop()


def _state_fracs(program, robot, layout):
    """Fraction bits of q, qd, qdd of every element: q revolute in the CORDIC angle format, q
    prismatic in the format of d, qd and qdd in their array inputs' formats."""
    out = []
    for e, lk in enumerate(robot.links):
        _, t = layout.place(e)
        base = DYN_INPUTS * t
        fq = trig_frac(program) if lk.joint == "revolute" else program.input_frac(base + 2)
        out.append((fq, program.input_frac(base + 3), program.input_frac(base + 4)))
    return out


def cordic_config_for(program, **overrides):
    """The CORDIC PE configuration matching ``program``'s cos/sin format: ``Q4.F``, ``F + 2`` iterations."""
    F = trig_frac(program)
    kw = dict(width=F + 4, frac=F, iterations=min(F + 2, F + 8), function="circular", mode="rotation",
              compensation="multiply", architecture="unrolled")
    kw.update(overrides)
    return CordicConfig(**kw)


def element_places(program, robot):
    """The element layout of ``robot``'s joints on ``program``'s lanes and ``(lane, slot)`` of every joint."""
    if program.meta.get("external"):
        raise ValueError("the CORDIC front end does not carry external-load inputs; generate the program "
                         "with external=False or feed cos/sin from the host")
    layout = Layout(robot.n, program.lanes)
    return layout, [layout.place(e) for e in range(robot.n)]


def angle_constants(program, robot):
    """theta0 codes (CORDIC angle format, ``W + 2`` bits), d0 codes (format of d), pi (angle format)."""
    layout = element_places(program, robot)[0]
    W, F = program.fmt.width, trig_frac(program)
    angle = FixedFormat(min(62, W + 2), F)
    theta0 = [int(angle.to_int(lk.theta, name=f"link {e + 1} theta")) for e, lk in enumerate(robot.links)]
    d0 = [int(FixedFormat(W, program.input_frac(DYN_INPUTS * layout.place(e)[1] + 2)).to_int(
        lk.d, name=f"link {e + 1} d")) for e, lk in enumerate(robot.links)]
    pi = int(round(math.pi * (1 << F)))
    return theta0, d0, pi


def state_codes(program, robot, q, qd, qdd):
    """Joint states (N, n) each -> front-end input codes ``(N, lanes, 3 * slots)`` (q, qd, qdd per slot)."""
    layout, places = element_places(program, robot)
    fracs = _state_fracs(program, robot, layout)
    q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=np.float64)) for a in (q, qd, qdd))
    N = q.shape[0]
    codes = np.zeros((N, program.lanes, N_STATE * layout.slots), dtype=np.int64)
    for e, (j, t) in enumerate(places):
        for k, arr in enumerate((q, qd, qdd)):
            codes[:, j, N_STATE * t + k] = FixedFormat(program.fmt.width, fracs[e][k]).to_int(
                arr[:, e], name="joint state")
    return codes


class SimdDynamics(wiring.Component):
    """CORDIC front end + :class:`~robocordic.hdl.simd.SimdArray` running a torque program: joint states in,
    joint torques out.

    Parameters
    ----------
    program : hdl.simd_isa.SimdProgram
        A Newton-Euler torque program (``gen.program.dynamics_program``) without external-load
        inputs; its inputs per slot are ``cos theta, sin theta, d, qd, qdd``.
    robot : gen.robot.Robot
        The robot the program was generated for (DH constants ``theta0``, ``d0`` and joint types).
    cordic_config : hdl.cordic_config.CordicConfig, optional
        The CORDIC PE; default :func:`cordic_config_for` (``Q4.F`` with ``F`` the fraction bits of
        the array's cos/sin inputs, which it must match).

    Members
    -------
    i : In(stream.Signature(ArrayLayout(ArrayLayout(signed(W), 3 * slots), P)))
        One joint state per sample: ``i.payload[lane][3 * slot + k]`` is ``q`` (``k = 0``), ``qd``
        (1) or ``qdd`` (2) of the joint at ``(lane, slot)`` (:class:`robocordic.hdl.simd_isa.Layout`).  ``q``
        in rad in the angle format ``Q(W - F).F`` of the cos/sin inputs (revolute) or in m in the
        format of ``d`` (prismatic); ``qd`` in rad/s (m/s), ``qdd`` in rad/s^2 (m/s^2), each in the
        format of its array input (:func:`state_codes` encodes; with uniform formats all are
        ``program.fmt``).  Unused words are ignored.
    o : Out(stream.Signature(StructLayout({"values": ArrayLayout(ArrayLayout(signed(W), n_outputs), P), "overflow": 1})))
        The array's output: ``values[lane][slot]`` is the torque tau of the joint at ``(lane, slot)``
        in N m (force in N for a prismatic joint), fraction bits ``program.output_frac(slot)``;
        ``overflow`` is the array's overflow of that sample ORed with the CORDIC's ``invalid``.
    overflow : Out(1)
        Sticky (until reset): some delivered sample had its ``overflow`` bit set.
    """

    def __init__(self, program, robot, cordic_config=None):
        self.program = program
        self.robot = robot
        self.cordic_config = cordic_config or cordic_config_for(program)
        if self.cordic_config.frac != trig_frac(program):
            raise ValueError(f"cordic_config.frac must equal the fraction bits {trig_frac(program)} of the "
                             f"array's cos/sin inputs")
        self.array = SimdArray(program)
        self.layout, self.places = element_places(program, robot)
        W = program.fmt.width
        self.in_layout = data.ArrayLayout(data.ArrayLayout(signed(W), N_STATE * self.layout.slots), program.lanes)
        super().__init__({
            "i": In(stream.Signature(self.in_layout)),
            "o": Out(stream.Signature(self.array.out_layout)),
            "overflow": Out(1),
        })

    @property
    def cycles(self):
        return self.program.cycles

    def waveform_traces(self):
        t = self.array.waveform_traces()
        t["frontend"] = [self.i.valid, self.i.ready]
        return t

    def elaborate(self, platform):
        m = Module()
        m.submodules.array = self.array
        m.submodules.cordic = cpe = CordicPE(self.cordic_config)
        theta0, d0, pi = angle_constants(self.program, self.robot)
        fe = _FrontEndState(self.in_layout, self.program.fmt.width, self.robot.n)
        thetas = self._angles(m, fe, theta0, pi)
        self._cordic(m, fe, cpe, thetas)
        self._offer(m, fe, d0)
        self._accept(m, fe)
        self._deliver(m, fe)
        return m

    def _angles(self, m, fe, theta0, pi):
        """Angles of every element, folded to [-pi, pi], in the CORDIC's width: theta0 + q registered,
        then the fold (range tests and both corrections side by side, one carry chain deep)
        registered; the CORDIC is fed from registers ``THETA_STAGES`` cycles after the state is latched."""
        W, CW = self.program.fmt.width, self.cordic_config.width
        thetas = []
        for e, (j, t) in enumerate(self.places):
            q = fe.buf[j][N_STATE * t]
            raw = Signal(signed(W + 2), name=f"theta_raw{e}")
            if self.robot.links[e].joint == "revolute":
                m.d.sync += raw.eq(q + theta0[e])
            else:
                m.d.comb += raw.eq(theta0[e])
            folded = fold_half_turn(m, raw, pi, name=f"theta{e}")
            thetas.append(folded[:CW].as_signed())
        with m.If(fe.settle < THETA_STAGES):
            m.d.sync += fe.settle.eq(fe.settle + 1)
        return thetas

    def _cordic(self, m, fe, cpe, thetas):
        """One joint per cycle into the CORDIC once the angles have settled; (cos, sin) collected in
        joint order, ``invalid`` remembered for the sample."""
        n = self.robot.n
        theta_sel = Array(thetas)
        m.d.comb += [cpe.i.payload.x.eq(1 << trig_frac(self.program)), cpe.i.payload.y.eq(0),
                     cpe.i.payload.z.eq(theta_sel[fe.issued]),
                     cpe.i.valid.eq(fe.have & (fe.settle == THETA_STAGES) & (fe.issued < n)),
                     cpe.o.ready.eq(1)]
        with m.If(cpe.i.valid & cpe.i.ready):
            m.d.sync += fe.issued.eq(fe.issued + 1)
        with m.If(cpe.o.valid):
            for e in range(n):
                with m.If(fe.collected == e):
                    m.d.sync += [fe.cos[e].eq(cpe.o.payload.x), fe.sin[e].eq(cpe.o.payload.y)]
            m.d.sync += fe.collected.eq(fe.collected + 1)
            with m.If(cpe.o.payload.invalid):
                m.d.sync += fe.invalid.eq(1)

    def _offer(self, m, fe, d0):
        """The assembled sample (cos, sin, d, qd, qdd of every joint) offered to the array once every
        joint's cos/sin has arrived."""
        arr, W = self.array, self.program.fmt.width
        ready_all = Signal()
        m.d.comb += ready_all.eq(fe.have & (fe.collected == self.robot.n))
        m.d.comb += arr.i.valid.eq(ready_all)
        for e, (j, t) in enumerate(self.places):
            base = DYN_INPUTS * t
            q, qd, qdd = (fe.buf[j][N_STATE * t + k] for k in range(3))
            d = (q + d0[e]) if self.robot.links[e].joint == "prismatic" else Const(d0[e], signed(W))
            m.d.comb += [arr.i.payload[j][base + 0].eq(fe.cos[e]), arr.i.payload[j][base + 1].eq(fe.sin[e]),
                         arr.i.payload[j][base + 2].eq(d), arr.i.payload[j][base + 3].eq(qd),
                         arr.i.payload[j][base + 4].eq(qdd)]
        with m.If(arr.i.valid & arr.i.ready):
            m.d.sync += [fe.have.eq(0), fe.inflight_invalid.eq(fe.invalid)]

    def _accept(self, m, fe):
        """A new state is latched when the previous one has been handed to the array."""
        m.d.comb += self.i.ready.eq(~fe.have)
        with m.If(self.i.valid & self.i.ready):
            m.d.sync += [fe.buf.eq(self.i.payload), fe.have.eq(1), fe.issued.eq(0), fe.collected.eq(0),
                         fe.invalid.eq(0), fe.settle.eq(0)]

    def _deliver(self, m, fe):
        """The array's output stream, its overflow bit ORed with the sample's CORDIC ``invalid``."""
        arr = self.array
        m.d.comb += [self.o.valid.eq(arr.o.valid), self.o.payload.values.eq(arr.o.payload.values),
                     self.o.payload.overflow.eq(arr.o.payload.overflow | fe.inflight_invalid),
                     arr.o.ready.eq(self.o.ready)]
        with m.If(self.o.valid & self.o.ready & self.o.payload.overflow):
            m.d.sync += self.overflow.eq(1)


class _FrontEndState:
    """The front end's registers: the latched state, the collected cos/sin, and the counters."""

    def __init__(self, in_layout, width, n):
        self.buf = Signal(in_layout, name="state_buf")
        self.cos = [Signal(signed(width), name=f"cos{e}") for e in range(n)]
        self.sin = [Signal(signed(width), name=f"sin{e}") for e in range(n)]
        self.invalid = Signal(name="cordic_invalid")
        self.inflight_invalid = Signal(name="inflight_invalid")
        self.have = Signal(name="have_sample")        # buffer holds a sample being converted / offered
        self.issued = Signal(range(n + 1), name="issued")
        self.collected = Signal(range(n + 1), name="collected")
        self.settle = Signal(range(THETA_STAGES + 1), name="theta_settle")   # cycles since the state was latched
