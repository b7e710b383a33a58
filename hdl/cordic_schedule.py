"""The CORDIC schedule: everything derived from a :class:`robocordic.hdl.cordic_config.CordicConfig`, once.

The bit-exact model (:mod:`robocordic.sim.bitexact.cordic`), the RTL generator (:mod:`robocordic.hdl.cordic`) and the
error bound all walk the same :class:`CordicSchedule`, so they cannot disagree about a shift
amount, an angle constant, a compensation step or a register width.

Dataflow of one sample (all integers; x/y internal: ``xw`` bits, ``F = frac + guard`` fraction
bits; z internal: ``zw`` bits, ``Fz = frac + zguard`` fraction bits):

1. **fold** (range reduction and domain checks): circular rotation with ``|z| > pi/2`` rotates by
   pi first (``x, y = -x, -y``, ``z -= sign(z) pi``); circular and hyperbolic vectoring with
   ``x < 0`` negate x and y (circular: ``z += pi`` if ``y >= 0`` else ``z -= pi``); linear
   vectoring keeps x and steers by ``sign(x) xor sign(y)`` instead;
   ``invalid`` is set where the micro-rotations cannot converge (rotation ``|z| > zlim[f]``,
   linear vectoring ``|y| > 2 |x|``, hyperbolic vectoring ``b |y| > a |x|`` (``hyp_ratio``),
   x = 0 in linear/hyperbolic vectoring, the zero vector).
2. **normalise** (vectoring only): x and y are shifted left by ``s`` (leading-zero count of
   ``(x ^ x>>sign) | (y ^ y>>sign)``, at most ``width - 2``) so that the iterations always see a
   vector of full magnitude; the shift is undone on the x output.
3. the **ops**: micro-rotations :class:`RotOp` (eq. 7/8), interleaved (``compensation=
   "interleaved"``) or trailing (``"multiply"``: 1/K as a product of factors, in the unrolled PE
   and in fixed-function serial PEs) normalisation factors :class:`ScaleOp` (eq. 10/11), the
   residual-angle correction :class:`CorrOp` (rotation), and the CSD constant-multiply terms
   :class:`CsdOp` (``"multiply"`` in a runtime-function serial PE).
4. **output**: round the internal values to the port format, ``invalid`` on overflow.

Rounding of every shifted term ``T(v, s)``: ``v >> s`` (truncate) or ``(v >> s) + bit(v, s-1)``
(nearest, ties up) -- the rounding bit enters the adder as its carry-in, so add/sub is one carry
chain: ``a + (T ^ sub) + (bit ^ sub)``.
"""

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from robocordic.hdl.cordic_bound import bound_components, quantisation_lsb, rounding_contribution
from robocordic.hdl.cordic_functions import M_OF, micro_angle
from robocordic.hdl.credit import comb_read_fits, credits_for

__all__ = ["auto_guard", "auto_iterations", "csd_digits", "RotOp", "ScaleOp", "CsdOp", "CorrOp", "BiasOp", "CordicSchedule", "build_schedule",
           "hyperbolic_repeats", "shifted", "HYP_RATIO", "SerialSlot", "serial_slots", "serial_latency",
           "serial_mul_digits", "digit_groups", "digit_credits"]

#: Hyperbolic vectoring (no range extension) is valid for ``b |y| <= a |x|``, (a, b) = (4, 5):
#: |y/x| <= 0.8, inside the convergence limit tanh(1.1182) = 0.8069 of the repeated schedule
#: (atanh 0.8 = 1.0986).  ``a x`` and ``b y`` are each at most one adder, so the check costs one
#: carry chain per pipeline stage.  With the negative-index iteration: (31, 32), 0.969 < 0.96995.
HYP_RATIO = (4, 5)
_HYP_RATIOS = {0: HYP_RATIO, 1: (31, 32)}


def hyp_ratio(extension):
    """(a, b): hyperbolic vectoring is valid for ``b |y| <= a |x|``."""
    return _HYP_RATIOS[extension]


def hyperbolic_repeats(limit):
    """Repeated hyperbolic shift amounts 4, 13, 40, ... (k <- 3k + 1) up to ``limit``."""
    out, k = [], 4
    while k <= limit:
        out.append(k)
        k = 3 * k + 1
    return out


def shifted(v, s, rounding):
    """The rounded shifted term ``T(v, s)`` on Python ints or int64 arrays (see module doc)."""
    if s == 0 or rounding == "truncate":
        return v >> s
    return (v >> s) + ((v >> (s - 1)) & 1)


@dataclass(frozen=True)
class RotOp:
    """One micro-rotation (eq. 8): ``x -= m sigma T(y, s)``, ``y += sigma T(x, s)``,
    ``z -= sigma angle``; sigma = +1 when z >= 0 (rotation) or y < 0 (vectoring), else -1.

    ``negative``: a negative-index hyperbolic iteration (Hu 1991): the terms are
    ``v - T(v, shift)`` and the angle atanh(1 - 2^-shift).
    ``angle[f]`` is the integer angle constant (z LSB) for each function the op is active for;
    functions not in ``angle`` pass through unchanged.  ``z_width`` is the width z is held in
    after this op (trimmed in fixed-rotation unrolled PEs where ``|z|`` provably shrinks).
    """
    shift: int
    angle: dict
    z_width: int
    negative: bool = False
    kind: str = "rot"


@dataclass(frozen=True)
class ScaleOp:
    """Normalisation factor (eq. 10/11): ``x += gamma T(x, s)``, ``y += gamma T(y, s)``.

    ``gamma[f]`` in {-1, 0, 1}.  ``merged``: interleaved with the preceding RotOp (same register
    stage in the unrolled PE, eq. 11); otherwise a trailing factor (eq. 10).
    """
    shift: int
    gamma: dict
    merged: bool
    kind: str = "scale"


@dataclass(frozen=True)
class CsdOp:
    """One term of the constant multiply by 1/K: ``acc (+)= sign T(src, shift)`` on x and y.

    ``term[f] = (shift, sign)`` per function, sign in {-1, 0, 1}; ``first`` copies x, y to the
    source registers and starts the accumulator at the term, ``last`` drops the source.
    """
    term: dict
    first: bool
    last: bool
    kind: str = "csd"


@dataclass(frozen=True)
class CorrOp:
    """Residual-angle correction (rotation samples only), first order in the residual z_n:
    ``zc = wrap(z, zbits)``; ``x -= m T(zc * (y >> t), shift)``; ``y += T(zc * (x >> t), shift)``.

    ``t`` drops low bits of x, y that cannot matter (``|zc| 2^(t - Fz) <= 1/4`` LSB), so the
    multipliers are only ``zbits`` x ``xw - t`` bits.  It is two ops: ``part="mul"`` (products,
    registered in the unrolled PE; a no-op cycle in the serial one) and ``part="add"``.
    """
    t: int
    shift: int
    zbits: int
    part: str = "add"          # "mul": the products (own pipeline step), "add": apply them
    kind: str = "corr"


@dataclass(frozen=True)
class BiasOp:
    """``x += b``, ``y += b`` (constant ``b = value[f]``): the output rounding's half LSB, added
    early (unrolled PE, see :func:`_output_bias`) so that the output stage only truncates.

    ``value[f]`` is ``2^(guard-1)`` divided by the gain of the factors that follow, rounded; the
    output rounding then errs by ``1/2 + |value * gain - 2^(guard-1)| / 2^guard`` output LSB.
    """
    value: dict
    kind: str = "bias"


@dataclass
class CordicSchedule:
    """Everything derived from a config; see the module docstring for the dataflow."""
    config: object
    guard: int
    zguard: int
    F: int                    # internal x/y fraction bits
    Fz: int                   # internal z fraction bits
    xw: int                   # internal x/y width
    zw: int                   # internal z width before/without trimming
    headroom: int             # integer bits of x/y above the port format
    functions: tuple
    modes: tuple
    normalise: bool
    pi_q: int
    half_pi_q: int
    zlim: dict                # rotation convergence limit per function (z LSB)
    residual: dict            # bound on |z| (rotation) / remaining angle after the last op (z LSB)
    hyp_ratio: tuple          # hyperbolic vectoring valid for b |y| <= a x
    gain: dict                # K per function
    comp_scale: dict          # achieved compensation factor per function (1.0 for none)
    ops: tuple
    steps: list = field(default_factory=list)     # op index groups sharing one adder depth
    stages: list = field(default_factory=list)    # unrolled: ("fold"|"normalise"|"output"|steps)
    loop_groups: tuple = ()   # digit: the op indices of each micro-rotation unit
    latency: int = 0
    period: int = 1
    prescale: int = 0         # x, y enter the ops as the port value << (guard - prescale)
    output_bias: dict = None  # {f: realised bias / 2^guard - 1/2} with a BiasOp: outputs truncated

    @property
    def n_rot(self):
        return sum(op.kind == "rot" for op in self.ops)

    @property
    def zero_lsbs(self):
        """``[(zx, zy)]`` per op: the low bits of x and y known to be 0 after it.

        x, y enter the ops as the port values shifted left by ``guard - prescale`` (normalised
        vectors further), so those low bits are 0; a micro-rotation ``x -= T(y, s)`` is exact
        while ``s <= zy`` (the term's rounding bit is then 0 too) and leaves ``min(zx, zy - s)``
        zero bits, a factor ``x += T(x, k)`` ``zx - k``; anything else none.  The first few
        micro-rotations therefore need no carry chain for their low bits (the RTL's
        ``zero_lsbs`` of :func:`robocordic.hdl.ecp5.add_sub`); values and the error bound are unchanged.
        """
        zx = zy = self.guard - self.prescale
        out = []
        for op in self.ops:
            if op.kind == "rot" and not op.negative:
                s = op.shift
                x_moves = any(f != "linear" for f in op.angle)
                nx = (min(zx, zy - s) if s <= zy else 0) if x_moves else zx
                ny = min(zy, zx - s) if s <= zx else 0
                zx, zy = nx, ny
            elif op.kind == "scale":
                k = op.shift
                zx = zx - k if k <= zx else 0
                zy = zy - k if k <= zy else 0
            elif not (op.kind == "corr" and op.part == "mul"):
                zx = zy = 0             # (a bias has low bits of its own)
            out.append((zx, zy))
        return out

    @property
    def correction_operand_bits(self):
        """``(residual-angle bits, multiplicand bits)`` of the correction's two products
        (``zbits``, ``xw - t``); None without a correction."""
        op = next((op for op in self.ops if op.kind == "corr" and op.part == "mul"), None)
        return None if op is None else (op.zbits, self.xw - op.t)


# -------------------------------------------------------------------------------------------------
# Compensation constants

def csd_digits(value_int):
    """Canonic signed digits of a non-negative integer: list of (bit position, sign)."""
    digits, pos, v = [], 0, value_int
    while v:
        if v & 1:
            d = 2 - (v & 3)          # +1 if v % 4 == 1, -1 if v % 4 == 3
            digits.append((pos, d))
            v -= d
        v >>= 1
        pos += 1
    return digits


def _csd_terms(c, frac_bits):
    """1/K as CSD terms [(shift, sign)], most significant first; and the value they represent.

    Shifts are >= 0 (right shifts only): for 1 <= c < 2 the constant is written 1 + CSD(c - 1)
    (a CSD of c itself could start with 2^1).
    """
    if not 0 < c < 2:
        raise ValueError(f"internal: compensation constant {c} outside (0, 2)")
    q = round(c * (1 << frac_bits))
    lead = []
    if q >= 1 << frac_bits:
        lead, q = [(0, 1)], q - (1 << frac_bits)
    terms = lead + [(frac_bits - p, s) for p, s in reversed(csd_digits(q))]
    assert all(k >= 0 for k, _ in terms)
    return terms, (q + (1 << frac_bits if lead else 0)) / (1 << frac_bits)


@lru_cache(maxsize=1024)
def _gamma_search(target, shifts, tol, beam=6000):
    """Choose gamma_k in {-1, 0, 1} so that prod(1 + gamma_k 2^-k) ~= target, with few nonzeros.

    Beam search in the log domain: candidates that can no longer reach the target with the
    remaining factors are pruned; the beam prefers a smaller remaining distance (in octaves), then
    fewer nonzero factors (each costs two adders and a rounding).  The result is the sparsest
    candidate within relative distance ``tol`` (else the closest).  Returns (dict shift -> gamma,
    achieved product).
    """
    t = math.log(target)
    logs = {k: (math.log1p(2.0 ** -k), math.log1p(-(2.0 ** -k))) for k in shifts}
    reach = np.zeros(len(shifts) + 1)
    for j in range(len(shifts) - 1, -1, -1):
        reach[j] = reach[j + 1] + logs[shifts[j]][0]
    sums = np.zeros(1)
    nnz = np.zeros(1)
    choices = np.zeros((1, 0), dtype=np.int8)
    for j, k in enumerate(shifts):
        cand_s = np.concatenate([sums, sums + logs[k][0], sums + logs[k][1]])
        cand_n = np.concatenate([nnz, nnz + 1, nnz + 1])
        cand_c = np.concatenate([np.hstack([choices, np.full((len(sums), 1), g, np.int8)])
                                 for g in (0, 1, -1)])
        rem = np.abs(t - cand_s)
        ok = rem <= reach[j + 1] * 1.0001 + tol
        if not ok.any():
            ok = rem == rem.min()
        cand_s, cand_n, cand_c, rem = cand_s[ok], cand_n[ok], cand_c[ok], rem[ok]
        order = np.lexsort((rem, cand_n, np.floor(np.log2(rem + tol))))[:beam]
        sums, nnz, choices = cand_s[order], cand_n[order], cand_c[order]
    rem = np.abs(t - sums)
    idx = np.nonzero(rem <= tol)[0]
    best = idx[np.lexsort((rem[idx], nnz[idx]))[0]] if idx.size else int(np.argmin(rem))
    gam = {k: int(g) for k, g in zip(shifts, choices[best]) if g}
    prod = 1.0
    for k, g in gam.items():
        prod *= 1 + g * 2.0 ** -k
    return gam, prod


# -------------------------------------------------------------------------------------------------

def _rot_shifts(function, n):
    """Shift amounts of the micro-rotations of one function (with hyperbolic repeats)."""
    if function == "hyperbolic":
        out = []
        for s in range(1, n + 1):
            out.append(s)
            if s in hyperbolic_repeats(n):
                out.append(s)
        return out
    return list(range(n))


def _build(config, guard, zguard):
    """Build the op list for fixed guard bits (no width trimming yet)."""
    n = config.n_iterations
    F, Fz = config.frac + guard, config.frac + zguard
    functions = config.functions
    # Union of the micro-rotations of all functions, in shift order; hyperbolic repeats follow
    # their first occurrence.  Each op lists the functions it is active for.
    rot = []                                   # (shift, {f: angle_int}, negative)
    ext = config.hyperbolic_extension if "hyperbolic" in functions else 0
    for s in range(ext + 1, 1, -1):            # i = 1 - ext .. 0, largest angle first
        rot.append((s, {"hyperbolic": round(micro_angle("hyperbolic", s, True) * (1 << Fz))}, True))
    for s in range(0, n + 1):
        act = {}
        for f in functions:
            if s in _rot_shifts(f, n):
                act[f] = round(micro_angle(f, s) * (1 << Fz))
        if act:
            rot.append((s, act, False))
        if "hyperbolic" in functions and s in hyperbolic_repeats(n):
            rot.append((s, {"hyperbolic": round(micro_angle("hyperbolic", s) * (1 << Fz))}, False))
    gain = {}
    for f in functions:
        m = M_OF[f]
        gain[f] = math.prod(math.sqrt(1 + m * 2.0 ** (-2 * s)) for s in _rot_shifts(f, n))
        if f == "hyperbolic":
            gain[f] *= math.prod(math.sqrt(1 - (1 - 2.0 ** -s) ** 2) for s, _, neg in rot if neg)
    return rot, gain, F, Fz


def _ops_with_compensation(config, rot, gain, F, prescale=0):
    """Attach the compensation ops; returns (ops as tuples, comp_scale).

    ``prescale``: the unrolled PE's inputs enter the datapath already scaled by ``2^-prescale``
    (see :func:`_prescale`); the factors then realise ``2^prescale / K``."""
    functions = config.functions
    comp_scale = {f: 1.0 for f in functions}
    ops = [("rot", s, act, neg) for s, act, neg in rot]
    if set(functions) == {"linear"}:
        return ops, comp_scale                  # K = 1: nothing to compensate
    if config.compensation == "multiply" and (config.architecture in ("unrolled", "digit")
                                              or config.function != "runtime"):
        # 1/K as a product of trailing factors (1 + gamma_k 2^-k) (ScaleOp, eq. 10): one adder per
        # coordinate and factor, nothing else held -- the CSD sum below needs copies of x and y
        # beside its accumulators in every stage (twice the registers) for a similar adder count.
        # Serial PEs: one slot pair per factor, 7 factors instead of 11 CSD terms at 24 bits and
        # no copies xs, ys; a runtime-function serial PE keeps the CSD sum (the union of the
        # functions' factors, 13-15, is longer than their CSD terms, 11-12).
        gammas = {}
        # rho * 2^(width-1) <= 1/16 LSB: each factor costs a register stage of x and y, and the
        # next one down (2^-(width+5), 1/64 LSB) needs one more factor at 24 bits
        tol = 2.0 ** -(config.width + 3)
        for f in functions:
            if f == "linear":
                gammas[f] = {}
                continue
            gammas[f], prod = _gamma_search(2.0 ** prescale / gain[f], tuple(range(1, F + 3)), tol)
            comp_scale[f] = prod / 2 ** prescale
        for k in sorted(set(k for f in functions for k in gammas[f])):
            ops.append(("scale", k, {f: gammas[f].get(k, 0) for f in functions}, False))
    elif config.compensation in ("multiply", "csd"):   # "csd": not offered by CordicConfig
        per_f = {}
        for f in functions:
            terms, val = _csd_terms(1.0 / gain[f], F + 2)
            per_f[f] = terms
            comp_scale[f] = val
        nterm = max(len(t) for t in per_f.values())
        for j in range(nterm):
            term = {f: (per_f[f][j] if j < len(per_f[f]) else (0, 0)) for f in functions}
            ops.append(("csd", term, j == 0, j == nterm - 1))
    elif config.compensation == "interleaved":
        gammas = {}
        for f in functions:
            if f == "linear":
                gammas[f] = {}
                continue
            own = sorted(set(s for s, act, neg in rot if f in act and s >= 1 and not neg))
            target = 1.0 / gain[f]
            best = None
            # Interleaved factors first (eq. 11, free in the unrolled PE); trailing factors (eq. 10)
            # only when the interleaved ones cannot reach 2^-(width+5) relative accuracy.
            tol = 2.0 ** -(config.width + 5)     # rho * 2^(width-1) <= 1/64 LSB
            for extra in range(0, 12):
                shifts = own + list(range(own[-1] + 1, own[-1] + 1 + extra))
                gam, prod = _gamma_search(target, tuple(shifts), tol)
                if best is None or abs(prod * gain[f] - 1) < abs(best[1] * gain[f] - 1):
                    best = (gam, prod)
                if abs(prod * gain[f] - 1) <= tol:
                    break
            gammas[f], comp_scale[f] = best
        new_ops, done = [], set()
        for op in ops:
            new_ops.append(op)
            s = op[1]
            if s in done or op[3]:
                continue
            done.add(s)
            gam = {f: gammas[f].get(s, 0) for f in functions}
            if any(gam.values()):
                new_ops.append(("scale", s, gam, True))
        tail = sorted(set(k for f in functions for k in gammas[f]) - done)
        for k in tail:
            new_ops.append(("scale", k, {f: gammas[f].get(k, 0) for f in functions}, False))
        ops = new_ops
    return ops, comp_scale


def _magnitude_headroom(config, ops, gain, scale=1.0):
    """Integer bits above the port format that x/y need so that no internal value can wrap.

    Coordinate bounds (units of 2^(width-1) input LSB) are propagated through the ops for every
    function: coordinate rule ``bx' = bx + by 2^-s`` (all functions), and the Euclidean rule
    ``|v'| = |v| sqrt(1 + 2^-2s)`` for circular (tighter); scale and CSD ops multiply by
    ``1 + 2^-k`` and the CSD partial sums.
    """
    worst = 1.0
    for f in config.functions:
        bx = by = scale               # the inputs as they enter the ops (``prescale``)
        eu = math.sqrt(2.0) * scale
        src = None
        acc = 0.0
        for op in ops:
            if op[0] == "rot" and f in op[2] and op[3]:
                c = 1 - 2.0 ** -op[1]
                bx, by = bx + by * c, by + bx * c
            elif op[0] == "rot" and f in op[2]:
                s = op[1]
                if f == "linear":
                    by = by + bx * 2.0 ** -s
                else:
                    bx, by = bx + by * 2.0 ** -s, by + bx * 2.0 ** -s
                    if f == "circular":
                        eu *= math.sqrt(1 + 2.0 ** (-2 * s))
                        bx, by = min(bx, eu), min(by, eu)
            elif op[0] == "scale" and op[2][f]:
                fac = 1 + op[2][f] * 2.0 ** -op[1] if op[2][f] < 0 else 1 + 2.0 ** -op[1]
                bx, by, eu = bx * fac, by * fac, eu * fac
            elif op[0] == "csd":
                k, sg = op[1][f]
                if op[2]:
                    src = max(bx, by)
                    acc = 0.0
                if sg:
                    acc = acc + 2.0 ** -k
                worst = max(worst, src * acc, src)
                if op[3]:
                    bx = by = src * acc
            worst = max(worst, bx, by)
    # strict: values must stay below 2^(width - 1 + headroom) (input LSB) -> small margin
    return max(1, math.ceil(math.log2(worst * (1 + 2.0 ** -20))))


def _z_bounds(functions, rot_ops_angles):
    """Forward bounds on |z| after each micro-rotation, per function, for |z0| <= zlim.

    ``|z_{j+1}| = ||z_j| - a_j| <= max(L_j - a_j, a_j)``, starting from ``L = zlim = sum(a) +
    a_last``.  When the schedule satisfies ``a_j <= sum(later) + a_last`` (it does for full
    schedules; truncated hyperbolic ones may miss by a few LSB) this ends at ``a_last``.
    Returns ({f: [L after op j, for every op; unchanged where f is inactive]}, zlim).
    """
    bounds, zlim = {}, {}
    for f in functions:
        own = [a[f] for a in rot_ops_angles if f in a]
        L = sum(own) + own[-1]
        zlim[f] = L
        seq = []
        for a in rot_ops_angles:
            if f in a:
                L = max(L - a[f], a[f])
            seq.append(L)
        bounds[f] = seq
    return bounds, zlim


def _trim_z(config, bounds, n, zw, negative=0):
    """z widths after each micro-rotation: trimmed to the bound in fixed-rotation unrolled PEs; in
    a digit PE each unit's register is as wide as the widest of its ops (``negative``: the
    leading negative-index ops, each a stage of its own)."""
    if config.modes != ("rotation",) or config.architecture not in ("unrolled", "digit"):
        return [zw] * n
    widths = [min(zw, max(bounds[f][j] for f in bounds).bit_length() + 1) for j in range(n)]
    if config.architecture == "digit":
        start = negative
        for size in digit_groups(n - negative, config.rotations_per_clock):
            widths[start:start + size] = [max(widths[start:start + size])] * size
            start += size
    return widths


def digit_groups(n, k):
    """Micro-rotations per unit of a digit PE: ``n`` consecutive micro-rotations over ``k`` units,
    the first ``n mod k`` units one more (each unit at most ``ceil(n / k)``: the period)."""
    q, r = divmod(n, k)
    return [q + 1] * r + [q] * (k - r)


#: Largest error (output LSB) the factors run beside the correction's multipliers may cause: the
#: products are taken from x, y before those factors and added after them (see
#: :func:`_fill_product_window`).
WINDOW_MISMATCH_LSB = 1 / 64


def _group(steps, k):
    """Register stages of a run of steps, ``k`` (``stages_per_register``) steps each.

    (One compensation factor per stage with ``k = 1``: with two, the first chain's sign bit
    reaches the second's upper half through general routing, which limits ECP5-85 to ~146 MHz.)"""
    return [sum(steps[j:j + k], []) for j in range(0, len(steps), k)]


def _fill_product_window(config, ops, i_mul, res_rad, headroom):
    """Move up to two trailing compensation factors between the correction's ``mul`` and ``add``.

    In the unrolled PE the products take two register stages (the DSP's operand and product
    registers) in which x and y only wait.  A factor ``(1 + g 2^-k)`` can run there instead: the
    products are then taken from x, y before it and added after it, i.e. the correction misses
    that factor.  The error is ``|prod(1 + g 2^-k) - 1| |P|`` with ``|P| <= |z_n| 2^(width - 1 +
    headroom)`` output LSB, so only factors with a large k qualify (the largest first, while the
    error stays within :data:`WINDOW_MISMATCH_LSB`); :mod:`robocordic.hdl.cordic_bound` adds it to the bound.
    """
    i_add = i_mul + 1
    cands = sorted((j for j in range(i_add + 1, len(ops))
                    if ops[j].kind == "scale" and not ops[j].merged),
                   key=lambda j: -ops[j].shift)
    pmax = res_rad * 2.0 ** (config.width - 1 + headroom)
    chosen, dev = [], {f: 1.0 for f in config.functions}
    for j in cands[:2]:
        trial = {f: dev[f] * (1 + ops[j].gamma.get(f, 0) * 2.0 ** -ops[j].shift) for f in dev}
        if max(abs(v - 1) for v in trial.values()) * pmax > WINDOW_MISMATCH_LSB:
            break
        chosen.append(j)
        dev = trial
    if not chosen:
        return ops
    chosen.sort()
    moved = [ops[j] for j in chosen]
    rest = [op for j, op in enumerate(ops) if j not in chosen]
    return rest[:i_add] + moved + rest[i_add:]


def _prescale(config, guard):
    """Bits the unrolled PE's x, y inputs enter the datapath below ``guard`` (0 or 1).

    Circular multiply compensation realises 1/K = 0.607 (24 bits) as a product of factors
    (1 + g 2^-k), the first of which is (1 - 2^-1) = 1/2 -- a shift.  A circular-rotation-only
    unrolled PE takes that shift at its input instead (x, y enter as ``x << (guard - 1)``: exact,
    the guard bits are 0): one factor stage fewer, and every value before the compensation is
    half as large, so x, y need one integer bit less (``headroom``).  The price: the rounding
    errors of the micro-rotations are no longer halved by that factor (the bound says by how
    much).  Vectoring PEs keep 0 (their normalisation defines the magnitude the angle
    resolution rests on), as do hyperbolic / runtime functions (1/K > 1 there).
    """
    if (config.architecture in ("unrolled", "digit") and config.compensation == "multiply"
            and config.functions == ("circular",) and config.modes == ("rotation",)
            and guard >= 1):
        return 1
    return 0


def _output_bias(config, ops, guard):
    """Put the output rounding's half LSB into the product window's second stage if it is idle.

    That stage (the DSP's product registers) holds x, y with no factor to run when no second
    factor qualifies (:func:`_fill_product_window`).  Adding there the constant that the later
    factors turn into half an output LSB makes the output rounding a truncation: no rounding
    chain and no register stage at the output.  Rotation-only PEs with round-to-nearest (the
    vectoring z output would still need its own rounding); the bias is per function, so a fixed
    function.  Returns (ops, {f: bias error in output LSB}) or (ops, None).
    """
    if (config.rounding != "nearest" or config.modes != ("rotation",)
            or len(config.functions) != 1):
        return ops, None
    i_mul = next(i for i, op in enumerate(ops) if op.kind == "corr" and op.part == "mul")
    i_add = next(i for i, op in enumerate(ops) if op.kind == "corr" and op.part == "add")
    if i_add - i_mul - 1 >= 2:
        return ops, None
    value, err = {}, {}
    for f in config.functions:
        gain = math.prod(1 + op.gamma[f] * 2.0 ** -op.shift for op in ops[i_add + 1:]
                         if op.kind == "scale")
        half = 2.0 ** (guard - 1)
        value[f] = round(half / gain)
        err[f] = abs(value[f] * gain - half) / 2.0 ** guard
    return ops[:i_add] + [BiasOp(value=value)] + ops[i_add:], err


def _assemble(config, guard, zguard):
    rot, gain, F, Fz = _build(config, guard, zguard)
    prescale = _prescale(config, guard)
    ops_t, comp_scale = _ops_with_compensation(config, rot, gain, F, prescale=prescale)
    headroom = _magnitude_headroom(config, ops_t, gain, scale=2.0 ** -prescale)
    xw = config.width + headroom + guard
    zw = config.width + 2 + zguard
    rot_angles = [t[2] for t in ops_t if t[0] == "rot"]
    zbounds, zlim = _z_bounds(config.functions, rot_angles)
    n_neg = sum(1 for t in ops_t if t[0] == "rot" and t[3])
    zws = iter(_trim_z(config, zbounds, len(rot_angles), zw, n_neg))
    output_bias = None
    ops = []
    for t in ops_t:
        if t[0] == "rot":
            ops.append(RotOp(shift=t[1], angle=dict(t[2]), z_width=next(zws), negative=t[3]))
        elif t[0] == "scale":
            ops.append(ScaleOp(shift=t[1], gamma=dict(t[2]), merged=t[3]))
        else:
            ops.append(CsdOp(term=dict(t[1]), first=t[2], last=t[3]))
    if config.correction and "rotation" in config.modes:
        rmax = max(zbounds[f][-1] for f in config.functions)
        zbits = rmax.bit_length() + 1
        # Operand truncation: the dropped low bits of x/y err by < |z_n| 2^(t - Fz) internal LSB;
        # allow 1/16 output LSB (2^(guard - 4)).  This keeps the products small: 18 x 18 bits,
        # one DSP multiplier each, for the default 24-bit PE.
        tcut = max(0, Fz - rmax.bit_length() + guard - 4)
        last = max(i for i, op in enumerate(ops) if op.kind == "rot")
        while last + 1 < len(ops) and ops[last + 1].kind == "scale" and ops[last + 1].merged:
            last += 1
        ops.insert(last + 1, CorrOp(t=tcut, shift=Fz - tcut, zbits=zbits, part="add"))
        ops.insert(last + 1, CorrOp(t=tcut, shift=Fz - tcut, zbits=zbits, part="mul"))
        if config.architecture in ("unrolled", "digit"):
            ops = _fill_product_window(config, ops, last + 1, rmax / (1 << Fz), headroom)
            ops, output_bias = _output_bias(config, ops, guard)
    sched = CordicSchedule(
        config=config, guard=guard, zguard=zguard, F=F, Fz=Fz, xw=xw, zw=zw, headroom=headroom,
        functions=config.functions, modes=config.modes, normalise="vectoring" in config.modes,
        pi_q=round(math.pi * (1 << Fz)), half_pi_q=round(math.pi / 2 * (1 << Fz)),
        zlim=zlim, hyp_ratio=hyp_ratio(config.hyperbolic_extension), residual={f: zbounds[f][-1] for f in config.functions}, gain=gain, comp_scale=comp_scale, ops=tuple(ops),
        prescale=prescale, output_bias=output_bias)
    # Steps: one carry chain each (a scale factor interleaved with iteration i (eq. 11) follows it
    # in the next step: in the same step it would put two adders in series).  Register stages
    # group ``stages_per_register`` steps; pre- and post-processing are split so that no stage
    # has more than one carry chain in series.
    sched.steps = [[i] for i in range(len(ops))]
    k = config.stages_per_register
    # the fold: compares (fold), their combination into flip / z pre-add (fold1b: no compare chain
    # feeds the flip register, which fans out to the negation chains), negation and z add (fold2)
    # -- rotation-only PEs: flip and z pre-add as LUTs in front of the negation chains
    # (fold12: the flip drives only x's and y's chains, a copy each)
    fold = ["fold", "fold12"] if config.modes == ("rotation",) else ["fold", "fold1b", "fold2"]
    stages = fold + (["normalise", "normalise2"] if sched.normalise else [])
    # The correction's products take two register stages of their own (operand registers, product
    # registers: a MULT18X18D's input and output registers on ECP5, so that no carry chain or
    # routing to the DSP shares a cycle with its 3.9 ns multiplier): [mul op, window factor],
    # [window factor] -- the factors of the product window (_fill_product_window) run on x, y
    # meanwhile; [] where there is none.
    mul = [j for j, st in enumerate(sched.steps) if any(
        ops[i].kind == "corr" and ops[i].part == "mul" for i in st)]
    if mul:
        add = next(j for j in range(mul[0] + 1, len(ops)) if ops[j].kind == "corr")
        window = sched.steps[mul[0] + 1:add]
        stages += _group(sched.steps[:mul[0]], k)
        stages += [sched.steps[mul[0]] + (window[0] if window else []), sum(window[1:], [])]
        stages += _group(sched.steps[add:], k)
    else:
        stages += _group(sched.steps, k)
    # (output2: the rounding chains; without them when a BiasOp made the rounding a truncation)
    stages += (["output"] if sched.normalise else []) + ([] if output_bias else ["output2"])
    stages += ["output3"]
    sched.stages = stages
    if config.architecture == "digit":
        _digit_stages(sched)
    elif config.architecture == "unrolled":
        # credit flow control: the last stage writes an output FIFO; read combinationally when
        # small (no cycle added: its memory is the output register), else through a register
        sched.latency = len(stages)
        if config.flow_control == "credit" and not comb_read_fits(credits_for(len(stages))):
            sched.latency += 1
        sched.period = 1
    else:
        # threads = 2 (hdl.cslow): each sample steps every other cycle, two at a time
        sched.period = serial_latency(sched)
        sched.latency = config.threads * sched.period
    return sched


def _digit_stages(sched):
    """A digit PE's stages, latency and period: the unrolled PE's stages with the run of
    micro-rotations (one stage each) replaced by ``"loop"`` (its units, ``sched.loop_groups``)."""
    config = sched.config
    loop = [i for i, op in enumerate(sched.ops) if op.kind == "rot" and not op.negative]
    sizes = digit_groups(len(loop), config.rotations_per_clock)
    starts = [sum(sizes[:g]) for g in range(len(sizes))]
    sched.loop_groups = tuple(tuple(loop[a:a + n]) for a, n in zip(starts, sizes))
    first = sched.stages.index([loop[0]])
    assert sched.stages[first:first + len(loop)] == [[i] for i in loop]
    sched.stages[first:first + len(loop)] = ["loop"]
    if "normalise" in sched.stages:
        # the normalisation's OR word registered before its leading-zero count (one stage more:
        # that stage limits the unrolled vectoring PE's clock)
        sched.stages.insert(sched.stages.index("normalise"), "normalise_or")
        if config.threads == 2:
            # and, with two threads, the priority select of its groups in two halves before
            # the count (that count stage's LUT levels limited the two-thread PEs' clock)
            sched.stages.insert(sched.stages.index("normalise"), "normalise_pri")
            if (config.width - 2).bit_length() == 5:
                # and its 5-bit shift's 8:1 level registered before the 4:1 level (the route
                # from the state register into the shift and both levels limited them next)
                sched.stages.insert(sched.stages.index("normalise2") + 1, "normalise2b")
    if config.threads == 2 and "fold12" in sched.stages:
        # and, with two threads, a rotation PE's inputs registered before the fold, z in a copy
        # per range-compare chain: z's compares, read by x's and y's negations, spanned the PE
        sched.stages.insert(0, "fold0")
    sched.period = max(sizes)
    # "loop" is one entry of the stages and len(loop) cycles (threads = 2: two per op, a cycle
    # to load the first unit)
    sched.latency = len(sched.stages) - 1 + (len(loop) if config.threads == 1 else 2 * len(loop) + 1)
    credits = digit_credits(sched.latency, sched.period, config.threads)
    if config.flow_control == "credit" and not comb_read_fits(credits):
        sched.latency += 1


def digit_credits(latency, period, threads=1):
    """Samples a digit PE can hold between input and output handshake at full rate: one per
    ``period`` (``threads = 2``: per thread one per ``2 period``, two a cycle apart)."""
    return threads * credits_for(latency, threads * period)


# -------------------------------------------------------------------------------------------------
# Word-serial PE: the slot plan (one source of truth for hdl.cordic_serial's ROM and for the latency)

@dataclass(frozen=True)
class SerialSlot:
    """One cycle of the word-serial PE's shift-add loop (see :func:`serial_slots`).

    ``src`` is the register the one shared barrel shifter reads in this slot (``x``, ``y``, the
    compensation sources ``xs``/``ys``, the correction products ``px``/``py``, or None), ``dst`` the
    register the one shared adder writes one cycle later with that term (None: no write).
    ``first``: the op's first slot (the direction sigma of a micro-rotation is latched here, from
    the state the op starts from); ``zupd``: the z update of a micro-rotation is in this slot in a
    rotation sample (its first slot: the next op's direction needs the new z), ``zupd_vec``: in a
    vectoring sample (its last slot: the direction is registered by then);
    ``copy``/``zero``: the first compensation term copies its source to ``xs``/``ys`` and starts
    the accumulator at zero; ``mload``: the correction multiplier's operands are loaded;
    ``out``: the output rounding through the same shifter and adder, ``v = T(v, guard)``
    (``x = T(x, guard + s)`` in a normalising PE, undoing the normalisation too).  ``op`` is -1
    for slots that belong to no op.
    """
    op: int
    src: object = None
    dst: object = None
    first: bool = False
    zupd: bool = False
    zupd_vec: bool = False
    copy: bool = False
    zero: bool = False
    mload: bool = False
    out: bool = False


def serial_mul_digits(corr):
    """Radix-4 digits of the residual angle ``zc`` (``corr.zbits`` bits, signed): cycles of the
    serial PE's sequential Booth multipliers."""
    return (corr.zbits + 1) // 2


def serial_slots(ops, functions, normalise=False, y_out=True):
    """The slot sequence of the word-serial PE: two slots per op, one term each.

    Every op updates x and y from two shifted terms; the serial PE has one shifter (a registered
    stage) and one adder (the next cycle), so an op takes two slots, one per term, and the adder
    of slot k runs in the same cycle as the shifter of slot k + 1.  The shifter of a slot must
    therefore never read the register the previous slot's adder is writing -- unless both slots
    belong to the same op, where reading the value from before the op is exactly what the op
    means.  The two terms of each op are ordered so that its first slot reads the other register
    (always possible: the two slots of an op read different registers).  The correction's ``mul``
    op loads the multiplier operands (the values the registers hold after the previous slot's
    adder, so no bubble) and waits one slot per radix-4 digit of the residual angle
    (:func:`serial_mul_digits`) and two more (the first digit's multiple is registered before
    the first accumulator step; the products are written to the source registers).  A term that is zero for every
    function of the config (``x -= m ...`` with m = 0: linear-only PEs) has no slot.

    ``normalise``: the PE shifts y left in the cycle before the loop (its one left shifter does x
    the cycle before), so the first slot must read x.  The loop ends with the output rounding of
    x and (``y_out``: rotation possible) y, ``out`` slots.
    """
    slots, last = [], ("y" if normalise else None)
    for i, op in enumerate(ops):
        if op.kind == "corr" and op.part == "mul":
            slots.append(SerialSlot(i, mload=True))
            # one cycle per digit, one to register the first digit's multiple, one to move the
            # products into the shift operand's source registers
            slots += [SerialSlot(i) for _ in range(serial_mul_digits(op) + 2)]
            last = None
            continue
        if op.kind == "rot":
            pair = [("y", "x"), ("x", "y")]
        elif op.kind == "corr":
            pair = [("py", "x"), ("px", "y")]
        elif op.kind == "csd" and not op.first:
            pair = [("xs", "x"), ("ys", "y")]
        else:                                   # scale, first compensation term
            pair = [("x", "x"), ("y", "y")]
        if op.kind in ("rot", "corr"):
            fns = op.angle if op.kind == "rot" else functions
            if all(f == "linear" for f in fns):
                pair = pair[1:]                 # m = 0: x does not change
        # x, or xs when the previous slot copied x to xs (the first compensation term's second
        # slot), is being written while this op's first slot would read it: start with the other
        if pair[0][0][0] == last:
            if len(pair) == 1:
                slots.append(SerialSlot(i))     # a bubble (not reached by the current schedules)
            pair.reverse()
        for k, (src, dst) in enumerate(pair):
            first_csd = op.kind == "csd" and op.first
            slots.append(SerialSlot(i, src, dst, first=k == 0, zupd=op.kind == "rot" and k == 0,
                                    zupd_vec=op.kind == "rot" and k == len(pair) - 1,
                                    copy=first_csd, zero=first_csd))
        last = pair[-1][1]
    # Only registers that the shifter reads anyway (else the output stage's own rounding adder
    # is cheaper than the operand select): x written by no slot (linear-only PEs) is the input
    # << guard and needs no rounding at all; linear-only PEs never read y.
    read = {sl.src for sl in slots}
    outs = (["x"] if normalise or ("x" in read and any(sl.dst == "x" for sl in slots)) else [])
    outs += ["y"] if y_out and "y" in read else []
    if not outs:
        return tuple(slots)
    if outs[0] == last:
        outs.reverse()
    if outs[0] == last:
        slots.append(SerialSlot(-1))              # bubble: the register is still being written
    for k, v in enumerate(outs):
        slots.append(SerialSlot(-1, v, v, first=k == 0, zero=True, out=True))
    return tuple(slots)


def serial_latency(sched):
    """Cycles from input handshake to output valid of the one-thread word-serial PE (= its period;
    ``threads = 2``: the period, the latency twice this).

    accept (raw inputs registered), fold stage 1 (comparisons, z +- pi, -x, -y registered), fold
    stage 2 (x, y, z loaded), [normalise: OR of the magnitudes, leading-zero count, shift x],
    one cycle to load the first shift operand [and shift y], one cycle per slot (shifter; the
    last slots round x and y), one to drain the adder, check and register the outputs; the next
    sample is accepted in the cycle the result is taken.
    """
    n = 1 if sched.normalise else 0
    slots = serial_slots(sched.ops, sched.functions, sched.normalise, "rotation" in sched.modes)
    fold = 2
    return 1 + fold + 3 * n + 1 + len(slots) + 1 + 1


def _quant_rad_of(config, zguard):
    """Worst-case angle-quantisation error (rad) per function for a z guard (cheap: rot ops only)."""
    rot, _, _, Fz = _build(config, 1, zguard)
    out = {}
    for f in config.functions:
        q = sum(abs(act[f] / (1 << Fz) - micro_angle(f, s, neg)) for s, act, neg in rot if f in act)
        if f == "circular":
            q += abs(round(math.pi * (1 << Fz)) / (1 << Fz) - math.pi)
        out[f] = q
    return out


#: Largest residual-angle contribution (output LSB) the automatic iteration count allows.
AUTO_ANGLE_LSB = 1 / 8


@lru_cache(maxsize=256)
def auto_iterations(config, angle_lsb=AUTO_ANGLE_LSB):
    """Smallest iteration count whose residual-angle contribution to the error bound
    (:func:`robocordic.hdl.cordic_bound.bound_components` ``"angle"``) is at most ``angle_lsb`` output LSB
    (default :data:`AUTO_ANGLE_LSB`, what ``iterations=None`` uses) for every function and mode
    of ``config`` (searched with ``compensation="none"``: the residual angle does not depend on
    the gain compensation)."""
    probe = config.replace(compensation="none")
    if config.architecture == "digit":       # the unrolled PE's micro-rotations
        probe = probe.replace(architecture="unrolled", rotations_per_clock=1, threads=1)
    hi = config.frac + (16 if config.guard is None else config.guard) + 8
    for n in range(4, hi + 1):
        sched = build_schedule(probe.replace(iterations=n))
        if all(bound_components(sched, f, m)["angle"] <= angle_lsb
               for f in sched.functions for m in sched.modes):
            return n
    return hi


#: Largest rounding contribution (output LSB) the automatic guard-bit choice allows.
AUTO_ROUNDING_LSB = 1 / 4


def _guarded(config, rounding_lsb):
    """The schedule with ``config.guard`` or, when it is ``None``, the fewest guard bits in 2..16
    whose rounding contribution to the error bound is <= ``rounding_lsb`` (16 if none is)."""
    guards = [config.guard] if config.guard is not None else list(range(2, 17))
    for g in guards:
        gz = g
        while gz < g + 24 and quantisation_lsb(config, _quant_rad_of(config, gz)) > 1 / 16:
            gz += 1
        sched = _assemble(config, g, gz)
        if config.guard is not None or rounding_contribution(sched) <= rounding_lsb:
            return sched
    return sched


@lru_cache(maxsize=256)
def auto_guard(config, rounding_lsb=AUTO_ROUNDING_LSB):
    """Fewest guard bits (2..16) whose rounding contribution to the error bound is at most
    ``rounding_lsb`` output LSB for ``config``'s other fields (default :data:`AUTO_ROUNDING_LSB`,
    what ``guard=None`` uses)."""
    return _guarded(config.replace(guard=None), rounding_lsb).guard


@lru_cache(maxsize=256)
def build_schedule(config):
    """The :class:`CordicSchedule` of ``config`` (guard bits resolved from the error analysis).

    Guard bits: ``config.guard`` or the smallest value in 2..16 whose rounding contribution to the
    error bound (:mod:`robocordic.hdl.cordic_bound`) is <= :data:`AUTO_ROUNDING_LSB`.  z guard bits: the
    smallest value >= the guard whose angle-quantisation contribution is <= 1/16 LSB.
    """
    return _guarded(config, AUTO_ROUNDING_LSB)
