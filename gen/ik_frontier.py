"""The IK pipeline's area / rate frontier: poses per second against LUT positions, one point per
architecture, and the straight line between the word-serial and the unrolled pipeline.

A point's rate is its placed Fmax over its period (cycles per pose, from its plan); its area the
LUT positions nextpnr placed (ECP5 ``TRELLIS_COMB``: logic LUTs, 2 per carry cell, LUT RAM).
The areas and Fmax of :data:`RECORDED` are the place-and-route results of docs/fpga.md (each with
the command that measured it), not a new run: placing an IK pipeline takes 30-95 minutes.
:func:`frontier` adds, for every point, the area the straight line from the serial to the
unrolled point needs for the same rate, and the point's area over it (the issue's yardstick: a
point within 2x of the line is on the frontier); :func:`frontier_table` prints it and
:func:`plot_frontier` draws it (matplotlib, the ``plot`` extra).
"""

from dataclasses import dataclass

from robocordic.hdl.errors import RobocordicError

__all__ = ["FrontierPoint", "RECORDED", "frontier", "frontier_table", "plot_frontier",
           "require_matplotlib"]


@dataclass(frozen=True)
class FrontierPoint:
    """One placed IK pipeline.

    Attributes
    ----------
    label : str
        Its name on the frontier (``serial``, ``shared``, ``unrolled``, ...).
    options : dict
        The plan's options: ``arch``, ``threads``, ``share``, ``internal_bits`` and, for digit
        PEs, ``period`` (as :func:`robocordic.gen.ik_plan.build_ik_plan` and ``CordicConfig`` take
        them).
    word_width : int
        Bits of the PEs' words (port width + internal bits).
    lut_positions : int
        LUT positions placed.
    fmax_mhz : float
        Placed Fmax.
    period : int
        Cycles per pose of the plan that was placed.
    source : str
        The command that placed it, and when.
    """

    label: str
    options: dict
    word_width: int
    lut_positions: int
    fmax_mhz: float
    period: int
    source: str

    @property
    def poses_per_s(self):
        return self.fmax_mhz * 1e6 / self.period


#: The IK pipelines placed in docs/fpga.md ("IK pipeline, 24-bit ports"), ECP5-85 speed grade 6.
RECORDED = (
    FrontierPoint("shared", {"arch": "serial", "threads": 2, "share": 2, "internal_bits": 0}, 24,
                  21_077, 100.5, 150,
                  "robocordic synth ik --arch serial --threads 2 --share 2 --router router2 --timing-weight 10 --no-timing-ripup --seed 2 "
                  "--late 6.67 --internal-bits 0 --io bare-shell (2026-12-23)"),
    FrontierPoint("serial", {"arch": "serial", "threads": 1, "share": 1, "internal_bits": 0}, 24,
                  27_509, 101.6, 75,
                  "robocordic synth ik --arch serial --router router2 --timing-weight 10 --no-timing-ripup --internal-bits 0 --io bare-shell (2026-12-23)"),
    FrontierPoint("digit P=4", {"arch": "digit", "threads": 1, "share": 1, "internal_bits": 3,
                                "period": 4}, 27,
                  70_085, 76.2, 4,
                  "robocordic synth ik --arch digit --period 4 --router router2 --timing-weight 10 --no-timing-ripup --io bare-shell (2026-12-24)"),
    FrontierPoint("digit P=8", {"arch": "digit", "threads": 1, "share": 1, "internal_bits": 3,
                                "period": 8}, 27,
                  53_614, 90.1, 8,
                  "robocordic synth ik --arch digit --period 8 --router router2 --timing-weight 10 --no-timing-ripup --io bare-shell (2026-12-24)"),
    FrontierPoint("shared digit P=46", {"arch": "digit", "threads": 2, "share": 2, "internal_bits": 3,
                                        "period": 46}, 27,
                  23_192, 161.8, 46,
                  "robocordic synth ik --arch digit --period 46 --freq 150 (2026-12-24)"),
    FrontierPoint("unrolled", {"arch": "unrolled", "threads": 1, "share": 1, "internal_bits": 3}, 27,
                  71_029, 87.5, 1,
                  "robocordic synth ik --arch unrolled --router router2 --timing-weight 10 --no-timing-ripup --io bare-shell (2026-12-23)"),
)


def frontier(points, low="serial", high="unrolled"):
    """Rows of the frontier, by rate: every point with ``poses_per_s``, ``poses_per_s_per_lut``
    and, when its rate lies between those of ``low`` and ``high`` (labels), ``line_lut`` -- the
    LUT positions of the straight line from ``low`` to ``high`` at its rate -- and
    ``area_over_line`` (its LUT positions over ``line_lut``); both ``None`` outside that range.

    Raises :class:`RobocordicError` when ``low`` or ``high`` is not among the points, or when
    ``high`` is not both faster and larger than ``low``.
    """
    points = list(points)
    by_label = {p.label: p for p in points}
    for name in (low, high):
        if name not in by_label:
            raise RobocordicError(f"frontier: no point labelled {name!r} (points: "
                                  f"{', '.join(by_label) or 'none'})")
    a, b = by_label[low], by_label[high]
    if not (b.poses_per_s > a.poses_per_s and b.lut_positions > a.lut_positions):
        raise RobocordicError(f"frontier: {high!r} must be faster and larger than {low!r}")
    slope = (b.lut_positions - a.lut_positions) / (b.poses_per_s - a.poses_per_s)
    rows = []
    for p in sorted(points, key=lambda p: (p.poses_per_s, p.lut_positions)):
        inside = a.poses_per_s <= p.poses_per_s <= b.poses_per_s
        line = a.lut_positions + slope * (p.poses_per_s - a.poses_per_s) if inside else None
        rows.append({"label": p.label, "options": dict(p.options), "word_width": p.word_width,
                     "lut_positions": p.lut_positions, "fmax_mhz": p.fmax_mhz, "period": p.period,
                     "poses_per_s": p.poses_per_s,
                     "poses_per_s_per_lut": p.poses_per_s / p.lut_positions,
                     "line_lut": line, "area_over_line": None if line is None else p.lut_positions / line,
                     "source": p.source})
    return rows


def frontier_table(rows):
    """The frontier as text: one line per point, then where each point's figures come from."""
    lines = [f"{'point':<17} {'words':>5} {'LUT pos.':>9} {'Fmax MHz':>9} {'cycles':>6} "
             f"{'poses/s':>12} {'per LUT':>8} {'line LUT':>9} {'area/line':>9}"]
    for r in rows:
        line = "-" if r["line_lut"] is None else f"{r['line_lut']:,.0f}"
        ratio = "-" if r["area_over_line"] is None else f"{r['area_over_line']:.2f}"
        lines.append(f"{r['label']:<17} {r['word_width']:>5} {r['lut_positions']:>9,} "
                     f"{r['fmax_mhz']:>9.1f} {r['period']:>6} {r['poses_per_s']:>12,.0f} "
                     f"{r['poses_per_s_per_lut']:>8.1f} {line:>9} {ratio:>9}")
    lines.append("(LUT positions and Fmax: the place-and-route results of docs/fpga.md, not a new "
                 "run; 'line LUT': the straight line from serial to unrolled at the point's rate)")
    for r in rows:
        lines.append(f"  {r['label']}: {r['source']}")
    return "\n".join(lines)


def require_matplotlib(option="--plot"):
    """matplotlib's ``pyplot`` (Agg backend), or :class:`RobocordicError` naming ``option`` and the
    extra that installs it."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise RobocordicError(f"{option} needs matplotlib: pip install -e '.[plot]'") from None
    return plt


def plot_frontier(rows, path, low="serial", high="unrolled", title="IK pipeline, ECP5-85"):
    """A PNG of ``rows`` (:func:`frontier`): poses/s against LUT positions, each point labelled,
    the straight line from ``low`` to ``high`` and the line of twice its area.  Returns ``path``."""
    plt = require_matplotlib()
    from matplotlib.ticker import FuncFormatter
    by_label = {r["label"]: r for r in rows}
    fig, ax = plt.subplots(figsize=(8, 5))
    a, b = by_label[low], by_label[high]
    ax.plot([a["lut_positions"], b["lut_positions"]], [a["poses_per_s"] / 1e6, b["poses_per_s"] / 1e6],
            "k--", lw=1, label=f"straight line {low} - {high}")
    ax.plot([2 * a["lut_positions"], 2 * b["lut_positions"]],
            [a["poses_per_s"] / 1e6, b["poses_per_s"] / 1e6], "k:", lw=1,
            label="twice the line's area")
    widest = max(r["lut_positions"] for r in rows)
    for k, r in enumerate(sorted(rows, key=lambda r: r["lut_positions"])):
        x, y = r["lut_positions"], r["poses_per_s"] / 1e6
        ax.plot(x, y, "o", ms=7)
        right = x == widest                     # the widest point's label to its left
        ax.annotate(f"{r['label']}: {y:.2f} M poses/s\n{x:,} LUT, {r['word_width']}-bit words",
                    (x, y), textcoords="offset points", fontsize=8,
                    xytext=(-8 if right else 6, -24 if right else 8 + 22 * (k % 2)),
                    ha="right" if right else "left",
                    arrowprops={"arrowstyle": "-", "lw": 0.5})
    ax.set_xlabel("LUT positions placed (ECP5 TRELLIS_COMB)")
    ax.set_ylabel("poses per second (millions)")
    ax.set_xlim(0, 1.1 * widest)
    ax.set_ylim(0, 1.15 * max(r["poses_per_s"] for r in rows) / 1e6)
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v / 1000:g}k"))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"{title}: area / rate frontier (placed Fmax / period; docs/fpga.md)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
