# amaranth: UnusedElaboratable=no
"""The pipeline generator: timing, back-pressure, flags and RTL == bit-exact model.

Part 1 uses a small hand-made graph and a stand-in PE (fixed latency, simple integer arithmetic,
its own numpy model) so that the generator's timing machinery is tested independently of the
CORDIC PE.  Part 2 (further down) builds the real PUMA pipeline from the task graph and the PE.
"""

import dataclasses

import numpy as np
import pytest
from amaranth.hdl import Module, Signal, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.pipeline import IKPipeline
from robocordic.hdl.pipeline_plan import CONFIG_BITS, Operand, PlanNode, make_plan, node_latency, pe_config
from robocordic.sim.bitexact.pipeline import pipeline_model
from robocordic.sim.testbench import run_stream


# --- a stand-in PE -------------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class FakeConfig:
    """Just what the generator reads from a CordicConfig."""
    width: int = 12
    frac: int = 8
    function: str = "circular"
    mode: str = "rotation"
    architecture: str = "unrolled"
    flow_control: str = "none"
    threads: int = 1
    unrolled_latency: int = 3
    serial_period: int = 4
    serial_latency: int = 6

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    @property
    def fmt(self):
        return FixedFormat(self.width, self.frac)

    @property
    def latency(self):
        return self.unrolled_latency if self.architecture == "unrolled" else self.serial_latency

    @property
    def period(self):
        return 1 if self.architecture == "unrolled" else self.serial_period


def fake_model(cfg, x, y, z):
    """(x + y, x - y, z + x >> 2); invalid where x + y overflows.  Same in FakePE."""
    fmt = cfg.fmt
    s = x + y
    return fmt.wrap(s), fmt.wrap(x - y), fmt.wrap(z + (x >> 2)), ~fmt.fits(s)


class FakePE(wiring.Component):
    """Unrolled: ``latency`` register stages.  Serial: accepts one sample, busy for ``period``
    cycles, output valid for one cycle ``latency`` cycles after the handshake."""

    def __init__(self, cfg):
        self.cfg = cfg
        w = cfg.width
        super().__init__({
            "i": In(stream.Signature(data.StructLayout({"x": signed(w), "y": signed(w),
                                                        "z": signed(w)}))),
            "o": Out(stream.Signature(data.StructLayout({"x": signed(w), "y": signed(w),
                                                         "z": signed(w), "invalid": 1}))),
        })

    def elaborate(self, platform):
        m = Module()
        cfg, w = self.cfg, self.cfg.width
        x, y, z = self.i.payload.x, self.i.payload.y, self.i.payload.z
        s = Signal(signed(w + 1))
        m.d.comb += s.eq(x + y)
        res = Signal(self.o.payload.shape())
        m.d.comb += [res.x.eq(s), res.y.eq(x - y), res.z.eq(z + (x >> 2)),
                     res.invalid.eq((s < -(1 << (w - 1))) | (s >= (1 << (w - 1))))]
        L = cfg.latency
        if cfg.architecture == "unrolled":
            m.d.comb += self.i.ready.eq(1)
            stage, valid = res, self.i.valid
            for k in range(L):
                nxt, nv = Signal.like(res, name=f"st{k}"), Signal(name=f"v{k}")
                m.d.sync += [nxt.eq(stage), nv.eq(valid)]
                stage, valid = nxt, nv
            m.d.comb += [self.o.payload.eq(stage), self.o.valid.eq(valid)]
        else:
            P = cfg.period
            busy = Signal(range(P + 1))
            m.d.comb += self.i.ready.eq(busy == 0)
            with m.If(self.i.valid & self.i.ready):
                m.d.sync += busy.eq(P - 1)
            with m.Elif(busy != 0):
                m.d.sync += busy.eq(busy - 1)
            stage, valid = res, self.i.valid & self.i.ready
            for k in range(L):
                nxt, nv = Signal.like(res, name=f"st{k}"), Signal(name=f"v{k}")
                m.d.sync += [nxt.eq(stage), nv.eq(valid)]
                stage, valid = nxt, nv
            m.d.comb += [self.o.payload.eq(stage), self.o.valid.eq(valid)]
        return m


# --- a hand-made graph -------------------------------------------------------------------------

def src(node, port, **kw):
    return Operand(port="", source=(node, port), **kw)


def const(value):
    op = Operand(port="")
    object.__setattr__(op, "const_value", value)
    return op


def toy_nodes():
    """px, py, pz -> A -> B -> switch(neg if arm) -> C; outputs of several depths and a constant."""
    N = PlanNode
    nodes = {
        "in": N("in", "input", outputs={"px": None, "py": None, "pz": None, "arm": None,
                                        "elbow": None, "wrist": None, "flip": None}),
        "A": N("A", "ccm", op=("circular", "vectoring"), angle_used=True,
               flags={"singular_toy": "short vector"},
               operands={"x": src("in", "px"), "y": src("in", "py"), "z": const(0.5)},
               outputs={"x": None, "y": None, "z": None}),
        "B": N("B", "ccm", op=("linear", "rotation"),
               operands={"x": src("A", "x"), "y": src("in", "pz"), "z": src("A", "z")},
               outputs={"x": None, "y": None, "z": None}),
        "S": N("S", "switch", op=("neg_if", 1),
               operands={"in": src("B", "y"), "bit": src("in", "arm")}, outputs={"out": None}),
        "C": N("C", "ccm", op=("hyperbolic", "vectoring"), flags={"unreachable_toy": "y >= x"},
               operands={"x": src("S", "out"), "y": src("A", "y"), "z": src("in", "py")},
               outputs={"x": None, "y": None, "z": None}),
        "out": N("out", "output",
                 operands={"theta1": src("C", "x"), "theta2": src("B", "z"), "theta3": src("A", "y"),
                           **{b: src("in", b) for b in CONFIG_BITS}}),
    }
    return nodes


def asap(nodes, latency):
    """Independent as-soon-as-possible schedule: start = latest operand arrival."""
    start, buffer = {}, {}
    for name, node in nodes.items():
        arrivals = {p: start[op.source[0]] + latency[op.source[0]]
                    for p, op in node.operands.items() if op.source is not None}
        start[name] = max(arrivals.values(), default=0)
        for p, t in arrivals.items():
            buffer[(name, p)] = start[name] - t
    return start, buffer


def toy_plan(arch, *, frac_b=6, memory_threshold=3, **cfg):
    base = FakeConfig(**cfg)
    nodes = toy_nodes()
    pe_arch = "serial" if arch == "serial" else "unrolled"
    lat = {n: node_latency(v.kind, base.replace(architecture=pe_arch) if v.kind == "ccm" else None,
                           arch=pe_arch) for n, v in nodes.items()}
    start, buffer = asap(nodes, lat)
    w = base.width
    formats = {"A": FixedFormat(w, 8), "B": FixedFormat(w, frac_b), "S": FixedFormat(w, frac_b),
               "C": FixedFormat(w, 7)}
    return make_plan(nodes, arch=arch, base_config=base, start=start, buffer=buffer,
                     formats=formats, input_formats={p: FixedFormat(w, 8) for p in ("px", "py", "pz")},
                     output_names=("theta1", "theta2", "theta3"), memory_threshold=memory_threshold,
                     singular_log2=5)


def random_inputs(plan, n, seed, scale=None):
    rng = np.random.default_rng(seed)
    w = plan.width
    hi = (1 << (w - 1)) if scale is None else scale
    inputs = {p: rng.integers(-hi, hi, n) for p in plan.input_formats}
    inputs["config"] = {b: rng.integers(0, 2, n) for b in CONFIG_BITS}
    return inputs


def as_payloads(inputs):
    n = len(next(iter(v for k, v in inputs.items() if k != "config")))
    return [{**{k: int(v[i]) for k, v in inputs.items() if k != "config"},
             "config": {b: int(inputs["config"][b][i]) for b in CONFIG_BITS}} for i in range(n)]


def check_equal(plan, run, expected):
    n = len(run.outputs)
    for name in plan.output_names:
        assert run.column(name).tolist() == list(expected[name][:n]), name
    for flag in ("unreachable", "singular", "invalid"):
        assert run.column(flag).astype(bool).tolist() == list(expected[flag][:n]), flag
    for b in CONFIG_BITS:
        assert run.column(f"config.{b}").tolist() == list(expected["config"][b][:n]), b


# --- tests of the generator with the stand-in PE ----------------------------------------------

@pytest.mark.parametrize("arch", ["unrolled", "serial"])
def test_toy_rtl_equals_model(arch):
    plan = toy_plan(arch)
    inputs = random_inputs(plan, 40, seed=1, scale=1500)
    expected = pipeline_model(plan, inputs, pe_model=fake_model)
    assert expected["invalid"].any() and not expected["invalid"].all()
    dut = IKPipeline(plan, pe_factory=FakePE)
    run = run_stream(dut, as_payloads(inputs))
    check_equal(plan, run, expected)


@pytest.mark.parametrize("arch", ["unrolled", "serial"])
def test_toy_credits_bound_what_a_stalled_sink_lets_in(arch):
    """With the sink stalled the pipeline accepts exactly ``plan.credits`` poses, then keeps
    i.ready low; released, it delivers them all, in order and bit-exact (FIFO never overflows)."""
    plan = toy_plan(arch)
    n = plan.credits + 4
    inputs = random_inputs(plan, n, seed=5, scale=300)
    expected = pipeline_model(plan, inputs, pe_model=fake_model)
    dut = IKPipeline(plan, pe_factory=FakePE)
    payloads = as_payloads(inputs)
    accepted, got = [], []

    async def bench(ctx):
        from robocordic.sim.testbench import payload_to_python
        ctx.set(dut.o.ready, 0)
        sent = 0
        for cycle in range(4 * plan.latency + 4 * plan.period * n):
            ctx.set(dut.i.valid, 1)
            ctx.set(dut.i.payload, payloads[sent])
            _, _, ready = await ctx.tick().sample(dut.i.ready)
            if ready:
                accepted.append(cycle)
                sent += 1
        ctx.set(dut.i.valid, 0)
        ctx.set(dut.o.ready, 1)
        for _ in range(plan.credits * 2 + 4):
            _, _, valid, p = await ctx.tick().sample(dut.o.valid, dut.o.payload)
            if valid:
                got.append(payload_to_python(p))

    from amaranth.sim import Simulator
    sim = Simulator(dut)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    assert len(accepted) == plan.credits == len(got)
    for k, out in enumerate(got):
        for name in plan.output_names:
            assert out[name] == int(expected[name][k]), (k, name)


@pytest.mark.parametrize("arch", ["unrolled", "serial"])
def test_toy_throughput_and_latency_equal_schedule(arch):
    plan = toy_plan(arch)
    inputs = random_inputs(plan, 30, seed=2, scale=300)
    run = run_stream(IKPipeline(plan, pe_factory=FakePE), as_payloads(inputs))
    assert set(run.latencies) == {plan.latency}
    gaps = np.diff(run.in_cycles)
    assert set(gaps.tolist()) == {plan.period}
    assert set(np.diff(run.out_cycles).tolist()) == {plan.period}
    # latency = output start + 3 = the schedule's critical path + the output FIFO (write, read,
    # output register)
    assert plan.latency == plan.output_node.start + 3
    if arch == "serial":
        assert plan.period == 4


@pytest.mark.parametrize("arch", ["unrolled", "serial"])
@pytest.mark.parametrize("probs", [(1.0, 0.3), (0.5, 0.5), (0.3, 1.0)])
def test_toy_backpressure_loses_nothing(arch, probs):
    plan = toy_plan(arch)
    inputs = random_inputs(plan, 25, seed=3, scale=400)
    expected = pipeline_model(plan, inputs, pe_model=fake_model)
    run = run_stream(IKPipeline(plan, pe_factory=FakePE), as_payloads(inputs),
                     in_valid_prob=probs[0], out_ready_prob=probs[1], seed=11)
    assert len(run.outputs) == 25
    check_equal(plan, run, expected)


def test_toy_buffers_from_memory_and_registers_agree():
    inputs = random_inputs(toy_plan("unrolled"), 20, seed=4, scale=500)
    runs = []
    for thr in (None, 2):
        plan = toy_plan("unrolled", memory_threshold=thr)
        runs.append(run_stream(IKPipeline(plan, pe_factory=FakePE), as_payloads(inputs),
                               out_ready_prob=0.7, seed=5).outputs)
    assert runs[0] == runs[1]


def test_toy_flags():
    """unreachable: hyperbolic vectoring with |y| > x; singular: short vector into an atan2."""
    plan = toy_plan("unrolled")
    inputs = random_inputs(plan, 6, seed=5, scale=300)
    inputs["px"][:] = [0, 1, 200, 200, -3, 100]
    inputs["py"][:] = [0, -1, 0, 3, 2, 100]
    expected = pipeline_model(plan, inputs, pe_model=fake_model)
    # singular threshold 2**-5 in Q.8 = 8 LSB: poses 0, 1, 4 have |px|, |py| < 8
    assert expected["singular"].tolist() == [True, True, False, False, True, False]
    run = run_stream(IKPipeline(plan, pe_factory=FakePE), as_payloads(inputs))
    check_equal(plan, run, expected)


def test_make_plan_rejects_misaligned_schedule():
    base = FakeConfig()
    nodes = toy_nodes()
    lat = {n: node_latency(v.kind, base if v.kind == "ccm" else None, arch="unrolled")
           for n, v in nodes.items()}
    start, buffer = asap(nodes, lat)
    buffer[("C", "y")] += 1
    w = base.width
    with pytest.raises(ValueError, match="C.y"):
        make_plan(nodes, arch="unrolled", base_config=base, start=start, buffer=buffer,
                  formats={k: FixedFormat(w, 8) for k in "ABSC"},
                  input_formats={p: FixedFormat(w, 8) for p in ("px", "py", "pz")},
                  output_names=("theta1", "theta2", "theta3"))
    with pytest.raises(ValueError, match="arch"):
        make_plan(nodes, arch="systolic", base_config=base, start=start, buffer=buffer,
                  formats={}, input_formats={}, output_names=())


def test_toy_conversion_overflow_flags_invalid():
    """A left shift between formats that overflows raises ``invalid`` although no PE does.

    px = py = 1023, pz = -2047 (Q.8): A.x = 2046 -> B (Q.6) 512, pz -> -512, B.y = 1024;
    S = -1024 (arm = 1) fits C's Q.7 as -2048, S = +1024 (arm = 0) overflows it.
    """
    plan = toy_plan("unrolled")
    inputs = random_inputs(plan, 2, seed=0)
    inputs["px"][:], inputs["py"][:], inputs["pz"][:] = 1023, 1023, -2047
    inputs["config"]["arm"][:] = [1, 0]
    expected = pipeline_model(plan, inputs, pe_model=fake_model)
    assert expected["invalid"].tolist() == [False, True]
    run = run_stream(IKPipeline(plan, pe_factory=FakePE), as_payloads(inputs))
    check_equal(plan, run, expected)


@pytest.mark.parametrize("src, dst", [(FixedFormat(10, 7), FixedFormat(6, 4)),
                                      (FixedFormat(12, 8), FixedFormat(8, 5))], ids=str)
def test_output_conversion_equals_model_on_every_code(src, dst):
    """The output node's conversion (no register: its overflow from compares on the unrounded
    code) gives convert_code's code and overflow on every code of the source format."""
    from amaranth.sim import Simulator
    from robocordic.hdl.pipeline import _convert
    from robocordic.hdl.pipeline_plan import convert_code
    m, v, flags = Module(), Signal(src.shape), []
    out = _convert(m, v, src, dst, flags, "t", stages=0)
    ovf, got = flags[0], []

    async def bench(ctx):
        for c in range(-(1 << (src.width - 1)), 1 << (src.width - 1)):
            ctx.set(v, c)
            got.append((ctx.get(out), ctx.get(ovf)))

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    want_code, want_ovf = convert_code(np.arange(-(1 << (src.width - 1)), 1 << (src.width - 1)), src, dst)
    assert [g for g, _ in got] == want_code.tolist() and [o for _, o in got] == want_ovf.astype(int).tolist()
    assert want_ovf.any() and not want_ovf.all()


@pytest.mark.parametrize("stages", [1, 2, 3])
@pytest.mark.parametrize("src, dst", [(FixedFormat(9, 5), FixedFormat(8, 4)),     # right shift
                                      (FixedFormat(8, 4), FixedFormat(10, 5))],   # left shift
                         ids=str)
def test_angle_conversion_equals_model_on_every_code(src, dst, stages):
    """An angle operand's registered conversion (wrapped into [-pi, pi], ``stages`` registers;
    with 3 each range-flag copy from a register and compares of its own) gives convert_code's
    code and overflow on every code of the source, ``stages`` cycles after it."""
    from amaranth.sim import Simulator
    from robocordic.hdl.pipeline import _convert
    from robocordic.hdl.pipeline_plan import convert_code
    m, v, flags = Module(), Signal(src.shape), []
    out = _convert(m, v, src, dst, flags, "t", wrap_angle=True, stages=stages)
    ovf, got = flags[0], []
    codes = np.arange(-(1 << (src.width - 1)), 1 << (src.width - 1))

    async def bench(ctx):
        for k in range(len(codes) + stages):
            if k < len(codes):
                ctx.set(v, int(codes[k]))
            await ctx.tick()
            if k >= stages - 1 and k - (stages - 1) < len(codes):
                got.append((ctx.get(out), ctx.get(ovf)))

    sim = Simulator(m)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    want_code, want_ovf = convert_code(codes, src, dst, wrap_angle=True)
    assert [g for g, _ in got] == want_code.tolist() and [o for _, o in got] == want_ovf.astype(int).tolist()
    # both range flags are exercised: codes above pi and below -pi
    scaled = codes * 2.0 ** (dst.frac - src.frac) / 2 ** dst.frac
    assert (scaled > np.pi).any() and (scaled < -np.pi).any()


# --- the hand-made graph with the real CORDIC PE -----------------------------------------------

def real_toy_plan(arch):
    from robocordic.hdl.cordic_config import CordicConfig
    digit = {"architecture": "digit", "rotations_per_clock": 3} if arch == "digit" else {}
    base = CordicConfig(width=16, frac=12, iterations=16, **digit)
    nodes = toy_nodes()
    w = 16
    formats = {"A": FixedFormat(w, 12), "B": FixedFormat(w, 11), "S": FixedFormat(w, 11),
               "C": FixedFormat(w, 12)}
    # the PE latency depends on the node's z format (the serial PE's correction multiplier)
    lat = {n: node_latency(v.kind, pe_config(base, v.op, formats[n].frac, arch)
                           if v.kind == "ccm" else None, arch=arch) for n, v in nodes.items()}
    start, buffer = asap(nodes, lat)
    return make_plan(nodes, arch=arch, base_config=base, start=start, buffer=buffer,
                     formats=formats, input_formats={p: FixedFormat(w, 12) for p in ("px", "py", "pz")},
                     output_names=("theta1", "theta2", "theta3"), memory_threshold=4)


@pytest.mark.parametrize("arch", ["unrolled", "serial", "digit"])
def test_real_pe_toy_rtl_equals_model(arch):
    """Real PEs of three functions/modes (different latencies), stalls: RTL == composed models."""
    plan = real_toy_plan(arch)
    assert len({n.latency for n in plan.ccms}) > 1
    inputs = random_inputs(plan, 24, seed=1, scale=6000)
    expected = pipeline_model(plan, inputs)
    assert expected["invalid"].any() and expected["unreachable"].any()
    run = run_stream(IKPipeline(plan), as_payloads(inputs), out_ready_prob=0.6, seed=2)
    check_equal(plan, run, expected)
    if arch != "unrolled":
        assert plan.period == max(n.config.period for n in plan.ccms)
    if arch == "digit":                # 3 micro-rotations per clock
        assert {n.config.period for n in plan.ccms} == {-(-n.config.n_loop // 3) for n in plan.ccms}


# --- the PUMA IK pipeline from the task graph --------------------------------------------------

def _puma_plan(arch, width=24, iterations=None, threads=1, share=1):
    from robocordic.gen.ik_plan import DEFAULT_MEMORY_THRESHOLD, build_ik_plan
    from robocordic.hdl.cordic_config import CordicConfig
    base = CordicConfig(width=width, frac=width - 3, iterations=iterations or width,
                        architecture="serial" if arch == "serial" else "unrolled", threads=threads)
    return build_ik_plan("puma560", arch=arch, base_config=base,
                         memory_threshold=DEFAULT_MEMORY_THRESHOLD, share=share)


@pytest.fixture(scope="module")
def puma():
    from robocordic.gen.robot import load_robot
    return load_robot("puma560")


def _poses(puma, n, seed, nonsingular=0.1):
    from robocordic.gen.ik_workspace import sample_workspace
    return sample_workspace(puma, n, np.random.default_rng(seed), nonsingular=nonsingular)


def _check_first_latency_and_spacing(plan, run):
    """Nothing stalls before the first output is valid: its latency and the input spacing are
    the plan's."""
    first_valid = next(r.cycle for r in run.trace if r.out_valid)
    assert first_valid - run.in_cycles[0] == plan.latency
    before = [c for c in run.in_cycles if c <= first_valid]
    assert len(before) >= 2 and set(np.diff(before).tolist()) == {plan.period}


# Reduced iteration counts keep the Python simulation short (building the simulator for the
# unrolled design dominates: ~25 s on a loaded 2-core machine); the structure is the full one.
@pytest.mark.parametrize("arch,width,iterations,threads,share", [
    ("unrolled", 20, 8, 1, 1), ("serial", 16, 8, 1, 1), ("serial", 16, 8, 2, 1)])
def test_puma_rtl_equals_model(arch, width, iterations, threads, share, puma):
    """RTL == bit-exact pipeline model on reachable and unreachable poses, with output stalls
    (nothing lost); latency and period measured before the first stall equal the plan's (two-
    thread PEs: an odd period, each PE's latency twice the one-thread PE's).  The shared pipeline's
    Verilog is checked against the model under Verilator (``tests/test_verilator.py``), its plan
    below."""
    from robocordic.sim.bitexact.pipeline import encode_poses
    plan = _puma_plan(arch, width, iterations, threads, share)
    if threads > 1:
        one = _puma_plan(arch, width, iterations)
        assert plan.period % 2 == 1 and plan.period in (one.period, one.period + 1)
        assert all(n.config.latency == 2 * o.config.latency
                   for n, o in zip(plan.ccms, one.ccms))
    n = 3 if threads > 1 else 5         # the two-thread designs simulate twice the registers
    q, T, configs = _poses(puma, n, seed=width)
    far = T[:2].copy()
    p = far[:, :3, 3]                               # 1.5 m from the base: beyond reach, and
    far[:, :3, 3] = 1.5 * p / np.linalg.norm(p, axis=1, keepdims=True)    # representable
    near = T[2:3].copy()
    d6 = puma.links[5].d                            # wrist centre p - d6 a on the base axis: r < d2
    near[:, :2, 3] = d6 * near[:, :2, 2]
    T_all = np.concatenate([T, far, near])
    c_all = np.concatenate([configs, configs[:3]])
    inputs = encode_poses(plan, T_all, c_all)
    expected = pipeline_model(plan, inputs)
    assert (expected["unreachable"] | expected["invalid"])[n:].all()
    assert expected["unreachable"][n:].any() and not expected["unreachable"][:n].any()
    run = run_stream(IKPipeline(plan), as_payloads(inputs), out_ready_prob=0.5, seed=1,
                     record=True)
    check_equal(plan, run, expected)
    _check_first_latency_and_spacing(plan, run)
    # after stalls poses still enter only in phase 0 (the FIFO may then deliver them closer)
    assert all(g % plan.period == 0 for g in np.diff(run.in_cycles).tolist())
    # latency bound: depth x (slowest PE + its input conversion register) + every switch + FIFO
    n_switches = sum(1 for n in plan.nodes.values() if n.kind == "switch")
    assert plan.latency <= (plan.depth * (plan.pe_latency + plan.convert_stages)
                            + n_switches * node_latency("switch", arch=plan.arch) + 3
                            + plan.fifo_write_stages + len(plan.pes))


def test_puma_shared_plan_pairs_ccms_of_one_configuration():
    """Shared PEs: two CCMs of one configuration per two-thread PE (an odd one out alone), the
    period a whole thread turn: twice the longest PE period, at least twice the unshared one's."""
    from collections import Counter
    plan, one = _puma_plan("serial", 16, 8, 2, 2), _puma_plan("serial", 16, 8)
    per_config = Counter(n.config for n in plan.ccms)
    assert plan.shared and len(plan.pes) == sum((c + 1) // 2 for c in per_config.values())
    assert all(len({n.config for n in v}) == 1 and len(v) <= 2 for v in plan.pes.values())
    assert plan.period == 2 * max(n.config.period for n in plan.ccms)
    assert plan.period % 2 == 0 and plan.period >= 2 * one.period


def test_puma_shared_digit_rtl_equals_model(puma):
    """Two-thread digit PEs shared by two CCMs each (``--arch digit --threads 2 --share 2``): at a
    period of twice the longest CCM's micro-rotations every PE runs one per clock, pairs of one
    configuration on opposite threads; RTL == bit-exact model on reachable and unreachable poses
    with output stalls, and the first pose's latency and the input spacing are the plan's."""
    from robocordic.gen.ik_plan import build_ik_plan
    from robocordic.hdl.cordic_config import CordicConfig
    from robocordic.sim.bitexact.pipeline import encode_poses
    base = CordicConfig(width=16, frac=13, iterations=8, architecture="digit", threads=2)
    longest = max(n.config.n_loop for n in _puma_plan("unrolled", 16, 8).ccms)
    plan = build_ik_plan("puma560", arch="digit", base_config=base, share=2, period=2 * longest + 1)
    assert plan.shared and plan.threads == 2 and plan.period == 2 * longest
    assert all(n.config.rotations_per_clock == 1 and n.config.period == n.config.n_loop
               for n in plan.ccms)
    assert all(len({(n.start + plan.convert_stages) % 2 for n in v}) == len(v)
               for v in plan.pes.values())
    q, T, configs = _poses(puma, 3, seed=16)
    far = T[:1].copy()
    p = far[:, :3, 3]                                # beyond reach, representable
    far[:, :3, 3] = 1.5 * p / np.linalg.norm(p, axis=1, keepdims=True)
    inputs = encode_poses(plan, np.concatenate([T, far]), np.concatenate([configs, configs[:1]]))
    expected = pipeline_model(plan, inputs)
    assert expected["unreachable"][3] and not expected["unreachable"][:3].any()
    run = run_stream(IKPipeline(plan), as_payloads(inputs), out_ready_prob=0.5, seed=1,
                     record=True)
    check_equal(plan, run, expected)
    _check_first_latency_and_spacing(plan, run)


def _bound(width):
    """Documented maximum joint error (rad) of the bit-exact pipeline at ``width`` bits."""
    from robocordic.gen.ik_workspace import joint_error_bound
    return joint_error_bound(width)


@pytest.mark.parametrize("width", [16, 24])
def test_puma_model_vs_golden(width, puma):
    """Bit-exact model vs the float golden IK on random reachable non-singular poses, all 16
    indicator encodings (8 configurations): joint and FK position errors within the bound."""
    from robocordic.gen.ik_eval import accuracy
    plan = _puma_plan("unrolled", width)
    q, T, configs = _poses(puma, 3000, seed=3)
    assert len({tuple(c) for c in configs.tolist()}) == 16
    acc = accuracy(plan, puma, q, T, configs)
    # flagged exactly where the float graph leaves a PE's domain (the graph's documented limits)
    assert acc["flagged_inside_domain"] == 0 and acc["flagged"] <= acc["outside_graph_domain"], acc
    assert acc["poses"] >= 0.85 * len(T), acc
    assert acc["max_joint_rad"] <= _bound(width), acc
    if width == 24:
        assert acc["max_joint_rad"] <= 1e-4 and acc["max_fk_mm"] <= 0.05, acc


def test_puma_flags_model(puma):
    """Unreachable poses (beyond reach, inside the shoulder cylinder) and wrist-singular poses
    raise their flags in the model (the RTL equals the model, above)."""
    from robocordic.sim.bitexact.pipeline import encode_poses
    from robocordic.sim.golden import kinematics as kin
    plan = _puma_plan("unrolled", 24)
    q, T, configs = _poses(puma, 200, seed=5)
    far = T.copy()
    far[:, :3, 3] *= 1.9                            # within the +-2 m input range
    sol = kin.ikine_puma(puma, far, config=(1, 1, 1, -1), full=True)
    assert sol.unreachable.mean() > 0.5
    out = pipeline_model(plan, encode_poses(plan, far, configs))
    assert (out["unreachable"] | out["invalid"])[sol.unreachable.ravel()].all()
    # wrist singularity: theta5 = 0
    q_s = q.copy()
    q_s[:, 4] = 0.0
    T_s = kin.fkine(puma, q_s)
    out = pipeline_model(plan, encode_poses(plan, T_s, configs))
    assert out["singular"][~out["invalid"]].all() and out["singular"].mean() > 0.8
    out = pipeline_model(plan, encode_poses(plan, T, configs))
    assert not out["singular"].any() and not out["unreachable"].any()


def test_puma_model_answers_the_boundaries(puma):
    """On and next to the shoulder-offset cylinder, the stretched elbow and theta5 = 0, the model
    answers every pose in every configuration (nothing unreachable or outside a PE's domain), and
    every answer -- wrist-singular ones included -- reaches its pose."""
    from robocordic.gen.ik_eval import pipeline_solutions
    from robocordic.gen.ik_workspace import boundary_poses
    from robocordic.sim.golden import kinematics as kin
    T = boundary_poses(puma, 300, np.random.default_rng(11))
    q, status = pipeline_solutions(_puma_plan("unrolled", 24), T, np.array(kin.CONFIGS), "model")
    assert np.isin(status, (kin.IK_OK, kin.IK_WRIST_SINGULAR)).all()
    assert (status == kin.IK_WRIST_SINGULAR).any()
    back = kin.fkine(puma, q.reshape(-1, 6)).reshape(len(T), 8, 4, 4)
    miss = np.abs(back - T[:, None])
    assert miss[..., :3, 3].max() <= 1e-5 and miss[..., :3, :3].max() <= 1e-5


def test_eval_ik_model_backend_cli(tmp_path, puma):
    """``robocordic eval ik --backend model`` (kinematics CLI -> solve_ik) against the golden IK."""
    from robocordic.gen.cli import main
    from robocordic.sim.golden import kinematics as kin
    q, T, configs = _poses(puma, 20, seed=9)
    poses = tmp_path / "poses.npy"
    np.save(poses, T)
    out = tmp_path / "q.npy"
    assert main(["eval", "ik", "--backend", "model", "--config", "all", "--in", str(poses),
                 "--out", str(out)]) == 0
    got = np.load(out)
    ref = kin.ikine_puma(puma, T)                      # (N, 8, 6), all configurations
    assert got.shape == ref.shape == (20, 8, 6)
    ok = ~np.isnan(got).any(axis=-1)
    assert ok.mean() > 0.8                             # the rest: outside a PE's domain (flagged)
    d = np.abs(kin.wrap_angle(got - ref))[ok]
    # wrist-indicator swaps near Omega = 0 aside (see gen.ik_eval.accuracy), within the bound
    assert np.quantile(d.max(axis=-1), 0.99) < 1e-4
    # the configuration each pose was sampled in (non-singular): its joint vector, within the bound
    from robocordic.gen.ik_workspace import joint_error_bound
    idx = [kin.config_index(c) for c in configs]
    mine = got[np.arange(20), idx]
    sel = ~np.isnan(mine).any(axis=1)
    assert sel.sum() >= 15
    assert np.abs(kin.wrap_angle(mine - q)[sel]).max() <= joint_error_bound(24)


def test_eval_ik_rtl_all_configs_one_simulation(tmp_path, puma, monkeypatch):
    """``eval ik --backend rtl --config all`` runs every configuration through one simulation
    (one build, one VCD): the RTL runner is called once with N x 8 samples, and the answers
    equal the bit-exact model's (here the runner is replaced by the model, which
    test_puma_rtl_equals_model ties to the RTL)."""
    import robocordic.gen.ik_eval as ik
    from robocordic.gen.cli import main
    from robocordic.sim.bitexact.pipeline import pipeline_model
    calls = []

    def fake_run_rtl(plan, inputs, **kwargs):
        calls.append((len(inputs["config"]["arm"]), kwargs.get("vcd")))
        return pipeline_model(plan, inputs), None

    monkeypatch.setattr(ik, "run_rtl", fake_run_rtl)
    _q, T, _configs = _poses(puma, 8, seed=4)          # N = 8 = K: the shape alone is ambiguous
    poses = tmp_path / "poses.npy"
    np.save(poses, T)
    vcd = tmp_path / "ik.vcd"
    for backend in ("rtl", "model"):
        assert main(["eval", "ik", "--backend", backend, "--config", "all", "--width", "16",
                     "--in", str(poses), "--out", str(tmp_path / f"{backend}.npy"),
                     *(["--vcd", str(vcd)] if backend == "rtl" else [])]) == 0
    assert calls == [(8 * 8, str(vcd))]
    rtl, model = np.load(tmp_path / "rtl.npy"), np.load(tmp_path / "model.npy")
    assert rtl.shape == (8, 8, 6)
    np.testing.assert_array_equal(rtl, model)
    # and each configuration column equals a single-configuration run of the model
    from robocordic.sim.golden import kinematics as kin
    for k in (0, 5):
        cfg = ",".join(str(int(v)) for v in kin.CONFIGS[k])
        assert main(["eval", "ik", "--backend", "model", f"--config={cfg}", "--width", "16",
                     "--in", str(poses), "--out", str(tmp_path / "one.npy")]) == 0
        np.testing.assert_array_equal(np.load(tmp_path / "one.npy"), model[:, k])


# --- shared PEs (two CCMs on the two threads of one PE) ----------------------------------------

def test_share_refusals_and_sharing_checks(capsys):
    import copy
    from robocordic.gen.cli import main
    from robocordic.hdl.cordic_config import CordicConfig
    from robocordic.hdl.pipeline_plan import check_share, check_sharing
    with pytest.raises(ValueError, match=r"share must be one of \(1, 2\)"):
        check_share(3, "serial", CordicConfig(architecture="serial", threads=2))
    with pytest.raises(ValueError, match="share=2 needs arch='serial' or 'digit' and PEs of at least 2 threads"):
        check_share(2, "serial", CordicConfig(architecture="serial"))
    with pytest.raises(ValueError, match="not arch='unrolled'"):
        check_share(2, "unrolled", CordicConfig())
    assert main(["verilog", "ik", "--arch", "serial", "--share", "2", "-o", "/dev/null"]) != 0
    assert "--share 2 needs --arch serial|digit --threads 2" in capsys.readouterr().err
    plan = copy.deepcopy(_puma_plan("serial", 16, 8, threads=2, share=2))
    check_sharing(plan)
    a, b = next(v for v in plan.pes.values() if len(v) == 2)
    b.start = a.start + 2                   # both CCMs on one thread
    with pytest.raises(ValueError, match="start in cycles of the same thread"):
        check_sharing(plan)
    b.start = a.start + 1
    plan.period -= 1                        # not a whole thread turn
    with pytest.raises(ValueError, match="not a whole number of thread turns"):
        check_sharing(plan)
