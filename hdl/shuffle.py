"""The inverse perfect shuffle, and the multistage network of the SIMD array built from it.

Lane indices of a ``P = 2**m`` lane array are ``m``-bit numbers.  The **perfect shuffle** sends the
value in lane ``i`` to lane ``rotl(i)`` (the index rotated left by one bit: the two halves of a deck
interleaved); the **inverse perfect shuffle** "reverses the arrows" (Lee & Chang, section 3.1) and sends
lane ``i`` to lane ``rotr(i)``: even lanes to the lower half, odd lanes to the upper half.

The network between the PEs (:class:`ShuffleNetwork`) is ``m`` passes of the inverse perfect shuffle,
each followed by a column of ``P/2`` two-by-two switches on lane pairs ``(2t, 2t+1)``; every switch
output picks either input of its pair, so a switch can pass, exchange or broadcast.  Routing is by
destination tag: after pass ``s`` the switch sets bit 0 of the position to bit ``(s + 1) mod m`` of the
destination, and the ``m - 1 - s`` later rotations carry that bit to its place, so after ``m`` passes
every value is in its destination lane whatever its source (each source-destination pair has exactly
one path).  A pattern is realisable when no wire is asked to carry two different sources
(:func:`route` checks this and raises :class:`RouteError` otherwise).

Recursive doubling through the network
--------------------------------------
Step ``k`` of recursive doubling (Kogge-Stone / Hillis-Steele, the ``doubling`` trace of
:mod:`robocordic.sim.golden.recurrence`) combines in lane ``j`` its own partial product with the one of lane
``j - 2**k`` (forward recurrences) or ``j + 2**k`` (backward).  That data movement is the cyclic
shift by ``2**k`` (:func:`doubling_sources`), which the ``m`` inverse-shuffle passes realise without
conflict for every ``k`` (tested for every ``P`` up to 64): the partner value arrives in the same clock
cycle as the lane's own operand, and the lanes without a partner (``j < 2**k``) are masked off by the
control unit.  ``ceil(log2 L)`` such steps solve a recurrence of ``L <= P`` elements.  The same
network gives the unit shift the Newton-Euler steps need (``z_{i-1}``, ``omega_{i-1}``,
``f_{i+1}``) and the block-boundary shift of the p-fold parallel algorithm (steps P4-P5).
"""

from amaranth.hdl import Module, Signal, unsigned, Mux
from amaranth.lib import wiring, data
from amaranth.lib.wiring import In, Out

__all__ = ["lanes_log2", "perfect_shuffle", "inverse_shuffle", "shuffle_permutation",
           "inverse_shuffle_permutation", "permute", "RouteError", "route", "network_model",
           "doubling_sources", "shift_sources", "InverseShuffle", "ShuffleNetwork"]


def lanes_log2(lanes):
    """``m`` with ``lanes == 2**m``; ``ValueError`` naming ``lanes`` otherwise (1 <= lanes <= 1024)."""
    if not isinstance(lanes, int) or lanes < 1 or lanes > 1024 or lanes & (lanes - 1):
        raise ValueError(f"lanes must be a power of two in 1..1024, not {lanes!r}")
    return lanes.bit_length() - 1


def _index_bits(i, lanes):
    """``m`` of ``lanes``, after checking that ``i`` is one of its lane indices."""
    m = lanes_log2(lanes)
    if not 0 <= i < lanes:
        raise ValueError(f"lane index must be in 0..{lanes - 1}, not {i!r}")
    return m


def perfect_shuffle(i, lanes):
    """Destination lane of lane ``i`` under the perfect shuffle (index rotated left by one bit)."""
    m = _index_bits(i, lanes)
    if m == 0:
        return i
    return ((i << 1) | (i >> (m - 1))) & (lanes - 1)


def inverse_shuffle(i, lanes):
    """Destination lane of lane ``i`` under the inverse perfect shuffle (rotated right by one bit)."""
    m = _index_bits(i, lanes)
    if m == 0:
        return i
    return (i >> 1) | ((i & 1) << (m - 1))


def shuffle_permutation(lanes):
    """``dest[i]`` of the perfect shuffle for every lane."""
    return [perfect_shuffle(i, lanes) for i in range(lanes)]


def inverse_shuffle_permutation(lanes):
    """``dest[i]`` of the inverse perfect shuffle for every lane."""
    return [inverse_shuffle(i, lanes) for i in range(lanes)]


def permute(values, dest):
    """``out[dest[i]] = values[i]`` along the first axis (a list or numpy array)."""
    if sorted(dest) != list(range(len(values))):
        raise ValueError("dest must be a permutation of the lane indices")
    out = list(values) if not hasattr(values, "shape") else values.copy()
    for i, d in enumerate(dest):
        out[d] = values[i]
    return out


class RouteError(ValueError):
    """A data movement the shuffle network cannot do in one pass (two sources on one wire)."""


def route(sources, lanes=None):
    """Switch settings that make destination lane ``d`` receive the value of lane ``sources[d]``.

    Parameters
    ----------
    sources : sequence of int or None
        One entry per destination lane; ``None`` = don't care.  Several destinations may name the
        same source (broadcast).
    lanes : int, optional
        ``P``; default ``len(sources)``.

    Returns
    -------
    tuple of tuple of int
        ``selects[s][pos]`` in {0, 1}: after pass ``s``, the output at position ``pos`` takes the pair
        input ``(pos & ~1) | select``.  Unused outputs select 0.
    """
    lanes = len(sources) if lanes is None else lanes
    m = lanes_log2(lanes)
    if len(sources) != lanes:
        raise ValueError(f"sources must have {lanes} entries, not {len(sources)}")
    wire = [dict() for _ in range(m)]         # wire[s][pos] = source carried after pass s
    selects = [[0] * lanes for _ in range(m)]
    for d, src in enumerate(sources):
        if src is None:
            continue
        if not 0 <= src < lanes:
            raise ValueError(f"sources[{d}] = {src!r} is not a lane index in 0..{lanes - 1}")
        pos = src
        for s in range(m):
            pos_in = inverse_shuffle(pos, lanes)
            bit = (d >> ((s + 1) % m)) & 1
            pos_out = (pos_in & ~1) | bit
            held = wire[s].get(pos_out)
            if held is not None and held != src:
                raise RouteError(f"pattern {list(sources)} needs lanes {held} and {src} on one wire "
                                 f"after pass {s} (position {pos_out})")
            wire[s][pos_out] = src
            selects[s][pos_out] = pos_in & 1
            pos = pos_out
        assert pos == d
    return tuple(tuple(row) for row in selects)


def network_model(values, selects):
    """What :class:`ShuffleNetwork` outputs for lane ``values`` (list or array, first axis = lanes)."""
    lanes = len(values)
    cur = list(values)
    dest = inverse_shuffle_permutation(lanes)
    for row in selects:
        shuffled = permute(cur, dest)
        cur = [shuffled[(pos & ~1) | row[pos]] for pos in range(lanes)]
    return cur


def shift_sources(lanes, distance):
    """Cyclic shift: lane ``d`` receives lane ``(d - distance) mod lanes``."""
    return [(d - distance) % lanes for d in range(lanes)]


def doubling_sources(lanes, step, direction="forward"):
    """Partner pattern of recursive-doubling step ``step`` (0-based): distance ``2**step``.

    Forward recurrences take the lower neighbour ``j - 2**step``, backward ones the upper
    ``j + 2**step``; lanes without a partner get the cyclic wrap-around (masked off by the program).
    """
    if direction not in ("forward", "backward"):
        raise ValueError(f"direction must be 'forward' or 'backward', not {direction!r}")
    dist = 1 << step
    return shift_sources(lanes, dist if direction == "forward" else -dist)


class InverseShuffle(wiring.Component):
    """The inverse perfect shuffle as wiring: ``o[rotr(i)] = i[i]`` (combinational, no logic).

    Parameters
    ----------
    lanes : int
        ``P``, a power of two.
    shape : amaranth shape
        Of one lane's value.

    Members
    -------
    i : In(ArrayLayout(shape, P))
        Lane values.
    o : Out(ArrayLayout(shape, P))
        ``o[rotr(k)] = i[k]``.
    """

    def __init__(self, lanes, shape):
        lanes_log2(lanes)
        self.lanes = lanes
        super().__init__({"i": In(data.ArrayLayout(shape, lanes)),
                          "o": Out(data.ArrayLayout(shape, lanes))})

    def elaborate(self, platform):
        m = Module()
        for i in range(self.lanes):
            m.d.comb += self.o[inverse_shuffle(i, self.lanes)].eq(self.i[i])
        return m


class ShuffleNetwork(wiring.Component):
    """``log2 P`` inverse-shuffle passes with a column of 2x2 switches after each (combinational).

    Destination lane ``d`` receives the value of lane ``sources[d]`` for the switch settings
    :func:`route` computes from ``sources`` (packed by :meth:`select_word`); a pattern that two
    sources would need one wire for has no settings (:class:`RouteError`).  The values pass
    unchanged: the network is format-agnostic (the SIMD array routes ``W``-bit register codes).

    Parameters
    ----------
    lanes : int
        ``P``, a power of two (1..1024); ``P = 1`` has no passes (``o = i``).
    shape : amaranth shape
        Of one lane's value.

    Members
    -------
    i : In(ArrayLayout(shape, P))
        Lane values.
    select : In(unsigned(max(1, log2(P) * P)))
        Switch settings: bit ``s * P + pos`` is ``selects[s][pos]`` of :func:`route` (after pass
        ``s``, output ``pos`` takes the odd input of its pair when set).
    o : Out(ArrayLayout(shape, P))
        Routed values: ``o[d] = i[sources[d]]``.
    """

    def __init__(self, lanes, shape):
        self.stages = lanes_log2(lanes)
        self.lanes = lanes
        super().__init__({"i": In(data.ArrayLayout(shape, lanes)),
                          "select": In(unsigned(max(1, self.stages * lanes))),
                          "o": Out(data.ArrayLayout(shape, lanes))})
        self._shape = shape

    @staticmethod
    def select_word(selects):
        """Pack :func:`route` settings into the integer for the ``select`` port."""
        word = 0
        lanes = len(selects[0]) if selects else 1
        for s, row in enumerate(selects):
            for pos, bit in enumerate(row):
                word |= (bit & 1) << (s * lanes + pos)
        return word

    def elaborate(self, platform):
        m = Module()
        P = self.lanes
        cur = [self.i[j] for j in range(P)]
        dest = inverse_shuffle_permutation(P)
        for s in range(self.stages):
            shuffled = permute(cur, dest)
            nxt = []
            for pos in range(P):
                w = Signal(self._shape, name=f"pass{s}_lane{pos}")
                base = pos & ~1
                m.d.comb += w.eq(Mux(self.select[s * P + pos], shuffled[base + 1], shuffled[base]))
                nxt.append(w)
            cur = nxt
        for j in range(P):
            m.d.comb += self.o[j].eq(cur[j])
        return m
