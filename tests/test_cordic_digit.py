"""The digit PE (``architecture="digit"``, k = ``rotations_per_clock`` micro-rotations per clock).

RTL (Amaranth simulation) == bit-exact model bit for bit for k = 1, 2, 3 and n over functions and
modes (12-bit PEs; the 24-bit default rotation and vectoring PEs); the model of a digit PE ==
the unrolled PE's model (identical where z is not trimmed, on every unflagged output where it
is); latency and period measured == the properties, under back-pressure nothing lost; samples
spaced by any gap >= the period with no flow control; errors for a bad k.
"""

import json
from types import SimpleNamespace

import numpy as np
import pytest
from amaranth import sim
from amaranth.hdl import Signal, signed

from robocordic.gen.cli import main
from robocordic.gen.emit import emit_verilog
from robocordic.gen.cordic_eval import (full_range_codes, mismatches, model_mismatches, model_outputs, quantise,
                                        run_rtl, runtime_codes, sample_inputs, stimulus_rows)
from robocordic.hdl.cordic import CordicPE
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.cordic_digit import DigitBuilder, loop_lut_estimate
from robocordic.hdl.cordic_schedule import digit_groups
from robocordic.hdl.ecp5 import ECP5Tech
from robocordic.hdl.errors import RobocordicError
from robocordic.sim.bitexact.cordic import cordic_model, error_bound
from robocordic.sim.testbench import run_stream
from robocordic.sim.verilator import verilator_available

SMALL = dict(width=12, frac=8, iterations=12)


def _vectors(cfg, n, seed):
    rng = np.random.default_rng(seed)
    x, y, z = full_range_codes(cfg, n, rng, edge_fraction=0.25, magnitudes="log")
    sel = runtime_codes(cfg, n, rng)
    return x, y, z, sel, stimulus_rows(x, y, z, sel)


def _check(cfg, n, seed=0, **kw):
    x, y, z, sel, inputs = _vectors(cfg, n, seed)
    run = run_stream(CordicPE(cfg), inputs, seed=seed, **kw)
    bad = model_mismatches(cfg, run, x, y, z, sel)
    assert bad.size == 0, (cfg, inputs[bad[0]], run.outputs[bad[0]])
    return run


def _full_rate(cfg, run):
    """At full rate: every sample after exactly ``latency`` cycles, one every ``period``."""
    assert set(run.latencies) == {cfg.latency}
    assert set(np.diff(run.in_cycles)) == {cfg.period}


@pytest.mark.parametrize("k", [1, 2, 3, 12])
def test_circular_rotation_each_k(k):
    cfg = CordicConfig(**SMALL, architecture="digit", rotations_per_clock=k)
    assert cfg.period == -(-12 // k) and cfg.n_loop == 12
    _full_rate(cfg, _check(cfg, 16, seed=k))


@pytest.mark.parametrize("function, mode, k, extra", [
    ("circular", "vectoring", 2, {}),
    ("linear", "rotation", 3, {}),
    ("linear", "vectoring", 1, {}),
    ("hyperbolic", "rotation", 3, {"hyperbolic_extension": 1}),
    ("hyperbolic", "vectoring", 2, {"compensation": "none", "rounding": "truncate"}),
    ("runtime", "runtime", 3, {}),
    ("circular", "runtime", 5, {"correction": False}),
])
def test_functions_and_modes(function, mode, k, extra):
    cfg = CordicConfig(**SMALL, function=function, mode=mode, architecture="digit",
                       rotations_per_clock=k, **extra)
    _full_rate(cfg, _check(cfg, 16, seed=k))


@pytest.mark.parametrize("mode, k", [("rotation", 1), ("vectoring", 4)])
def test_default_24_bit(mode, k):
    cfg = CordicConfig(mode=mode, architecture="digit", rotations_per_clock=k)
    unrolled = CordicConfig(mode=mode)
    assert cfg.period == -(-unrolled.n_loop // k)
    assert cfg.latency <= unrolled.latency         # the same stages (no deep FIFO read register)
    _full_rate(cfg, _check(cfg, 10, seed=3))


@pytest.mark.parametrize("flow_control", ["credit", "stall"])
def test_back_pressure(flow_control):
    """Random valid / ready: nothing lost or duplicated, in order, never faster than the period."""
    cfg = CordicConfig(**SMALL, architecture="digit", rotations_per_clock=2, flow_control=flow_control)
    run = _check(cfg, 30, seed=5, in_valid_prob=0.7, out_ready_prob=0.4)
    assert min(np.diff(run.in_cycles)) >= cfg.period
    assert min(run.latencies) >= cfg.latency


def test_no_flow_control_any_gap_of_a_period():
    """``flow_control="none"``: samples offered with random gaps >= the period (exactly the
    period included) all come out after ``latency`` cycles, equal to the model."""
    cfg = CordicConfig(**SMALL, mode="vectoring", architecture="digit", rotations_per_clock=3,
                       flow_control="none")
    rng = np.random.default_rng(7)
    _feed(cfg, np.cumsum(cfg.period + rng.integers(0, 3, 24) * (rng.random(24) < 0.5)))


def _feed(cfg, starts):
    """The PE without flow control fed at the cycles ``starts``: each result ``latency``
    cycles after its sample, equal to the model."""
    pe = CordicPE(cfg)
    n = len(starts)
    x, y, z, _, inputs = _vectors(cfg, n, seed=7)
    outs = []

    async def bench(ctx):
        k = 0
        for cycle in range(int(starts[-1]) + cfg.latency + 2):
            feed = k < n and cycle == starts[k]
            if feed:
                for key, val in inputs[k].items():
                    ctx.set(pe.i.payload[key], val)
            ctx.set(pe.i.valid, int(feed))
            k += int(feed)
            _, _, valid, payload = await ctx.tick().sample(pe.o.valid, pe.o.payload)
            if valid:
                outs.append((cycle, payload.x, payload.y, payload.z, payload.invalid))

    simulator = sim.Simulator(pe)
    simulator.add_clock(1e-8)
    simulator.add_testbench(bench)
    simulator.run()
    assert [c for c, *_ in outs] == list(starts + cfg.latency)
    mx, my, mz, minv = cordic_model(cfg, x, y, z)
    assert [o[1:] for o in outs] == list(zip(mx.tolist(), my.tolist(), mz.tolist(), minv.astype(int).tolist()))


@pytest.mark.parametrize("k, function, mode", [(1, "circular", "rotation"), (2, "circular", "vectoring"),
                                               (3, "runtime", "runtime"), (12, "hyperbolic", "rotation")])
def test_two_threads(k, function, mode):
    """``threads=2``: shift and add in separate cycles, two samples per unit a cycle apart; at
    full rate two samples back to back every ``2 period`` cycles, ``latency`` = the unrolled
    stages + 2 n + 1 (+ 1 for the normalisation's priority stage, + 1 for its split shift
    with a 5-bit count, + 1 for a rotation PE's input registers before its fold)."""
    cfg = CordicConfig(**SMALL, function=function, mode=mode, architecture="digit",
                       rotations_per_clock=k, threads=2)
    one = cfg.replace(threads=1)
    pri = int("normalise_pri" in cfg.schedule.stages)           # (vectoring: its own stage)
    assert pri == int(cfg.schedule.normalise)
    split = int("normalise2b" in cfg.schedule.stages)
    assert split == int(cfg.schedule.normalise and (cfg.width - 2).bit_length() == 5)
    inputs = int(cfg.schedule.stages[0] == "fold0")
    assert inputs == int(cfg.modes == ("rotation",)) and "fold0" not in one.schedule.stages
    assert cfg.period == one.period and cfg.latency == one.latency + cfg.n_loop + 1 + pri + split + inputs
    run = _check(cfg, 16, seed=k)
    assert set(run.latencies) == {cfg.latency}
    assert set(np.diff(run.in_cycles)) == ({1} if cfg.period == 1 else {1, 2 * cfg.period - 1})


@pytest.mark.parametrize("function, width", [("circular", 16), ("hyperbolic", 18)])
def test_two_threads_wide_shifter(function, width):
    """A two-thread unit with a 5-bit shift select (vectoring, k = 1: shifts over 17 or more
    values): its barrel shifter a 4:1 level by 8, a 4:1 level by 2 and a 2:1 level by 1 (no
    ``L6MUX21`` on ECP5: the term register's input a LUT's; the normalisation's shifts with a
    5-bit count keep their 8:1 levels, one ``L6MUX21`` per bit); equal to the model (hyperbolic:
    with the ratio test's parts a stage late)."""
    cfg = CordicConfig(width=width, frac=width - 3, function=function, mode="vectoring",
                       architecture="digit", rotations_per_clock=1, threads=2)
    ops = cfg.schedule.loop_groups[0]
    shifts = [cfg.schedule.ops[i].shift for i in ops]
    assert (max(shifts) - min(shifts)).bit_length() == 5
    gate = emit_verilog(CordicPE(cfg), "top", platform=ECP5Tech())
    xw = cfg.schedule.xw
    # the normalisation's shift of x and y (xw bits) where its count has 5 bits (18 bits:
    # 0..16); the unit's x and y terms (xw + 1 bits) two PFUMX levels
    normalise = 2 * xw if (width - 2).bit_length() == 5 else 0
    assert gate.count("L6MUX21 ") == normalise
    assert gate.count("PFUMX ") >= 2 * 2 * (xw + 1) + 2 * normalise
    run = _check(cfg, 12, seed=3)
    assert set(run.latencies) == {cfg.latency}
    assert {o["invalid"] for o in run.outputs} == {0, 1}      # the domain flags exercised


@pytest.mark.parametrize("mode", ["vectoring", "runtime"])
def test_two_threads_zero_vector(mode):
    """The two-thread fold's zero test (x = y = 0 flags a circular vectoring sample invalid),
    its groups' flags registered and ANDed a stage later: equal to the model, (0, 0) flagged and
    its neighbours (one bit set in a single group of x or y) not."""
    cfg = CordicConfig(**SMALL, mode=mode, architecture="digit", rotations_per_clock=2, threads=2)
    x = np.array([0, 0, 1, 0, 1 << 9, 0, -1, 0, 300], dtype=np.int64)
    y = np.array([0, 1, 0, 1 << 9, 0, -1, 0, 0, -200], dtype=np.int64)
    z = np.zeros_like(x)
    sel = {"mode": np.ones(len(x), dtype=np.int64)} if mode == "runtime" else {}   # (1: vectoring)
    run = run_stream(CordicPE(cfg), stimulus_rows(x, y, z, sel), seed=2)
    assert model_mismatches(cfg, run, x, y, z, sel).size == 0
    flagged = [o["invalid"] for o in run.outputs]
    assert flagged[0] == 1 and flagged[7] == 1 and not any(flagged[1:7]) and flagged[8] == 0


def test_two_threads_ratio_boundary():
    """The two-thread hyperbolic ratio test on its boundary, ``b |y| = a |x|`` (the zero tests
    of ``a x -+ b y``, flags per group registered a stage before ``inv``), and ``d`` codes of y
    beyond it (d = 1, 4, 32, 256: the difference in each group of the zero tests' bits), both
    signs of x and y: equal to the model, the boundary valid, beyond it flagged."""
    cfg = CordicConfig(**SMALL, function="hyperbolic", mode="vectoring", architecture="digit",
                       rotations_per_clock=2, threads=2)
    a, b = cfg.schedule.hyp_ratio
    k = np.array([1, 3, 7, 20, 51, 90], dtype=np.int64)
    rows = [(sx, sy, d) for sx in (1, -1) for sy in (1, -1) for d in (0, 1, 4, 32, 256)]
    x = np.concatenate([sx * b * k for sx, _, _ in rows])
    y = np.concatenate([sy * (a * k + d) for _, sy, d in rows])
    z = np.zeros_like(x)
    run = run_stream(CordicPE(cfg), stimulus_rows(x, y, z), seed=4)
    assert model_mismatches(cfg, run, x, y, z).size == 0
    flagged = np.array([o["invalid"] for o in run.outputs]).reshape(len(rows), len(k))
    beyond = np.array([d > 0 for _, _, d in rows])
    assert flagged[beyond].all() and not flagged[~beyond].any()


@pytest.mark.parametrize("width", [16, 27])
def test_two_threads_normalisation_count(width):
    """The two-thread normalisation's count from its OR stage's groups (``_normalise_or`` ->
    ``_normalise_pri`` -> ``_normalise_count``), against ``max(lz(o) - 1, 0)`` (``w - 2`` for ``o = 0``) of the OR
    word ``o`` of the magnitudes computed here in Python: every top bit position, either sign."""
    cfg = CordicConfig(width=width, frac=width - 3, mode="vectoring", architecture="digit",
                       rotations_per_clock=2, threads=2)
    pe = CordicPE(cfg)
    pe._MustUse__silence = True                     # (only its builder's two stages are used)
    builder = DigitBuilder(pe)
    g, w = cfg.schedule.guard, cfg.width
    x, y = Signal(signed(cfg.schedule.xw)), Signal(signed(cfg.schedule.xw))
    groups = builder._normalise_or({"x": x, "y": y}, "t")
    count = builder._normalise_count(builder._normalise_pri(groups, "t"), "t")["s"]

    def expected(xv, yv):
        o = 0
        for v in (xv >> g, yv >> g):
            o |= ~v if v < 0 else v
        o &= (1 << w) - 1
        return max(w - o.bit_length() - 1, 0) if o else w - 2

    rng = np.random.default_rng(width)
    cases = [(0, 0)]
    for top in range(1, w + 1):
        for _ in range(6):
            xv = int(rng.integers(0, 1 << top)) * int(rng.choice([-1, 1]))
            yv = int(rng.integers(-(1 << top), 1 << top))
            cases.append((xv << g, (yv << g) + int(rng.integers(0, 1 << g))))
    got = []

    async def bench(ctx):
        for xv, yv in cases:
            ctx.set(x, xv)
            ctx.set(y, yv)
            got.append(ctx.get(count))

    simulator = sim.Simulator(builder.m)
    simulator.add_testbench(bench)
    simulator.run()
    assert got == [expected(xv, yv) for xv, yv in cases]
    assert len(set(got)) == w - 1                  # every count 0 .. w - 2


@pytest.mark.parametrize("flow_control", ["credit", "stall"])
def test_two_threads_back_pressure(flow_control):
    cfg = CordicConfig(**SMALL, architecture="digit", rotations_per_clock=2, threads=2,
                       flow_control=flow_control)
    run = _check(cfg, 30, seed=9, in_valid_prob=0.6, out_ready_prob=0.4)
    cycles = np.array(run.in_cycles)
    for parity in (0, 1):
        if flow_control == "credit":     # (stall: the parity steps in enabled cycles only)
            assert min(np.diff(cycles[cycles % 2 == parity])) >= 2 * cfg.period


@pytest.mark.parametrize("gap", ["odd", "double"])
def test_two_threads_uniform_rate(gap):
    """Without flow control a uniform stream works at any odd gap >= the period (consecutive
    samples alternate between the threads) and at any gap >= twice the period."""
    cfg = CordicConfig(**SMALL, architecture="digit", rotations_per_clock=3, threads=2,
                       flow_control="none")
    step = cfg.period | 1 if gap == "odd" else 2 * cfg.period
    _feed(cfg, 3 + step * np.arange(14))


@pytest.mark.parametrize("function, mode", [("circular", "rotation"), ("hyperbolic", "rotation"),
                                            ("runtime", "runtime")])
def test_model_equals_unrolled(function, mode):
    """The same integers as the unrolled PE: everywhere where z is not trimmed (vectoring,
    runtime mode), on every unflagged output of a fixed-rotation PE (z held per unit); the
    flags always; and the same error bound."""
    base = CordicConfig(function=function, mode=mode)
    rng = np.random.default_rng(11)
    n = 20_000
    x, y, z = full_range_codes(base, n, rng, edge_fraction=0.1, magnitudes="log")
    sel = {k: v for k, v in runtime_codes(base, n, rng).items()}
    ref = cordic_model(base, x, y, z, **sel)
    for k in (1, 3, base.n_loop):
        cfg = base.replace(architecture="digit", rotations_per_clock=k)
        out = cordic_model(cfg, x, y, z, **sel)
        assert np.array_equal(out[3], ref[3])
        ok = ~ref[3] if mode == "rotation" else np.ones(n, bool)
        for a, b in zip(out[:3], ref[:3]):
            assert np.array_equal(a[ok], b[ok])
        for f in cfg.functions:
            for md in cfg.modes:
                assert error_bound(cfg, f, md) == error_bound(base, f, md)


def test_groups_and_unrolled_degenerate():
    assert digit_groups(14, 4) == [4, 4, 3, 3] and digit_groups(14, 14) == [1] * 14
    cfg = CordicConfig(architecture="digit", rotations_per_clock=14, flow_control="none")
    assert (cfg.period, cfg.latency) == (1, CordicConfig(flow_control="none").latency)
    assert cfg.schedule.loop_groups == tuple((i,) for i in range(14))


@pytest.mark.parametrize("fields, match", [
    ({"architecture": "digit", "rotations_per_clock": 0}, r"rotations_per_clock must be an integer >= 1"),
    ({"architecture": "digit", "rotations_per_clock": 15}, r"rotations_per_clock must be an integer in 1\.\.14"),
    ({"architecture": "digit", "mode": "vectoring", "rotations_per_clock": 25}, r"in 1\.\.24"),
    ({"architecture": "digit", "rotations_per_clock": True}, r"rotations_per_clock"),
    ({"architecture": "serial", "rotations_per_clock": 2}, r"rotations_per_clock=2 needs architecture='digit'"),
    ({"architecture": "digit", "compensation": "interleaved"}, r"compensation='interleaved'"),
    ({"architecture": "digit", "stages_per_register": 2}, r"stages_per_register=2"),
    ({"architecture": "unrolled", "threads": 2}, r"threads=2 needs architecture='serial' or 'digit'"),
])
def test_bad_fields(fields, match):
    with pytest.raises(RobocordicError, match=match):
        CordicConfig(**fields)


@pytest.mark.parametrize("argv, message", [
    (["--arch", "digit", "--rotations-per-clock", "15"], "--rotations-per-clock must be in 1..14"),
    (["--rotations-per-clock", "2"], "--rotations-per-clock 2 applies to --arch digit"),
    (["--arch", "digit", "--compensation", "interleaved"], "--compensation interleaved needs"),
])
def test_cli_errors(argv, message, capsys, tmp_path):
    assert main(["verilog", "cordic", *argv, "-o", str(tmp_path / "d.v")]) == 2
    assert message in capsys.readouterr().err


class _Placed:
    """What ``bench cordic`` reads of a placed design (a stand-in for the minute of P&R)."""

    def __init__(self, k):
        self.cells, self.fmax_mhz, self.log_dir = 900 + k, 100.0, "build/synth/x"
        self.resources = {"lut": {"used": 500 + 100 * k}}
        self.cell_types = {"MULT18X18D": 2}


@pytest.mark.filterwarnings("ignore:.*created but never used")    # the PEs the stand-in does not build
def test_bench_dial(in_tmp, cli, monkeypatch):
    """``bench cordic --rotations-per-clock``: per k the simulated period and latency equal to
    the config's, samples/s = Fmax / period, per LUT position, and against seqcordic's
    93 MHz / 28 cycles / 1,267 LUT positions."""
    placed = []
    monkeypatch.setattr("robocordic.gen.commands.cordic.synthesize",
                        lambda pe, tag, **kw: placed.append(pe.config) or _Placed(pe.config.rotations_per_clock))
    out = cli.ok(["bench", "cordic", *("--width 12 --frac 8 --iterations 12".split()), "--quick",
                  "--samples", "500", "--rtl-samples", "6", "--rotations-per-clock", "1,3", "--quiet",
                  "--dial-threads", "1,2"])
    report = json.loads((in_tmp / "build" / "bench" / "cordic.json").read_text())
    pairs = [(1, 1), (1, 3), (2, 1), (2, 3)]
    assert [(c.architecture, c.threads, c.rotations_per_clock) for c in placed] == [("digit", *p) for p in pairs]
    assert "--rotations-per-clock 1,3 --dial-threads 1,2" in report["command"] and "x seqcordic" in out
    for row, (threads, k) in zip(report["dial"], pairs):
        assert row["threads"] == threads
        period = -(-12 // k)
        assert row["period_cycles"] == row["measured_period_cycles"] == period
        assert row["measured_latency_cycles"] == row["latency_cycles"] and row["rtl_matches_model"]
        assert row["samples_per_s"] == pytest.approx(100e6 / period)
        assert row["samples_per_s_per_lut"] == pytest.approx(100e6 / period / (500 + 100 * k))
        assert row["vs_seqcordic_per_lut"] == pytest.approx(row["samples_per_s_per_lut"] / (93e6 / 28 / 1267))
        assert row["max_lsb"] == report["accuracy"][0]["max_lsb"]


@pytest.mark.filterwarnings("ignore:.*created but never used")
@pytest.mark.parametrize("dial, message", [("0,2", "distinct integers >= 1"), ("2,2", "distinct"),
                                           ("a", "comma-separated list"),
                                           ("13", "--rotations-per-clock must be in 1..12")])
def test_bench_dial_errors(in_tmp, cli, dial, message, monkeypatch, capsys):
    monkeypatch.setattr("robocordic.gen.commands.cordic.synthesize", lambda *a, **kw: pytest.fail("synthesised"))
    argv = ["bench", "cordic", *("--width 12 --frac 8 --iterations 12".split()), "--quick", "--samples", "50",
            "--rtl-samples", "2", "--rotations-per-clock", dial]
    if message.startswith("--"):
        assert message in cli.error(argv)
    else:
        with pytest.raises(SystemExit):
            main(argv)
        assert message in capsys.readouterr().err


def test_loop_lut_estimate_against_placed():
    """The units' LUT estimate plus the PE's other stages (about 950 LUT positions at 24 bits
    with one thread, 1,100 with two) against the placed 24-bit rotation PEs of docs/cordic.md
    (``bench cordic --rotations-per-clock --dial-threads 1,2``): one thread within 3 % for
    k = 1..4, 12 % for k = 7; two threads within 3 %."""
    placed = {(1, 1): 1441, (1, 2): 1732, (1, 3): 2045, (1, 4): 2218, (1, 7): 3080,
              (2, 1): 1535, (2, 2): 1859, (2, 3): 2214, (2, 4): 2434, (2, 7): 2920}
    estimate = CordicPE.loop_lut_estimate.fget        # the property, without building a PE
    for (threads, k), luts in placed.items():
        cfg = CordicConfig(architecture="digit", rotations_per_clock=k, threads=threads)
        assert estimate(SimpleNamespace(config=cfg)) == loop_lut_estimate(cfg)
        tol = 0.03 if threads == 2 or k <= 4 else 0.12
        rest = 1100 if threads == 2 else 950
        assert abs(loop_lut_estimate(cfg) + rest - luts) <= tol * luts
    assert estimate(SimpleNamespace(config=CordicConfig())) is None


def test_verilog_under_verilator():
    """The emitted Verilog of a two-thread digit PE with runtime mode, under Verilator with random
    valid / ready: equal to the model (skipped without Verilator)."""
    if not verilator_available():
        pytest.skip("verilator not installed (apt-get install verilator)")
    cfg = CordicConfig(mode="runtime", architecture="digit", rotations_per_clock=3, threads=2)
    rng = np.random.default_rng(4)
    x, y, z, functions, modes = sample_inputs(cfg, 300, rng)
    xi, yi, zi = quantise(cfg, x, y, z)
    out, run = run_rtl(cfg, xi, yi, zi, functions, modes, simulator="verilator", seed=4,
                       in_valid_prob=0.7, out_ready_prob=0.6)
    assert len(mismatches(out, model_outputs(cfg, xi, yi, zi, functions, modes))) == 0
    assert min(run.latencies) == cfg.latency
