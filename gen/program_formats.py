"""Fixed-point formats per quantity for a scheduled SIMD program (``formats="per-quantity"``).

From the float peaks of a provisional run of the same schedule (:func:`robocordic.sim.bitexact.simd.run_float`)
:class:`QuantityFormats` gives every value the fraction bits its range allows and every MAC chain
its accumulator fraction position; :class:`robocordic.gen.program_builder.ProgramBuilder` then derives the
alignment shifts of every instruction from them.
"""

import math

__all__ = ["QuantityFormats"]


def _key(v):
    return (v.kind, v.index)


class QuantityFormats:
    """Formats per quantity from the float peaks of a provisional run of the same schedule.

    Values that a merge or an ADD-slot operation combines without a shift (a result and its
    fallback; ``x``, ``y`` and the result of an addition) share one format (union-find); each
    group gets ``I = 1 + ceil(log2(headroom * peak))`` integer bits (at least 1), ``F = W - I``.
    Constants used as multiplier operands or as a chain's base get a format of their own (the
    most fraction bits their values allow).  Each MAC chain gets the accumulator fraction
    position ``F_acc = acc_width - I_acc`` from the peak of its accumulator (same headroom),
    not beyond what its terms need.

    Parameters
    ----------
    blocks : list of gen.program_builder.Block
    mac_slots, add_slots : list
        The schedule (:meth:`robocordic.gen.program_schedule.ListScheduler.run`).
    peaks : tuple
        ``(input peaks {("input", k): peak}, per-instruction peaks {("mac" | "add" | "acc", pc): peak})``.
    width, acc_width : int
        Register and accumulator widths (bits).
    headroom : float
    """

    def __init__(self, blocks, mac_slots, add_slots, peaks, width, acc_width, headroom):
        self.width, self.acc_width, self.headroom = width, acc_width, headroom
        self.parent = {}
        self.const_need = {}           # value key -> consts whose codes must be in its group's format
        reg_peak, pc_peak = peaks
        peak = self._value_peaks(mac_slots, add_slots, reg_peak, pc_peak)
        self._link(blocks, add_slots)
        self.group_frac = self._group_fracs(peak)
        self.f_acc = self._accumulator_fracs(blocks, mac_slots, pc_peak)

    # union-find over value keys
    def find(self, k):
        parent = self.parent
        parent.setdefault(k, k)
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    def union(self, u, v):
        ru, rv = self.find(u), self.find(v)
        if ru != rv:
            self.parent[ru] = rv

    @staticmethod
    def _value_peaks(mac_slots, add_slots, reg_peak, pc_peak):
        """The peak of every value: results from their instruction's peak, inputs as measured."""
        peak = {}
        for t, op in enumerate(mac_slots):
            if op is not None and op["rd"] is not None:
                peak[_key(op["rd"])] = pc_peak.get(("mac", t), 0.0)
        for t, op in enumerate(add_slots):
            if op is not None:
                peak[_key(op["rd"])] = pc_peak.get(("add", t), 0.0)
        peak.update(reg_peak)     # inputs
        return peak

    def _link(self, blocks, add_slots):
        """Values combined without a shift share a group; constants among them are noted."""
        on_add = {id(op["blk"]) for op in add_slots if op is not None}
        for blk in blocks:
            linked = [blk.fallback] if blk.fallback is not None else []
            if id(blk) in on_add:
                linked += [blk.adder[0], blk.adder[2]]
            for v in linked:
                if v.kind == "const":
                    self.const_need.setdefault(_key(blk.rd), []).append(v)
                else:
                    self.union(_key(blk.rd), _key(v))

    def int_bits(self, top):
        return max(1, 1 + math.ceil(math.log2(self.headroom * top))) if top > 0 else 1

    def fits(self, values, frac):
        return all(abs(round(x * 2.0 ** frac)) < (1 << (self.width - 1)) for x in values)

    def _group_fracs(self, peak):
        """Fraction bits of every group: from its peak, fewer where a linked constant would not fit."""
        group_peak = {}
        for k, pk in peak.items():
            r = self.find(k)
            group_peak[r] = max(group_peak.get(r, 0.0), pk)
        for k, consts in self.const_need.items():
            r = self.find(k)
            group_peak[r] = max([group_peak.get(r, 0.0)] + [abs(x) for v in consts for x in v.values])
        group_frac = {}
        for r, top in group_peak.items():
            frac = self.width - self.int_bits(top)
            consts = [v for k, cs in self.const_need.items() if self.find(k) == r for v in cs]
            while frac > 0 and not all(self.fits(v.values, frac) for v in consts):
                frac -= 1
            group_frac[r] = frac
        return group_frac

    def frac_of(self, v):
        """Fraction bits of value ``v`` (its group's)."""
        return self.group_frac.get(self.find(_key(v)), self.width - 1)

    def const_frac(self, values):
        """The most fraction bits with which every one of ``values`` fits."""
        width = self.width
        top = max(abs(x) for x in values)
        if top == 0:
            return width - 1
        frac = min(width - 1, width - (2 + math.floor(math.log2(top))))
        while frac > 0 and not self.fits(values, frac):
            frac -= 1
        return frac

    def use_frac(self, v):
        """Fraction bits of ``v`` as a multiplier operand or a chain's base."""
        return self.const_frac(v.values) if v.kind == "const" else self.frac_of(v)

    def _accumulator_fracs(self, blocks, mac_slots, pc_peak):
        """The accumulator fraction position of every MAC chain."""
        acc_peak = {}             # MAC chain -> largest accumulator magnitude over its instructions
        for t, op in enumerate(mac_slots):
            if op is not None:
                bid = id(op["blk"])
                acc_peak[bid] = max(acc_peak.get(bid, 0.0), pc_peak.get(("acc", t), 0.0))
        f_acc = {}
        for blk in blocks:
            if id(blk) not in acc_peak:
                continue
            # as many fraction bits as the accumulator's range leaves, but no more than the terms,
            # the base and a rounding bit below the result need; never fewer than base and result have
            terms = max(self.use_frac(a) + self.use_frac(b) for _, a, _, b in blk.terms)
            rd = self.frac_of(blk.rd)
            base = self.use_frac(blk.add) if blk.add is not None else 0
            frac = min(self.acc_width - self.int_bits(acc_peak[id(blk)]), max(terms, base, rd + 1))
            f_acc[id(blk)] = max(frac, base, rd)
        return f_acc
