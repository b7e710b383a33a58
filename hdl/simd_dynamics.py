"""Inverse dynamics unit: a CORDIC PE computing cos/sin of the joint angles, feeding the SIMD array.

``q, qd, qdd`` in (one stream sample: ``P`` lanes x ``slots`` x 3 words in the array's format),
``tau`` out (the :class:`hdl.simd.SimdArray` output stream).  The front end:

1. latches the sample; for each element (joint) ``e`` forms the DH angle
   ``theta_e = theta0_e + q_e`` (revolute; the constant ``theta0_e`` for prismatic joints), folded once
   into ``[-pi, pi]`` by adding or subtracting ``2 pi`` (valid for ``|theta0 + q| < 3 pi``), and the
   offset ``d_e = d0_e + q_e`` (prismatic; ``d0_e`` for revolute);
2. sends ``(x, y, z) = (1, 0, theta_e)`` into one pipelined :class:`hdl.cordic.CordicPE` (circular
   rotation, gain compensated), one joint per cycle, and collects ``(cos theta_e, sin theta_e)``;
3. offers ``cos, sin, d, qd, qdd`` of every joint to the array as one input sample.

The CORDIC format is ``Q4.F`` with ``F`` the fraction bits of the array's cos/sin inputs, so its
outputs are array codes without conversion; the state codes are ``q`` in that angle format
(revolute) or in the format of ``d`` (prismatic), ``qd`` and ``qdd`` in the formats of their array
inputs (:func:`state_codes`; with one format for every register all of these are the array's).  While the array computes sample ``k`` the front end prepares sample ``k + 1``,
so a torque set still costs :attr:`SimdProgram.cycles` array cycles in steady state; the first one
waits ``n + CORDIC latency + 2 + THETA_STAGES`` cycles more.  A CORDIC ``invalid`` flag is ORed into the ``overflow``
bit of that sample's output.  :func:`front_end_model` is the bit-exact model of steps 1-3.
"""

import math

import numpy as np

from amaranth.hdl import Array, Const, Module, Signal, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from .cordic import CordicPE
from .cordic_config import CordicConfig
from .simd import SimdArray

__all__ = ["cordic_config_for", "front_end_model", "SimdDynamics", "state_codes", "simulate_dynamics"]

N_STATE = 3   # q, qd, qdd per slot
THETA_STAGES = 2  # registers between the latched state and the CORDIC input (theta0 + q, fold)
DYN_INPUTS = 5  # cos, sin, d, qd, qdd per slot (gen.program.DYN_INPUTS)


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


def _elements(program, robot):
    from robocordic.gen.program import Layout
    if program.meta.get("external"):
        raise ValueError("the CORDIC front end does not carry external-load inputs; generate the program "
                         "with external=False or feed cos/sin from the host")
    layout = Layout(robot.n, program.lanes)
    return layout, [layout.place(e) for e in range(robot.n)]


def _angle_constants(program, robot):
    """theta0 codes (CORDIC angle format, ``W + 2`` bits), d0 codes (format of d), pi (angle format)."""
    from robocordic.hdl.fixed import FixedFormat
    layout = _elements(program, robot)[0]
    W, F = program.fmt.width, trig_frac(program)
    angle = FixedFormat(min(62, W + 2), F)
    theta0 = [int(angle.to_int(lk.theta, name=f"link {e + 1} theta")) for e, lk in enumerate(robot.links)]
    d0 = [int(FixedFormat(W, program.input_frac(DYN_INPUTS * layout.place(e)[1] + 2)).to_int(
        lk.d, name=f"link {e + 1} d")) for e, lk in enumerate(robot.links)]
    pi = int(round(math.pi * (1 << F)))
    return theta0, d0, pi


def state_codes(program, robot, q, qd, qdd):
    """Joint states (N, n) each -> front-end input codes ``(N, lanes, 3 * slots)`` (q, qd, qdd per slot)."""
    from robocordic.hdl.fixed import FixedFormat
    layout, places = _elements(program, robot)
    fracs = _state_fracs(program, robot, layout)
    q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=np.float64)) for a in (q, qd, qdd))
    N = q.shape[0]
    codes = np.zeros((N, program.lanes, N_STATE * layout.slots), dtype=np.int64)
    for e, (j, t) in enumerate(places):
        for k, arr in enumerate((q, qd, qdd)):
            codes[:, j, N_STATE * t + k] = FixedFormat(program.fmt.width, fracs[e][k]).to_int(
                arr[:, e], name="joint state")
    return codes


def front_end_model(program, robot, config, codes):
    """Bit-exact model of the front end: state codes -> (array input codes, cordic invalid (N,))."""
    from robocordic.sim.bitexact.cordic import cordic_model
    layout, places = _elements(program, robot)
    theta0, d0, pi = _angle_constants(program, robot)
    codes = np.asarray(codes, dtype=np.int64)
    N = codes.shape[0]
    out = np.zeros((N, program.lanes, DYN_INPUTS * layout.slots), dtype=np.int64)
    invalid = np.zeros(N, dtype=bool)
    one = 1 << trig_frac(program)
    for e, (j, t) in enumerate(places):
        q, qd, qdd = (codes[:, j, N_STATE * t + k] for k in range(3))
        rev = robot.links[e].joint == "revolute"
        theta = theta0[e] + q if rev else np.full(N, theta0[e], dtype=np.int64)
        theta = np.where(theta > pi, theta - 2 * pi, np.where(theta < -pi, theta + 2 * pi, theta))
        x, y, _z, inv = cordic_model(config, np.full(N, one, dtype=np.int64), np.zeros(N, dtype=np.int64), theta)
        invalid |= np.asarray(inv, dtype=bool)
        base = DYN_INPUTS * t
        out[:, j, base + 0] = x
        out[:, j, base + 1] = y
        out[:, j, base + 2] = (d0[e] + q) if not rev else d0[e]
        out[:, j, base + 3] = qd
        out[:, j, base + 4] = qdd
    fmt = program.fmt
    if ((out < fmt.min_int) | (out > fmt.max_int)).any():
        raise ValueError(f"joint offsets d0 + q do not fit {fmt.width} bits")
    return out, invalid


class SimdDynamics(wiring.Component):
    """CORDIC front end + :class:`~hdl.simd.SimdArray` running a torque program.

    Ports
    -----
    i : In(stream.Signature(ArrayLayout(ArrayLayout(signed(W), 3 * slots), P)))
        ``q, qd, qdd`` of the joint in each lane / slot (array format).
    o : Out(stream) — the array's output (torques), ``overflow`` ORed with the CORDIC's ``invalid``.
    overflow : Out(1) — sticky.
    """

    def __init__(self, program, robot, cordic_config=None):
        self.program = program
        self.robot = robot
        self.cordic_config = cordic_config or cordic_config_for(program)
        if self.cordic_config.frac != trig_frac(program):
            raise ValueError(f"cordic_config.frac must equal the fraction bits {trig_frac(program)} of the "
                             f"array's cos/sin inputs")
        self.array = SimdArray(program)
        self.layout, self.places = _elements(program, robot)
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
        prog, robot = self.program, self.robot
        W, Fa = prog.fmt.width, trig_frac(prog)
        cfg = self.cordic_config
        CW = cfg.width
        n = robot.n
        m.submodules.array = arr = self.array
        m.submodules.cordic = cpe = CordicPE(cfg)
        theta0, d0, pi = _angle_constants(prog, robot)

        buf = Signal(self.in_layout, name="state_buf")
        cos_b = [Signal(signed(W), name=f"cos{e}") for e in range(n)]
        sin_b = [Signal(signed(W), name=f"sin{e}") for e in range(n)]
        inv_b = Signal(name="cordic_invalid")
        inflight_inv = Signal(name="inflight_invalid")
        have = Signal(name="have_sample")        # buffer holds a sample being converted / offered
        issued = Signal(range(n + 1), name="issued")
        collected = Signal(range(n + 1), name="collected")

        # Angles of every element, folded to [-pi, pi], in the CORDIC's width: theta0 + q registered,
        # then the fold (range tests and both corrections side by side, one carry chain deep)
        # registered; the CORDIC is fed from registers ``THETA_STAGES`` cycles after the state is latched.
        thetas = []
        for e, (j, t) in enumerate(self.places):
            q = buf[j][N_STATE * t]
            raw = Signal(signed(W + 2), name=f"theta_raw{e}")
            if robot.links[e].joint == "revolute":
                m.d.sync += raw.eq(q + theta0[e])
            else:
                m.d.comb += raw.eq(theta0[e])
            folded = Signal(signed(W + 2), name=f"theta{e}")
            with m.If(raw > pi):
                m.d.sync += folded.eq(raw - 2 * pi)
            with m.Elif(raw < -pi):
                m.d.sync += folded.eq(raw + 2 * pi)
            with m.Else():
                m.d.sync += folded.eq(raw)
            thetas.append(folded[:CW].as_signed())
        theta_sel = Array(thetas)
        settle = Signal(range(THETA_STAGES + 1), name="theta_settle")   # cycles since the state was latched
        with m.If(settle < THETA_STAGES):
            m.d.sync += settle.eq(settle + 1)

        m.d.comb += [cpe.i.payload.x.eq(1 << Fa), cpe.i.payload.y.eq(0),
                     cpe.i.payload.z.eq(theta_sel[issued]),
                     cpe.i.valid.eq(have & (settle == THETA_STAGES) & (issued < n)),
                     cpe.o.ready.eq(1)]
        with m.If(cpe.i.valid & cpe.i.ready):
            m.d.sync += issued.eq(issued + 1)
        with m.If(cpe.o.valid):
            for e in range(n):
                with m.If(collected == e):
                    m.d.sync += [cos_b[e].eq(cpe.o.payload.x), sin_b[e].eq(cpe.o.payload.y)]
            m.d.sync += collected.eq(collected + 1)
            with m.If(cpe.o.payload.invalid):
                m.d.sync += inv_b.eq(1)

        # Offer the assembled sample to the array.
        ready_all = Signal()
        m.d.comb += ready_all.eq(have & (collected == n))
        m.d.comb += arr.i.valid.eq(ready_all)
        for e, (j, t) in enumerate(self.places):
            base = DYN_INPUTS * t
            q, qd, qdd = (buf[j][N_STATE * t + k] for k in range(3))
            d = (q + d0[e]) if robot.links[e].joint == "prismatic" else Const(d0[e], signed(W))
            m.d.comb += [arr.i.payload[j][base + 0].eq(cos_b[e]), arr.i.payload[j][base + 1].eq(sin_b[e]),
                         arr.i.payload[j][base + 2].eq(d), arr.i.payload[j][base + 3].eq(qd),
                         arr.i.payload[j][base + 4].eq(qdd)]
        with m.If(arr.i.valid & arr.i.ready):
            m.d.sync += [have.eq(0), inflight_inv.eq(inv_b)]

        m.d.comb += self.i.ready.eq(~have)
        with m.If(self.i.valid & self.i.ready):
            m.d.sync += [buf.eq(self.i.payload), have.eq(1), issued.eq(0), collected.eq(0), inv_b.eq(0),
                         settle.eq(0)]

        m.d.comb += [self.o.valid.eq(arr.o.valid), self.o.payload.values.eq(arr.o.payload.values),
                     self.o.payload.overflow.eq(arr.o.payload.overflow | inflight_inv),
                     arr.o.ready.eq(self.o.ready)]
        with m.If(self.o.valid & self.o.ready & self.o.payload.overflow):
            m.d.sync += self.overflow.eq(1)
        return m


def simulate_dynamics(program, robot, codes, cordic_config=None, **kw):
    """RTL of :class:`SimdDynamics` on state codes (N, lanes, 3 * slots) -> (outputs, overflow, StreamRun).

    ``kw``: :func:`sim.testbench.simulate_stream`'s (``simulator="verilator"``: no waveform)."""
    from robocordic.sim.testbench import simulate_stream
    dut = SimdDynamics(program, robot, cordic_config)
    codes = np.asarray(codes)
    payloads = [[[int(v) for v in codes[s, j]] for j in range(program.lanes)] for s in range(codes.shape[0])]
    traces = kw.pop("traces", None)
    if callable(traces):
        traces = traces(dut)
    slack = 1.0 / min(kw.get("in_valid_prob", 1.0), kw.get("out_ready_prob", 1.0))
    kw.setdefault("max_cycles", int(10_000 + 2 * slack * (program.cycles + robot.n + 64) * (len(payloads) + 1)))
    run = simulate_stream(dut, payloads, traces=traces, **kw)
    outs = np.array([[o["values"][j] for j in range(program.lanes)] for o in run.outputs], dtype=np.int64)
    ovf = np.array([bool(o["overflow"]) for o in run.outputs])
    return outs, ovf, run
