"""Torque-set architectures side by side: throughput, latency, device share, the multiplier bound,
accuracy against the float64 golden model and Pinocchio's software rate (``bench dynamics``).

An architecture is a small record (:class:`Architecture`): its name, the formulation it runs, cycles
per torque set (initiation interval), latency, operand width, products per set, a function computing
torques, and where its placed figures come from.  :func:`architectures` lists those of a robot;
adding one is a record built from its plan.

The **multiplier bound** (:func:`multiplier_bound`): an LFE5U-85 has 156 ``MULT18X18D``; a product of
``W``-bit operands takes ``ceil(W / 18)^2`` of them (1 up to 18 x 18, 4 up to 36 x 36), so at one
product per multiplier per cycle a set of ``P`` products (``robocordic opcount`` for the formulation,
without external load: the architectures take none) needs at least ``P / floor(156 / DSPs per product)``
cycles, and the throughput is at most ``Fmax`` over that.  The ratio of an architecture to its bound
is that bound's cycles per set over the architecture's (the same Fmax on both sides).

Placed figures (Fmax, LUT positions, DSP, EBR) come from the report the synth command writes
(``robocordic synth dynamics ... --json FILE``, or ``build/synth/<design>/summary.json``), else from
the figures recorded in docs/fpga.md (:data:`RECORDED`); each row says which.
"""

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from robocordic.gen.program import dynamics_outputs
from robocordic.gen.dynamics_eval import dynamics_for, relative_error, torque_codes
from robocordic.gen.ne_dataflow import DEFAULT_MULTIPLIERS, DEFAULT_WIDTH, dataflow_plan, dataflow_torques, synth_tag
from robocordic.gen.testrobots import random_states
from robocordic.hdl.dataflow import core_latency
from robocordic.hdl.dataflow_dynamics import DataflowDynamics
from robocordic.hdl.errors import RobocordicError
from robocordic.hdl.simd_dynamics import THETA_STAGES, cordic_config_for
from robocordic.hdl.simd_isa import PE_PIPELINES
from robocordic.sim.golden.dynamics import ne_base
from robocordic.sim.opcount import count_ne_base, count_rne_link

__all__ = ["DEVICE", "DEVICE_MULTIPLIERS", "DEVICE_LUTS", "DSP_OPERAND_BITS", "Placed", "RECORDED",
           "Architecture", "dsps_per_product", "multiplier_bound", "products_per_set", "array_architecture",
           "dataflow_architecture", "architectures", "same_design", "read_synth_report", "find_synth_report",
           "placed_figures", "architecture_row", "compare", "plot_compare"]

#: The device of the bound and of the device shares.
DEVICE = "LFE5U-85"
#: 18 x 18 multipliers (MULT18X18D) on the LFE5U-85.
DEVICE_MULTIPLIERS = 156
#: LUT positions (TRELLIS_COMB) on the LFE5U-85: the device share's denominator.
DEVICE_LUTS = 83640
#: Operand bits of one MULT18X18D.
DSP_OPERAND_BITS = 18


@dataclass(frozen=True)
class Placed:
    """Placed-design figures of an architecture: Fmax (MHz), LUT positions (and their share of the
    device), DSPs, EBRs, and where they come from (a report file or the recorded table)."""
    fmax_mhz: float
    lut: int
    lut_fraction: float
    dsp: int
    ebr: int
    source: str
    recorded: bool


def _recorded(fmax, lut, dsp, ebr, command):
    return Placed(fmax, lut, lut / DEVICE_LUTS, dsp, ebr, f"recorded in docs/fpga.md ({command})", True)


#: Placed figures recorded in docs/fpga.md (Yosys 0.71, nextpnr 0.11.1; seed 1 unless the command
#: gives one), by the synth command's design name.
RECORDED = {
    "dynamics-p8-w32-s1-cordic": _recorded(17.2, 21646, 34, 2,
                                           "robocordic synth dynamics --router router2 --freq 30 --io bare-shell"),
    "dynamics-p8-w32-s7-host": _recorded(57.9, 19755, 32, 2, "robocordic synth dynamics --stages 7 --trig host "
                                         "--router router2 --freq 60 --io bare-shell"),
    "dynamics-p8-w32-s7-cordic": _recorded(79.3, 21900, 34, 4, "robocordic synth dynamics --stages 7 --freq 60 "
                                           "--io bare-shell"),
    "dynamics-dataflow-puma560-m24-w26-c4.5.7.3.5-a1.1.2.1.1-fma-cordic": _recorded(
        86.7, 25178, 100, 0, "robocordic synth dynamics-dataflow --multipliers 24 --width 26 --cluster links "
        "--fuse --freq 60 --seed 3 --clock-pin G2 --router router1"),
}


@dataclass(frozen=True)
class Architecture:
    """One torque-set architecture as ``bench dynamics`` compares it.

    ``torques(q, qd, qdd) -> (tau, overflow)`` computes torque sets with the architecture's bit-exact
    model; ``synth_design`` is the design name the synth command gives its report (None: none yet).
    """
    name: str
    formulation: str                 # "base NE" or "link NE" (the opcount row the bound uses)
    cycles_per_set: int              # initiation interval
    latency_cycles: int              # one set, input to output, idle
    width: int                       # operand bits of the products
    products: int                    # multiplications per set (opcount)
    torques: Callable
    synth_design: str = None
    options: str = ""                # the synth command that places it, and notes (for the output)


def dsps_per_product(width):
    """``MULT18X18D`` per product of two ``width``-bit operands: 1 up to 18 bits, 4 up to 36, 9 up to 54."""
    if not isinstance(width, int) or width < 1:
        raise RobocordicError(f"operand width must be a positive number of bits, not {width!r}")
    return math.ceil(width / DSP_OPERAND_BITS) ** 2


def multiplier_bound(products, width, fmax_mhz=None, multipliers=DEVICE_MULTIPLIERS):
    """The throughput bound of a set of ``products`` ``width``-bit products on ``multipliers`` DSPs.

    Returns ``{"dsps_per_product", "multipliers", "cycles_per_set", "sets_per_s"}`` (``sets_per_s``
    None without ``fmax_mhz``).
    """
    if products < 1:
        raise RobocordicError(f"products per set must be >= 1, not {products}")
    per = dsps_per_product(width)
    avail = multipliers // per
    if avail < 1:
        raise RobocordicError(f"{width}-bit products take {per} DSPs each, more than the {multipliers} there are")
    cycles = products / avail
    return {"dsps_per_product": per, "multipliers": avail, "cycles_per_set": cycles,
            "sets_per_s": None if fmax_mhz is None else fmax_mhz * 1e6 / cycles}


def products_per_set(robot, formulation):
    """Multiplications of one torque set without external load (``robocordic opcount --no-external``):
    ``"base NE"`` the base-coordinate NE with serial recurrences, ``"link NE"`` Luh-Walker-Paul's."""
    if formulation == "base NE":
        return count_ne_base(robot, "serial", external=False).mults
    if formulation == "link NE":
        return count_rne_link(robot, external=False).mults
    raise RobocordicError(f"formulation must be 'base NE' or 'link NE', not {formulation!r}")


def array_architecture(robot, *, pes, width, stages, formats="uniform", trig="cordic", products=None):
    """The SIMD array (:mod:`robocordic.hdl.simd`, with the CORDIC front end for ``trig="cordic"``) as
    an :class:`Architecture`: one torque set at a time, ``program.cycles`` per set."""
    program = dynamics_for(robot, pes, width, stages=stages, formats=formats)
    latency = program.latency
    if trig == "cordic":                 # the front end's first sample (hdl.simd_dynamics)
        latency += robot.n + cordic_config_for(program).latency + 2 + THETA_STAGES

    def torques(q, qd, qdd):
        out, ovf, _ = torque_codes(program, robot, q, qd, qdd, rtl=False, trig=trig)
        return dynamics_outputs(program, robot, out), np.asarray(ovf, dtype=bool)

    design = f"dynamics-p{pes}-w{width}-s{stages}-{trig}" + ("" if formats == "uniform" else f"-{formats}")
    opts = f"synth dynamics --pes {pes} --width {width} --stages {stages} --formats {formats} --trig {trig}"
    return Architecture(name=f"SIMD array, --stages {stages}", formulation="base NE",
                        cycles_per_set=program.cycles, latency_cycles=latency, width=width,
                        products=products_per_set(robot, "base NE") if products is None else products,
                        torques=torques, synth_design=design, options=opts)


def architectures(robot, *, pes, width, formats="uniform", trig="cordic", dataflow_multipliers=(DEFAULT_MULTIPLIERS,),
                  dataflow_width=DEFAULT_WIDTH, dataflow_cluster=None, dataflow_fuse=False):
    """The architectures of ``robot``: the SIMD array at each PE pipeline (``--stages``) with the given
    array options, then the link-NE dataflow pipeline with each of ``dataflow_multipliers`` (and
    ``dataflow_cluster`` and ``dataflow_fuse``, :func:`robocordic.gen.ne_dataflow.dataflow_plan`'s
    ``cluster`` and ``fuse``); ``trig``
    (``"cordic"``: the CORDIC front end in front of each, ``"host"``: cos/sin as inputs) for all."""
    base = products_per_set(robot, "base NE")
    archs = [array_architecture(robot, pes=pes, width=width, stages=s, formats=formats, trig=trig, products=base)
             for s in sorted(PE_PIPELINES)]
    link = products_per_set(robot, "link NE")
    archs += [dataflow_architecture(robot, multipliers=m, width=dataflow_width, trig=trig, products=link,
                                    cluster=dataflow_cluster, fuse=dataflow_fuse) for m in dataflow_multipliers]
    return archs


def dataflow_architecture(robot, *, multipliers=DEFAULT_MULTIPLIERS, width=DEFAULT_WIDTH, trig="cordic",
                          products=None, cluster=None, fuse=False):
    """The modulo-scheduled link-NE pipeline (:func:`robocordic.gen.ne_dataflow.dataflow_plan`) as an
    :class:`Architecture`: with ``trig="cordic"`` the whole
    :class:`robocordic.hdl.dataflow_dynamics.DataflowDynamics` (joint states in, the CORDIC front end's
    cos/sin), with ``"host"`` the :class:`robocordic.hdl.dataflow.DataflowCore` alone (cos/sin as
    inputs); their initiation interval and latency."""
    plan = dataflow_plan(robot, multipliers=multipliers, width=width, cluster=cluster, fuse=fuse)
    if trig == "cordic":
        unit = DataflowDynamics(plan, robot)
        unit._MustUse__silence = True    # read for its interval and latency, never elaborated
        interval, latency = unit.initiation_interval, unit.latency
    elif trig == "host":
        interval, latency = plan.initiation_interval, core_latency(plan)
    else:
        raise RobocordicError(f"trig must be 'cordic' or 'host', not {trig!r}")

    def torques(q, qd, qdd):
        return dataflow_torques(plan, robot, q, qd, qdd, trig=trig)

    links = isinstance(plan.cluster, (tuple, dict))
    name = (f"NE dataflow, M = {plan.multipliers}" + ("" if plan.width == DEFAULT_WIDTH else f", {plan.width}-bit")
            + (", link clusters" if links else "") + (", multiply-adds" if fuse else ""))
    return Architecture(name=name, formulation="link NE", cycles_per_set=interval, latency_cycles=latency,
                        width=plan.width,
                        products=products_per_set(robot, "link NE") if products is None else products,
                        torques=torques, synth_design=synth_tag(plan, trig),
                        options=f"synth dynamics-dataflow --multipliers {plan.multipliers} --width {plan.width} "
                                f"--cluster {'links' if links else plan.cluster}{' --fuse' if fuse else ''} --trig {trig}; "
                                f"{plan.adders} adders, {plan.n_mul} multiplications + "
                                f"{plan.n_add} additions scheduled, core interval {plan.initiation_interval}")


# --- placed figures -----------------------------------------------------------------------------------

#: What the synth command appends to a design name for its flow options (gen.commands.fpga._flow_tag).
_FLOW_SUFFIX = re.compile(r"(-nofp)?(-io(?:direct|shell|bare-shell))?(-router\w+)?(-tw\d+)?(-tmg)?(-clk[A-Z][0-9]+)?(-static)?(-speed\d+)?(-seed\d+)?(-pnr[0-9a-f]{4})?")


def same_design(name, design):
    """True when report design ``name`` is ``design`` built with some flow options (``-router2``,
    ``-seed3``, ...; not another design such as ``<design>-per-quantity``)."""
    return name.startswith(design) and _FLOW_SUFFIX.fullmatch(name[len(design):]) is not None


def _placed_from(data, source):
    """``Placed`` of a placed synth report dict (``SynthReport.to_json``)."""
    res = data.get("resources", {})
    lut = res.get("lut", {})
    used = lambda key: int(res.get(key, {}).get("used", data.get(key, 0)))
    return Placed(float(data["fmax_mhz"]), int(lut.get("used", 0)),
                  float(lut.get("fraction", lut.get("used", 0) / DEVICE_LUTS)), used("dsp"), used("ebr"), source, False)


def _best_of_sweep(data, path):
    """The best seed of a seed sweep (``seeds.json``, or ``synth --seeds ... --json``): its own
    ``summary.json`` when there, else its row with the synthesis' DSP and EBR counts."""
    best = next((r for r in data.get("runs", []) if r.get("seed") == data.get("best_seed")), None)
    if best is None or best.get("fmax_mhz") is None:
        raise RobocordicError(f"--synth-json {path}: the seed sweep of {data['design']} has no placed run")
    source = f"seed sweep {path}, best seed {best['seed']} of {len(data['runs'])}"
    run = Path(best.get("log_dir") or "") / "summary.json"
    if best.get("log_dir") and run.is_file():
        return _placed_from(json.loads(run.read_text()), source)
    syn = data.get("synthesis", {})
    lut = int(best.get("lut_positions") or 0)
    return Placed(float(best["fmax_mhz"]), lut, lut / DEVICE_LUTS, int(syn.get("dsp", 0)), int(syn.get("ebr", 0)),
                  source, False)


def read_synth_report(path):
    """A placed synth report (the JSON of ``robocordic synth ... --json``, a ``summary.json``, or a seed
    sweep's ``seeds.json``: its best seed): ``(design name, Placed)``.  Raises RobocordicError for an
    unreadable or unplaced report."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise RobocordicError(f"--synth-json {path}: not a readable synth report ({exc})") from None
    if not isinstance(data, dict) or "design" not in data:
        raise RobocordicError(f"--synth-json {path}: not a synth report (no 'design' field)")
    if "runs" in data and "best_seed" in data:
        return data["design"], _best_of_sweep(data, path)
    if not data.get("placed") or data.get("fmax_mhz") is None:
        raise RobocordicError(f"--synth-json {path}: {data['design']} was not placed and routed (no Fmax); "
                              f"run the synth command without --no-place")
    return data["design"], _placed_from(data, f"synth report {path}")


def find_synth_report(design, root=Path("build") / "synth"):
    """The newest placed report of ``design`` (any flow options) under ``root``: ``<design>*/summary.json``
    or a seed sweep's ``<design>*/seeds.json`` (its best seed); None when there is none."""
    found = []
    for name in ("summary.json", "seeds.json"):
        for path in Path(root).glob(f"{design}*/{name}"):
            if same_design(path.parent.name, design):
                try:
                    found.append((path.stat().st_mtime, read_synth_report(path)[1]))
                except RobocordicError:
                    continue             # synthesised only, or unreadable: not a placed figure
    return max(found, key=lambda t: t[0])[1] if found else None


def placed_figures(arch, reports=(), root=Path("build") / "synth"):
    """The placed figures of ``arch``: from ``reports`` (``(design, Placed)`` pairs, the files given),
    else the newest placed report under ``root``, else :data:`RECORDED`, else None."""
    if arch.synth_design is None:
        return None
    for design, placed in reports:
        if same_design(design, arch.synth_design):
            return placed
    return find_synth_report(arch.synth_design, root) or RECORDED.get(arch.synth_design)


# --- the comparison -----------------------------------------------------------------------------------

def architecture_row(arch, placed, rel_error, overflowed, pinocchio=None):
    """The report row of one architecture (JSON-ready): cycles, latency, placed figures, the bound."""
    fmax = placed.fmax_mhz if placed else None
    bound = multiplier_bound(arch.products, arch.width, fmax)
    sets = fmax * 1e6 / arch.cycles_per_set if fmax else None
    row = {
        "name": arch.name, "options": arch.options, "formulation": arch.formulation, "width": arch.width,
        "cycles_per_set": arch.cycles_per_set, "latency_cycles": arch.latency_cycles,
        "latency_us": arch.latency_cycles / fmax if fmax else None,
        "fmax_mhz": fmax, "sets_per_s": sets,
        "lut": placed.lut if placed else None, "lut_fraction": placed.lut_fraction if placed else None,
        "dsp": placed.dsp if placed else None, "ebr": placed.ebr if placed else None,
        "placed_source": placed.source if placed else (f"none (no synth report, none recorded: robocordic "
                                                       f"{arch.options.split(';')[0]} --json FILE, then "
                                                       f"--synth-json FILE)"),
        "placed_recorded": placed.recorded if placed else None,
        "products_per_set": arch.products, "dsps_per_product": bound["dsps_per_product"],
        "multipliers_available": bound["multipliers"], "bound_cycles_per_set": bound["cycles_per_set"],
        "bound_sets_per_s": bound["sets_per_s"], "fraction_of_bound": bound["cycles_per_set"] / arch.cycles_per_set,
        "max_rel_error": rel_error, "overflowed_states": overflowed,
        "times_pinocchio": sets / pinocchio["calls_per_s"] if sets and pinocchio else None,
    }
    return row


def compare(robot, archs, *, states, seed, reports=(), pinocchio=None, root=Path("build") / "synth"):
    """The comparison of ``archs`` on ``states`` random joint states (``seed``): a list of
    :func:`architecture_row` rows; ``pinocchio`` the :func:`robocordic.gen.pinocchio_ref.rnea_timing`
    result or None."""
    q, qd, qdd = random_states(robot, states, seed=seed)
    gold = ne_base(robot, q, qd, qdd)
    rows = []
    for arch in archs:
        tau, ovf = arch.torques(q, qd, qdd)
        ok = ~np.asarray(ovf, dtype=bool)
        rel = relative_error(tau[ok], gold[ok]) if ok.any() else float("nan")
        rows.append(architecture_row(arch, placed_figures(arch, reports, root), rel, int((~ok).sum()), pinocchio))
    return rows


def plot_compare(rows, path, robot_name, pinocchio=None):
    """A PNG at ``path``: sets/s against device share (LUT positions, %) of each placed architecture,
    its multiplier bound beside it, Pinocchio's calls/s as a horizontal line.  Needs matplotlib."""
    try:
        import matplotlib                    # optional dependency (the plot extra)
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise RobocordicError("--plot needs matplotlib (pip install 'robocordic[plot]')") from None
    fig, ax = plt.subplots(figsize=(7, 5.5))
    placed = [r for r in rows if r["sets_per_s"]]
    for k, r in enumerate(placed):
        color = f"C{k}"
        x = 100 * r["lut_fraction"]
        ax.plot([x], [r["sets_per_s"]], "o", color=color, label=f"{r['name']} ({r['fmax_mhz']:g} MHz)")
        ax.plot([x], [r["bound_sets_per_s"]], "v", color=color, mfc="none")
        ax.annotate(f"{r['sets_per_s'] / 1e6:.2f} M/s", (x, r["sets_per_s"]), textcoords="offset points",
                    xytext=(6, -3), fontsize=8)
    ax.plot([], [], "v", color="gray", mfc="none", label="multiplier bound at the same Fmax")
    if pinocchio:
        ax.axhline(pinocchio["calls_per_s"], color="k", ls="--",
                   label=f"Pinocchio rnea from Python ({pinocchio['seconds_per_call'] * 1e6:.2f} us per call)")
    unplaced = [r["name"] for r in rows if not r["sets_per_s"]]
    if unplaced:
        ax.text(0.01, 0.99, "not placed: " + "; ".join(unplaced), transform=ax.transAxes, ha="left",
                va="top", fontsize=7, color="gray")
    ax.set_xlabel(f"device share (LUT positions, % of the {DEVICE})")
    ax.set_ylabel("torque sets per second")
    ax.set_yscale("log")
    ax.set_xlim(0, min(100.0, 1.3 * max((100 * r["lut_fraction"] for r in placed), default=20.0) + 5))
    ax.margins(y=0.2)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.13))   # below the axes: no point hidden
    ax.set_title(f"Inverse dynamics, {robot_name}: throughput against device share")
    fig.tight_layout()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
