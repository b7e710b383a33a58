"""Float64 golden model of the CORDIC PE: the contract every other model and the RTL are judged by.

The contract is gain compensated (the CORDIC scale factor K_m is not part of it):

=========== ========== ==============================================================
function    mode       (x, y, z) out
=========== ========== ==============================================================
circular    rotation   (x cos z - y sin z,  x sin z + y cos z,  0)
circular    vectoring  (sqrt(x^2 + y^2),    0,                  z + atan2(y, x))
linear      rotation   (x,                  y + x z,            0)
linear      vectoring  (x,                  0,                  z + y / x)
hyperbolic  rotation   (x cosh z + y sinh z, x sinh z + y cosh z, 0)
hyperbolic  vectoring  (sqrt(x^2 - y^2),    0,                  z + atanh(y / x))
=========== ========== ==============================================================

Where a result is undefined (``x = 0`` in linear vectoring, ``|y| >= |x|`` in hyperbolic vectoring)
the result is NaN.  Domains in which the hardware promises its error bound are in
:func:`robocordic.sim.bitexact.cordic.in_domain`.
"""

import numpy as np

__all__ = ["cordic_golden"]

_FUNCTIONS = ("circular", "linear", "hyperbolic")
_MODES = ("rotation", "vectoring")


def _one(function, mode, x, y, z):
    if function == "circular" and mode == "rotation":
        c, s = np.cos(z), np.sin(z)
        return x * c - y * s, x * s + y * c, np.zeros_like(z)
    if function == "circular":
        return np.hypot(x, y), np.zeros_like(y), z + np.arctan2(y, x)
    if function == "linear" and mode == "rotation":
        return x.copy(), y + x * z, np.zeros_like(z)
    if function == "linear":
        with np.errstate(divide="ignore", invalid="ignore"):
            q = np.where(x != 0, y / np.where(x != 0, x, 1.0), np.nan)
        return x.copy(), np.zeros_like(y), z + q
    if mode == "rotation":
        c, s = np.cosh(z), np.sinh(z)
        return x * c + y * s, x * s + y * c, np.zeros_like(z)
    with np.errstate(divide="ignore", invalid="ignore"):
        ok = np.abs(y) < np.abs(x)
        xs = np.where(ok, x, 1.0)
        mag = np.where(ok, np.sqrt(np.where(ok, x * x - y * y, 0.0)), np.nan)
        ang = np.where(ok, np.arctanh(np.where(ok, y / xs, 0.0)), np.nan)
    return mag, np.zeros_like(y), z + ang


def cordic_golden(function, mode, x, y, z):
    """Evaluate the CORDIC contract in float64.

    Parameters
    ----------
    function : str or array of str
        ``"circular"``, ``"linear"`` or ``"hyperbolic"``; an array selects per sample.
    mode : str or array of str
        ``"rotation"`` or ``"vectoring"``; an array selects per sample.
    x, y, z : array_like
        Real-valued inputs (z in radians for circular/hyperbolic), broadcast together.

    Returns
    -------
    (x, y, z) : tuple of float64 ndarrays
        The contract of the module docstring; NaN where it is undefined.
    """
    x, y, z = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (x, y, z)))
    fa, ma = np.asarray(function), np.asarray(mode)
    for name, arr, allowed in (("function", fa, _FUNCTIONS), ("mode", ma, _MODES)):
        bad = set(np.unique(arr).tolist()) - set(allowed)
        if bad:
            raise ValueError(f"{name} must be one of {allowed}, not {sorted(bad)!r}")
    if fa.ndim == 0 and ma.ndim == 0:
        return _one(str(fa), str(ma), x, y, z)
    fa = np.broadcast_to(fa, x.shape)
    ma = np.broadcast_to(ma, x.shape)
    out = [np.full(x.shape, np.nan) for _ in range(3)]
    for f in _FUNCTIONS:
        for m in _MODES:
            sel = (fa == f) & (ma == m)
            if sel.any():
                r = _one(f, m, x[sel], y[sel], z[sel])
                for o, v in zip(out, r):
                    o[sel] = v
    return tuple(out)
