"""The IK area / rate frontier (gen.ik_frontier): rates, the straight line between the serial and
the unrolled point, the recorded points against docs/fpga.md, the plot and ``bench ik --plot``."""

import re
import sys
from pathlib import Path

import pytest

from robocordic.gen.ik_frontier import RECORDED, FrontierPoint, frontier, frontier_table, plot_frontier
from robocordic.hdl.errors import RobocordicError

ROOT = Path(__file__).resolve().parents[1]


def _point(label, lut, fmax, period):
    return FrontierPoint(label, {"arch": "serial", "threads": 1, "share": 1, "internal_bits": 0}, 24,
                         lut, fmax, period, "made up")


def test_line_between_serial_and_unrolled():
    # serial 1 M poses/s in 10,000 LUT, unrolled 100 M in 50,000: the line needs 10,000 + 40,000 *
    # (r - 1 M) / 99 M LUT positions at rate r
    points = [_point("unrolled", 50_000, 100.0, 1), _point("serial", 10_000, 100.0, 100),
              _point("mid", 45_000, 100.0, 2), _point("slow", 8_000, 50.0, 100)]
    rows = frontier(points)
    assert [r["label"] for r in rows] == ["slow", "serial", "mid", "unrolled"]      # by rate
    by = {r["label"]: r for r in rows}
    assert by["mid"]["poses_per_s"] == 50e6 and by["slow"]["poses_per_s"] == 0.5e6
    assert by["mid"]["line_lut"] == pytest.approx(10_000 + 40_000 * 49 / 99)
    assert by["mid"]["area_over_line"] == pytest.approx(45_000 / (10_000 + 40_000 * 49 / 99))
    assert by["serial"]["area_over_line"] == pytest.approx(1) == by["unrolled"]["area_over_line"]
    assert by["slow"]["line_lut"] is None and by["slow"]["area_over_line"] is None
    assert by["mid"]["poses_per_s_per_lut"] == pytest.approx(50e6 / 45_000)
    text = frontier_table(rows)
    assert re.search(r"^mid\s+24\s+45,000\s+100\.0\s+2\s+50,000,000\s+1111\.1\s+29,798\s+1\.51$", text,
                     re.M), text
    with pytest.raises(RobocordicError, match="no point labelled 'serial'"):
        frontier(points[2:])
    with pytest.raises(RobocordicError, match="'unrolled' must be faster and larger than 'serial'"):
        frontier([_point("serial", 10_000, 100.0, 1), _point("unrolled", 50_000, 100.0, 100)])


def test_recorded_points_are_those_of_docs_fpga():
    """Each recorded point's LUT positions and Fmax stand in the docs/fpga.md table row of its
    command, and its period in the row's throughput (1 per N cycles)."""
    table = (ROOT / "docs" / "fpga.md").read_text().split("### IK pipeline", 1)[1].split("\n\n")[1]
    for p in RECORDED:
        command = p.source.rsplit(" (", 1)[0]
        (row,) = [ln for ln in table.splitlines() if f"`{command}`" in ln]
        assert f"| {p.lut_positions:,} (" in row and f"| {p.fmax_mhz} MHz" in row, (p.label, row)
        assert f"1 per {p.period} cycle" in row.replace("1 per cycle", "1 per 1 cycle"), (p.label, row)


def test_plot_frontier_png(tmp_path):
    pytest.importorskip("matplotlib")
    import matplotlib.image
    path = plot_frontier(frontier(RECORDED), tmp_path / "frontier.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    height, width, _ = matplotlib.image.imread(path).shape
    assert (width, height) == (960, 600)                 # 8 x 5 in at 120 dpi


def test_bench_plot_needs_matplotlib(cli, monkeypatch, in_tmp):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # (import fails)
    err = cli.error(["bench", "ik", "--plot", "f.png"])
    assert "--plot needs matplotlib: pip install -e '.[plot]'" in err
    assert not (in_tmp / "build").exists()               # before any work


def test_bench_frontier_checks_todays_plans(tmp_path, capsys):
    """``bench ik``'s frontier: the table, the PNG, and a stale-point note exactly for the points
    whose plan takes another period today than the one placed."""
    pytest.importorskip("matplotlib")
    from robocordic.gen.commands.ik import _bench_frontier
    from robocordic.gen.ik_plan import build_ik_plan
    from robocordic.hdl.cordic_config import CordicConfig
    rows = _bench_frontier(tmp_path / "f.png")
    out = capsys.readouterr().out
    assert "area / rate frontier" in out and (tmp_path / "f.png").exists()
    for p in RECORDED:
        o = p.options
        plan = build_ik_plan(arch=o["arch"], share=o["share"], internal_bits=o["internal_bits"],
                             base_config=CordicConfig(architecture=o["arch"], threads=o["threads"]),
                             period=o.get("period"))
        (row,) = [r for r in rows if r["label"] == p.label]
        assert row["plan_period_today"] == plan.period
        assert (f"note: {p.label}: today's plan takes" in out) == (plan.period != p.period)
