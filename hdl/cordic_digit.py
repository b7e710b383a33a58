"""The digit PE: k micro-rotations per clock, between the word-serial and the unrolled PE.

``CordicConfig(architecture="digit", rotations_per_clock=k)``.  The PE is the unrolled PE (the
same stages of the same schedule: fold, normalisation, Hu's negative-index iteration, the
compensation factors, the residual correction, the output) with its run of n micro-rotations
replaced by a chain of k *units*.  Unit g runs the consecutive micro-rotations
``schedule.loop_groups[g]`` (:func:`robocordic.hdl.cordic_schedule.digit_groups`: at most
``ceil(n / k)`` each) on one sample, one per cycle, on its own register, barrel shifter and three
adders::

    src = first ? previous unit's register : own register      (a 2:1 select)
    own register <= micro-rotation(src, shift, angle of this cycle's op)

The sample's first op in unit g reads the previous unit's register, the others the unit's own: a
sample enters unit g the cycle after it left unit g - 1, so the chain takes exactly n cycles, as
the n unrolled stages do (the latency is the unrolled PE's; vectoring PEs register the
normalisation's OR word before its leading-zero count, a stage more), and holds a unit for at most
``period = ceil(n / k)`` cycles.  Any two samples at least ``period`` cycles apart therefore never
meet in a unit: ``i.ready`` waits ``period`` cycles after each accepted sample (a down-counter),
besides the unrolled PE's credit or stall condition.  The valid bit chain of the unrolled
pipeline (``v[j]``: a sample runs loop op j now) gives each unit's source select; a counter per
unit steps the op index, and a registered ROM gives the next cycle's shift selects, angle
constant and active flags (runtime functions).

``threads=2``: each unit is a ring of two register stages, the shift (the unit's register ->
the registered terms and a copy of the state) and the add (-> the unit's register, or the next
unit's when the op was the unit's last), so each op takes two cycles and a unit holds two samples
a cycle apart; the shifter and the adder no longer share a cycle (the 24-bit k = 1 PE: 186
against 122 MHz).  The spacing rule is per thread (cycle parity): ``2 period`` cycles, so two
samples may enter back to back; ``latency`` is the unrolled stages' plus ``2 n + 1`` (and the
stages added below).

The barrel shifter of unit g covers the shift amounts of its ops, ``base + d`` with ``d`` in
4:1 levels (:func:`robocordic.hdl.ecp5.mux4`) after a constant shift ``base``, and yields the
rounded term ``T(v, s)`` of the schedule as ``w = (v << 1) >> s``, ``T = w >> 1``, carry-in
``w[0]`` (``nearest``): the same integers as the unrolled PE's constant shifts.  A unit with one
op and one thread is the unrolled PE's stage (constant shift, no select):
``rotations_per_clock = n`` is the unrolled pipeline.

Two threads, retimed for the shared IK pipeline's clock (registers, and in the fold one cycle of
latency, no period): a 5-bit ``d`` is a 4:1 level by 8 (shifts by 0, 8, 16, 24), a 4:1 level by 2 and a
2:1 level by 1 in a LUT of its own, which nextpnr packs with the term register (it packs a
register with a LUT's output, never with a ``PFUMX``'s or an ``L6MUX21``'s: an 8:1 level last
left each term register a route away); the shift select is a copy per SELECT_GROUP term bits of x and
of y, each loaded from a register of the next op's ROM word a cycle ahead (one LUT of two
registers); the add stage's direction reads a copy of the sign bits per carry chain and each
state register's load select a copy of its own.
The vectoring normalisation's OR stage registers, per LZ_GROUP bits, a nonzero flag and the
group's own leading zeros, so that the count's stage is a priority select; a 5-bit count drives
the shift (8:1 and 4:1 levels) through a copy per NORMALISE_GROUP bits, x's and y's copies from
priority selects on sets of the OR stage's registers of their own, the 8:1 level registered
before the 4:1 level (stage ``normalise2b``); the output's de-normalising
shift is in 4:1 levels through a copy of the count per SELECT_GROUP bits.  The fold's tests that ended in the ``inv`` flag's LUTs after a carry chain or a
wide AND -- the hyperbolic ratio test (its signs and zero tests) and circular vectoring's
``x = y = 0`` (flags per ZERO_GROUP bits) -- are registered as parts and ORed into ``inv`` in
the next stage; a rotation PE's fold flags (``c_big``, ``c_small``: its range compares) are
registered in a copy per negation chain, x's and y's from compare chains of their own, each
on a copy of z in the PE's input registers (stage ``fold0``, a cycle more: the compares read
z, the flags drive x's and y's negations, and the two were a route across the PE).  The
add stage's angle ROM reads a copy of the op counter per ROM_GROUP bits, and each shift-select
copy a copy of the run flag.

:class:`robocordic.hdl.cordic.CordicPE` is the component; its ``elaborate`` calls :func:`build_digit`.
"""

from amaranth.hdl import Cat, Const, Mux, Signal, signed

from robocordic.hdl.cordic_datapath import Decode, direction, leading_zeros, ratio_ok_of
from robocordic.hdl.cordic_unrolled import UnrolledBuilder, stored_fields
from robocordic.hdl.credit import CreditFifo, comb_read_fits
from robocordic.hdl.ecp5 import add_signed_const, mux4, mux8, negate_if

__all__ = ["build_digit", "DigitBuilder", "loop_lut_estimate", "SELECT_GROUP"]

#: Term bits per copy of a two-thread unit's shift select (each copy drives its group's
#: multiplexers at every level of the barrel shifter).
SELECT_GROUP = 8
#: Bits per group of the two-thread normalisation's leading-zero count (its OR stage's groups),
#: and the bits of a group's own count.
LZ_GROUP = 4
LZ_BITS = 2
#: Bits of x or y per copy of the two-thread normalisation's count (fewer copies than the
#: units' selects: the count's own stage routes to each of them).
NORMALISE_GROUP = 16
#: Bits per group of the two-thread fold's zero tests (circular vectoring's x and y, the
#: hyperbolic ratio test's e1 and e2), registered and ANDed a stage later.
ZERO_GROUP = 8
#: Bits of a two-thread unit's add-stage constants (angles, active flags) per copy of the op
#: counter that looks them up.
ROM_GROUP = 8
#: The fold's registered range compares that decide a rotation PE's negations (``fold12``),
#: each registered in a copy per chain with two threads.
FOLD_FLAGS = ("c_big", "c_small")


def build_digit(pe, platform=None):
    """The :class:`amaranth.hdl.Module` of the digit PE ``pe`` (a :class:`robocordic.hdl.cordic.CordicPE`)."""
    return DigitBuilder(pe, platform).build()


def _and(a, b):
    if isinstance(a, Const):
        return b if a.value else Const(0, 1)
    if isinstance(b, Const):
        return a if b.value else Const(0, 1)
    return a & b


def _any(bits):
    """OR of 1-bit values, constants folded (a constant enable stays a constant for ``add_sub``)."""
    out = Const(0, 1)
    for b in bits:
        if isinstance(b, Const):
            if b.value:
                return Const(1, 1)
            continue
        out = b if isinstance(out, Const) else out | b
    return out


class DigitBuilder(UnrolledBuilder):
    """The unrolled builder with the micro-rotations as a chain of units (see the module
    docstring)."""

    def build(self):
        cfg, s, pe = self.cfg, self.s, self.pe
        if cfg.threads == 2:
            self.em.zero_groups = ZERO_GROUP
        self.en = self._flow_control()
        f = pe.i.payload.function if cfg.function == "runtime" else None
        mc = pe.i.payload.mode if cfg.mode == "runtime" else None
        st = None
        valid_prev = self.accept
        for k, stage in enumerate(s.stages):
            pre = f"st{k}"
            st = self._ratio_combined(st, pre)
            if stage == "output3":
                self._output(st, valid_prev, pre)
                break
            if stage == "loop":
                st, valid_prev = self._loop(st, valid_prev, pre)
                continue
            st, done = self._stage(k, stage, st, f, mc, pre)
            if cfg.threads == 2 and _next_stage(s, k) == "output" and "s" in st:
                # the de-normalising shift's select in a copy per SELECT_GROUP bits of x
                st = st | {f"s_o{c}": st["s"] for c in range(-(-s.xw // SELECT_GROUP))}
            st, valid_prev = self._register(st, done, valid_prev, pre)
        return self.m

    def _stage(self, k, stage, st, f, mc, pre):
        """The unrolled PE's stage, but the normalisation in two: the OR word of the magnitudes
        (``normalise_or``), then its leading-zero count (:meth:`robocordic.hdl.cordic_datapath.DatapathEmitter.normalise`'s);
        and the hyperbolic ratio test of ``fold2`` registered as its sign and zero tests, which
        the next stage combines into the ``inv`` flag (:meth:`_ratio_deferred`)."""
        if stage == "fold2" and "ax" in st:
            return self._ratio_deferred(st, pre), {}
        if stage == "fold0":
            return self._fold_inputs(f), {}
        if self.cfg.threads == 2 and stage == "fold" and _next_stage(self.s, k) == "fold12":
            return self._fold_registered(st, mc, pre), {}
        if stage == "fold12" and "c_big_x" in st:
            return self._fold12_copies(st, pre), {}
        if stage == "output" and self.cfg.threads == 2:
            return self._output_shift(st, pre), {}
        if stage == "normalise_or":
            return self._normalise_or(st, pre), {}
        if stage == "normalise_pri":
            return self._normalise_pri(st, pre), {}
        if stage == "normalise":
            return self._normalise_count(st, pre), {}
        if stage == "normalise2":
            return self._normalise_shift(st, pre, split=_next_stage(self.s, k) == "normalise2b"), {}
        if stage == "normalise2b":
            return self._normalise_shift_high(st, pre), {}
        return super()._stage(k, stage, st, f, mc, pre)

    def _fold_inputs(self, f):
        """``fold0``: the PE's inputs, z also in a copy per x's and y's range-compare chain
        (``zc_x``, ``zc_y``, kept apart by :meth:`_register`), and the function code where it
        is a run-time input."""
        p = self.pe.i.payload
        out = {"x": p.x, "y": p.y, "z": p.z, "zc_x": p.z, "zc_y": p.z}
        return out | ({"f": f} if f is not None else {})

    def _fold_registered(self, st, mc, pre):
        """``fold`` of a rotation PE with two threads, on the inputs registered by ``fold0``
        (:meth:`_fold_inputs`), and its range compares in a chain per negation
        (:meth:`_fold_flag_chains`)."""
        f = st.get("f")
        out = self.em.fold(st["x"], st["y"], st["z"], f, mc, pre, split=True)
        flags = {key: out.pop(key) for key in FOLD_FLAGS}
        return out | self._fold_flag_chains(st, flags, f, mc, pre)

    def _fold_flag_chains(self, st, flags, f, mc, pre):
        """The fold's range compares (``flags``: ``c_big``, ``c_small`` on z) for each chain of
        :meth:`_fold12_copies`: z's are the fold's, x's and y's the same compares on z's copies
        (``st``: the registered inputs, ``zc_x``, ``zc_y``) in chains of their own, so that each
        flag register sits at its compare chain and its negation chain (one compare chain
        driving all three was a route across the PE)."""
        s, em = self.s, self.em
        dec = Decode(self.cfg, f, mc)
        on = ~dec.vec & dec.is_f["circular"]
        out = {f"{key}_z": val for key, val in flags.items()}
        # (the inputs' z: the fold's z without its zero guard bits, as DatapathEmitter.gt / lt)
        big, small = s.half_pi_q >> s.zguard, -(s.half_pi_q >> s.zguard)
        for pad, chain in ((1, "x"), (2, "y")):
            v = st[f"zc_{chain}"].as_signed()
            # (2^pad v against 2^pad c, + 2^pad - 1 for ">": the same tests, in chains whose
            # cells differ from the first one on, so that synthesis merges none of them)
            u = Cat(Const(0, pad), v).as_signed()
            out[f"c_big_{chain}"] = em.sig(1, f"{pre}_c_big_{chain}",
                                           on & em.gt(u, (big << pad) + (1 << pad) - 1, f"{pre}_big_{chain}"))
            out[f"c_small_{chain}"] = em.sig(1, f"{pre}_c_small_{chain}",
                                             on & em.lt(u, small << pad, f"{pre}_small_{chain}"))
        return out

    def _fold12_copies(self, st, pre):
        """:meth:`robocordic.hdl.cordic_datapath.DatapathEmitter.fold12` with each chain's
        negation flags a copy of its own (``c_big_x`` ...: the registered range compares, kept
        apart by :meth:`_register`), so that no flag register drives all three chains."""
        s = self.s
        out = {key: val for key, val in st.items() if not key.startswith("c_")}
        for key in ("x", "y"):
            out[key] = negate_if(self.m, self.platform, st[key], st[f"c_big_{key}"],
                                 st[f"c_small_{key}"], width=s.xw, name=f"{pre}_{key}",
                                 zero_lsbs=s.guard - s.prescale)
        out["z"] = add_signed_const(self.m, self.platform, st["z"], s.pi_q, st["c_big_z"],
                                    st["c_small_z"], width=s.zw, name=f"{pre}_z")
        return out

    def _ratio_deferred(self, st, pre):
        """``fold2`` with its ratio test's parts (:meth:`robocordic.hdl.cordic_datapath.DatapathEmitter.ratio_parts`:
        the zero tests as flags per ZERO_GROUP bits) and the sign of x as state (``okp_*``): no
        carry chain or wide AND feeds the ``inv`` flag's LUTs in the same cycle."""
        rest = {key: val for key, val in st.items() if key not in ("ax", "by")}
        out = self.em.fold2(rest, pre)
        parts = self.em.ratio_parts(st["ax"], st["by"], pre, groups=ZERO_GROUP)
        parts["xneg"] = st["x"][-1]
        out.update({f"okp_{key}": self.em.sig(len(val), f"{pre}_okp_{key}", val)
                    for key, val in parts.items()})
        return out

    def _ratio_combined(self, st, pre):
        """``st`` with the deferred ratio test (``okp_*``, :meth:`_ratio_deferred`) ORed into
        ``inv`` as :meth:`robocordic.hdl.cordic_datapath.DatapathEmitter.fold2` does, and the
        fold's deferred zero test of circular vectoring (``zero_x``, ``zero_y``: its groups'
        flags, ``DatapathEmitter.zero_groups``) as its ``_fold_checks`` does."""
        if st is not None and "zero_x" in st:
            dec = self.em.decode(st)
            st = {key: val for key, val in st.items() if not key.startswith("zero_")} | {
                "inv": self.em.sig(1, f"{pre}_inv0", st["inv"] | (
                    dec.vec & dec.is_f["circular"] & st["zero_x"].all() & st["zero_y"].all()))}
        if st is None or "okp_xneg" not in st:
            return st
        parts = {key[4:]: val for key, val in st.items() if key.startswith("okp_")}
        out = {key: val for key, val in st.items() if not key.startswith("okp_")}
        dec = self.em.decode(st)
        ok = ratio_ok_of(parts, parts["xneg"])
        out["inv"] = self.em.sig(1, f"{pre}_inv", st["inv"] | (dec.vec & dec.is_f["hyperbolic"] & ~ok))
        return out

    def _normalise_shift(self, st, pre, split=False):
        """The normalisation's shift (:meth:`robocordic.hdl.cordic_datapath.DatapathEmitter.normalise2`:
        x, y ``<< s``, ``xw`` bits) in 4:1 levels (:func:`robocordic.hdl.ecp5.mux4`) instead of
        synthesis' 2:1 levels: the same bits, half the logic levels; with two threads as the
        units' shifters (:meth:`_levels`: a 5-bit count as an 8:1 and a 4:1 level, a copy of the
        count per NORMALISE_GROUP bits, ``s_g*``).  ``split`` (stage ``normalise2b`` next): the
        8:1 level alone, by the count's low three bits; the copies stay for the next stage."""
        xw = self.s.xw
        out = {key: val for key, val in st.items() if split or not key.startswith("s_g")}
        copies = self._shift_copies(st)
        for key in ("x", "y"):
            v = st[key].as_signed()
            w = Cat(v, v[-1].replicate(max(0, xw - len(v))))[:xw]
            sels = copies[key] or [st["s"]]
            if split:
                w = self._level(w, [sel[:3] for sel in sels], lambda u, k: (u << k)[:xw], 1,
                                f"{pre}_{key}_l0", NORMALISE_GROUP)
            else:
                w = self._levels(w, len(st["s"]), sels, lambda u, k: (u << k)[:xw],
                                 f"{pre}_{key}", wide=bool(copies[key]), group=NORMALISE_GROUP)
            out[key] = self.em.sig(signed(xw), f"{pre}_{key}", w.as_signed())
        return out

    def _normalise_shift_high(self, st, pre):
        """The second stage of a split normalisation shift (:meth:`_normalise_shift`): the 4:1
        level by the count's top two bits (shifts of 0, 8, 16, 24)."""
        xw = self.s.xw
        out = {key: val for key, val in st.items() if not key.startswith("s_g")}
        copies = self._shift_copies(st)
        for key in ("x", "y"):
            w = self._level(st[key], [sel[3:5] for sel in copies[key]], lambda u, k: (u << k)[:xw], 8,
                            f"{pre}_{key}_l3", NORMALISE_GROUP)
            out[key] = self.em.sig(signed(xw), f"{pre}_{key}", w.as_signed())
        return out

    @staticmethod
    def _shift_copies(st):
        """The count's copies in ``st`` (``s_g*``), ``{"x": [...], "y": [...]}`` (x's the first
        half)."""
        copies = [st[f"s_g{c}"] for c in range(sum(k.startswith("s_g") for k in st))]
        return {"x": copies[:len(copies) // 2], "y": copies[len(copies) // 2:]}

    def _output_shift(self, st, pre):
        """The output's undoing of the normalisation (:meth:`robocordic.hdl.cordic_datapath.DatapathEmitter.output`:
        x ``>> s`` where vectoring) in 4:1 levels (:meth:`_levels`) instead of synthesis' 2:1
        levels."""
        out = {key: val for key, val in st.items() if key != "s" and not key.startswith("s_o")}
        sels = [st[key] for key in sorted((k for k in st if k.startswith("s_o")), key=lambda k: int(k[3:]))]
        shifted = self._levels(st["x"].as_signed(), len(st["s"]), sels or [st["s"]], lambda u, k: u >> k,
                               f"{pre}_xs")
        out["x"] = self.em.sig(signed(self.s.xw), f"{pre}_xsel",
                               Mux(self.em.decode(st).vec, shifted, st["x"]))
        return out

    def _level(self, w, sels, shifted, step, name, group):
        """One multiplexer level of :meth:`_levels`: option ``j`` is ``shifted(w, j * step)``,
        ``sels`` equal 1-, 2- or 3-bit selects, copy ``c`` driving bits ``c * group ...`` (the
        last one the rest)."""
        n = len(sels[0])
        opts = [shifted(w, j * step) for j in range(1 << n)]
        parts = []
        for c, sel in enumerate(sels):
            lo = c * group
            hi = len(w) if c == len(sels) - 1 else (c + 1) * group
            piece = [o[lo:hi] for o in opts]
            tag = name + (f"_g{c}" if len(sels) > 1 else "")
            if n == 3:
                parts.append(mux8(self.m, self.platform, sel, piece, name=tag))
            elif n == 2:
                parts.append(mux4(self.m, self.platform, sel, piece, name=tag))
            else:
                parts.append(Mux(sel[0], piece[1], piece[0]))
        return Cat(*parts).as_signed()

    def _levels(self, w, nbits, sels, shifted, name, wide=False, group=SELECT_GROUP, coarse_first=False,
                lut_last=False):
        """``w`` through a multiplexer level per select bits (``nbits`` in all): a 4:1 level
        per two bits (:func:`robocordic.hdl.ecp5.mux4`), a 2:1 level for an odd one; ``wide``
        and 5 bits: an 8:1 level (:func:`robocordic.hdl.ecp5.mux8`) for the lowest three and a
        4:1 level, two routed levels instead of three for a LUT4 more per bit.  ``shifted(v,
        k)`` is option ``k`` of a level; ``sels``: equal copies of the select, copy ``c``
        driving bits ``c * group ...`` of every level (the last one the rest).
        ``coarse_first``: the levels in the opposite order (the highest select bits first: the
        same shift), so that the last level's options are neighbouring bits.  ``lut_last`` and 5
        bits (the two-thread unit's shifter): 4:1 levels by 8 and by 2, then a 2:1 level by 1 in
        a LUT of its own, since nextpnr packs a register only with a LUT's output, never a
        ``PFUMX``'s or an ``L6MUX21``'s (an 8:1 level last left the term register a route away)."""
        if lut_last and nbits == 5:
            for b, n in ((3, 2), (1, 2), (0, 1)):
                w = self._level(w, [sel[b:b + n] for sel in sels], shifted, 1 << b, f"{name}_l{b}", group)
            return w
        levels, b = [], 0
        while b < nbits:
            n = 3 if wide and b == 0 and nbits == 5 else min(2, nbits - b)
            levels.append((b, n))
            b += n
        for b, n in (reversed(levels) if coarse_first else levels):
            w = self._level(w, [sel[b:b + n] for sel in sels], shifted, 1 << b, f"{name}_l{b}", group)
        return w

    def _normalise_or(self, st, pre):
        """The OR word ``o`` of the magnitudes; with two threads not ``o`` but its top bit and,
        per group of LZ_GROUP bits of the rest from the top, whether it is nonzero and its own
        leading zeros (``or_top``, ``or_nz``, ``or_lz``: two LUT levels), so that the count's
        stage is a priority select of the groups (:meth:`_normalise_count`)."""
        w, g = self.cfg.width, self.s.guard
        xi, yi = st["x"][g:].as_signed(), st["y"][g:].as_signed()
        a = xi.as_unsigned() ^ xi[-1].replicate(len(xi))
        b = yi.as_unsigned() ^ yi[-1].replicate(len(yi))
        o = self.em.sig(w, f"{pre}_or", (a | b)[:w])
        if self.cfg.threads != 2:
            return {**st, "or": o}
        nz, lz = [], []
        for lo, hi in _lz_groups(w - 1):
            nz.append(o[lo:hi].any())
            cnt, _ = leading_zeros(o[lo:hi])
            lz.append(Cat(cnt, Const(0, LZ_BITS))[:LZ_BITS])
        out = dict(st)
        # a set of these registers for the count and one each for its copies of x's and of y's
        # groups (_normalise_count): their priority selects read registers of their own
        for c in range(3 if self._count_copies() else 1):
            tag = "or" if c == 0 else f"orc{c}"
            out.update({f"{tag}_top": self.em.sig(1, f"{pre}_{tag}_top", o[w - 1]),
                        f"{tag}_nz": self.em.sig(len(nz), f"{pre}_{tag}_nz", Cat(*nz)),
                        f"{tag}_lz": self.em.sig(LZ_BITS * len(lz), f"{pre}_{tag}_lz", Cat(*lz))})
        return out

    def _count_copies(self):
        """Copies of the two-thread normalisation's 5-bit count (``s_g*``): one per
        NORMALISE_GROUP bits of x and of y (0 for a narrower count)."""
        w = self.cfg.width
        if self.cfg.threads != 2 or max(1, (w - 2).bit_length()) != 5:
            return 0
        return 2 * -(-self.s.xw // NORMALISE_GROUP)

    def _normalise_pri(self, st, pre):
        """Two threads: the priority select of the OR stage's groups in two halves, each set of
        its registers (the count's and its copies', :meth:`_normalise_or`) as ``{tag}_zero``
        (``o``'s top bit or not vectoring: a count of 0), ``{tag}_hany`` (a nonzero group in
        the upper half) and the two halves' counts ``{tag}_hcnt`` / ``{tag}_lcnt`` (the lower
        half's ``w - 2`` when all its groups are zero), so that the count's stage is one LUT
        level (:meth:`_normalise_count`)."""
        w = self.cfg.width
        vec = self.em.decode(st).vec
        width = max(1, (w - 2).bit_length())
        out = {key: val for key, val in st.items() if not key.startswith("or")}
        for tag in sorted({key.rsplit("_", 1)[0] for key in st if key.startswith("or")}):
            nz, lz = st[f"{tag}_nz"], st[f"{tag}_lz"]
            half = (len(nz) + 1) // 2                   # groups 0 .. half - 1: the upper half
            cnt = {"h": Const(0, width), "l": Const(w - 2, width)}
            for j in reversed(range(len(nz))):          # the top group last: the first one wins
                part = "h" if j < half else "l"
                cnt[part] = Mux(nz[j], LZ_GROUP * j + lz[LZ_BITS * j:LZ_BITS * (j + 1)], cnt[part])
            out.update({f"{tag}_zero": self.em.sig(1, f"{pre}_{tag}_zero", ~vec | st[f"{tag}_top"]),
                        f"{tag}_hany": self.em.sig(1, f"{pre}_{tag}_hany", nz[:half].any()),
                        f"{tag}_hcnt": self.em.sig(width, f"{pre}_{tag}_hcnt", cnt["h"]),
                        f"{tag}_lcnt": self.em.sig(width, f"{pre}_{tag}_lcnt", cnt["l"])})
        return out

    def _normalise_count(self, st, pre):
        """The normalisation's count ``max(lz(o) - 1, 0)`` (``w - 2`` for ``o = 0``), from ``o``
        or, with two threads, from the halves of :meth:`_normalise_pri`; with a 5-bit count,
        copies of it for the shift's groups of bits."""
        w = self.cfg.width
        width = max(1, (w - 2).bit_length())
        out = {key: val for key, val in st.items() if not key.startswith("or")}
        if "or" in st:
            vec = self.em.decode(st).vec
            o = st["or"]
            lz_rest, rest_zero = leading_zeros(o[:w - 1])
            cnt = Mux(o[w - 1], 0, Mux(rest_zero, w - 2, lz_rest))
            out["s"] = self.em.sig(width, f"{pre}_s", Mux(vec, cnt, 0))
            return out
        # the count, and its copies that select the shift's groups of x and y bits (_register
        # keeps them apart), x's and y's from a set of the earlier stages' registers of their own
        copies = self._count_copies()
        for c in range(3 if copies else 1):
            tag = "or" if c == 0 else f"orc{c}"
            cnt = self.em.sig(width, f"{pre}_{'s' if c == 0 else tag}",
                              Mux(st[f"{tag}_zero"], 0, Mux(st[f"{tag}_hany"], st[f"{tag}_hcnt"],
                                                            st[f"{tag}_lcnt"])))
            keys = ["s"] if c == 0 else [f"s_g{g}" for g in range(copies) if (g >= copies // 2) == (c == 2)]
            out.update({key: cnt for key in keys})
        return out

    def _register(self, st, done, valid_prev, pre):
        """The unrolled PE's stage registers; the copies of a select (``s_g*``) kept apart by
        synthesis (``keep``, as :func:`robocordic.hdl.ecp5.register_copies`)."""
        regs, v = super()._register(st, done, valid_prev, pre)
        self._valid_in = valid_prev          # (the input of the last stage's valid: _loop2)
        for key, reg in regs.items():
            if key.startswith(("s_g", "s_o", "orc", "zc_")) or key.split("_")[0:2] in (["c", "big"], ["c", "small"]):
                reg.attrs["keep"] = 1
        return regs, v

    # --- flow control: the unrolled PE's, and one sample per period ------------------------------

    def _flow_control(self):
        """The pipeline's clock enable; ``self.accept``, the input handshake.  ``i.ready`` is the
        unrolled PE's condition and the spacing register ``free`` (``period`` cycles since the
        last accepted sample)."""
        m, pe, cfg = self.m, self.pe, self.cfg
        fc = cfg.flow_control
        if fc == "none":
            self.accept = pe.i.valid          # the producer keeps the spacing
            return Const(1, 1)
        free = Signal(init=1, name="free")
        accept = self.accept = Signal(name="accept")
        if fc == "stall":
            en = Signal()
            m.d.comb += [en.eq(pe.o.ready | ~pe.o.valid), pe.i.ready.eq(en & free),
                         accept.eq(pe.i.valid & free)]      # registered under en
        else:
            en = Const(1, 1)
            fields = self.fields = stored_fields(cfg)
            fifo = self.fifo = self.m.submodules.out_fifo = CreditFifo(
                sum(len(pe.o.payload[k]) for k in fields), pe.credits,
                registered_read=not comb_read_fits(pe.credits))
            m.d.comb += [pe.i.ready.eq(fifo.has_credit & free), accept.eq(pe.i.valid & pe.i.ready),
                         fifo.take_in.eq(accept),
                         pe.o.valid.eq(fifo.o.valid), fifo.o.ready.eq(pe.o.ready)]
            pos = 0
            for k in fields:
                wd = len(pe.o.payload[k])
                m.d.comb += pe.o.payload[k].eq(fifo.o.payload[pos:pos + wd])
                pos += wd
        self._spacing(free, en)
        return en

    def _spacing(self, free, en):
        """``free``: no sample accepted in the last ``period - 1`` (enabled) cycles; with two
        threads, none of this cycle's parity in the last ``2 period - 1`` (a register per parity,
        the parity a toggling register)."""
        m, threads = self.m, self.cfg.threads
        gap = threads * self.cfg.period
        if gap == 1:
            m.d.comb += free.eq(1)
            return
        parity = Signal(name="parity")
        frees = [Signal(init=1, name=f"free{t}") for t in range(threads)]
        with m.If(en):
            m.d.sync += parity.eq(~parity if threads == 2 else 0)
        for t, ft in enumerate(frees):
            cnt = Signal(range(gap), name=f"gap{t}")
            mine = (parity == t) if threads == 2 else Const(1, 1)
            with m.If(en):
                with m.If(self.accept & mine):
                    m.d.sync += [cnt.eq(gap - 1), ft.eq(0)]
                with m.Elif(cnt != 0):
                    m.d.sync += [cnt.eq(cnt - 1), ft.eq(cnt == 1)]
        m.d.comb += free.eq(frees[0] if threads == 1 else Mux(parity, frees[1], frees[0]))

    # --- the units --------------------------------------------------------------------------------

    def _loop(self, st, valid, pre):
        """The chain of units on the registered state ``st`` (valid ``valid``): the last unit's
        registers and their valid bit, ``len(loop)`` cycles later."""
        m, s, en = self.m, self.s, self.en
        n = sum(len(g) for g in s.loop_groups)
        if self.cfg.threads == 2:
            return self._loop2(st, valid, n, pre)
        v = [valid]
        for j in range(n):
            r = Signal(name=f"{pre}_v{j + 1}")
            with m.If(en):
                m.d.sync += r.eq(v[-1])
            v.append(r)
        start = 0
        for g, ops in enumerate(s.loop_groups):
            upre = f"{pre}_u{g}"
            if len(ops) == 1:        # the unrolled PE's stage
                out = self.em.op(s.ops[ops[0]], st, upre, s.zero_lsbs[ops[0]])
                st, _ = self._register(out, {}, v[start], upre)
            else:
                st = self._unit(ops, st, v[start:start + len(ops)], upre)
            start += len(ops)
        return st, v[n]

    def _loop2(self, st, valid, n, pre):
        """Two threads: every unit a ring of two register stages, the shift (``R`` -> the terms
        ``TW`` and a copy ``Q`` of the state) and the add (``Q``, ``TW`` -> ``R``), each op two
        cycles, the two samples of a unit a cycle apart; a sample is loaded into the first unit's
        ``R`` from the stage before (one cycle) and into unit g's from unit g - 1's add; the last
        unit's add writes an output register (the post stages' input)."""
        m, s, en = self.m, self.s, self.en
        v = [valid]                       # v[c]: the sample entered the first unit c cycles ago
        for c in range(2 * n + 1):
            r = Signal(name=f"{pre}_v{c + 1}")
            with m.If(en):
                m.d.sync += r.eq(v[-1])
            v.append(r)
        # (the load select of unit g, v[2 start], in copies registered from its input: the
        # valid register's input of the stage before for the first unit)
        incoming, load_in, start = st, self._valid_in, 0
        for g, ops in enumerate(s.loop_groups):
            upre = f"{pre}_u{g}"
            zwid = s.ops[ops[0]].z_width
            # (z as wide as it comes in: the first op's direction reads it at the previous
            # unit's width, as the model does)
            regs = {key: Signal(val.shape(), name=f"{upre}_r_{key}", reset_less=True)
                    for key, val in incoming.items()}
            q = {key: Signal(val.shape(), name=f"{upre}_q_{key}", reset_less=True)
                 for key, val in regs.items()}
            ctl = self._control2(ops, v[2 * start + 1:2 * (start + len(ops)) + 1], upre)
            tw = {}
            for key in ("x", "y"):
                term, rbit = self._term(regs[key], ctl, f"{upre}_t{key}",
                                        copies=ctl.get("d_copies", {}).get(key), wide=True)
                tw[key] = Signal(signed(len(term) + 1), name=f"{upre}_tw{key}", reset_less=True)
                with m.If(en):
                    m.d.sync += tw[key].eq(Cat(rbit, term))
            with m.If(en):
                m.d.sync += [q[key].eq(regs[key]) for key in regs]
            terms = {key: (tw[key][1:].as_signed(), tw[key][0]) for key in tw}
            out = self._rot(ops, q, ctl, zwid, upre, terms=terms, signs=self._sign_copies(regs, upre))
            loads = self._load_copies(load_in, list(regs), upre)
            with m.If(en):
                m.d.sync += [regs[key].eq(Mux(loads[key], incoming[key], out[key])) for key in regs]
            incoming, load_in = out, v[2 * (start + len(ops)) - 1]
            start += len(ops)
        final = {key: Signal(val.shape(), name=f"{pre}_out_{key}", reset_less=True)
                 for key, val in incoming.items()}
        with m.If(en):
            m.d.sync += [final[key].eq(incoming[key]) for key in final]
        return final, v[2 * n + 1]

    def _load_copies(self, source, keys, pre):
        """``{key: bit}``: a register of ``source`` per state register ``key`` of a unit (its
        load select, each driving one register's multiplexers), kept apart by synthesis."""
        return {key: self._kept(source, f"{pre}_load_{key}") for key in keys}

    def _kept(self, source, name, reset_less=False):
        """A register of the one-bit ``source``, loaded where the PE moves (``en``), that
        synthesis keeps apart from its equal copies (``keep``)."""
        bit = Signal(name=name, reset_less=reset_less, attrs={"keep": 1})
        with self.m.If(self.en):
            self.m.d.sync += bit.eq(source)
        return bit

    def _sign_copies(self, regs, pre):
        """The add stage's direction sources, ``{chain: {key: bit}}``: per carry chain (x, y, z)
        a copy of the sign bits of ``Q`` that the direction reads (z in rotation, y in
        vectoring, all three with a runtime mode or the linear function), each registered from
        ``R`` beside ``Q`` and kept apart by synthesis, so that no sign bit drives all three
        chains."""
        cfg = self.cfg
        if cfg.mode == "rotation":
            keys = ("z",)
        elif cfg.mode == "vectoring" and "linear" not in cfg.functions:
            keys = ("y",)
        else:
            keys = ("x", "y", "z")
        return {chain: {key: self._kept(regs[key][-1], f"{pre}_qs_{chain}{key}", reset_less=True) for key in keys}
                for chain in ("x", "y", "z")}

    def _control2(self, ops, v, pre):
        """The two-thread unit's op constants: the shift select for the shift stage, the angle
        and active flags for the add stage.  ``v[2 j]`` / ``v[2 j + 1]``: a sample in the unit's
        shift / add stage of its op j now.  Counters: the shift stage's op follows op ``j`` of
        this cycle's add stage (op 0 after the last or none), the add stage's is the shift
        stage's a cycle later (held as that op + 1)."""
        m, en = self.m, self.en
        table, base = self._op_table(ops)
        n_ops = len(ops)
        # (kept: the ROM counter copies load the same value, and synthesis would merge them)
        c_s = Signal(range(n_ops), name=f"{pre}_ops", attrs={"keep": 1})
        c_a = Signal(range(n_ops + 1), name=f"{pre}_opa1")     # the add stage's op + 1
        nxt = Signal(range(n_ops), name=f"{pre}_ops_next")
        # "the add stage runs an op but the last" (v[1], v[3], ... v[2 n - 3] now), as registers
        # (a copy for the counter, and one per shift-select copy: _shift_select)
        run_of = self._run_flag(v, n_ops, f"{pre}_run")
        m.d.comb += nxt.eq(Mux(run_of, c_a, 0))
        ctl = {"base": base}
        for name, vals, shape in table:
            ctl[name] = Const(vals[0], shape) if len(set(vals)) == 1 else \
                Signal(shape, init=vals[0], name=f"{pre}_{name}")
        # the shift select drives every bit of both barrel shifters at each level: a copy per
        # group of SELECT_GROUP term bits of x's and of y's, kept apart by synthesis (``keep``, as
        # hdl.ecp5.register_copies), each next to its group
        rom = [(name, vals) for name, vals, _ in table if isinstance(ctl[name], Signal)]
        if isinstance(ctl["d"], Signal):
            copies = -(-(self.s.xw + 1) // SELECT_GROUP)
            ctl["d_copies"] = {}
            for key in ("x", "y"):
                ctl["d_copies"][key] = [Signal(ctl["d"].shape(), init=ctl["d"].init,
                                               name=f"{pre}_d_{key}{c}", attrs={"keep": 1})
                                        for c in range(copies)]
                rom += [(sig.name, table[0][1]) for sig in ctl["d_copies"][key]]
            rom = [(name, vals) for name, vals in rom if name != "d"]
            for sig in ctl["d_copies"]["x"] + ctl["d_copies"]["y"]:
                ctl[sig.name] = sig
            ctl["d"] = ctl["d_copies"]["x"][0]
        shift_regs = {sig.name for key in ctl.get("d_copies", {}) for sig in ctl["d_copies"][key]}
        with m.If(en):
            m.d.sync += [c_s.eq(nxt), c_a.eq(c_s + 1)]
        self._add_stage_rom(ctl, [(name, vals) for name, vals in rom if name not in shift_regs],
                            nxt, n_ops, pre)
        if shift_regs:
            self._shift_select(ctl, table[0][1], c_s, v, pre)
        return ctl

    def _add_stage_rom(self, ctl, rom, nxt, n_ops, pre):
        """The add stage's constants (angles, active flags: ``rom``, ``[(name, values)]``) of the
        next cycle's op ``nxt``, ROM_GROUP bits at a time, each group from a copy of the op
        counter of its own (``{pre}_ops_rom{k}``): one counter drove every angle bit's LUTs,
        a route across the unit."""
        m, k = self.m, 0
        for name, vals in rom:
            sig = ctl[name]
            for lo in range(0, len(sig), ROM_GROUP):
                hi = min(len(sig), lo + ROM_GROUP)
                c_rom = Signal(range(n_ops), name=f"{pre}_ops_rom{k}", attrs={"keep": 1})
                k += 1
                with m.If(self.en):
                    m.d.sync += c_rom.eq(nxt)
                    with m.Switch(c_rom):
                        for j in range(n_ops):
                            # (the last op as the default: every index loads, no enable logic)
                            with (m.Case(j) if j < n_ops - 1 else m.Default()):
                                m.d.sync += sig[lo:hi].eq(Const(vals[j], sig.shape())[lo:hi])

    def _run_flag(self, v, n_ops, name):
        """A register ``R = v[1] | v[3] | ... | v[2 n - 3]`` (the add stage runs op 0 .. n - 2
        now; ``v``: the unit's valid bits, ``v[2 j]`` / ``v[2 j + 1]`` a sample in its shift /
        add stage of op j), loaded with one LUT of two registers: ``R <= v[0] | Y`` with
        ``Y <= R & ~v[2 n - 3]``.  That is ``R`` two cycles on: the bits shift by two, the
        oldest leaves, ``v[1]`` enters.  Dropping the oldest by masking is exact because two
        samples of one thread are at least ``2 period >= 2 n`` cycles apart, so at most one of
        ``R``'s bits is set.  (An OR of the ``n - 1`` bits took two LUT levels and a route
        across the unit's valid chain.)  Each call makes a recurrence of its own, so that
        copies of the flag are not one LUT routed to every copy."""
        if n_ops == 1:
            return Const(0, 1)
        if n_ops == 2:
            return self._kept(v[0], name)
        m = self.m
        r = Signal(name=name, attrs={"keep": 1})
        y = Signal(name=f"{name}_y", attrs={"keep": 1})
        with m.If(self.en):
            m.d.sync += [y.eq(r & ~v[2 * n_ops - 3]), r.eq(v[0] | y)]
        return r

    def _shift_select(self, ctl, vals, c_s, v, pre):
        """The shift select copies of the next cycle, ``ROM[nxt]`` with ``nxt = run ? c_a : 0``,
        as ``run ? ROM[c_a] : ROM[0]``: ``ROM[c_a]`` (``c_a`` is ``c_s + 1`` a cycle later)
        registered a cycle early from ``c_s``, so that the copies' inputs are one LUT of two
        registers, not the counter's select and the ROM behind it (``v``: the unit's valid
        bits, for each copy's run flag, :meth:`_run_flag`)."""
        m, n_ops = self.m, len(vals)
        for key, copies in ctl["d_copies"].items():
            # (x's and y's each a ROM register of their own, and each copy its own copy of the
            # run flag: one run register drove the selects of both shifters)
            ahead = Signal(ctl["d"].shape(), init=vals[0], name=f"{pre}_d_ahead_{key}",  # ROM[c_a = 0]
                           attrs={"keep": 1})
            with m.If(self.en):
                with m.Switch(c_s):
                    for j in range(n_ops):
                        with (m.Case(j) if j < n_ops - 1 else m.Default()):
                            m.d.sync += ahead.eq(vals[min(j + 1, n_ops - 1)])
            for sig in copies:
                run_c = self._run_flag(v, n_ops, f"{sig.name}_run")
                with m.If(self.en):
                    m.d.sync += sig.eq(Mux(run_c, ahead, vals[0]))

    def _op_table(self, ops):
        """The per-op constants of a unit: ``[(name, values, shape)]`` (``d``: shift minus the
        smallest, ``a_f``: angle per function, ``act_f``: active flag where the functions' ops
        differ) and the smallest shift."""
        s, cfg = self.s, self.cfg
        rots = [s.ops[i] for i in ops]
        base = min(op.shift for op in rots)
        table = {"d": [op.shift - base for op in rots]}
        for f in cfg.functions:
            table[f"a_{f}"] = [op.angle.get(f, 0) for op in rots]
            if any(f not in op.angle for op in rots):
                table[f"act_{f}"] = [int(f in op.angle) for op in rots]
        out = []
        for name, vals in table.items():
            width = max(1, max(abs(x) for x in vals).bit_length() + (1 if name.startswith("a_") else 0))
            out.append((name, vals, signed(width) if name.startswith("a_") else width))
        return out, base

    def _unit(self, ops, prev, v, pre):
        """One unit of several ops: its registers (``prev``'s keys; z as wide as its ops' widths),
        the select of its source, its registered op control and the micro-rotation."""
        m, s, en = self.m, self.s, self.en
        zwid = s.ops[ops[0]].z_width
        regs = {}
        for key, val in prev.items():
            shape = signed(zwid) if key == "z" else val.shape()
            regs[key] = Signal(shape, name=f"{pre}_r_{key}", reset_less=True)
        first = v[0]
        src = {key: Mux(first, prev[key], regs[key]) for key in regs}
        ctl = self._control(ops, v, pre)
        out = self._rot(ops, src, ctl, zwid, pre)
        with m.If(en):
            m.d.sync += [regs[key].eq(out[key]) for key in regs]
        return regs

    def _control(self, ops, v, pre):
        """Registered per-op constants of a unit (:meth:`_op_table`), each looked up for the op
        of the next cycle by a counter: op ``c + 1`` after a cycle in which the unit ran a
        sample's op ``c`` other than its last (``v[c]``), else the unit's first op."""
        m, en = self.m, self.en
        table, base = self._op_table(ops)
        cnt = Signal(range(len(ops)), name=f"{pre}_op")
        nxt = Signal(range(len(ops)), name=f"{pre}_op_next")
        m.d.comb += nxt.eq(Mux(_any(v[:-1]), cnt + 1, 0))
        ctl = {"base": base}
        regs = []
        for name, vals, shape in table:
            if len(set(vals)) == 1:
                ctl[name] = Const(vals[0], shape)
                continue
            ctl[name] = Signal(shape, init=vals[0], name=f"{pre}_{name}")
            regs.append((ctl[name], vals))
        with m.If(en):
            m.d.sync += cnt.eq(nxt)
            with m.Switch(nxt):
                for j in range(len(ops)):
                    with m.Case(j):
                        m.d.sync += [reg.eq(vals[j]) for reg, vals in regs]
        return ctl

    def _term(self, val, ctl, name, copies=None, wide=False):
        """``(T(val, base + d), rounding bit)`` through the unit's barrel shifter (:meth:`_levels`:
        a 4:1 level per two bits of ``d``, :func:`robocordic.hdl.ecp5.mux4`: LUT4 + LUT4 + PFUMX
        per bit on ECP5, as synthesis would not build it; ``wide``, the two-thread unit whose
        shift has a cycle of its own: a 5-bit ``d`` as 4:1 levels by 8 and by 2 and a 2:1 level
        by 1, see the module docstring).  ``copies``: equal copies of ``d``, each selecting a
        group of the term's bits; with ``wide`` the coarse level first (shifts by 0, 8, 16,
        24), so that the routes between the levels, inside the two-thread loop, join
        neighbouring bits: with the fine level first, each of its outputs went to four 4:1
        levels 8 bits apart, the loop's longest route."""
        w = Cat(Const(0, 1), val).as_signed() >> ctl["base"]
        w = self._levels(w, len(ctl["d"]), copies or [ctl["d"]], lambda u, k: u >> k, name,
                         coarse_first=wide, lut_last=wide)
        rbit = w[0] if self.cfg.rounding == "nearest" else Const(0, 1)
        return w[1:].as_signed(), rbit

    def _rot(self, ops, st, ctl, zwid, pre, terms=None, signs=None):
        """A micro-rotation with the unit's shift and angle: the unrolled PE's
        :meth:`robocordic.hdl.cordic_datapath.DatapathEmitter._rot` with variable constants
        (``terms``: the shifted terms of x and y, registered already; ``signs``: per chain the
        copies of the state's sign bits its direction reads, :meth:`_sign_copies`)."""
        cfg, em, xw = self.cfg, self.em, self.s.xw
        X, Y, Z = st["x"], st["y"], st["z"]
        dec = Decode(cfg, st.get("f"), st.get("m"))
        act = {f: ctl.get(f"act_{f}", Const(1, 1)) for f in cfg.functions}
        active = _any(_and(dec.is_f[f], act[f]) for f in cfg.functions)
        xen = _any(_and(dec.is_f[f], act[f]) for f in cfg.functions if f != "linear")
        if terms is None:
            terms = {"y": self._term(Y, ctl, f"{pre}_ty"), "x": self._term(X, ctl, f"{pre}_tx")}
        (ty, ry), (tx, rx) = terms["y"], terms["x"]

        def steer(chain):
            own = (signs or {}).get(chain, {})
            xs, ys, zs = (own.get(k, v[-1]) for k, v in (("x", X), ("y", Y), ("z", Z)))
            pos = Mux(dec.vec, ys ^ (dec.is_f["linear"] & xs), ~zs)
            return direction(cfg, dec, pos, ys, zs)
        subx = steer("x")[2]
        dsrc, dinv, _ = steer("y")
        out = dict(st)
        out["x"] = em.addsub(X, ty, ry, subx[0], xen, xw, f"{pre}_x", sub_inv=subx[1])
        out["y"] = em.addsub(Y, tx, rx, dsrc, active, xw, f"{pre}_y", sub_inv=not dinv)
        dsrc, dinv, _ = steer("z")
        ang = Const(0, signed(2))
        for f in cfg.functions:
            ang = Mux(dec.is_f[f], ctl[f"a_{f}"], ang) if cfg.function == "runtime" else ctl[f"a_{f}"]
        out["z"] = em.addsub(Z, ang, 0, dsrc, None, zwid, f"{pre}_z", sub_inv=dinv)
        return out


def _next_stage(schedule, k):
    """The stage after stage ``k`` of ``schedule`` (None after the last)."""
    return schedule.stages[k + 1] if k + 1 < len(schedule.stages) else None


def _lz_groups(n):
    """``[(lo, hi)]``: the groups of LZ_GROUP bits of an ``n``-bit word from its top bit down
    (the last one the rest)."""
    out, hi = [], n
    while hi > 0:
        out.append((max(0, hi - LZ_GROUP), hi))
        hi -= LZ_GROUP
    return out


def _unit_luts(s, ops, cfg):
    """LUT positions of one unit (see :func:`loop_lut_estimate`)."""
    rots = [s.ops[i] for i in ops]
    moves_x = any(f != "linear" for op in rots for f in op.angle)
    if len(ops) == 1:
        op, (zx, zy) = rots[0], s.zero_lsbs[ops[0]]
        return (s.xw - zx if moves_x else 0) + s.xw - zy + op.z_width
    zwid = rots[0].z_width
    levels = (max(op.shift for op in rots) - min(op.shift for op in rots)).bit_length()
    per_bit = 2 * (levels // 2) + levels % 2
    shifter = (s.xw + 1) * per_bit * (2 if moves_x else 1)
    chains = (s.xw if moves_x else 0) + s.xw + zwid
    select = 2 * s.xw + zwid + 1
    rom = levels + len(cfg.functions) * zwid // 2 + 4
    return chains + shifter + select + rom


def loop_lut_estimate(config):
    """ECP5 LUT positions of a digit PE's micro-rotation units (each carry-chain bit, barrel
    shifter bit per 4:1 level (two LUT4) or 2:1 level, source-select bit and op-ROM bit one LUT
    position), the part of the PE that ``rotations_per_clock`` changes; the rest is the unrolled
    PE's stages and the output FIFO.  ``rotations_per_clock = n_loop`` gives the unrolled PE's
    micro-rotation stages.  Against placed 24-bit rotation PEs (docs/cordic.md): the rest is
    about 950 positions for k = 1..4 (estimate + 950 within 3 % of the placed total), units of
    two ops cost more than counted (k = 7: 11 % under); two threads: about 1,100 (within 3 % for
    k = 1..7)."""
    if config.architecture != "digit":
        raise ValueError(f"loop_lut_estimate needs architecture='digit', not {config.architecture!r}")
    s = config.schedule
    return sum(_unit_luts(s, ops, config) for ops in s.loop_groups) + (0 if config.period == 1 else 4)
