"""``bench dynamics``: the architectures side by side (gen.dynamics_compare), the multiplier bound against
a hand computation from opcount's counts, placed figures from a synth report, the JSON, the PNG and the
Pinocchio timing (gen.pinocchio_ref; skipped without the ref extra)."""

import importlib.util
import json
import os
from pathlib import Path

import pytest

from robocordic.gen.cli import main
from robocordic.gen.dynamics_compare import (RECORDED, dsps_per_product, find_synth_report, multiplier_bound,
                                             products_per_set)
from robocordic.gen.ne_dataflow import dataflow_plan
from robocordic.gen.pinocchio_ref import pinocchio_available
from robocordic.gen.robot import load_robot
from robocordic.sim.opcount import count_ne_base, count_rne_link

PUMA = load_robot("puma560")
HAVE_PIN = pinocchio_available()
HAVE_MPL = importlib.util.find_spec("matplotlib") is not None
DOCS = Path(__file__).resolve().parent.parent / "docs"


def _synth_report(path, design, fmax, lut, dsp=36, ebr=3, placed=True):
    """A synth report as ``robocordic synth ... --json`` writes it (the fields bench reads)."""
    data = {"design": design, "target": "ecp5-85", "placed": placed, "fmax_mhz": fmax if placed else None,
            "lut4": lut // 2, "dsp": dsp, "ebr": ebr,
            "resources": {"lut": {"used": lut, "available": 83640, "fraction": lut / 83640},
                          "dsp": {"used": dsp, "available": 156, "fraction": dsp / 156},
                          "ebr": {"used": ebr, "available": 208, "fraction": ebr / 208}}}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(data))
    return str(path)


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    """One ``bench dynamics`` run (in an empty directory: no build/synth reports): stages 2 placed from a
    --synth-json report, the others recorded; with a plot and Pinocchio when installed."""
    tmp = tmp_path_factory.mktemp("bench")
    synth = _synth_report(tmp / "s2.json", "dynamics-p8-w32-s2-cordic-router2", 50.0, 30000)
    argv = ["bench", "dynamics", "--states", "50", "--rtl-states", "1", "--json", str(tmp / "b.json"),
            "--synth-json", synth]
    if HAVE_MPL:
        argv += ["--plot", str(tmp / "b.png")]
    if HAVE_PIN:
        argv += ["--pinocchio-calls", "2000"]
    cwd = os.getcwd()
    os.chdir(tmp)
    try:
        assert main(argv) == 0
    finally:
        os.chdir(cwd)
    return tmp, json.loads((tmp / "b.json").read_text())


def test_multiplier_bound_by_hand():
    # opcount's products per set without external load: base NE serial, link NE
    base, link = count_ne_base(PUMA, "serial", external=False).mults, count_rne_link(PUMA, external=False).mults
    assert products_per_set(PUMA, "base NE") == base and products_per_set(PUMA, "link NE") == link
    assert (base, link) == (541, 296)
    # 32-bit products: 4 MULT18X18D each, 156 // 4 = 39 multipliers
    b = multiplier_bound(link, 32, 79.3)
    assert (b["dsps_per_product"], b["multipliers"]) == (4, 39)
    assert b["cycles_per_set"] == pytest.approx(296 / 39) and b["sets_per_s"] == pytest.approx(79.3e6 * 39 / 296)
    # 18 x 18: one DSP each, all 156
    b = multiplier_bound(link, 18, 100.0)
    assert (b["multipliers"], b["sets_per_s"]) == (156, pytest.approx(100e6 * 156 / 296))
    assert [dsps_per_product(w) for w in (8, 18, 19, 36, 37)] == [1, 1, 4, 4, 9]
    assert multiplier_bound(base, 32)["sets_per_s"] is None


def test_bench_array_report(bench):
    _tmp, report = bench
    assert {"cycles_per_torque_set", "pes", "max_rel_error", "sim_cycles_per_s", "mac_cycles", "overhead_cycles",
            "paper_multiplication_steps", "architectures", "pinocchio", "multiplier_bound"} <= set(report)
    assert report["pes"] == 8 and report["max_rel_error"] <= 1e-3 and report["rtl_bit_exact_with_model"]
    assert report["cycles_per_torque_set"] == report["mac_cycles"] + report["overhead_cycles"]
    assert report["mac_cycles"] <= report["paper_multiplication_steps"] == 197
    if not HAVE_PIN:
        assert "skipped" in report["pinocchio"]


def test_bench_json_rows(bench):
    _tmp, report = bench
    rows = {r["name"]: r for r in report["architectures"]}
    flow = dataflow_plan(PUMA)
    assert list(rows) == ["SIMD array, --stages 1", "SIMD array, --stages 2", "SIMD array, --stages 7",
                          f"NE dataflow, M = {flow.multipliers}"]
    keys = {"cycles_per_set", "latency_cycles", "latency_us", "fmax_mhz", "sets_per_s", "lut", "lut_fraction",
            "dsp", "ebr", "placed_source", "products_per_set", "multipliers_available", "bound_cycles_per_set",
            "bound_sets_per_s", "fraction_of_bound", "max_rel_error", "times_pinocchio"}
    for name, r in rows.items():
        assert keys <= set(r), name
        products = 296 if name.startswith("NE dataflow") else 541      # opcount: link NE, base NE serial
        assert r["products_per_set"] == products and r["multipliers_available"] == 156 // 4
        assert r["bound_cycles_per_set"] == pytest.approx(products / 39)
        assert r["fraction_of_bound"] == pytest.approx(products / 39 / r["cycles_per_set"])
        assert r["max_rel_error"] <= 1e-3 and r["overflowed_states"] == 0
        if r["fmax_mhz"] is None:
            assert r["sets_per_s"] is r["bound_sets_per_s"] is r["latency_us"] is None
            continue
        assert r["sets_per_s"] == pytest.approx(r["fmax_mhz"] * 1e6 / r["cycles_per_set"])
        assert r["fraction_of_bound"] == pytest.approx(r["sets_per_s"] / r["bound_sets_per_s"])
        assert r["latency_us"] == pytest.approx(r["latency_cycles"] / r["fmax_mhz"])
    df = rows[f"NE dataflow, M = {flow.multipliers}"]
    assert (df["cycles_per_set"], df["width"]) == (flow.initiation_interval, flow.width)
    assert df["cycles_per_set"] == -(-flow.n_mul // flow.multipliers)
    # the configured array (--stages 1) is the detailed report's: same cycles, same model error
    s1, s2, s7 = list(rows.values())[:3]
    assert s1["cycles_per_set"] == report["cycles_per_torque_set"] == 190
    assert s1["max_rel_error"] == report["max_rel_error"]
    # the RTL-measured first latency (CORDIC front end + array) is the row's latency
    assert s1["latency_cycles"] == report["rtl_first_latency_cycles"]
    assert s7["cycles_per_set"] == 219
    # stages 2 from the --synth-json report, the others from the recorded figures
    assert (s2["fmax_mhz"], s2["lut"], s2["dsp"], s2["ebr"]) == (50.0, 30000, 36, 3)
    assert s2["placed_source"].startswith("synth report") and not s2["placed_recorded"]
    assert s7["placed_recorded"] and s7["fmax_mhz"] == 79.3 and s7["sets_per_s"] == pytest.approx(79.3e6 / 219)


def test_bench_png(bench):
    if not HAVE_MPL:
        pytest.skip("matplotlib not installed (the plot extra)")
    tmp, _ = bench
    assert (tmp / "b.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_bench_pinocchio(bench):
    if not HAVE_PIN:
        pytest.skip("Pinocchio not installed (the ref extra)")
    _tmp, report = bench
    pin = report["pinocchio"]
    assert pin["calls"] == 2000 and pin["calls_per_s"] == pytest.approx(1 / pin["seconds_per_call"])
    assert 1e-8 < pin["seconds_per_call"] < 1e-3
    for r in report["architectures"]:
        expected = r["sets_per_s"] / pin["calls_per_s"] if r["sets_per_s"] else None
        assert r["times_pinocchio"] == pytest.approx(expected)


def test_recorded_figures_are_the_docs():
    """RECORDED holds the figures of docs/fpga.md's table (Fmax, LUT positions and share, DSP / EBR)."""
    text = (DOCS / "fpga.md").read_text()
    for design, p in RECORDED.items():
        assert f"{p.lut:,} ({100 * p.lut_fraction:.1f} %)" in text, design
        assert f"| {p.dsp} / {p.ebr} |" in text and f"{p.fmax_mhz} MHz" in text, design


def test_synth_report_lookup(tmp_path):
    root = tmp_path / "synth"
    design = "dynamics-p8-w32-s7-cordic"
    assert find_synth_report(design, root) is None
    _synth_report(root / f"{design}-per-quantity" / "summary.json", f"{design}-per-quantity", 90.0, 100)
    _synth_report(root / f"{design}-seed3" / "summary.json", f"{design}-seed3", 0, 100, placed=False)
    assert find_synth_report(design, root) is None        # another design; not placed
    old = _synth_report(root / f"{design}-router2" / "summary.json", f"{design}-router2", 70.0, 200)
    _synth_report(root / design / "summary.json", design, 80.0, 300)
    os.utime(old, (1, 1))
    found = find_synth_report(design, root)
    assert (found.fmax_mhz, found.lut) == (80.0, 300) and found.source.endswith("summary.json")
    # a seed sweep (newer): its best seed, from that seed's summary.json or else its row
    sweep = root / f"{design}-router2-seed4"
    _synth_report(sweep / "seed2" / "summary.json", design, 85.0, 310, dsp=34, ebr=4)
    runs = [{"seed": 1, "fmax_mhz": 84.0, "lut_positions": 305, "log_dir": str(sweep / "seed1")},
            {"seed": 2, "fmax_mhz": 85.0, "lut_positions": 310, "log_dir": str(sweep / "seed2")}]
    data = {"design": design, "runs": runs, "best_seed": 2, "synthesis": {"dsp": 34, "ebr": 4}}
    (sweep / "seeds.json").write_text(json.dumps(data))
    found = find_synth_report(design, root)
    assert (found.fmax_mhz, found.lut, found.dsp) == (85.0, 310, 34) and "best seed 2 of 2" in found.source
    (sweep / "seeds.json").write_text(json.dumps(dict(data, best_seed=1)))
    assert (find_synth_report(design, root).fmax_mhz, find_synth_report(design, root).ebr) == (84.0, 4)


@pytest.mark.parametrize("extra,words", [
    (["--plot", "x.svg"], ["--plot", ".png"]),
    (["--pinocchio-calls", "-1"], ["--pinocchio-calls", ">= 0", "not -1"]),
    (["--synth-json", "missing.json"], ["--synth-json", "missing.json", "not a readable"]),
    (["--synth-json", "@unplaced"], ["not placed"]),
    (["--synth-json", "@other"], ["dynamics-p8-w24-s1-cordic", "none of the architectures"]),
    (["--synth-json", "@pq"], ["per-quantity-router2", "none of the architectures"]),
    (["--multipliers", "16,0"], ["--multipliers", "1..512", "'16,0'"]),
    (["--dataflow-width", "40"], ["--dataflow-width", "8..32", "not 40"]),
    (["--multipliers", "4,16", "--dataflow-cluster", "6"], ["--dataflow-cluster", "0..4", "not 6"]),
])
def test_bench_errors(tmp_path, capsys, extra, words):
    _synth_report(tmp_path / "unplaced.json", "dynamics-p8-w32-s1-cordic", 0, 100, placed=False)
    _synth_report(tmp_path / "other.json", "dynamics-p8-w24-s1-cordic", 60.0, 100)
    _synth_report(tmp_path / "pq.json", "dynamics-p8-w32-s1-cordic-per-quantity-router2", 60.0, 100)
    extra = [str(tmp_path / f"{e[1:]}.json") if e.startswith("@") else e for e in extra]
    assert main(["bench", "dynamics", "--json", str(tmp_path / "b.json")] + extra) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert not (tmp_path / "b.json").exists()


def test_pinocchio_calls_without_pinocchio(tmp_path, capsys, monkeypatch):
    import robocordic.gen.commands.simd as simd_cli
    monkeypatch.setattr(simd_cli, "pinocchio_available", lambda: False)
    assert main(["bench", "dynamics", "--pinocchio-calls", "10", "--json", str(tmp_path / "b.json")]) == 2
    assert "robocordic[ref]" in capsys.readouterr().err


@pytest.mark.parametrize("router, placer, speed, seed, extra, weight", [
    ("router1", "heap", None, 1, [], 10), ("router2", "static", None, 2, [], None),
    ("router2", "static", 8, 3, ["--router2-heatmap", "h"], None), ("router1", "static", None, 1, [], None),
    ("router2", "heap", 7, 4, ["--router2-heatmap", "h"], 30)])
@pytest.mark.parametrize("ripup, pin", [(False, None), (True, "G2"), (False, "A9")])
def test_same_design_matches_every_flow_tag(router, placer, speed, seed, extra, weight, ripup, pin):
    """``bench dynamics`` finds a placed run under any log-directory suffix the synth command
    gives its ``--io`` and flow options (``_flow_tag``), and not another design's."""
    from argparse import Namespace
    from robocordic.gen.commands.fpga import _flow_tag
    from robocordic.gen.dynamics_compare import same_design
    args = Namespace(router=router, placer=placer, speed=speed, seed=seed, nextpnr_args=" ".join(extra),
                     timing_weight=weight, timing_ripup=ripup, clock_pin=pin)
    design = "dynamics-dataflow-puma560-m24-w26-c6-cordic"
    for io in ("", "-iodirect", "-ioshell", "-iobare-shell"):      # (synth's "-io{--io}", not auto)
        assert same_design(design + io + _flow_tag(args), design)
    assert not same_design(design + "-per-quantity" + _flow_tag(args), design)


def test_link_cluster_architecture_row():
    from robocordic.gen.dynamics_compare import dataflow_architecture
    from robocordic.gen.ne_dataflow import dataflow_plan
    from robocordic.gen.robot import load_robot
    robot = load_robot("puma560")
    arch = dataflow_architecture(robot, multipliers=24, width=26, cluster="links")
    plan = dataflow_plan(robot, multipliers=24, width=26, cluster="links")
    assert arch.name.endswith("link clusters") and "--cluster links" in arch.options
    assert arch.cycles_per_set == plan.ii > dataflow_plan(robot, multipliers=24, width=26).ii
    # the synth command's design name of that plan, so its placed figures are found
    assert ".".join(map(str, plan.cluster)) in arch.synth_design
