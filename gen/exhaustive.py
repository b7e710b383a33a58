"""Exhaustive checks of the CORDIC PE at small widths: every input through the emitted Verilog under
Verilator and through the bit-exact model, and the model against the float64 contract and its
analytic error bound.

Input ``n`` (0 .. 2^(3w) - 1) is the raw input payload: ``x`` its low ``w`` bits, then ``y``, then
``z`` (two's complement), the runtime ``function`` / ``mode`` fields fixed per pass.  Per input:

* ``mismatches``: RTL output (x, y, z, invalid) != the bit-exact model's;
* ``bound_violations``: in the domain (:func:`robocordic.sim.bitexact.cordic.in_domain`) and the model's
  error against the contract beyond :func:`~robocordic.sim.bitexact.cordic.error_bound` (or flagged
  ``invalid``: ``flagged_in_domain`` counts those);
* ``unflagged_out_of_domain``: outside the domain, ``invalid`` clear and the result beyond the bound
  -- a wrong result without its flag.  Outside the domain but computed within the bound is no
  failure (``out_of_domain_unflagged_within_bound``: the domain keeps a margin of ``bound + 1`` LSB
  from the range's edge, and circular rotation converges up to ``|z| <= pi + zlim``);
* ``max_error_lsb``: the largest error of an in-domain result, output LSB (the outputs that carry a
  result: x, y in rotation, x, z in vectoring).

The RTL runs in chunks through a C++ harness that enumerates the inputs itself (one per cycle
into an unrolled PE, at the PE's rate into a serial one; output always ready) and writes the raw
output payloads, in order, to a binary file.
"""

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robocordic.hdl.cordic import CordicPE, input_layout, output_layout
from robocordic.hdl.cordic_config import FUNCTION_CODE, MODE_CODE
from robocordic.sim.bitexact.cordic import cordic_model, error_bound, in_domain
from robocordic.sim.golden.cordic import cordic_golden
from robocordic.sim.verilator import build_verilator, emit_top_verilog, verilator_name

__all__ = ["CHUNK", "PassReport", "input_codes", "check_chunk", "exhaustive_pass", "rtl_runner"]

#: Inputs per chunk (one Verilator run, one model call).
CHUNK = 1 << 20

#: Slack on the bound for float64 rounding of the golden contract, LSB.
BOUND_SLACK = 1e-9


@dataclass
class PassReport:
    """The result of one (function, mode) pass; see the module docstring for the counts."""

    function: str
    mode: str
    width: int
    frac: int
    arch: str
    rtl: bool
    inputs: int = 0
    mismatches: int = 0
    bound_violations: int = 0
    flagged_in_domain: int = 0
    unflagged_out_of_domain: int = 0
    out_of_domain_unflagged_within_bound: int = 0
    in_domain: int = 0
    max_error_lsb: float = 0.0
    bound_lsb: float = 0.0
    seconds: float = 0.0
    first_failures: list = field(default_factory=list)

    @property
    def ok(self):
        return not (self.mismatches or self.bound_violations or self.flagged_in_domain
                    or self.unflagged_out_of_domain)


def input_codes(width, start, count, z_step=1):
    """The (x, y, z) codes of inputs ``start .. start + count - 1`` (int64 arrays).  ``z_step``
    > 1: input ``n`` stands for x, y of ``n`` and z code ``-2^(w-1) + z_step * (n >> 2w)``."""
    n = np.arange(start, start + count, dtype=np.int64)
    mask, half = (1 << width) - 1, 1 << (width - 1)

    def signed(v):
        return ((v + half) & mask) - half

    x, y = signed(n & mask), signed((n >> width) & mask)
    z = signed(n >> (2 * width)) if z_step == 1 else -half + z_step * (n >> (2 * width))
    return x, y, z


def _errors(config, function, mode, x, y, z, out):
    """Per input: the largest error of the result outputs against the contract, output LSB."""
    fmt = config.fmt
    lsb = fmt.lsb
    with np.errstate(all="ignore"):
        gx, gy, gz = cordic_golden(function, mode, x * lsb, y * lsb, z * lsb)
        sc = config.output_scale(function)
        ex = np.abs(out[0] * lsb - gx * sc) / lsb
        second = (np.abs(out[1] * lsb - gy * sc) if mode == "rotation" else np.abs(out[2] * lsb - gz)) / lsb
        err = np.maximum(ex, second)
    return np.where(np.isfinite(err), err, np.inf)


def check_chunk(config, function, mode, x, y, z, report, rtl=None, start=0):
    """Add the checks of inputs (x, y, z) to ``report`` (a :class:`PassReport`); ``rtl``: the
    RTL's (x, y, z, invalid) arrays for the same inputs, or None (model only)."""
    kw = {}
    if config.function == "runtime":
        kw["function"] = np.full(len(x), FUNCTION_CODE[function])
    if config.mode == "runtime":
        kw["mode"] = np.full(len(x), MODE_CODE[mode])
    model = cordic_model(config, x, y, z, **kw)
    bad = np.zeros(len(x), dtype=bool)
    if rtl is not None:
        for a, b in zip(rtl, model):
            bad |= np.asarray(a, dtype=np.int64) != np.asarray(b, dtype=np.int64)
        report.mismatches += int(bad.sum())
    lsb = config.fmt.lsb
    inside = np.asarray(in_domain(config, function, mode, x * lsb, y * lsb, z * lsb), dtype=bool)
    inv = np.asarray(model[3], dtype=bool)
    err = _errors(config, function, mode, x, y, z, model)
    beyond = err > report.bound_lsb + BOUND_SLACK
    checks = {"bound_violations": inside & ~inv & beyond, "flagged_in_domain": inside & inv,
              "unflagged_out_of_domain": ~inside & ~inv & beyond}
    for name, mask in checks.items():
        setattr(report, name, getattr(report, name) + int(mask.sum()))
    report.out_of_domain_unflagged_within_bound += int((~inside & ~inv & ~beyond).sum())
    report.in_domain += int(inside.sum())
    ok = inside & ~inv
    if ok.any():
        report.max_error_lsb = max(report.max_error_lsb, float(err[ok].max()))
    report.inputs += len(x)
    failing = bad | checks["bound_violations"] | checks["flagged_in_domain"] | checks["unflagged_out_of_domain"]
    for k in np.flatnonzero(failing)[:max(0, 5 - len(report.first_failures))]:
        report.first_failures.append({
            "input": int(start + k), "x": int(x[k]), "y": int(y[k]), "z": int(z[k]),
            "model": [int(v[k]) for v in model], "error_lsb": float(err[k]), "in_domain": bool(inside[k]),
            **({"rtl": [int(v[k]) for v in rtl]} if rtl is not None else {})})


# --- the RTL under Verilator -------------------------------------------------------------------

_MAIN = r"""// Generated by gen/exhaustive.py: inputs START .. START + COUNT - 1 as raw payloads (| FIXED),
// input valid and output ready held high, the raw output payloads in order to a binary file.
#include "Vtop.h"
#include "verilated.h"
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <vector>

int main(int argc, char** argv) {{
    if (argc != 5) {{ fprintf(stderr, "usage: %s START COUNT FIXED OUTPUT\n", argv[0]); return 2; }}
    uint64_t start = strtoull(argv[1], 0, 10), count = strtoull(argv[2], 0, 10);
    uint64_t fixed = strtoull(argv[3], 0, 10);
    VerilatedContext* context = new VerilatedContext;
    Vtop* top = new Vtop{{context}};
    std::vector<uint64_t> out;
    out.reserve(count);
    top->clk = 0; top->rst = 0; top->eval();
    uint64_t sent = 0, limit = count * {period} + {latency} + 64, cycle = 0;
    while (out.size() < count && cycle < limit) {{
        top->i___05Fpayload = (start + (sent < count ? sent : 0)) | fixed;
        top->i___05Fvalid = sent < count;
{set_ready}
        top->eval();
        if (sent < count && {in_ready}) sent++;
        if (top->o___05Fvalid) out.push_back((uint64_t)top->o___05Fpayload);
        top->clk = 1; top->eval();
        top->clk = 0; top->eval();
        cycle++;
    }}
    FILE* f = fopen(argv[4], "wb");
    if (!f) return 2;
    fwrite(out.data(), sizeof(uint64_t), out.size(), f);
    fclose(f);
    top->final();
    delete top; delete context;
    return out.size() == count ? 0 : 3;
}}
"""


def rtl_runner(config):
    """A function ``run(start, count, fixed) -> (x, y, z, invalid)`` running the emitted Verilog
    of the PE of ``config`` under Verilator (built once, cached under ``build/verilator``)."""
    import subprocess
    import tempfile

    pe = CordicPE(config)
    verilog = emit_top_verilog(pe)
    in_w = input_layout(config).size
    if in_w > 64 or output_layout(config).size > 64:
        raise ValueError("exhaustive RTL runs take payloads of at most 64 bits (width <= 20)")
    ready = "i__ready" in verilog
    text = _MAIN.format(period=config.period, latency=config.latency + 8,
                        set_ready="        top->o___05Fready = 1;" if "o__ready" in verilog else "",
                        in_ready=f"top->{verilator_name('i__ready')}" if ready else "1")
    model = build_verilator(pe, name="exhaustive", verilog=verilog, harness=text)
    layout = output_layout(config)

    def run(start, count, fixed=0):
        with tempfile.TemporaryDirectory(prefix="exh-", dir=model.directory) as tmp:
            path = Path(tmp) / "out.bin"
            proc = subprocess.run([str(model.executable), str(start), str(count), str(fixed), str(path)],
                                  capture_output=True, text=True)
            raw = np.fromfile(path, dtype=np.uint64) if path.exists() else np.zeros(0, np.uint64)
        if proc.returncode != 0 or len(raw) != count:
            raise RuntimeError(f"Verilator run of inputs {start}..{start + count - 1} gave {len(raw)} "
                               f"outputs (exit {proc.returncode}): {proc.stderr[-1000:]}")
        return _decode(layout, raw)

    return run


def _decode(layout, raw):
    """(x, y, z, invalid) arrays from raw output payloads."""
    out = []
    for name in ("x", "y", "z", "invalid"):
        fld = layout[name]
        w = fld.width
        v = ((raw >> np.uint64(fld.offset)) & np.uint64((1 << w) - 1)).astype(np.int64)
        if fld.shape.signed:
            v = ((v + (1 << (w - 1))) & ((1 << w) - 1)) - (1 << (w - 1))
        out.append(v.astype(bool) if name == "invalid" else v)
    return tuple(out)


def _fixed_bits(config, function, mode):
    """The raw bits of the runtime selector fields for one pass (0 for a fixed PE)."""
    layout, bits = input_layout(config), 0
    if config.function == "runtime":
        bits |= FUNCTION_CODE[function] << layout["function"].offset
    if config.mode == "runtime":
        bits |= MODE_CODE[mode] << layout["mode"].offset
    return bits


def exhaustive_pass(config, function, mode, *, rtl=True, z_step=1, start=0, count=None,
                    progress=None, runner=None):
    """Every input of one (function, mode) of the PE of ``config`` (or inputs ``start`` ..
    ``start + count - 1``): a :class:`PassReport`.

    Parameters
    ----------
    rtl : bool
        Run the emitted Verilog under Verilator too (else the model alone).
    z_step : int
        Every ``z_step``-th z code (1: all; model only).
    progress : callable, optional
        ``progress(done, total, seconds)`` after each chunk.
    runner : callable, optional
        A :func:`rtl_runner` of ``config`` (built once for several passes).
    """
    w = config.width
    z_codes = -(-(1 << w) // z_step)
    total = (1 << (2 * w)) * z_codes
    count = total - start if count is None else count
    if not 0 <= start < total or not 1 <= count <= total - start:
        raise ValueError(f"inputs {start}..{start + count - 1} are outside 0..{total - 1}")
    if rtl and z_step != 1:
        raise ValueError("z_step > 1 is for the model alone")
    report = PassReport(function, mode, w, config.frac, config.architecture, rtl,
                        bound_lsb=float(error_bound(config, function, mode)))
    if rtl and runner is None:
        runner = rtl_runner(config)
    fixed = _fixed_bits(config, function, mode)
    t0 = time.perf_counter()
    for lo in range(start, start + count, CHUNK):
        n = min(CHUNK, start + count - lo)
        x, y, z = input_codes(w, lo, n, z_step)
        out = runner(lo, n, fixed) if rtl else None
        check_chunk(config, function, mode, x, y, z, report, out, lo)
        if progress is not None:
            progress(lo + n - start, count, time.perf_counter() - t0)
    report.seconds = time.perf_counter() - t0
    if math.isinf(report.max_error_lsb):
        report.max_error_lsb = float("inf")
    return report
