"""Bit-exact vectorised numpy model of the CORDIC PE, its error bound, its domain, its accuracy.

The model walks the same :class:`robocordic.hdl.cordic_schedule.CordicSchedule` as the RTL
(:mod:`robocordic.hdl.cordic`), op by op, with the same integer widths, wraps and roundings, so for every
input the two agree bit for bit -- including outputs flagged ``invalid``.  Both architectures
execute the same op sequence; only the z register widths differ (trimmed in fixed-rotation unrolled
PEs), and the schedule records those.
"""

import argparse
import math
import time

import numpy as np

from robocordic.hdl import cordic_bound
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.cordic_functions import FUNCTIONS, MODES, FUNCTION_CODE, MODE_CODE
from robocordic.hdl.cordic_schedule import shifted
from robocordic.hdl.fixed import wrap, fits
from robocordic.sim.golden.cordic import cordic_golden

__all__ = ["cordic_model", "error_bound", "error_bounds", "sample_domain", "in_domain",
           "measure_accuracy", "accuracy_table", "function_codes", "mode_codes"]

_M = {0: 1, 1: 0, 2: -1}


def _codes(values, table, name, n, fixed):
    if fixed is not None:
        if values is not None:
            raise ValueError(f"{name} is fixed by the config ({fixed!r}); do not pass a {name} array")
        return np.full(n, table[fixed], dtype=np.int64)
    if values is None:
        raise ValueError(f"{name} must be given (array of {tuple(table)} or codes) for a runtime "
                         f"{name} config")
    arr = np.asarray(values)
    if arr.dtype.kind in "US":
        bad = set(np.unique(arr).tolist()) - set(table)
        if bad:
            raise ValueError(f"{name} must be one of {tuple(table)}, not {sorted(bad)!r}")
        arr = np.vectorize(table.__getitem__, otypes=[np.int64])(arr)
    arr = np.broadcast_to(np.asarray(arr, dtype=np.int64), (n,)).copy()
    return arr


def function_codes(config, function, n):
    """Per-sample function codes (0 circular, 1 linear, 2 hyperbolic; 3 is flagged invalid)."""
    fixed = None if config.function == "runtime" else config.function
    c = _codes(function, FUNCTION_CODE, "function", n, fixed)
    if ((c < 0) | (c > 3)).any():
        raise ValueError("function codes must be in 0..3")
    return c


def mode_codes(config, mode, n):
    """Per-sample mode codes (0 rotation, 1 vectoring)."""
    fixed = None if config.mode == "runtime" else config.mode
    c = _codes(mode, MODE_CODE, "mode", n, fixed)
    if ((c < 0) | (c > 1)).any():
        raise ValueError("mode codes must be 0 or 1")
    return c


def _round_shift(v, k, rounding):
    """``v >> k`` rounded (k may be a per-sample array, k >= 1)."""
    if rounding == "truncate":
        return v >> k
    return (v >> k) + ((v >> (k - 1)) & 1)


def cordic_model(config, x, y, z, function=None, mode=None):
    """Run the PE on integer inputs, bit-exactly.

    Parameters
    ----------
    config : hdl.cordic_config.CordicConfig
    x, y, z : array_like of int
        Port codes (``config.fmt``: two's complement, ``frac`` fraction bits).
    function, mode : array_like, optional
        Per-sample selection (names or codes) -- only for runtime-selected configs.

    Returns
    -------
    (x, y, z, invalid) : int64, int64, int64, bool ndarrays
        Output codes and the invalid flag (domain violation, non-convergence or output overflow).
    """
    x, y, z = _input_codes(config.width, x, y, z)
    shape = x.shape
    st = _State(config, *(a.reshape(-1).copy() for a in (x, y, z)), function, mode)
    st.fold()
    st.normalise()
    for op in st.sched.ops:
        st.STEPS[op.kind if op.kind != "corr" else f"corr_{op.part}"](st, op)
    return st.outputs(shape)


def _input_codes(width, x, y, z):
    """x, y, z as broadcast int64 arrays; non-integer or out-of-range codes raise ValueError."""
    arrs = []
    for name, v in (("x", x), ("y", y), ("z", z)):
        a = np.atleast_1d(np.asarray(v))
        if a.dtype.kind not in "iu":
            raise ValueError(f"{name} must be integer codes, not {a.dtype}")
        a = a.astype(np.int64)
        if not fits(a, width).all():
            raise ValueError(f"{name} has codes outside the {width}-bit two's-complement range")
        arrs.append(a)
    return np.broadcast_arrays(*arrs)


class _State:
    """The PE's registers (X, Y internal with ``guard`` fraction bits, Z with ``zguard``), walked
    through the schedule's stages as the RTL does: fold, normalise, the ops, the output rounding."""

    def __init__(self, config, x, y, z, function, mode):
        self.config, self.sched = config, config.schedule
        self.n = n = x.size
        self.x, self.y, self.z = x, y, z
        self.fc = function_codes(config, function, n)
        self.vec = mode_codes(config, mode, n) == 1
        self.inv = self.fc == 3
        self.fe = np.minimum(self.fc, 2)
        self.rnd = config.rounding
        self.s = np.zeros(n, dtype=np.int64)
        self.mvec = np.vectorize(_M.get, otypes=[np.int64])(self.fe)
        self.XS = self.YS = None

    def _per_function(self, values):
        """The per-function constant ``values[f]`` of each sample's function (0 elsewhere)."""
        out = np.zeros(self.n, dtype=np.int64)
        for f, v in values.items():
            out = np.where(self.fe == FUNCTION_CODE[f], v, out)
        return out

    def fold(self):
        """Fold the input into the convergence domain (and flag what cannot be)."""
        sched, g, vec, fe = self.sched, self.sched.guard, self.vec, self.fe
        # a circular-rotation unrolled PE takes the compensation's factor 1/2 here: schedule.prescale
        X, Y, Z = self.x << (g - sched.prescale), self.y << (g - sched.prescale), self.z << sched.zguard
        circ, lin, hyp = fe == 0, fe == 1, fe == 2
        big = ~vec & circ & (Z > sched.half_pi_q)
        small = ~vec & circ & (Z < -sched.half_pi_q)
        negv = vec & (X < 0) & ~lin
        flip = big | small | negv
        Z = Z - np.where(big, sched.pi_q, 0) + np.where(small, sched.pi_q, 0)
        Z = Z + np.where(negv & circ, np.where(Y >= 0, sched.pi_q, -sched.pi_q), 0)
        X, Y = np.where(flip, -X, X), np.where(flip, -Y, Y)
        zlim = self._per_function({f: sched.zlim[f] for f in sched.functions})
        self.inv |= ~vec & (np.abs(Z) > zlim)
        a, b = sched.hyp_ratio
        self.inv |= vec & circ & (X == 0) & (Y == 0)
        self.inv |= vec & lin & ((X == 0) | (2 * np.abs(X) - np.abs(Y) < 0))
        self.inv |= vec & hyp & ((X == 0) | (a * X - b * Y < 0) | (a * X + b * Y < 0))
        self.X, self.Y, self.Z = wrap(X, sched.xw), wrap(Y, sched.xw), wrap(Z, sched.zw)

    def normalise(self):
        """Vectoring: shift small vectors up by ``s`` bits (undone at the output)."""
        sched, g, w = self.sched, self.sched.guard, self.config.width
        if not sched.normalise:
            return
        xi, yi = self.X >> g, self.Y >> g
        o = (xi ^ (xi >> 63)) | (yi ^ (yi >> 63))
        bitlen = sum(((o >> k) != 0).astype(np.int64) for k in range(w + 1))
        s = np.where(o == 0, w - 2, np.maximum(0, w - 1 - bitlen))
        self.s = np.where(self.vec, s, 0)
        self.X, self.Y = wrap(self.X << self.s, sched.xw), wrap(self.Y << self.s, sched.xw)

    def rot(self, op):
        """One micro-rotation (only for the functions that have it at this index)."""
        X, Y, Z, vec, lin, xw = self.X, self.Y, self.Z, self.vec, self.fe == 1, self.sched.xw
        active = np.isin(self.fe, [FUNCTION_CODE[f] for f in op.angle])
        ang = self._per_function(op.angle)
        sigma = np.where(vec, np.where((Y < 0) != (lin & (X < 0)), 1, -1), np.where(Z >= 0, 1, -1))
        tx, ty = shifted(X, op.shift, self.rnd), shifted(Y, op.shift, self.rnd)
        if op.negative:
            tx, ty = X - tx, Y - ty
        Xn = wrap(X - self.mvec * sigma * ty, xw)
        Yn = wrap(Y + sigma * tx, xw)
        Zn = wrap(Z - sigma * ang, op.z_width)
        self.X, self.Y = np.where(active, Xn, X), np.where(active, Yn, Y)
        self.Z = np.where(active, Zn, wrap(Z, op.z_width))

    def corr_mul(self, op):
        """The correction's products of x, y as they are here; ops between "mul" and "add" (the
        unrolled PE's product window: compensation factors) change x, y but not the products."""
        zc = wrap(self.Z, op.zbits)
        self.py = shifted(zc * (self.Y >> op.t), op.shift, self.rnd)
        self.px = shifted(zc * (self.X >> op.t), op.shift, self.rnd)

    def corr_add(self, op):
        """The correction's rotation by the residual angle, to first order (rotation mode only)."""
        rot, xw = ~self.vec, self.sched.xw
        self.X = np.where(rot, wrap(self.X - self.mvec * self.py, xw), self.X)
        self.Y = np.where(rot, wrap(self.Y + self.px, xw), self.Y)

    def bias(self, op):
        b = self._per_function(op.value)
        self.X, self.Y = wrap(self.X + b, self.sched.xw), wrap(self.Y + b, self.sched.xw)

    def scale(self, op):
        """A compensation factor (1 + gamma 2^-shift)."""
        gam, rnd, xw = self._per_function(op.gamma), self.rnd, self.sched.xw
        self.X = wrap(self.X + gam * shifted(self.X, op.shift, rnd), xw)
        self.Y = wrap(self.Y + gam * shifted(self.Y, op.shift, rnd), xw)

    def csd(self, op):
        """One canonic-signed-digit term of the compensation's constant multiply."""
        if op.first:
            self.XS, self.YS = self.X, self.Y
            self.X = np.zeros(self.n, dtype=np.int64)
            self.Y = np.zeros(self.n, dtype=np.int64)
        for f, (k, sg) in op.term.items():
            if sg:
                sel = self.fe == FUNCTION_CODE[f]
                self.X = np.where(sel, wrap(self.X + sg * shifted(self.XS, k, self.rnd), self.sched.xw), self.X)
                self.Y = np.where(sel, wrap(self.Y + sg * shifted(self.YS, k, self.rnd), self.sched.xw), self.Y)

    STEPS = {"rot": rot, "corr_mul": corr_mul, "corr_add": corr_add, "bias": bias, "scale": scale,
             "csd": csd}

    def outputs(self, shape):
        """Round to the port format; an output that does not fit is flagged ``invalid``."""
        g, gz, w, rnd, vec = self.sched.guard, self.sched.zguard, self.config.width, self.rnd, self.vec
        if self.sched.output_bias:                  # the rounding's half LSB is in already (BiasOp)
            xo, yo = self.X >> g, self.Y >> g
        else:
            xo = np.where(vec, _round_shift(self.X, g + self.s, rnd), _round_shift(self.X, g, rnd))
            yo = np.where(vec, 0, _round_shift(self.Y, g, rnd))
        zo = np.where(vec, _round_shift(self.Z, gz, rnd), 0)
        inv = self.inv | ~fits(xo, w) | ~fits(yo, w) | ~fits(zo, w)
        out = [wrap(v, w).reshape(shape) for v in (xo, yo, zo)]
        return out[0], out[1], out[2], inv.reshape(shape)


# -------------------------------------------------------------------------------------------------
# Error bound

def error_bounds(config, function=None, mode=None):
    """Bound components and per-output bounds (output LSB); see :mod:`robocordic.hdl.cordic_bound`."""
    function, mode = config.resolve(function, mode)
    return cordic_bound.bound_components(config.schedule, function, mode)


def error_bound(config, function=None, mode=None):
    """Worst-case error in output LSB of any output, for inputs in :func:`in_domain`.

    The analysis (full derivation in :mod:`robocordic.hdl.cordic_bound`) adds (1) the residual angle after
    the last micro-rotation, (2) the worst-case sum of the angle-constant quantisation errors,
    (3) the rounding errors of every shifted term propagated through the later iterations and the
    compensation, (4) the error of the realised 1/K and (5) the final rounding to the port format.
    In rotation mode angle errors act on the output through ``|y'| d``, bounded by
    ``2^(width-1)`` LSB; in vectoring mode the normalisation guarantees a vector of at least
    ``2^(width-2)`` input LSB, so rounding errors cost a fixed small angle whatever the input size.
    """
    return error_bounds(config, function, mode)["max"]


# -------------------------------------------------------------------------------------------------
# Domain

def _zlim_real(config, function):
    s = config.schedule
    return s.zlim[function] / (1 << s.Fz)


def in_domain(config, function, mode, x, y, z):
    """True where real inputs (x, y, z) lie in the documented domain of ``function``/``mode``.

    Inputs must be representable in ``config.fmt``; beyond that:

    * circular rotation: ``|z| <= pi``; circular vectoring: any ``(x, y) != (0, 0)``;
    * linear rotation: ``|z| <= 2``; linear vectoring: ``x != 0``, ``|y| <= 2 |x|``;
    * hyperbolic rotation: ``|z| <= zlim - 1 LSB`` (1.118 rad for the default schedule, wider
      with ``hyperbolic_extension``); hyperbolic vectoring: ``x != 0``, ``|y| <= a/b |x|`` with
      ``(a, b) = schedule.hyp_ratio`` (3/4, or 31/32 with the extension);
    * and every contract output (scaled by :meth:`CordicConfig.output_scale`) at least
      ``bound + 1`` LSB inside the representable range.
    """
    fmt = config.fmt
    x, y, z = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) + 0.0 for v in (x, y, z)))
    ok = np.ones(x.shape, dtype=bool)
    for v in (x, y, z):
        ok &= (v >= fmt.min_value) & (v <= fmt.max_value) & np.isfinite(v)
    if function == "circular" and mode == "rotation":
        ok &= np.abs(z) <= math.pi
    elif function == "circular":
        ok &= (x != 0) | (y != 0)
    elif function == "linear" and mode == "rotation":
        ok &= np.abs(z) <= 2
    elif function == "linear":
        ok &= (x != 0) & (np.abs(y) <= 2 * np.abs(x))
    elif mode == "rotation":
        ok &= np.abs(z) <= _zlim_real(config, "hyperbolic") - fmt.lsb
    else:
        a, b = config.schedule.hyp_ratio
        ok &= (x != 0) & (b * np.abs(y) <= a * np.abs(x))
    with np.errstate(all="ignore"):
        gx, gy, gz = cordic_golden(function, mode, x, y, z)
    sc = config.output_scale(function) if function in config.functions else 1.0
    margin = (error_bound(config, function, mode) + 1) * fmt.lsb
    lim = fmt.max_value - margin
    for v, scale in ((gx, sc), (gy, sc), (gz, 1.0)):
        ok &= np.isfinite(v) & (np.abs(v * scale) <= lim)
    return ok


def sample_domain(config, function, mode, n, rng):
    """``n`` random real inputs (x, y, z) on the port grid inside :func:`in_domain`.

    A mixture: uniform magnitudes, log-uniform magnitudes down to 1 LSB (small vectors), angles
    near +-pi / the convergence edges, x < 0 vectoring.  Values are exact multiples of the LSB.
    """
    if isinstance(rng, (int, np.integer)) or rng is None:
        rng = np.random.default_rng(rng)
    fmt = config.fmt
    R = fmt.max_value
    out = [np.empty(0)] * 3
    while out[0].size < n:
        m = max(4 * n, 64)
        kind = rng.integers(0, 3, m)
        r = np.where(kind == 0, rng.uniform(0, R, m),
                     np.exp(rng.uniform(math.log(fmt.lsb), math.log(R), m)))
        phi = rng.uniform(-math.pi, math.pi, m)
        x, y = r * np.cos(phi), r * np.sin(phi)
        if mode == "rotation":
            zmax = {"circular": lambda: math.pi, "linear": lambda: 2.0,
                    "hyperbolic": lambda: _zlim_real(config, "hyperbolic") - fmt.lsb}[function]()
            z = rng.uniform(-zmax, zmax, m)
            edge = rng.random(m) < 0.2
            z = np.where(edge, np.sign(z) * (zmax - rng.uniform(0, 1e-3, m)), z)
        else:
            z = rng.uniform(-R, R, m) * np.where(rng.random(m) < 0.5, 1.0, 0.05)
            if function == "linear":
                q = rng.uniform(-2, 2, m)
                x = np.where(kind == 2, r * np.sign(x + 1e-300), x)
                y = np.where(kind == 2, x * q / 2 * 0.999, y)
            elif function == "hyperbolic":
                a, b = config.schedule.hyp_ratio
                q = rng.uniform(-a / b, a / b, m)
                y = np.where(kind != 1, x * q, y)
        # + 0.0 turns -0.0 into +0.0, as integer codes have no negative zero (atan2 cares)
        x, y, z = (np.round(v / fmt.lsb) * fmt.lsb + 0.0 for v in (x, y, z))
        ok = in_domain(config, function, mode, x, y, z)
        out = [np.concatenate([o, v[ok]]) for o, v in zip(out, (x, y, z))]
    return tuple(o[:n] for o in out)


def measure_accuracy(config, function=None, mode=None, n=100_000, seed=0):
    """Error of the bit-exact model against the golden contract over ``n`` in-domain inputs.

    Returns
    -------
    dict
        ``max_lsb``, ``rms_lsb`` (over the outputs that carry a result: x, y in rotation, x, z in
        vectoring), ``bound_lsb`` (:func:`error_bound`), ``n``, ``invalid`` (samples flagged
        although in the domain -- must be 0), and ``max_lsb_by_output``.
    """
    function, mode = config.resolve(function, mode)
    rng = np.random.default_rng(seed)
    x, y, z = sample_domain(config, function, mode, n, rng)
    fmt = config.fmt
    xi, yi, zi = (fmt.to_int(v) for v in (x, y, z))
    kw = {}
    if config.function == "runtime":
        kw["function"] = np.full(n, FUNCTION_CODE[function])
    if config.mode == "runtime":
        kw["mode"] = np.full(n, MODE_CODE[mode])
    mx, my, mz, inv = cordic_model(config, xi, yi, zi, **kw)
    gx, gy, gz = cordic_golden(function, mode, xi * fmt.lsb, yi * fmt.lsb, zi * fmt.lsb)
    sc = config.output_scale(function)
    errs = {"x": np.abs(mx * fmt.lsb - gx * sc) / fmt.lsb,
            "y": np.abs(my * fmt.lsb - gy * sc) / fmt.lsb,
            "z": np.abs(mz * fmt.lsb - gz) / fmt.lsb}
    used = ("x", "y") if mode == "rotation" else ("x", "z")
    ok = ~inv
    allerr = np.concatenate([errs[k][ok] for k in used])
    return {"function": function, "mode": mode, "n": int(n),
            "max_lsb": float(allerr.max()) if allerr.size else float("nan"),
            "rms_lsb": float(np.sqrt(np.mean(allerr ** 2))) if allerr.size else float("nan"),
            "bound_lsb": float(error_bound(config, function, mode)),
            "invalid": int(inv.sum()),
            "max_lsb_by_output": {k: float(errs[k][ok].max()) if ok.any() else float("nan")
                                  for k in ("x", "y", "z")}}


def accuracy_table(base=None, n=100_000, seed=0):
    """Per (function, mode): max and rms error in output LSB of the bit-exact model against golden.

    :func:`measure_accuracy` on ``n`` random in-domain inputs of ``base`` (default: the default
    :class:`CordicConfig`) with function and mode fixed to each pair, in the order of
    ``FUNCTIONS`` x ``MODES``.  Returns a list of dicts: ``function``, ``mode``, ``samples``,
    ``max_lsb``, ``rms_lsb``, ``bound_lsb``, ``invalid`` (inputs flagged), ``max_lsb_by_output``
    and ``model_seconds`` (wall-clock time of the measurement).
    """
    base = CordicConfig() if base is None else base
    rows = []
    for function in FUNCTIONS:
        for mode in MODES:
            fixed = base.replace(function=function, mode=mode)
            start = time.perf_counter()
            result = measure_accuracy(fixed, function, mode, n=n, seed=seed)
            seconds = time.perf_counter() - start
            row = {"function": function, "mode": mode, "samples": int(result.get("n", n)),
                   "max_lsb": float(result["max_lsb"]), "rms_lsb": float(result["rms_lsb"]),
                   "bound_lsb": float(result.get("bound_lsb", error_bound(fixed, function, mode))),
                   "invalid": int(result.get("invalid", 0))}
            if "max_lsb_by_output" in result:
                row["max_lsb_by_output"] = {k: float(v) for k, v in result["max_lsb_by_output"].items()}
            row["model_seconds"] = round(seconds, 3)
            rows.append(row)
    return rows


def _main(argv=None):
    ap = argparse.ArgumentParser(description="Accuracy of the bit-exact CORDIC model vs golden")
    ap.add_argument("--width", type=int, default=24)
    ap.add_argument("--frac", type=int, default=20)
    ap.add_argument("--iterations", type=int, default=None)
    ap.add_argument("--compensation", default="multiply")
    ap.add_argument("--rounding", default="nearest")
    ap.add_argument("--no-correction", action="store_true")
    ap.add_argument("-n", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    base = CordicConfig(width=a.width, frac=a.frac, iterations=a.iterations,
                        compensation=a.compensation, rounding=a.rounding,
                        correction=not a.no_correction)
    print(f"{'function':<11} {'mode':<10} {'max LSB':>8} {'rms LSB':>8} {'bound':>6} {'flagged':>7}")
    for r in accuracy_table(base, a.n, a.seed):
        print(f"{r['function']:<11} {r['mode']:<10} {r['max_lsb']:8.3f} {r['rms_lsb']:8.3f} "
              f"{r['bound_lsb']:6.3f} {r['invalid']:7d}")


if __name__ == "__main__":
    _main()
