"""Cross-simulation: the emitted Verilog under Verilator against the Amaranth simulator, cycle for cycle.

Skipped when Verilator is absent, unless ``ROBOCORDIC_REQUIRE_VERILATOR=1`` (set by ``.ci/run``), in
which case a missing Verilator fails these tests.
"""

import os

from amaranth import Module, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out
import numpy as np
import pytest

from robocordic.gen.emit import emit_verilog
from robocordic.gen.ik_plan import DEFAULT_MEMORY_THRESHOLD, build_ik_plan
from robocordic.gen.ik_workspace import sample_workspace
from robocordic.gen.program import dynamics_program
from robocordic.gen.robot import load_robot
from robocordic.hdl.cordic import CordicPE
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.pipeline import IKPipeline
from robocordic.hdl.pipeline_plan import CONFIG_BITS
from robocordic.hdl.simd import SimdArray
from robocordic.sim import verilator as vl
from robocordic.sim.bitexact.cordic import sample_domain
from robocordic.sim.bitexact.pipeline import encode_poses
from robocordic.sim.cross_check import cross_check
from robocordic.sim.rows import payload_rows
from robocordic.sim.testbench import run_stream, simulate_stream

REQUIRED = os.environ.get("ROBOCORDIC_REQUIRE_VERILATOR") == "1"


@pytest.fixture(autouse=True)
def _need_verilator():
    if not vl.verilator_available():
        if REQUIRED:
            pytest.fail("ROBOCORDIC_REQUIRE_VERILATOR=1 but verilator (or a C++ compiler) is not on PATH")
        pytest.skip("verilator not installed (apt-get install verilator); "
                    "set ROBOCORDIC_REQUIRE_VERILATOR=1 to make this a failure")


class Butterfly(wiring.Component):
    """Stand-in: registered shift-add stages with a stall-on-full handshake and a static ``shift``."""

    def __init__(self, width=16, stages=3, extra=0):
        self.width, self.stages, self.extra = width, stages, extra
        in_layout = data.StructLayout({"a": signed(width), "b": signed(width), "tag": unsigned(extra)})
        out_layout = data.StructLayout({"s": signed(width), "d": signed(width), "tag": unsigned(extra),
                                        "neg": 1})
        super().__init__({"i": In(stream.Signature(in_layout)), "o": Out(stream.Signature(out_layout)),
                          "shift": In(2)})

    def elaborate(self, platform):
        m = Module()
        enable = ~self.o.valid | self.o.ready
        m.d.comb += self.i.ready.eq(enable)
        a, b, tag, valid = self.i.payload.a, self.i.payload.b, self.i.payload.tag, self.i.valid
        for k in range(self.stages):
            na, nb = Signal(signed(self.width)), Signal(signed(self.width))
            ntag, nv = Signal(self.extra), Signal()
            with m.If(enable):
                m.d.sync += [na.eq(a + (b >> (k + self.shift))), nb.eq(b - (a >> k)), nv.eq(valid),
                             ntag.eq(tag + 1)]
            a, b, tag, valid = na, nb, ntag, nv
        m.d.comb += [self.o.payload.s.eq(a), self.o.payload.d.eq(b), self.o.payload.tag.eq(tag),
                     self.o.payload.neg.eq(a < 0), self.o.valid.eq(valid)]
        return m


def _inputs(rng, n, width, extra):
    half = 1 << (width - 1)
    return [{"a": int(a), "b": int(b), "tag": int(t)}
            for a, b, t in zip(rng.integers(-half, half, n), rng.integers(-half, half, n),
                               rng.integers(0, 1 << extra, n))]


def test_verilator_name_mangling():
    assert vl.verilator_name("i__payload") == "i___05Fpayload"
    assert vl.verilator_name("clk") == "clk"
    assert vl.verilator_name("a_b") == "a_b"


@pytest.mark.parametrize("valid_p, ready_p", [(1.0, 1.0), (0.6, 0.5)])
def test_standin_identical_cycle_for_cycle(valid_p, ready_p):
    # 16 + 16 + 40 = 72-bit input payload (wide on the C++ side), 16 + 16 + 40 + 1 output bits.
    design = Butterfly(16, 3, extra=40)
    rng = np.random.default_rng(7)
    inputs = _inputs(rng, 150, 16, 40)
    check = cross_check(design, inputs, in_valid_prob=valid_p, out_ready_prob=ready_p, seed=11,
                           static={"shift": 1})
    assert check.identical, check.describe()
    assert len(check.verilator.outputs) == 150
    assert check.verilator.cycles == check.amaranth.cycles == len(check.verilator.trace)
    # Independent of both simulators: the stage arithmetic in numpy (shift=1 adds 1 to the a-path shift).
    a = np.array([x["a"] for x in inputs], dtype=np.int64)
    b = np.array([x["b"] for x in inputs], dtype=np.int64)
    for k in range(3):
        a, b = a + (b >> (k + 1)), b - (a >> k)
        a = ((a + 2**15) & 0xFFFF) - 2**15
        b = ((b + 2**15) & 0xFFFF) - 2**15
    assert [o["s"] for o in check.verilator.outputs] == a.tolist()
    assert [o["d"] for o in check.verilator.outputs] == b.tolist()
    assert [o["neg"] for o in check.verilator.outputs] == (a < 0).astype(int).tolist()
    assert [o["tag"] for o in check.verilator.outputs] == [(x["tag"] + 3) % 2**40 for x in inputs]
    if ready_p < 1:
        assert check.verilator.cycles > 150 + 3   # back-pressure really happened


def test_run_verilator_equals_run_stream_without_trace():
    design = Butterfly(12, 2)
    inputs = _inputs(np.random.default_rng(3), 80, 12, 0)
    for x in inputs:
        del x["tag"]
    # (through sim.testbench.simulate_stream, the eval commands' route to run_verilator)
    vrun = simulate_stream(design, inputs, simulator="verilator", in_valid_prob=0.8, out_ready_prob=0.7, seed=5)
    arun = run_stream(design, inputs, in_valid_prob=0.8, out_ready_prob=0.7, seed=5)
    assert vrun.outputs == arun.outputs
    assert vrun.in_cycles == arun.in_cycles and vrun.out_cycles == arun.out_cycles
    assert vrun.trace == []
    again = vl.build_verilator(design)
    assert again.cached


def test_mismatch_is_reported():
    # The same design with one operator changed in its Verilog must be caught, at the first cycle
    # where the output differs.
    design = Butterfly(12, 1)
    text = emit_verilog(design, "top")
    assert text.count(" - ") >= 1
    broken = text.replace(" - ", " + ", 1)
    inputs = [{"a": 100, "b": 7, "tag": 0}, {"a": -3, "b": 50, "tag": 0}]
    for x in inputs:
        del x["tag"]
    check = cross_check(design, inputs, verilog=broken, name="butterfly-broken")
    assert not check.identical
    cycle, field, _, _ = check.mismatches[0]
    assert field == "out_payload" and cycle == check.amaranth.out_cycles[0]


def test_unknown_static_port_is_an_error():
    design = Butterfly(12, 1)
    with pytest.raises(ValueError, match="static input"):
        vl.run_verilator(design, [{"a": 1, "b": 2}], static={"nope": 1})


# --- project designs ---------------------------------------------------------------------------------------

def _pe_inputs(config, n, rng, runtime):
    half = 1 << (config.width - 2)    # random, in and out of the convergence domain: flags must agree too
    inputs = []
    for x, y, z in rng.integers(-half, half, (n, 3)):
        sample = {"x": int(x), "y": int(y), "z": int(z)}
        inputs.append(sample)
    if runtime:
        for sample in inputs:
            if "function" in runtime:
                sample["function"] = int(rng.integers(0, 3))
            if "mode" in runtime:
                sample["mode"] = int(rng.integers(0, 2))
    return inputs


@pytest.mark.parametrize("arch, function, mode, threads", [
    ("unrolled", "circular", "rotation", 1),
    ("unrolled", "runtime", "runtime", 1),
    ("serial", "circular", "vectoring", 1),
    ("serial", "runtime", "runtime", 1),
    ("serial", "runtime", "runtime", 2),
])
def test_cordic_pe_identical(arch, function, mode, threads):
    config = CordicConfig(width=16, frac=12, iterations=12, function=function, mode=mode,
                          architecture=arch, threads=threads)
    pe = CordicPE(config)
    runtime = [name for name, value in (("function", function), ("mode", mode)) if value == "runtime"]
    inputs = _pe_inputs(config, 60, np.random.default_rng(1), runtime)
    check = cross_check(pe, inputs, in_valid_prob=0.7, out_ready_prob=0.6, seed=2,
                           name=f"cordic-{arch}-{function}-{mode}" + ("" if threads == 1 else f"-t{threads}"))
    assert check.identical, check.describe()
    assert len(check.verilator.outputs) == 60


def _ik_plan(arch, threads=1, share=1):
    # Narrow PEs with few iterations keep the Verilog emission and the Verilator build short (the
    # unrolled pipeline is ~25 x iterations stages); the structure (CCMs, delay lines in registers
    # and block RAM, flags) is that of the 24-bit pipeline.
    base = (CordicConfig(width=12, frac=9, iterations=8) if arch == "unrolled"
            else CordicConfig(width=16, frac=13, iterations=16, architecture="serial",
                              threads=threads))
    return build_ik_plan("puma560", arch=arch, base_config=base,
                         memory_threshold=DEFAULT_MEMORY_THRESHOLD, share=share)


def _ik_payloads(plan, n, rng):
    _q, poses, configs = sample_workspace(load_robot("puma560"), n, rng, nonsingular=0.05)
    inputs = encode_poses(plan, poses, configs)
    fields = [k for k in inputs if k != "config"]
    payloads = payload_rows(inputs)
    # plus poses that are garbage (random codes): unreachable / singular / invalid paths must agree too
    for _ in range(2):
        payloads.append({**{k: int(rng.integers(-(1 << (plan.input_formats[k].width - 1)),
                                                1 << (plan.input_formats[k].width - 1)))
                            for k in fields},
                         "config": {b: int(rng.integers(0, 2)) for b in CONFIG_BITS}})
    return payloads


@pytest.mark.parametrize("arch,threads,share", [("unrolled", 1, 1), ("serial", 2, 2)])
def test_ik_pipeline_identical(arch, threads, share):
    """The unrolled pipeline and the shared serial variant: two-thread PEs, two CCMs on most of them
    (the operand selects and the registered FIFO write).  The one-thread serial pipeline's Verilog
    is that of its PEs (``test_cordic_pe_identical``) with the same delay lines and control, and its
    Amaranth simulation equals the model (``tests/test_pipeline.py``): its Verilator build (the
    suite's longest) is left to ``robocordic eval ik --backend verilator --arch serial``."""
    plan = _ik_plan(arch, threads, share)
    assert plan.shared == (share > 1)
    payloads = _ik_payloads(plan, 4, np.random.default_rng(4))
    check = cross_check(IKPipeline(plan), payloads, in_valid_prob=0.8, out_ready_prob=0.7, seed=3,
                           name=f"ik-{arch}" + ("-shared" if share > 1 else ""))
    assert check.identical, check.describe()
    assert len(check.verilator.outputs) == len(payloads)


@pytest.mark.parametrize("formats,stages", [("uniform", 1), ("per-quantity", 1), ("uniform", 7)])
def test_simd_array_identical(formats, stages):
    # 2 PEs, host-side trigonometry: the smallest array that still runs the whole PUMA torque program
    # (every instruction kind, the shuffle network, masks, overflow) - short to build.  Per-quantity
    # formats add the alignment shifters of every MAC instruction; stages=7 is the fully registered PE.
    program = dynamics_program(load_robot("puma560"), lanes=2, width=24, formats=formats, stages=stages)
    array = SimdArray(program)
    rng = np.random.default_rng(6)
    half = 1 << (program.fmt.width - 3)   # random words: in-range and overflowing samples alike
    payloads = [[[int(v) for v in rng.integers(-half, half, max(1, program.n_inputs))]
                 for _lane in range(program.lanes)] for _ in range(3)]
    check = cross_check(array, payloads, in_valid_prob=0.7, out_ready_prob=0.6, seed=8,
                           name=("simd-p2-w24" if formats == "uniform" else "simd-pq-p2-w24")
                           + ("" if stages == 1 else f"-s{stages}"))
    assert check.identical, check.describe()
    assert len(check.verilator.outputs) == 3


# --- the eval commands' --backend verilator -------------------------------------------------------

def test_eval_cordic_backend_verilator_equals_model(tmp_path, monkeypatch, cli):
    monkeypatch.chdir(tmp_path)
    config = CordicConfig(width=16, frac=12, iterations=14, function="hyperbolic", mode="vectoring")
    x, y, z = sample_domain(config, "hyperbolic", "vectoring", 200, np.random.default_rng(2))
    np.save("in.npy", np.stack([x, y, z], axis=1))
    common = ["eval", "cordic", "--width", "16", "--frac", "12", "--iterations", "14", "--function",
              "hyperbolic", "--mode", "vectoring", "--in", "in.npy"]
    out = cli.ok([*common, "--backend", "verilator", "--out", "v.npy"])
    assert out.startswith("verilator: 200 samples") and "cycles/s" in out
    cli.ok([*common, "--backend", "model", "--out", "m.npy"])
    v, m = np.load("v.npy"), np.load("m.npy")
    assert v.shape == (200, 4)
    np.testing.assert_array_equal(v, m)


@pytest.mark.parametrize("argv", [["eval", "dynamics", "--trig", "host", "--pes", "2", "--width", "24"],
                                  ["eval", "recurrence", "--op", "matprod", "--pes", "2"]])
def test_eval_simd_backend_verilator_equals_model(argv, tmp_path, monkeypatch, cli):
    # the SIMD array on 2 PEs (host trigonometry: the CORDIC front end is covered above and in
    # test_cordic_pe_identical): torques of random PUMA states, products of random 3x3 matrices
    monkeypatch.chdir(tmp_path)
    rng = np.random.default_rng(5)
    data_in = rng.uniform(-1, 1, (3, 3, 6)) if argv[1] == "dynamics" else rng.uniform(-1, 1, (3, 4, 3, 3))
    np.save("in.npy", data_in)
    cli.ok([*argv, "--in", "in.npy", "--out", "v.npy", "--backend", "verilator"])
    cli.ok([*argv, "--in", "in.npy", "--out", "m.npy", "--backend", "model"])
    v, m = np.load("v.npy"), np.load("m.npy")
    assert np.isfinite(v).all()
    np.testing.assert_array_equal(v, m)
