"""Worst-case error analysis of the CORDIC PE (in output LSB), from its :class:`CordicSchedule`.

Notation: output LSB ``2^-frac``; internal x/y LSB ``2^-F`` (``F = frac + guard``); z LSB
``2^-Fz``; ``r`` = 1/2 (nearest) or 1 (truncate) internal LSB per rounded shifted term;
``r_o`` = 1/2 or 1 output LSB for the final rounding; ``A = 2^(width-1)`` output LSB, the largest
magnitude of a representable output coordinate.

1. **Angle residual.**  With |z0| <= zlim = sum(angles) + last angle the micro-rotations converge
   and the residual satisfies ``|z_n| <= a_last``: the forward bound ``L_{j+1} = max(L_j - a_j, a_j)``
   of the quantised schedule (equal to the last angle when the schedule satisfies the convergence
   condition).  Vectoring: the remaining angle of the vector is at most ``a_last`` likewise.
2. **Angle quantisation.**  Each angle constant is rounded to ``2^-Fz``; the worst case adds every
   error: ``q = sum |a_q - a| (+ |pi_q - pi|, circular)``.
3. **Rounding propagation.**  Each rounded term adds <= r to its coordinate; errors are propagated
   through the later ops with the coordinate rule ``e_x' = e_x + e_y 2^-s + r`` (and the Euclidean
   rule ``E' = E sqrt(1 + 2^-2s) + r sqrt 2`` for circular, keeping the smaller), through scale
   factors by ``(1 + 2^-k)`` and through the CSD multiply by the sum of its digit magnitudes plus
   ``r`` per term.  This gives ``E`` internal LSB on x/y at the end, ``E / 2^guard`` output LSB.
4. **Compensation.**  ``rho = |K * C - 1|`` where C is the realised 1/K (CSD value or product of
   normalisation factors); an output coordinate of magnitude <= A then errs by ``rho A``.

Rotation (x, y outputs; z output is 0 by contract)::

    bound = A (d + 2 d^2) + rho A + E / 2^guard + r_o,    d = a_last + q  (rad)

(a rotation-angle error d moves x' by y' sinh/sin(d) + x'(cosh/cos(d) - 1) <= A (d + 2 d^2)).
With the residual correction (``config.correction``) the residual z_n is rotated away to first
order: ``d = q`` and ``A a_last^2`` is added (circular: ``sqrt(2) A a_last^2 / 2 sqrt(1 + a_last^2
/ 9)``, the norm of ``(e^(ia) - 1 - ia) v``), and the correction's own error (its operands are
truncated so that ``|z_n| 2^(t - Fz) <= 1/4``, plus one product rounding) enters E.

Vectoring (z output; x = magnitude; y output is 0 by contract).  After normalisation the vector
entering the iterations has max(|x|, |y|) >= 2^(width-2) input LSB, so its final length is at least
``v_min`` = 2^(width-2+guard) K (circular), 2^(width-3+guard) (linear, as |y| <= 2x),
2^(width-2+guard) K sqrt(1 - t^2) (hyperbolic, |y| <= t x, t = 25/32 or ``hyp_ratio``); rounding errors E_rot (before the CSD
multiply) move the decided angle by at most ``2 E_rot / v_min`` (first order, the factor 2 covers
the perturbed direction decisions)::

    bound_z = 2^frac (a_last + q + 2 E_rot / v_min) + r_o
    bound_x = A (rho + phi^2) + E / 2^guard + r_o,   phi = a_last + 2 E_rot / v_min

The bound is reported per output and as the maximum over the outputs.
"""

import math

from robocordic.hdl.cordic_functions import micro_angle

__all__ = ["bound_components", "error_bound", "rounding_contribution", "quantisation_lsb"]


def _xy_errors(sched, f, mode="rotation"):
    """(E_rot, E_total): coordinate error bounds (internal LSB) before / after the CSD multiply."""
    r = 0.5 if sched.config.rounding == "nearest" else 1.0
    res_rad = sched.residual[f] / (1 << sched.Fz)
    ex = ey = 0.0
    eu = 0.0
    src = src_u = acc = acc_u = 0.0
    e_rot = None
    window = None                # product of the factors run between the correction's mul and add
    for op in sched.ops:
        if op.kind == "corr" and op.part == "mul":
            window = 1.0
        elif op.kind == "scale" and window is not None and op.gamma[f]:
            window *= 1 + op.gamma[f] * 2.0 ** -op.shift
        if op.kind == "rot" and f in op.angle and op.negative:
            # term v - T(v, s): the other coordinate's error (factor < 1) plus one rounding
            ex, ey = ex + ey + r, ey + ex + r
            eu = eu * 2 + r * math.sqrt(2)
        elif op.kind == "rot" and f in op.angle:
            s = op.shift
            rs = r if s > 0 else 0.0
            if f == "linear":
                ey = ey + ex * 2.0 ** -s + rs
                eu = max(ex, ey)
            else:
                ex, ey = ex + ey * 2.0 ** -s + rs, ey + ex * 2.0 ** -s + rs
                g = math.sqrt(1 + 2.0 ** (-2 * s)) if f == "circular" else 1 + 2.0 ** -s
                eu = eu * g + rs * math.sqrt(2)
        elif op.kind == "corr" and op.part == "add" and mode == "rotation":
            # truncated operand (< residual * 2^(t - Fz)), product rounding, and the propagated
            # error of the other coordinate times the residual angle
            ec = sched.residual[f] * 2.0 ** (op.t - sched.Fz) + r
            # products taken before the window's factors, added after them: |P| |window - 1|,
            # |P| <= |z_n| |v| < res_rad 2^(xw - 1)
            ec += abs(window - 1) * res_rad * 2.0 ** (sched.xw - 1)
            window = None
            ex, ey = ex + res_rad * ey + (ec if f != "linear" else 0.0), ey + res_rad * ex + ec
            eu = eu * (1 + res_rad) + ec * math.sqrt(2)
        elif op.kind == "scale" and op.gamma[f]:
            # (v + e) + g T(v + e, k) - v (1 + g 2^-k) = e (1 + g 2^-k) + g rho, |rho| <= r
            fac = 1 + op.gamma[f] * 2.0 ** -op.shift
            ex, ey, eu = ex * fac + r, ey * fac + r, eu * fac + r * math.sqrt(2)
        elif op.kind == "csd":
            if op.first:
                e_rot = min(max(ex, ey), eu)
                src, src_u, acc, acc_u = max(ex, ey), eu, 0.0, 0.0
            k, sg = op.term[f]
            if sg:
                rk = r if k > 0 else 0.0
                acc += src * 2.0 ** -k + rk
                acc_u += src_u * 2.0 ** -k + rk * math.sqrt(2)
            if op.last:
                ex = ey = acc
                eu = acc_u
    e_tot = min(max(ex, ey), eu)
    return (e_tot if e_rot is None else e_rot), e_tot


def _quant_rad(sched, f):
    sc = 1 << sched.Fz
    q = sum(abs(op.angle[f] / sc - micro_angle(f, op.shift, op.negative))
            for op in sched.ops if op.kind == "rot" and f in op.angle)
    if f == "circular":
        q += abs(sched.pi_q / sc - math.pi)
    return q


def quantisation_lsb(config, quant_rad):
    """Largest angle-quantisation contribution (output LSB) for per-function errors ``quant_rad``."""
    worst = 0.0
    for f, q in quant_rad.items():
        for m in config.modes:
            worst = max(worst, q * (2.0 ** (config.width - 1) if m == "rotation"
                                    else 2.0 ** config.frac))
    return worst


def bound_components(sched, function, mode):
    """Components of the bound (output LSB) for one function and mode; see module docstring.

    Returns a dict with ``angle``, ``quantisation``, ``rounding``, ``compensation``, ``output``
    (the contributions) and ``x``, ``y``, ``z``, ``max`` (bounds per output and overall).
    """
    cfg = sched.config
    A = 2.0 ** (cfg.width - 1)
    r_o = 0.5 if cfg.rounding == "nearest" else 1.0
    if sched.output_bias:
        # the half LSB added early (BiasOp): truncation of value + bias errs by 1/2 + its error
        r_o = 0.5 + sched.output_bias[function]
    a_last = sched.residual[function] / (1 << sched.Fz)
    q = _quant_rad(sched, function)
    e_rot, e_tot = _xy_errors(sched, function, mode)
    corrected = any(op.kind == "corr" for op in sched.ops)
    K = sched.gain[function]
    rho = 0.0 if cfg.compensation == "none" else abs(K * sched.comp_scale[function] - 1)
    g = sched.guard
    out = {"output": r_o, "compensation": rho * A, "rounding": e_tot / 2 ** g}
    if mode == "rotation":
        if corrected:
            # the residual is rotated away to first order: what is left is its square.
            # Circular: the error vector is (e^(ia) - 1 - ia) v, |e^(ia) - 1 - ia| <=
            # a^2/2 sqrt(1 + a^2/9) (|1 - cos a| <= a^2/2, |a - sin a| <= a^3/6), and
            # |v| = |output vector| < sqrt(2) A; hyperbolic keeps the cruder A a^2
            d = q
            if function == "circular":
                res = math.sqrt(2) * A * a_last * a_last / 2 * math.sqrt(1 + a_last * a_last / 9)
            else:
                res = A * a_last * a_last
            out["angle"] = res
            bxy = A * (d + 2 * d * d) + res + rho * A + e_tot / 2 ** g + r_o
        else:
            d = a_last + q
            out["angle"] = A * (a_last + 2 * d * d)
            bxy = A * (d + 2 * d * d) + rho * A + e_tot / 2 ** g + r_o
        out["quantisation"] = A * q
        out.update(x=bxy, y=bxy, z=0.0)
    else:
        inter = sched.comp_scale[function] if cfg.compensation == "interleaved" else 1.0
        if function == "circular":
            v_min = 2.0 ** (cfg.width - 2 + g) * K * inter
        elif function == "linear":
            v_min = 2.0 ** (cfg.width - 3 + g)
        else:
            t = sched.hyp_ratio[0] / sched.hyp_ratio[1]
            v_min = 2.0 ** (cfg.width - 2 + g) * K * inter * math.sqrt(1 - t * t)
        dr = 2 * e_rot / v_min
        out["angle"] = 2.0 ** cfg.frac * a_last
        out["quantisation"] = 2.0 ** cfg.frac * q
        out["rounding"] = max(out["rounding"], 2.0 ** cfg.frac * dr)
        phi = a_last + dr
        bz = 2.0 ** cfg.frac * (a_last + q + dr) + r_o
        if function == "linear":
            bx = r_o
        else:
            bx = A * (rho + phi * phi) + e_tot / 2 ** g + r_o
        out.update(x=bx, y=0.0, z=bz)
    out["max"] = max(out["x"], out["y"], out["z"])
    return out


def error_bound(sched, function, mode):
    """Worst-case error (output LSB) over the x, y, z outputs."""
    return bound_components(sched, function, mode)["max"]


def rounding_contribution(sched):
    """Largest rounding contribution over the PE's functions and modes (output LSB)."""
    return max(bound_components(sched, f, m)["rounding"]
               for f in sched.functions for m in sched.modes)
