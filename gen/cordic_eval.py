"""The CORDIC PE on rows of samples: stimulus, bit-exact model, golden contract, RTL, comparison.

What ``verilog/sim/eval/bench cordic`` and ``demo`` compute, as library functions:

* :func:`sample_inputs` - random in-domain real inputs over the PE's (function, mode) pairs (the
  stimulus of ``sim``, ``bench`` and ``demo``); :func:`full_range_codes` - codes over the whole port
  range, edge values included; :func:`quantise` - reals to the PE's integer codes;
* :func:`model_outputs` (:func:`robocordic.sim.bitexact.cordic.cordic_model`), :func:`golden_eval` (the float64
  contract with the PE's ``invalid`` rule) and :func:`run_rtl` (:func:`robocordic.sim.rows.run_rows` on the
  Amaranth PE, Amaranth or Verilator) on integer codes, and :func:`mismatches` between two of them;
* :func:`measure_architectures` - the short RTL runs of ``bench cordic`` (latency, throughput,
  simulation speed, RTL = model) per architecture.

Outputs are tuples ``(x, y, z, invalid)`` of arrays (codes; ``invalid`` bool).
"""

import numpy as np

from robocordic.hdl.cordic import CordicPE
from robocordic.hdl.cordic_config import FUNCTION_CODE, FUNCTIONS, MODE_CODE, MODES
from robocordic.sim.bitexact.cordic import cordic_model, in_domain, sample_domain
from robocordic.sim.golden.cordic import cordic_golden
from robocordic.sim.rows import payload_rows, run_rows
from robocordic.sim.waveforms import gtkw_signed_decimal, stream_traces

__all__ = ["FIXED_PAIRS", "pairs_of", "is_runtime", "runtime_selection", "sample_inputs",
           "full_range_codes", "runtime_codes", "stimulus_rows", "model_mismatches", "quantise", "model_outputs", "golden_outputs", "golden_eval", "run_rtl",
           "mismatches", "measure_architectures"]

#: Every (function, mode) pair, in the order of the accuracy tables.
FIXED_PAIRS = tuple((f, m) for f in FUNCTIONS for m in MODES)


def pairs_of(config):
    """The (function, mode) pairs a configuration computes (all of them for runtime fields)."""
    return [(f, m) for f in config.functions for m in config.modes]


def is_runtime(config):
    """True when the PE takes its function or its mode with each sample."""
    return config.function == "runtime" or config.mode == "runtime"


def runtime_selection(config, functions, modes):
    """``(functions, modes)`` for a PE that takes them with each sample, else ``(None, None)``."""
    return (functions, modes) if is_runtime(config) else (None, None)


def _selector_codes(config, functions, modes):
    """Integer codes of the runtime ``function``/``mode`` payload fields (``None`` when fixed)."""
    f_codes = m_codes = None
    if config.function == "runtime":
        f_codes = np.array([FUNCTION_CODE[f] for f in functions], dtype=np.int64)
    if config.mode == "runtime":
        m_codes = np.array([MODE_CODE[m] for m in modes], dtype=np.int64)
    return f_codes, m_codes


def _selection_codes(config, functions, modes):
    if functions is None and modes is None:
        return None, None
    return _selector_codes(config, functions, modes)


def sample_inputs(config, n, rng, pairs=None):
    """``n`` random in-domain real inputs spread evenly over ``pairs``, shuffled.

    Parameters
    ----------
    config : hdl.cordic_config.CordicConfig
    n : int
    rng : numpy.random.Generator
    pairs : list of (function, mode), optional
        Default: every pair the configuration computes (:func:`pairs_of`).

    Returns
    -------
    (x, y, z, functions, modes)
        float64 arrays (real values) and lists of names.
    """
    pairs = pairs_of(config) if pairs is None else pairs
    counts = [n // len(pairs) + (k < n % len(pairs)) for k in range(len(pairs))]
    xs, ys, zs, fs, ms = [], [], [], [], []
    for (function, mode), count in zip(pairs, counts):
        if count == 0:
            continue
        x, y, z = sample_domain(config, function, mode, count, rng)
        xs.append(np.asarray(x, dtype=np.float64))
        ys.append(np.asarray(y, dtype=np.float64))
        zs.append(np.asarray(z, dtype=np.float64))
        fs += [function] * count
        ms += [mode] * count
    order = rng.permutation(n)
    x, y, z = (np.concatenate(a)[order] for a in (xs, ys, zs))
    return x, y, z, [fs[k] for k in order], [ms[k] for k in order]


def full_range_codes(config, n, rng, *, edge_fraction=1 / 3, edges_first=False, magnitudes="uniform"):
    """Codes ``(x, y, z)`` over the whole port range with edge values (extremes, 0, +-1 and +-2 LSB,
    +-pi, +-pi/2), so that out-of-domain inputs and their ``invalid`` flags are exercised too.

    Parameters
    ----------
    config : robocordic.hdl.cordic_config.CordicConfig
    n : int
    rng : numpy.random.Generator
    edge_fraction : float
        Share of the codes replaced by a random edge value (ignored with ``edges_first``).
    edges_first : bool
        Put every edge value, in random order, at the start of each coordinate instead (short
        stimuli that must see them all).
    magnitudes : {"uniform", "log"}
        ``"log"``: each code shifted right by a random 0..width-2 bits, so that small vectors
        (the normaliser's inputs) are as common as large ones.
    """
    fmt = config.fmt
    pi_code = int(round(np.pi * (1 << fmt.frac)))
    edges = np.array([fmt.min_int, fmt.max_int, 0, 1, -1, 2, -2, pi_code, -pi_code,
                      min(pi_code // 2, fmt.max_int), -(pi_code // 2)], dtype=np.int64)
    edges = np.clip(edges, fmt.min_int, fmt.max_int)
    codes = []
    for _ in range(3):
        v = rng.integers(fmt.min_int, fmt.max_int + 1, n, dtype=np.int64)
        if magnitudes == "log":
            v = v >> rng.integers(0, config.width - 1, n)
        if edges_first:
            k = min(n, len(edges))
            v[:k] = rng.permutation(edges)[:k]
        elif edge_fraction:
            pick = rng.random(n) < edge_fraction
            v = np.where(pick, rng.choice(edges, n), v)
        codes.append(v)
    return tuple(codes)


def runtime_codes(config, n, rng):
    """Random per-sample selector codes of a PE that takes them (``{}`` for a fixed PE): ``function``
    0..3 (3 is reserved: flagged ``invalid``) and ``mode`` 0..1, as :func:`model_outputs` and the
    payload take them."""
    sel = {}
    if config.function == "runtime":
        sel["function"] = rng.integers(0, 4, n)
    if config.mode == "runtime":
        sel["mode"] = rng.integers(0, 2, n)
    return sel


def stimulus_rows(x, y, z, sel=None):
    """Input payload rows of the PE from code columns and selector codes."""
    return payload_rows({"x": x, "y": y, "z": z, **(sel or {})})


def model_mismatches(config, run, x, y, z, sel=None):
    """Indices of the samples whose simulated outputs (``run``, in order) differ from the bit-exact
    model on the same codes; every index when a sample was lost or duplicated."""
    model = cordic_model(config, x, y, z, **(sel or {}))
    rtl = tuple(run.column(name) for name in ("x", "y", "z", "invalid"))
    if len(rtl[0]) != len(model[0]):
        return np.arange(max(len(rtl[0]), len(model[0])))
    return mismatches(rtl, model)


def quantise(config, x, y, z):
    """Real inputs to the PE's integer codes (``ValueError`` naming a value out of range)."""
    fmt = config.fmt
    return (fmt.to_int(x, name="x"), fmt.to_int(y, name="y"), fmt.to_int(z, name="z"))


def model_outputs(config, xi, yi, zi, functions=None, modes=None):
    """Bit-exact model on integer codes; ``functions``/``modes`` are name lists for runtime configs."""
    f_codes, m_codes = _selection_codes(config, functions, modes)
    return cordic_model(config, xi, yi, zi, function=f_codes, mode=m_codes)


def golden_outputs(function, mode, x, y, z):
    """float64 golden results (the contract, gain compensated) for one (function, mode)."""
    return tuple(np.asarray(v, dtype=np.float64) for v in cordic_golden(function, mode, x, y, z))


def golden_eval(config, xi, yi, zi):
    """The contract on the values the hardware sees (codes ``xi, yi, zi`` of a fixed-function PE):
    ``(x, y, z, invalid)`` reals, ``invalid`` where an input is outside the domain or a result is
    not representable in the format."""
    fmt = config.fmt
    xf, yf, zf = fmt.to_float(xi), fmt.to_float(yi), fmt.to_float(zi)
    gx, gy, gz = golden_outputs(config.function, config.mode, xf, yf, zf)
    inside = np.asarray(in_domain(config, config.function, config.mode, xf, yf, zf), dtype=bool)
    with np.errstate(invalid="ignore"):
        representable = np.ones(len(gx), dtype=bool)
        for v in (gx, gy, gz):
            representable &= np.isfinite(v) & (v >= fmt.min_value) & (v <= fmt.max_value)
    return gx, gy, gz, ~(inside & representable)


def run_rtl(config, xi, yi, zi, functions=None, modes=None, *, vcd=None, gtkw=None, seed=0,
            in_valid_prob=1.0, out_ready_prob=1.0, dut=None, simulator="amaranth"):
    """Simulate the Amaranth PE on integer codes; returns ``((x, y, z, invalid), StreamRun)``.

    ``simulator``: ``"amaranth"`` (waveforms: ``vcd`` and ``gtkw``, the streams grouped, signed
    fields in decimal) or ``"verilator"`` (the emitted Verilog, no waveform; :func:`robocordic.sim.rows.run_rows`)."""
    dut = CordicPE(config) if dut is None else dut
    f_codes, m_codes = _selection_codes(config, functions, modes)
    rows = payload_rows({"x": xi, "y": yi, "z": zi, "function": f_codes, "mode": m_codes})
    run = run_rows(dut, rows, simulator=simulator, vcd=vcd, gtkw=gtkw, traces=stream_traces, seed=seed,
                   in_valid_prob=in_valid_prob, out_ready_prob=out_ready_prob)
    if gtkw is not None:
        gtkw_signed_decimal(gtkw, dut)
    outs = tuple(run.column(name) for name in ("x", "y", "z"))
    invalid = run.column("invalid").astype(bool)
    return (*outs, invalid), run


def mismatches(a, b):
    """Indices where two (x, y, z, invalid) tuples of arrays differ."""
    diff = np.zeros(len(a[0]), dtype=bool)
    for u, v in zip(a, b):
        diff |= np.asarray(u, dtype=np.int64) != np.asarray(v, dtype=np.int64)
    return np.flatnonzero(diff)


def measure_architectures(base, n, seed):
    """Short RTL runs of ``bench cordic``: per architecture (unrolled, serial), the PE of ``base``'s
    function and mode and the PE with runtime-selected function and mode, on ``n`` random in-domain
    inputs, checked against the model.

    Latency and period are properties of the configuration (they can depend on the function:
    hyperbolic repeats iterations); the runs measure them.  Returns a list of dicts (the
    ``architectures`` of the benchmark report).
    """
    archs = []
    for arch in ("unrolled", "serial"):
        for function, mode in ((base.function, base.mode), ("runtime", "runtime")):
            config = base.replace(architecture=arch, function=function, mode=mode)
            rng = np.random.default_rng(seed)
            x, y, z, fs, ms = sample_inputs(config, n, rng)
            xi, yi, zi = quantise(config, x, y, z)
            sel = (fs, ms) if function == "runtime" else (None, None)
            rtl, run = run_rtl(config, xi, yi, zi, *sel, seed=seed)
            model = model_outputs(config, xi, yi, zi, *sel)
            span = run.out_cycles[-1] - run.out_cycles[0]
            archs.append({
                "architecture": arch,
                "function": function,
                "mode": mode,
                "latency_cycles": config.latency,
                "period_cycles": config.period,
                "throughput_samples_per_cycle": 1.0 / config.period,
                "latency_by_function": {f: base.replace(architecture=arch, function=f,
                                                        mode=base.mode if mode != "runtime" else "rotation").latency
                                        for f in FUNCTIONS},
                "measured_latency_cycles": min(run.latencies),
                "measured_samples_per_cycle": (len(xi) - 1) / span if span else None,
                "rtl_samples": len(xi),
                "rtl_cycles": run.cycles,
                "rtl_seconds": round(run.seconds, 3),
                "rtl_cycles_per_s": run.cycles_per_s,
                "rtl_matches_model": len(mismatches(rtl, model)) == 0,
            })
    return archs
