"""Fixed-point formats: the one type used wherever values cross between float and fixed point.

A :class:`FixedFormat` is a two's-complement format ``Q(int_bits, frac)`` of ``width`` bits in total,
``int_bits = width - frac`` of them (sign included) above the binary point.  The hardware takes its
signal shapes from it, the bit-exact models take their wrap/round rules from it, and the command line
converts real-valued files with it, so a format is defined once.
"""

from dataclasses import dataclass

import numpy as np
from amaranth.hdl import signed

__all__ = ["FixedFormat", "wrap", "fits"]


def wrap(value, width):
    """Wrap integer(s) to a ``width``-bit two's-complement register, as hardware assignment does.

    ``value`` is a Python int or an integer numpy array; the result has the same kind.  Arrays of
    dtype ``object`` (Python ints, for words wider than 63 bits) stay exact and keep their dtype.
    """
    half = 1 << (width - 1)
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            return ((value + half) & ((1 << width) - 1)) - half
        return ((value.astype(np.int64) + half) & ((1 << width) - 1)) - half
    return ((int(value) + half) & ((1 << width) - 1)) - half


def fits(value, width):
    """True where integer(s) ``value`` are representable in ``width``-bit two's complement."""
    half = 1 << (width - 1)
    return (value >= -half) & (value < half)


@dataclass(frozen=True)
class FixedFormat:
    """Two's-complement fixed-point format.

    Parameters
    ----------
    width : int
        Total bits, sign included; 2 to 62 (values are held in numpy ``int64`` by the models, and
        products of two values must not overflow Python ints in hardware-free code).
    frac : int
        Fraction bits, 0 <= ``frac`` < ``width``.  One LSB is ``2**-frac`` of the unit (metres,
        radians, ... as the user documents).
    """

    width: int
    frac: int

    def __post_init__(self):
        if not isinstance(self.width, int) or not 2 <= self.width <= 62:
            raise ValueError(f"FixedFormat width must be an integer in 2..62, not {self.width!r}")
        if not isinstance(self.frac, int) or not 0 <= self.frac < self.width:
            raise ValueError(f"FixedFormat frac must be an integer in 0..{self.width - 1} "
                             f"(below width={self.width}), not {self.frac!r}")

    def __str__(self):
        return f"Q{self.int_bits}.{self.frac}"

    # Derived values ------------------------------------------------------------------------------

    @property
    def int_bits(self):
        """Integer bits including the sign bit."""
        return self.width - self.frac

    @property
    def lsb(self):
        """Value of one least significant bit, ``2**-frac``."""
        return 2.0 ** -self.frac

    @property
    def min_int(self):
        return -(1 << (self.width - 1))

    @property
    def max_int(self):
        return (1 << (self.width - 1)) - 1

    @property
    def min_value(self):
        return self.min_int * self.lsb

    @property
    def max_value(self):
        return self.max_int * self.lsb

    @property
    def shape(self):
        """The Amaranth shape of a signal in this format."""
        return signed(self.width)

    # Conversions ---------------------------------------------------------------------------------

    def to_int(self, value, *, name="value", rounding="nearest"):
        """Convert real value(s) to integer codes (numpy ``int64``).

        Raises ``ValueError`` naming ``name`` when a value is NaN or outside
        [``min_value``, ``max_value``]; never wraps.  ``rounding`` is ``"nearest"`` (ties away from
        zero) or ``"truncate"`` (towards minus infinity).
        """
        arr = np.asarray(value, dtype=np.float64)
        if np.isnan(arr).any():
            raise ValueError(f"{name} contains NaN")
        codes = self.round_codes(arr, rounding)
        bad = ~self.holds(arr, rounding)
        if bad.any():
            worst = arr[bad].flat[0]
            raise ValueError(f"{name} = {float(worst)!r} is outside the range of {self} "
                             f"[{self.min_value!r}, {self.max_value!r}]")
        return codes.astype(np.int64)

    def round_codes(self, value, rounding="nearest"):
        """Value(s) scaled to LSB and rounded as :meth:`to_int` does, as float64, unchecked (out of
        range, inf and NaN stay as they are)."""
        scaled = np.asarray(value, dtype=np.float64) * (1 << self.frac)
        if rounding == "nearest":
            return np.where(scaled >= 0, np.floor(scaled + 0.5), -np.floor(-scaled + 0.5))
        if rounding == "truncate":
            return np.floor(scaled)
        raise ValueError(f"rounding must be 'nearest' or 'truncate', not {rounding!r}")

    def holds(self, value, rounding="nearest"):
        """True where real value(s) are finite and, rounded as :meth:`to_int` rounds them, inside
        [``min_value``, ``max_value``]: the values :meth:`to_int` converts without raising."""
        arr = np.asarray(value, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            codes = self.round_codes(arr, rounding)
            return np.isfinite(arr) & (codes >= self.min_int) & (codes <= self.max_int)

    def to_float(self, code):
        """Convert integer code(s) to float64 value(s)."""
        return np.asarray(code, dtype=np.float64) * self.lsb

    def wrap(self, code):
        """Wrap integer code(s) to this format's width (what a hardware register does)."""
        return wrap(code, self.width)

    def fits(self, code):
        """True where integer code(s) are representable."""
        return fits(code, self.width)
