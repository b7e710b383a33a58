"""The normalising shift of the IK pipeline's square roots, in numpy and in Amaranth.

A CORDIC square root ``sqrt(w)`` by hyperbolic vectoring of ``(w + c, w - c)`` converges only while
``(w - c) / (w + c)`` stays inside the PE's domain (4/5, or 31/32 with the hyperbolic extension), so a
fixed ``c`` covers a fixed ratio of ``w`` and fails towards ``w = 0`` -- the shoulder-offset cylinder and
the stretched elbow of the PUMA.  Shifting ``w`` by an even number of bits first, ``w' = w 4**k`` in
``[1/16, 1/4)``, puts every positive ``w`` in the middle of the domain: ``hyp(w' + 1/16, w' - 1/16)
= sqrt(w') / 2`` with ratio at most 3/5, and ``sqrt(w) = 2 sqrt(w') 2**-k`` is the root shifted back.

Two switch operations of the task graph use it (:data:`robocordic.hdl.pipeline_plan.SWITCH_OPS`):

``("normalise", offset)``
    ``out = in 4**k + offset`` with ``k = normalising_shift(ref)``;
``("denormalise", scale_log2)``
    ``out = in 2**(scale_log2 - k)``, ``k`` again of ``ref``.

``ref`` is the raw code of the value being square-rooted, in its producer's format (not converted), so
both nodes of a root find the same ``k`` whatever their own formats.  On integer codes ``k`` is limited
to the shifts the format can hold (:func:`shift_range`); in real arithmetic (``fmt=None``) it is exact.

A value ``<= 0`` has root 0: ``normalise`` then gives the vectoring the in-domain operands of
``w' = 1/16`` and ``denormalise`` returns 0.  A value within :data:`ROOT_TOLERANCE_LSB` below 0 is a
rounding error of a pose on the boundary (the wrist centre on the shoulder-offset cylinder, the arm
fully stretched), not a pose out of reach; below that, :func:`out_of_reach` is the pose's
``unreachable`` test.
"""

import math

import numpy as np
from amaranth.hdl import Cat, Const, Mux
from amaranth.lib import data

__all__ = ["NORMAL_RANGE", "ROOT_TOLERANCE_LSB", "out_of_reach", "out_of_reach_hdl", "shift_code_layout",
           "shift_code_hdl", "SHIFT_REGISTERS", "shift_range", "normalising_shift", "shift_codes", "shift_values",
           "normalise_value", "denormalise_value", "normalise_hdl", "denormalise_hdl"]

#: ``w 4**k`` lands in ``[NORMAL_RANGE[0], NORMAL_RANGE[1])``.
NORMAL_RANGE = (1 / 16, 1 / 4)

#: Codes of a square root's argument down to this many LSB below 0 are a boundary pose's rounding
#: (root 0), not a pose out of reach.
ROOT_TOLERANCE_LSB = 16

#: Bits per flag of :func:`shift_code_hdl`'s sign tests of the reference (``ref > 0``, out of
#: reach), registered and combined a stage later.
FLAG_GROUP = 8


def out_of_reach(ref, fmt=None):
    """The argument ``ref`` of a square root is negative beyond rounding: real values below 0, or
    codes of ``fmt`` more than :data:`ROOT_TOLERANCE_LSB` below 0."""
    ref = np.asarray(ref)
    return ref < (0 if fmt is None else -ROOT_TOLERANCE_LSB)


def out_of_reach_hdl(ref):
    """Amaranth :func:`out_of_reach` of a raw code."""
    return ref < -ROOT_TOLERANCE_LSB


def shift_range(fmt):
    """``(kmin, kmax)``: the shifts of a code of :class:`~robocordic.hdl.fixed.FixedFormat` ``fmt``,
    from the largest value (``kmin``, a right shift) to one LSB (``kmax``) landing in :data:`NORMAL_RANGE`."""
    kmax = (fmt.frac - 3) // 2                     # 2**-frac 4**kmax < 1/4
    kmin = math.floor((fmt.frac - fmt.width - 1) / 2)   # 2**(width-1-frac) 4**kmin <= 1/4
    return kmin, kmax


def normalising_shift(ref, fmt=None):
    """``k`` with ``ref 4**k`` in :data:`NORMAL_RANGE` (0 where ``ref <= 0``).

    ``ref`` real values (``fmt=None``) or integer codes of ``fmt``.
    """
    ref = np.asarray(ref)
    if fmt is None:
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.ceil(-np.log(np.where(ref > 0, ref, 1.0)) / math.log(4) - 1) - 1
        return np.where(ref > 0, k, 0).astype(np.int64)
    kmin, kmax = shift_range(fmt)
    ref = ref.astype(np.int64)
    k = np.full(ref.shape, kmin, dtype=np.int64)
    for j in range(kmin + 1, kmax + 1):
        k = np.where(ref < _threshold(fmt, j), j, k)
    return np.where(ref > 0, k, 0)


def _threshold(fmt, k):
    """Codes of ``fmt`` below ``2**(frac - 2 - 2k)`` (value ``4**-k / 4``) take shift ``k`` or more."""
    e = fmt.frac - 2 - 2 * k
    return 1 << e if e >= 0 else 0


def shift_codes(code, s):
    """``code 2**s`` on integer codes, rounded half up where ``s < 0``."""
    code = np.asarray(code, dtype=np.int64)
    s = np.asarray(s, dtype=np.int64)
    up = code << np.maximum(s, 0)
    r = np.maximum(-s, 0)
    down = (code + np.where(r > 0, np.int64(1) << np.maximum(r - 1, 0), 0)) >> r
    return np.where(s >= 0, up, down)


def shift_values(v, s):
    """``v 2**s`` in real arithmetic."""
    return np.asarray(v, dtype=np.float64) * np.exp2(np.asarray(s, dtype=np.float64))


def normalise_value(op, v, ref, fmt=None, ref_fmt=None):
    """``("normalise", offset)`` on real values or (with formats) codes of ``fmt``."""
    k = normalising_shift(ref, ref_fmt)
    positive = np.asarray(ref) > 0
    if fmt is None:
        return np.where(positive, shift_values(v, 2 * k), NORMAL_RANGE[0]) + op[1]
    return np.where(positive, shift_codes(v, 2 * k), _code(NORMAL_RANGE[0], fmt)) + _code(op[1], fmt)


def _code(value, fmt):
    return int(round(value * 2 ** fmt.frac))


def denormalise_value(op, v, ref, fmt=None, ref_fmt=None):
    """``("denormalise", scale_log2)`` on real values or (with formats) codes of ``fmt``."""
    k = normalising_shift(ref, ref_fmt)
    return np.where(np.asarray(ref) > 0, (shift_values if fmt is None else shift_codes)(v, op[1] - k), 0)


def _shift_hdl(v, s, add=0):
    """Amaranth ``v 2**s + add`` for a constant ``s``, rounded half up for right shifts: one adder
    (the rounding half and the integer ``add``, shifted up, are one constant)."""
    if s >= 0:
        return (v << s) + add if add else v << s
    return (v + ((1 << (-s - 1)) + (add << -s))) >> -s


def shift_code_layout(ref_fmt):
    """The :func:`shift_code_hdl` of a reference in format ``ref_fmt``: the shift's index
    ``k - kmin``, ``positive`` (``ref > 0``) and ``out_of_reach`` (:func:`out_of_reach`)."""
    kmin, kmax = shift_range(ref_fmt)
    return data.StructLayout({"index": (kmax - kmin).bit_length(), "positive": 1, "out_of_reach": 1})


def _same(value, _tag):
    return value


def shift_code_hdl(ref, ref_fmt, register=_same):
    """What a shift needs of its reference, as an Amaranth value of :func:`shift_code_layout`.

    The pipeline registers it in place of the raw reference, so that the comparisons and the count
    run in the operand's conversion cycles and the switch's own cycle is one barrel shift and one
    add.  The index counts the conditions ``ref < threshold(k)``, which hold for every ``k`` up to
    the shift (a thermometer code).  The thresholds are powers of two: ``ref < 2**e`` is ``ref``
    negative or its bits from ``e`` up all zero, so the reference's bits are cut into the regions
    between consecutive thresholds, each with a nonzero flag (an OR of two bits, no compare
    chain), and the index is that of the first nonzero region from the top (all of them for a
    negative ``ref``): a priority select.  ``ref > 0`` and out of reach come from the sign and
    flags per FLAG_GROUP bits.  ``register(value, tag)``: the flags as the count sees them (a
    register between the flags and the count; default: none)."""
    kmin, kmax = shift_range(ref_fmt)
    top = len(ref) - 1                     # the sign bit
    regions, hi = [], top
    for k in range(kmin + 1, kmax + 1):
        e = _threshold(ref_fmt, k).bit_length() - 1        # >= 1 for every k of shift_range
        regions.append(ref[e:hi].any() if e < hi else Const(0, 1))
        hi = min(hi, e)
    t = ROOT_TOLERANCE_LSB.bit_length() - 1
    nonzero = [ref[i:i + FLAG_GROUP].any() for i in range(0, top, FLAG_GROUP)]
    ones = [ref[i:i + FLAG_GROUP].all() for i in range(t, len(ref), FLAG_GROUP)]
    flags = register(Cat(ref[-1], *regions, *nonzero, *ones), "flags")
    n = len(regions)
    sign = flags[0]
    regions, nonzero = flags[1:1 + n], flags[1 + n:1 + n + len(nonzero)]
    ones = flags[1 + n + len(nonzero):]
    index = Const(n, range(n + 1))
    for j in reversed(range(n)):           # the top region last: the first nonzero one wins
        index = Mux(regions[j], j, index)
    index = Mux(sign, n, index)
    return Cat(index[:n.bit_length()], ~sign & nonzero.any(), sign & ~ones.all())


def normalise_hdl(op, v, code, fmt, ref_fmt, register=_same):
    """Amaranth :func:`normalise_value` of the signed code ``v`` (format ``fmt``) by the shift
    ``code`` (:func:`shift_code_hdl`, a :class:`~amaranth.lib.data.View` or its bits):
    ``v 4**k = (v << 2 (k - kmin)) 4**kmin``, one barrel shift by a variable amount, then a fixed
    rounding shift with the offset in its adder (rounded once, as :func:`shift_codes`).
    ``register(value, tag)``: one stage of registers (default: none) after each of the barrel
    shift's two parts (:func:`_barrel`), ``ref > 0`` delayed with them: with registers the
    result is :data:`SHIFT_REGISTERS` cycles later."""
    kmin, _ = shift_range(ref_fmt)
    code = data.View(shift_code_layout(ref_fmt), code)
    wide = _barrel(v, code.index, 1, register)
    shifted = _shift_hdl(wide, 2 * kmin, add=_code(op[1], fmt))
    positive = register(register(code.positive, "positive_0"), "positive")
    return Mux(positive, shifted, _code(NORMAL_RANGE[0] + op[1], fmt))


def denormalise_hdl(op, v, code, fmt, ref_fmt, register=_same):
    """Amaranth :func:`denormalise_value` of the signed code ``v`` (format ``fmt``) by the shift
    ``code`` (:func:`shift_code_hdl`): ``v 2**(s - k) = (v << (kmax - k)) 2**(s - kmax)``;
    ``register`` as :func:`normalise_hdl`'s."""
    kmin, kmax = shift_range(ref_fmt)
    code = data.View(shift_code_layout(ref_fmt), code)
    back = (Const(kmax - kmin) - code.index).as_unsigned()[:(kmax - kmin).bit_length()]
    wide = _barrel(v, back, 0, register)
    positive = register(register(code.positive, "positive_0"), "positive")
    return Mux(positive, _shift_hdl(wide, op[1] - kmax), 0)


#: Register stages :func:`normalise_hdl` / :func:`denormalise_hdl` put in with a ``register``.
SHIFT_REGISTERS = 2


def _barrel(v, amount, log2_step, register):
    """``v << (amount << log2_step)`` in two parts, by ``amount``'s two low bits and then by
    the rest, each through ``register`` (tags ``shifted_0``, ``shifted``), so that with registers
    each part is one 4:1 level per bit."""
    low = register(v << (amount[:2] << log2_step), "shifted_0")
    rest = register(amount[2:], "amount_0")
    return register(low << (rest << (log2_step + 2)), "shifted")
