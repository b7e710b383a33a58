"""The CORDIC processing element (Amaranth), unrolled or word-serial.

Both architectures execute the op sequence of :class:`hdl.cordic_schedule.CordicSchedule`, which
the bit-exact model :func:`sim.bitexact.cordic.cordic_model` executes too; see that schedule's
docstring for the dataflow (fold, normalise, micro-rotations, compensation, output).

Ports (``lib.stream``, ready/valid):

* ``i.payload``: ``x, y, z`` (``signed(width)``, ``frac`` fraction bits; z in radians) plus
  ``function`` (``unsigned(2)``: 0 circular, 1 linear, 2 hyperbolic, 3 flagged invalid) when
  ``function="runtime"`` and ``mode`` (``unsigned(1)``: 0 rotation, 1 vectoring) when
  ``mode="runtime"``.
* ``o.payload``: ``x, y, z`` (same format) and ``invalid`` (1 = outside the domain, did not
  converge, or an output overflowed; the x/y/z values are then meaningless but never silently
  presented as valid).

Flow control: unrolled -- ``config.flow_control``: ``"credit"`` (default; the pipeline never
stalls, results wait in an output FIFO, ``i.ready`` from a credit register), ``"stall"`` (one
global enable ``o.ready | ~o.valid``, which is ``i.ready``) or ``"none"``; one sample per cycle,
latency ``config.latency`` cycles.  Serial -- a new sample is accepted when the datapath is idle or its
result is being taken; ``config.latency == config.period`` cycles per sample.  Serial with
``config.threads == 2`` -- the same machine C-slowed (:mod:`hdl.cslow`): two samples in flight,
thread ``t mod 2`` owns cycle ``t``, each sample ``config.latency = 2 * config.period`` cycles,
results in the order the samples came.
"""

import itertools

from amaranth.hdl import Module, Signal, Const, Cat, Mux, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from robocordic.hdl.cordic_config import FUNCTION_CODE
from robocordic.hdl.credit import CreditFifo, comb_read_fits, credits_for
from robocordic.hdl.cslow import CSlowModule
from robocordic.hdl.ecp5 import MULT18_BITS, add_signed_const, add_sub, is_ecp5, mult18, mux4, negate_if, register_copies
from robocordic.hdl.cordic_schedule import csd_digits, serial_mul_digits, serial_slots


__all__ = ["CordicPE", "input_layout", "output_layout"]


def input_layout(config):
    """``lib.data.StructLayout`` of the input payload."""
    fields = {"x": signed(config.width), "y": signed(config.width), "z": signed(config.width)}
    if config.function == "runtime":
        fields["function"] = unsigned(2)
    if config.mode == "runtime":
        fields["mode"] = unsigned(1)
    return data.StructLayout(fields)


def output_layout(config):
    """``lib.data.StructLayout`` of the output payload."""
    return data.StructLayout({"x": signed(config.width), "y": signed(config.width),
                              "z": signed(config.width), "invalid": unsigned(1)})


def _nonzero_outputs(config):
    """The x, y, z outputs that are not constant 0: y is 0 in vectoring, z in rotation."""
    modes = config.modes
    return ["x"] + (["y"] if "rotation" in modes else []) + (["z"] if "vectoring" in modes else [])


def _guarded(v, k):
    """Port value ``v`` in the internal format with ``k`` guard bits: ``v << k``, signed."""
    return Cat(Const(0, k), v).as_signed()


def _term(v, s, rounding):
    """(v >> s, rounding bit) for a constant shift s (see hdl.cordic_schedule.shifted)."""
    if s == 0:
        return v, Const(0, 1)
    if s >= len(v):
        t = v[-1].replicate(len(v)).as_signed()
    else:
        t = v >> s
    rbit = v[s - 1] if (rounding == "nearest" and s - 1 < len(v)) else \
        (v[-1] if rounding == "nearest" else Const(0, 1))
    return t, rbit


#: Largest number of shifter bits one copy of a registered select drives (the serial PE).  64:
#: one copy (the widest serial datapath is 38 bits).  Measured in the serial IK pipeline (session 7,
#: ECP5-85, router2, seed 1): copies of 12 bits each, kept apart (gen.synth marks the flip-flops of
#: keep wires keep), 41,910 cells and 111.1 / 109.5 MHz (default / --placer-heap-timingweight 40),
#: ~300-350 endpoints slower than 6.67 ns; the same copies merged by Yosys into one flip-flop (as
#: before the flow kept them apart), 40,988 cells and 125.1 / 124.5 MHz, ~180-280 endpoints.  The
#: extra flip-flops spread the PE's loop more than the shorter select nets gain.
_SELECT_FANOUT = 64


def _fanout_copies(width):
    """Copies of a registered select that drives ``width`` bits (at most _SELECT_FANOUT each)."""
    return max(1, -(-width // _SELECT_FANOUT))


def _serial_shift(m, v2, sh, rounding, start=0, platform=None, sh_const=None):
    """(T(v, sh), rounding bit) for a variable shift of ``v2 = 2v >> sh[:start]`` (the low
    ``start`` bits of the shift already applied): a barrel shifter as levels of 4:1 multiplexers
    (one LUT4 pair and a PFUMX each on ECP5, instantiated: :func:`hdl.ecp5.mux4`; elsewhere
    behavioural with "keep" on each level's wires).  ``sh`` is a list of copies of the same
    registered shift amount; bit i uses copy ``i * len(sh) // width``.  ``sh_const[k]`` is the
    value of shift bit k when it is the same for every slot (else None): constant select bits
    choose their option at elaboration.
    """
    width = len(v2)
    bits = [v2[i] for i in range(width)]
    pos = start
    nsh = len(sh[0])
    level = 0
    while pos < nsh:
        nb = min(2, nsh - pos)
        known = [None if sh_const is None else sh_const[pos + k] for k in range(nb)]
        if all(kv is not None for kv in known):
            # a constant shift by this level's bits: wiring
            amount = sum(kv << k for k, kv in enumerate(known)) << pos
            bits = [bits[min(i + amount, width - 1)] for i in range(width)]
            pos += nb
            continue
        def src(i, k):
            return min(i + (k << pos), width - 1)      # the option's bit of the previous level
        # on ECP5 a bit with four different options is a mux4 (per select copy); a bit whose
        # options repeat (the sign extension at the top) stays logic that Yosys simplifies
        full = [i for i in range(width) if len({src(i, k) for k in range(4)}) == 4] \
            if nb == 2 and is_ecp5(platform) and known == [None, None] else []
        nxt = [None] * width
        for c in range(len(sh)):
            idx = [i for i in full if i * len(sh) // width == c]
            if idx:
                o = mux4(m, platform, sh[c][pos:pos + 2],
                         [Cat(*(bits[src(i, k)] for i in idx)) for k in range(4)],
                         name=f"shift_l{level}_c{c}")
                for j, i in enumerate(idx):
                    nxt[i] = o[j]
        for i in range(width):
            if nxt[i] is not None:
                continue
            c = i * len(sh) // width
            sel = sh[c][pos:pos + nb]
            opts = [bits[src(i, k)] for k in range(1 << nb)]
            if nb == 2:
                val = Mux(sel[1], Mux(sel[0], opts[3], opts[2]), Mux(sel[0], opts[1], opts[0]))
            else:
                val = Mux(sel[0], opts[1], opts[0])
            nxt[i] = val
        lv = Signal(width, name=f"shift_l{level}", attrs={"keep": 1})
        m.d.comb += lv.eq(Cat(*nxt))
        bits = [lv[i] for i in range(width)]
        pos += nb
        level += 1
    out = Cat(*bits)
    rbit = out[0] if rounding == "nearest" else Const(0, 1)
    return out[1:].as_signed(), rbit


def _times_const(v, c):
    """v * c for a constant c >= 1 with at most two nonzero CSD digits, as shifts and one adder
    (Yosys would map ``c * v`` to a DSP block, whose delay alone is ~4 ns on ECP5)."""
    digits = sorted(csd_digits(c), key=lambda pd: -pd[1])   # a positive digit first
    if len(digits) > 2:
        return c * v
    out = None
    for p, d in digits:
        t = v << p
        out = (t if d > 0 else -t) if out is None else (out + t if d > 0 else out - t)
    return out


def _lzc(v):
    """(leading zeros of v, v == 0) with a log-depth tree; v unsigned of any width."""
    n = 1
    while n < len(v):
        n *= 2
    bits = Cat(Const(0, n - len(v)), v) if n > len(v) else v   # pad below: no effect on leading zeros

    def rec(b):
        if len(b) == 1:
            return Const(0, 0), ~b[0]
        h = len(b) // 2
        ch, zh = rec(b[h:])
        cl, zl = rec(b[:h])
        cnt = Cat(Mux(zh, cl, ch), zh) if len(ch) else zh
        return cnt, zh & zl

    cnt, zero = rec(bits)
    return cnt, zero


def _is_const(v):
    return isinstance(v, Const)


def _not(a):
    """~a, folded to a Const when a is one (so that hdl.ecp5.add_sub sees constants)."""
    return Const(1 - a.value, 1) if _is_const(a) else ~a


def _and(a, b):
    if _is_const(a):
        return b if a.value else Const(0, 1)
    if _is_const(b):
        return a if b.value else Const(0, 1)
    return a & b


def _or(a, b):
    if _is_const(a):
        return Const(1, 1) if a.value else b
    if _is_const(b):
        return Const(1, 1) if b.value else a
    return a | b


class _Decode:
    """Per-sample function/mode decode: Python constants when fixed, signals when runtime."""

    def __init__(self, config, f, m):
        one, zero = Const(1, 1), Const(0, 1)
        # the registers decoded (None when fixed): a C-slowed PE decodes their early stage too
        self.f = f if config.function == "runtime" else None
        self.m = m if config.mode == "runtime" else None
        if config.function == "runtime":
            self.is_f = {"circular": f == 0, "linear": f == 1, "hyperbolic": f[1]}
            self.code3 = f == 3
        else:
            self.is_f = {fn: (one if fn == config.function else zero)
                         for fn in ("circular", "linear", "hyperbolic")}
            self.code3 = zero
        self.vec = m if config.mode == "runtime" else (one if config.mode == "vectoring" else zero)

    def any_of(self, functions):
        out = Const(0, 1)
        for fn in functions:
            out = _or(out, self.is_f[fn])
        return out

    def select(self, per_function, shape, default=0):
        """Constant per function -> value for the sample's function."""
        out = Const(default, shape)
        for fn, val in per_function.items():
            out = Mux(self.is_f[fn], Const(val, shape), out)
        return out


class _Emit:
    """Builds the combinational logic of each schedule op; shared by both architectures."""

    def __init__(self, m, config, platform=None):
        self.m = m
        self.cfg = config
        self.platform = platform
        self.s = config.schedule
        self.n = 0
        # the unrolled PE builds its fold negation through add_sub on every platform (the same
        # structure as on ECP5: the low bits of the stage registers are then unused either way)
        self.unrolled = False

    def addsub(self, a, t, rbit, sub, en, width, name, sub_inv=False, zero_lsbs=0):
        """``a +- (t + rbit)`` (sub, inverted when sub_inv) where ``en`` (None: always), else
        ``a``: one carry chain, CCU2C-mapped with no LUT in front on ECP5
        (:func:`hdl.ecp5.add_sub`); ``zero_lsbs``: low bits of t known to be 0 (the chain
        skips them; the rounding bit is then dropped: it is 0 or the term disabled)."""
        if zero_lsbs:
            rbit = 0
        return add_sub(self.m, self.platform, a, t, sub=sub, cin=rbit, en=en, width=width, name=name,
                       sub_inv=sub_inv, zero_lsbs=zero_lsbs)

    def gt(self, v, c, name, zero_lsbs=0):
        """``v > c`` for a constant c; on ECP5 the sign of ``c - v`` from one CCU2C chain's sum
        output (a compare's carry out would need one more cell to leave the chain).
        ``zero_lsbs``: the low bits of v are 0, so ``v > c`` iff ``v_hi > floor(c / 2^L)``: the
        chain compares the upper bits only."""
        if not is_ecp5(self.platform):
            return v > c
        v, c = v[zero_lsbs:].as_signed(), c >> zero_lsbs
        w = max(len(v), abs(c).bit_length() + 1) + 1      # c - v cannot overflow
        d = self.addsub(Const(c, signed(w)), v, 0, 1, None, w, name)
        return d[-1]

    def lt(self, v, c, name, zero_lsbs=0):
        """``v < c`` for a constant c (see :meth:`gt`): the sign of ``v - c``; with zero low
        bits ``v_hi < ceil(c / 2^L)``."""
        if not is_ecp5(self.platform):
            return v < c
        v, c = v[zero_lsbs:].as_signed(), -((-c) >> zero_lsbs)
        w = max(len(v), abs(c).bit_length() + 1) + 1
        d = self.addsub(v, Const(c, signed(w)), 0, 1, None, w, name)
        return d[-1]

    def sig(self, shape, name, value):
        sg = Signal(shape, name=name)
        self.m.d.comb += sg.eq(value)
        return sg

    # fold: range reduction + domain checks, as two stages of one carry chain each -----------------
    def fold(self, x, y, z, f, mcode, prefix, split=False):
        """Stage 1: every comparison on the raw inputs (in parallel), and a*x for the hyperbolic
        vectoring check.  Equivalent, exactly, to checking the folded values (see the model).

        ``split`` (the unrolled PE): the fold conditions are returned as they are (``c_big``,
        ``c_small``, ``c_negv``, ``c_ypos``) and :meth:`fold1b` combines them into ``flip`` and
        ``zadd`` one register stage later, so that no compare chain feeds the flip register's
        OR (and its fan-out to the negation chains) in the same cycle."""
        s, cfg = self.s, self.cfg
        g, gz = s.guard - s.prescale, s.zguard        # (prescale: see the schedule)
        dec = _Decode(cfg, f, mcode)
        X, Y, Z = _guarded(x, g), _guarded(y, g), _guarded(z, gz)
        vec, circ, lin = dec.vec, dec.is_f["circular"], dec.is_f["linear"]
        st = {"x": X, "y": Y, "z": Z}
        big = ~vec & circ & self.gt(Z, s.half_pi_q, f"{prefix}_big", gz)
        small = ~vec & circ & self.lt(Z, -s.half_pi_q, f"{prefix}_small", gz)
        negv = vec & x[-1] & ~lin
        if split:
            for key, val in (("c_big", big), ("c_small", small), ("c_negv", negv),
                             ("c_ypos", ~y[-1])):
                st[key] = self.sig(1, f"{prefix}_{key}", val)
            return self._fold_checks(st, dec, x, y, X, Y, Z, f, mcode, prefix)
        self._fold_flip(st, big, small, negv, circ, ~y[-1], prefix)
        return self._fold_checks(st, dec, x, y, X, Y, Z, f, mcode, prefix)

    def fold1b(self, st, prefix):
        """The flip and z pre-add of the fold from the registered conditions (see :meth:`fold`)."""
        dec = self.decode(st)
        out = {k: v for k, v in st.items() if not k.startswith("c_")}
        self._fold_flip(out, st["c_big"], st["c_small"], st["c_negv"], dec.is_f["circular"],
                        st["c_ypos"], prefix)
        return out

    def fold12(self, st, prefix):
        """:meth:`fold1b` and :meth:`fold2` in one stage (rotation-only PEs): x and y negated by
        :func:`hdl.ecp5.negate_if` straight from the registered compares (the OR is inside the
        carry cells: no flip LUT fanning out to the chains), z plus its pre-add (LUTs of the
        compares in front of its chain)."""
        s = self.s
        out = {k: v for k, v in st.items() if not k.startswith("c_")}
        low = s.guard - s.prescale                     # the raw inputs' zero guard bits
        out["x"] = negate_if(self.m, self.platform, st["x"], st["c_big"], st["c_small"],
                             width=s.xw, name=f"{prefix}_x", zero_lsbs=low)
        out["y"] = negate_if(self.m, self.platform, st["y"], st["c_big"], st["c_small"],
                             width=s.xw, name=f"{prefix}_y", zero_lsbs=low)
        out["z"] = add_signed_const(self.m, self.platform, st["z"], s.pi_q, st["c_big"],
                                    st["c_small"], width=s.zw, name=f"{prefix}_z")
        return out

    def _fold_flip(self, st, big, small, negv, circ, ypos, prefix):
        s = self.s
        st["flip"] = self.sig(1, f"{prefix}_flip", big | small | negv)
        if is_ecp5(self.platform):
            # a second flip register for y's chain (each drives 2 x 17 CCU2C inputs): "keep"
            # and a different (equivalent) expression so that Yosys does not merge the two
            fy = Signal(name=f"{prefix}_flipy", attrs={"keep": 1})
            self.m.d.comb += fy.eq(~(~big & ~small & ~negv))
            st["flipy"] = fy
        zc = signed(s.zw)
        zadd = Mux(big, Const(-s.pi_q, zc),
                   Mux(small | (negv & circ & ypos), Const(s.pi_q, zc),
                       Mux(negv & circ, Const(-s.pi_q, zc), Const(0, zc))))
        st["zadd"] = self.sig(zc, f"{prefix}_zadd", zadd)

    def _fold_checks(self, st, dec, x, y, X, Y, Z, f, mcode, prefix):
        s, cfg = self.s, self.cfg
        xw = s.xw
        vec, circ, lin, hyp = dec.vec, dec.is_f["circular"], dec.is_f["linear"], dec.is_f["hyperbolic"]
        inv = dec.code3
        if "rotation" in cfg.modes:
            # |z after the fold| > zlim  <=>  |z| > zlim + pi (circular; zlim > pi/2), |z| > zlim
            rl = 0
            for fn in cfg.functions:
                lim = s.zlim[fn] + (s.pi_q if fn == "circular" else 0)
                rl = rl | (dec.is_f[fn] & (self.gt(Z, lim, f"{prefix}_over_{fn}", s.zguard) |
                                           self.lt(Z, -lim, f"{prefix}_under_{fn}", s.zguard)))
            inv = inv | (~vec & rl)
        if "vectoring" in cfg.modes:
            if "circular" in cfg.functions:
                inv = inv | (vec & circ & (x == 0) & (y == 0))
            if "linear" in cfg.functions:
                # 2|x| >= |y|: the ratio test of 2x against y (as the hyperbolic one)
                ok = self._ratio_ok(X * 2, Y, X[-1], f"{prefix}_lin")
                inv = inv | (vec & lin & ((x == 0) | ~ok))
            if "hyperbolic" in cfg.functions:
                a, b = s.hyp_ratio          # a = 2^p (+-) 2^q, b likewise: one adder each
                st["ax"] = self.sig(signed(xw + a.bit_length() + 1), f"{prefix}_ax", _times_const(X, a))
                st["by"] = self.sig(signed(xw + b.bit_length() + 1), f"{prefix}_by", _times_const(Y, b))
                inv = inv | (vec & hyp & (x == 0))
        st["inv"] = self.sig(1, f"{prefix}_inv", inv)
        if cfg.function == "runtime":
            st["f"] = f
        if cfg.mode == "runtime":
            st["m"] = mcode
        return st

    def fold2(self, st, prefix):
        """Stage 2: negation of x, y and z +- pi (in parallel); hyperbolic ratio check."""
        s = self.s
        dec = self.decode(st)
        X, Y, Z, flip = st["x"], st["y"], st["z"], st["flip"]
        out = {k: v for k, v in st.items() if k not in ("flip", "flipy", "zadd", "ax", "by")}
        if is_ecp5(self.platform) or self.unrolled:
            # -v as 0 + (v ^ flip) + flip: one CCU2C chain, no LUT before or select after it
            # (the guard bits of the raw inputs are 0: no chain for them)
            out["x"] = self.addsub(Const(0, 1), X, 0, flip, None, s.xw, f"{prefix}_x",
                                   zero_lsbs=s.guard - s.prescale)
            out["y"] = self.addsub(Const(0, 1), Y, 0, st.get("flipy", flip), None, s.xw,
                                   f"{prefix}_y", zero_lsbs=s.guard - s.prescale)
        else:
            out["x"] = self.sig(signed(s.xw), f"{prefix}_x", Mux(flip, -X, X))
            out["y"] = self.sig(signed(s.xw), f"{prefix}_y", Mux(flip, -Y, Y))
        out["z"] = self.sig(signed(s.zw), f"{prefix}_z", Z + st["zadd"])
        if "ax" in st:
            ok = self._ratio_ok(st["ax"], st["by"], X[-1], prefix)
            out["inv"] = self.sig(1, f"{prefix}_inv", st["inv"] | (dec.vec & dec.is_f["hyperbolic"] & ~ok))
        return out

    def _ratio_ok(self, ax, by, xneg, prefix):
        """The ratio test ``|by| <= |ax|`` of the vectoring domains (hyperbolic: a x against b y;
        linear: 2 x against y; ax has the sign of x, ``xneg``): the sign
        cases of e1 = ax - by and e2 = ax + by.  Only the signs come from the two carry chains;
        the zero tests come from the operands, in parallel with them: ``e1 == 0`` is ``ax == by``
        and ``e2 == 0`` the carry-free test ``a ^ b == (a | b) << 1`` (bit i of a + b is 0 for
        every i iff a_i ^ b_i equals a_{i-1} | b_{i-1}; exact here, the width holds e2).  As
        ``e <= 0`` on the chain's sum the compare was a second chain after the first: the
        unrolled IK's longest path (pe_W's fold, 10.7 ns)."""
        wd = max(len(ax), len(by)) + 1
        a = self.sig(signed(wd), f"{prefix}_ra", ax)
        b = self.sig(signed(wd), f"{prefix}_rb", by)
        e1 = self.sig(signed(wd), f"{prefix}_e1", a - b)
        e2 = self.sig(signed(wd), f"{prefix}_e2", a + b)
        au, bu = a.as_unsigned(), b.as_unsigned()
        z1 = au == bu
        z2 = (au ^ bu) == Cat(Const(0, 1), (au | bu)[:wd - 1])
        s1, s2 = e1[-1], e2[-1]
        return Mux(xneg, (s1 | z1) & (s2 | z2), ~s1 & ~s2)

    def decode(self, st):
        return _Decode(self.cfg, st.get("f"), st.get("m"))

    # normalise: leading-zero count, then shift of x, y (vectoring) -------------------------------
    def normalise(self, st, prefix):
        s, cfg = self.s, self.cfg
        w, g = cfg.width, s.guard
        dec = self.decode(st)
        xi, yi = st["x"][g:].as_signed(), st["y"][g:].as_signed()
        a = xi.as_unsigned() ^ xi[-1].replicate(len(xi))
        b = yi.as_unsigned() ^ yi[-1].replicate(len(yi))
        o = self.sig(w, f"{prefix}_or", (a | b)[:w])
        # max(lz(o) - 1, 0) (w - 2 for o = 0) without a subtraction after the log-depth count:
        # 0 if o's top bit is set, else the leading zeros of the rest
        lz_rest, rest_zero = _lzc(o[:w - 1])
        sbits = max(1, (w - 2).bit_length())
        cnt = Mux(o[w - 1], 0, Mux(rest_zero, w - 2, lz_rest))
        out = dict(st)
        out["s"] = self.sig(sbits, f"{prefix}_s", Mux(dec.vec, cnt, 0))
        return out

    def normalise2(self, st, prefix):
        s = self.s
        out = dict(st)
        out["x"] = self.sig(signed(s.xw), f"{prefix}_x", st["x"] << st["s"])
        out["y"] = self.sig(signed(s.xw), f"{prefix}_y", st["y"] << st["s"])
        return out

    # one op with constant parameters (unrolled) ------------------------------------------------
    def op(self, op, st, prefix, zeros=(0, 0)):
        """The logic of one op on the state ``st``; ``zeros``: the low bits of x and y known to
        be 0 after it (:attr:`hdl.cordic_schedule.CordicSchedule.zero_lsbs`), skipped by its
        carry chains."""
        s, cfg, rnd = self.s, self.cfg, self.cfg.rounding
        dec = self.decode(st)
        X, Y, Z = st["x"], st["y"], st["z"]
        out = dict(st)
        xw = s.xw
        if op.kind == "rot":
            active = dec.any_of(op.angle)
            pos = Mux(dec.vec, Y[-1] ^ (dec.is_f["linear"] & X[-1]), ~Z[-1])
            ty, ry = _term(Y, op.shift, rnd)
            tx, rx = _term(X, op.shift, rnd)
            if op.negative:          # Hu's negative-index iteration: v - T(v, s), exact
                ty = self.addsub(Y, ty, ry, 1, None, xw, f"{prefix}_ny")
                tx = self.addsub(X, tx, rx, 1, None, xw, f"{prefix}_nx")
                ry = rx = Const(0, 1)
            xen = _and(dec.any_of([f for f in op.angle if f != "linear"]), active)
            # the direction as (source bit, inverted): pos = dsrc ^ dinv; with a fixed mode and
            # function the inversion is folded into the CCU2C INIT on ECP5 (no LUT before the chain)
            if cfg.mode == "rotation":
                dsrc, dinv = Z[-1], True
            elif cfg.mode == "vectoring" and "linear" not in cfg.functions:
                dsrc, dinv = Y[-1], False
            else:
                dsrc, dinv = pos, False
            circ = dec.is_f["circular"]
            subx = (dsrc, dinv if circ.value else not dinv) if _is_const(circ) else \
                (Mux(circ, pos, ~pos), False)
            zx, zy = zeros if not op.negative else (0, 0)
            out["x"] = self.addsub(X, ty, ry, subx[0], xen, xw, f"{prefix}_x", sub_inv=subx[1],
                                   zero_lsbs=zx)
            out["y"] = self.addsub(Y, tx, rx, dsrc, active, xw, f"{prefix}_y", sub_inv=not dinv,
                                   zero_lsbs=zy)
            ang = dec.select(op.angle, signed(op.z_width + 1))
            # an angle constant with low zero bits (2^-s exactly, late iterations) leaves z's
            # low bits as they are: the chain covers only the bits above them
            az = min(((v & -v).bit_length() - 1 if v else op.z_width) for v in op.angle.values())
            out["z"] = self.addsub(Z, ang, 0, dsrc, None, op.z_width, f"{prefix}_z", sub_inv=dinv,
                                   zero_lsbs=min(az, op.z_width - 1))
        elif op.kind == "corr" and op.part == "mul":
            zc = Z[:op.zbits].as_signed()
            for key, SRC in (("x", Y), ("y", X)):
                out["p" + key] = self.sig(signed(op.zbits + xw - op.t), f"{prefix}_p{key}",
                                          zc * SRC[op.t:].as_signed())
        elif op.kind == "corr":
            rot = _not(dec.vec)
            xen = _and(rot, _not(dec.is_f["linear"]))
            for key, V, en, sub in (("x", X, xen, dec.is_f["circular"]), ("y", Y, rot, Const(0, 1))):
                t, r = _term(out.pop("p" + key), op.shift, rnd)
                tt = self.sig(signed(xw), f"{prefix}_t{key}", t)
                out[key] = self.addsub(V, tt, r, sub, en, xw, f"{prefix}_{key}")
        elif op.kind == "bias":
            for key, V in (("x", X), ("y", Y)):
                b = dec.select(op.value, signed(xw))
                out[key] = self.addsub(V, b, 0, 0, None, xw, f"{prefix}_{key}")
        elif op.kind == "scale":
            en = dec.any_of([f for f, gm in op.gamma.items() if gm])
            sub = dec.any_of([f for f, gm in op.gamma.items() if gm < 0])
            for key, V, zk in (("x", X, zeros[0]), ("y", Y, zeros[1])):
                t, r = _term(V, op.shift, rnd)
                out[key] = self.addsub(V, t, r, sub, en, xw, f"{prefix}_{key}", zero_lsbs=zk)
        else:
            if op.first:
                out["xs"], out["ys"] = X, Y
            XS, YS = out["xs"], out["ys"]
            en = dec.any_of([f for f, (k, sg) in op.term.items() if sg])
            sub = dec.any_of([f for f, (k, sg) in op.term.items() if sg < 0])
            for key, V, SRC in (("x", X, XS), ("y", Y, YS)):
                t, r = None, None
                for f, (k, sg) in op.term.items():
                    tf, rf = _term(SRC, k, rnd)
                    if t is None:
                        t, r = tf, rf
                    else:
                        t, r = Mux(dec.is_f[f], tf, t), Mux(dec.is_f[f], rf, r)
                base = Const(0, signed(xw)) if op.first else V
                out[key] = self.addsub(base, t, r, sub, en, xw, f"{prefix}_{key}")
            if op.last:
                del out["xs"], out["ys"]
        return out

    # output: undo normalisation (stage 1, vectoring), round + overflow (stage 2) ----------------
    def output(self, st, prefix):
        out = {k: v for k, v in st.items() if k not in ("s",)}
        dec = self.decode(st)
        out["x"] = self.sig(signed(self.s.xw), f"{prefix}_xsel", Mux(dec.vec, st["x"] >> st["s"], st["x"]))
        return out

    def output2(self, st, prefix):
        """Round x, y, z to the port's fraction bits (one carry chain each; the overflow test is
        the next stage's, on the rounded values).  Keys of :func:`_nonzero_outputs` that ``st``
        lacks are left out (the serial PE rounds its registers one at a time)."""
        s, rnd = self.s, self.cfg.rounding
        out = {k: v for k, v in st.items() if k not in ("x", "y", "z")}
        for key in _nonzero_outputs(self.cfg):
            if key not in st:
                continue
            k = s.zguard if key == "z" else s.guard
            v = st[key]
            t = self.sig(signed(len(v) - k), f"{prefix}_{key}t", v >> k)
            r = v[k - 1] if rnd == "nearest" else Const(0, 1)
            out[key] = self.sig(signed(len(v) - k + 1), f"{prefix}_{key}o", t + r)
        return out

    def output3(self, st, prefix):
        """Overflow of each rounded value -- its bits above the port width are not all copies of
        its sign: one LUT level -- merged into ``invalid``; y (vectoring) and z (rotation) are 0."""
        w = self.cfg.width
        dec = self.decode(st)

        def ovf(o):
            top = o[w - 1:]
            return ~(top.all() | ~top.any())

        bad = ovf(st["x"])
        zero = Const(0, signed(w))
        y_out = z_out = zero
        if "y" in st:
            bad = bad | (~dec.vec & ovf(st["y"]))
            y_out = Mux(dec.vec, zero, st["y"][:w].as_signed())
        if "z" in st:
            bad = bad | (dec.vec & ovf(st["z"]))
            z_out = Mux(dec.vec, st["z"][:w].as_signed(), zero)
        return {"x": st["x"][:w].as_signed(), "y": y_out, "z": z_out, "invalid": st["inv"] | bad}


class CordicPE(wiring.Component):
    """CORDIC PE for a :class:`hdl.cordic_config.CordicConfig` (see module docstring)."""

    def __init__(self, config):
        self.config = config
        free = config.flow_control == "none"
        super().__init__({
            "i": In(stream.Signature(input_layout(config), always_ready=free)),
            "o": Out(stream.Signature(output_layout(config), always_ready=free)),
        })

    @property
    def credits(self):
        """Samples the PE may hold, in flight or in its output FIFO (``flow_control="credit"``,
        unrolled; else 0): :func:`hdl.credit.credits_for` its latency."""
        cfg = self.config
        if cfg.architecture != "unrolled" or cfg.flow_control != "credit":
            return 0
        return credits_for(cfg.latency)

    @property
    def latency(self):
        return self.config.latency

    @property
    def period(self):
        return self.config.period

    def elaborate(self, platform):
        if self.config.architecture == "unrolled":
            return self._unrolled(platform)
        return self._serial(platform)

    # ---------------------------------------------------------------------------------------------
    def _unrolled(self, platform=None):
        m = Module()
        cfg, s = self.config, self.config.schedule
        em = _Emit(m, cfg, platform)
        em.unrolled = True
        p = self.i.payload
        fc = cfg.flow_control
        if fc == "stall":
            en = Signal()
            m.d.comb += [en.eq(self.o.ready | ~self.o.valid), self.i.ready.eq(en)]
        else:
            en = Const(1, 1)             # free-running pipeline: no clock enable on its registers
        if fc == "credit":
            # Credits: samples in flight + results in the FIFO never exceed its depth, so the FIFO
            # cannot overflow; i.ready comes from a register-fed compare, not from o.ready.
            fields = self._stored_fields()
            # read combinationally when small (LUT RAM): no output register, no cycle
            # (hdl.credit.comb_read_fits; the schedule's latency follows the same rule)
            fifo = m.submodules.out_fifo = CreditFifo(
                sum(len(self.o.payload[k]) for k in fields), self.credits,
                registered_read=not comb_read_fits(self.credits))
            m.d.comb += [self.i.ready.eq(fifo.has_credit),
                         fifo.take_in.eq(self.i.valid & self.i.ready),
                         self.o.valid.eq(fifo.o.valid), fifo.o.ready.eq(self.o.ready)]
            pos = 0
            for k in fields:
                wd = len(self.o.payload[k])
                m.d.comb += self.o.payload[k].eq(fifo.o.payload[pos:pos + wd])
                pos += wd
        f = p.function if cfg.function == "runtime" else None
        mc = p.mode if cfg.mode == "runtime" else None
        st = None
        valid_prev = self.i.valid & self.i.ready if fc == "credit" else self.i.valid
        products = {}                # the correction products, registered by the stage after theirs
        product_stage = None         # that stage's index
        for k, stage in enumerate(s.stages):
            pre = f"st{k}"
            done = {}                # values that are registers already (the DSP products)
            if stage == "fold":
                st = em.fold(p.x, p.y, p.z, f, mc, pre, split=s.stages[1] in ("fold1b", "fold12"))
            elif stage == "fold12":
                st = em.fold12(st, pre)
            elif stage in ("fold1b", "fold2", "normalise", "normalise2", "output", "output2"):
                st = getattr(em, stage)(st, pre)
            elif stage == "output3":
                if s.output_bias:
                    # the rounding's half LSB is in (BiasOp): truncate, no rounding chain
                    st = {**st, "x": st["x"][s.guard:].as_signed(), "y": st["y"][s.guard:].as_signed()}
                out = em.output3(st, pre)
                if fc == "credit":
                    m.d.comb += [fifo.w_data.eq(Cat(*(out[k] for k in fields))),
                                 fifo.w_en.eq(valid_prev)]
                    break
                with m.If(en):
                    m.d.sync += [self.o.payload.x.eq(out["x"]), self.o.payload.y.eq(out["y"]),
                                 self.o.payload.z.eq(out["z"]),
                                 self.o.payload.invalid.eq(out["invalid"]),
                                 self.o.valid.eq(valid_prev)]
                break
            else:
                todo = list(stage)
                if self._dsp_products(stage):
                    # The correction products on two registered multipliers: operand registers
                    # at the end of this stage, product registers at the end of the next (a
                    # MULT18X18D's input and output registers on ECP5); x, y go on through the
                    # product window's factors meanwhile (see build_schedule).
                    op = s.ops[todo.pop(0)]
                    products = {}
                    for key, src in (("x", "y"), ("y", "x")):
                        zc = st["z"][:op.zbits].as_signed()
                        products["p" + key] = mult18(m, platform, zc, st[src][op.t:].as_signed(),
                                                     en=en, name=f"{pre}_m{key}")
                    product_stage = k + 1
                for idx in todo:
                    st = em.op(s.ops[idx], st, f"{pre}_op{idx}", s.zero_lsbs[idx])
                if k == product_stage:
                    done, products = products, {}
            regs = dict(done)
            v = Signal(name=f"{pre}_valid")
            with m.If(en):
                m.d.sync += v.eq(valid_prev)
                for key, val in st.items():
                    if key in regs:
                        continue
                    # data registers without reset (only the valid bits need one; reset-less
                    # registers also feed the DSP operand registers directly)
                    r = Signal(val.shape(), name=f"{pre}_r_{key}", reset_less=True)
                    m.d.sync += r.eq(val)
                    regs[key] = r
            st, valid_prev = regs, v
        return m

    def _dsp_products(self, stage):
        """True when the unrolled stage ``stage`` starts with the correction's multiply and its
        operands fit 18 x 18 bits: the products then come from :func:`hdl.ecp5.mult18`."""
        s = self.config.schedule
        if not isinstance(stage, list) or not stage:
            return False
        op = s.ops[stage[0]]
        return (op.kind == "corr" and op.part == "mul"
                and max(s.correction_operand_bits) <= MULT18_BITS)

    def _stored_fields(self):
        """Output fields that are not constant for this PE (what the output FIFO must hold): y is
        0 in vectoring and z is 0 in rotation, so a fixed-mode PE stores one of them."""
        return _nonzero_outputs(self.config) + ["invalid"]

    # ---------------------------------------------------------------------------------------------
    #: Serial PE: apply the direction in the adder (CCU2C carry cells on ECP5) instead of in the
    #: shift stage -- chosen for ECP5 platforms; tests set it to simulate that structure.
    serial_sub_in_adder = False
    #: Serial PE on ECP5: its select copies as TRELLIS_FF instances (hdl.ecp5.register_copies) and
    #: its shifter levels as LUT4 + PFUMX instances (hdl.ecp5.mux4).  Measured (session 5): the IK
    #: pipeline's PE types alone run 152.8-189.6 -> 160.5-180.2 MHz with them, but the serial IK
    #: pipeline grew from 39,131 to 43,543 cells (28.6 -> 30.4 % LUT positions: the instances keep
    #: logic that Yosys folds away in the pipeline's context) and placed at 98.8 / 118.1 MHz against
    #: 118.4 without them -- so they are off by default.
    SERIAL_CELL_INSTANCES = False
    serial_cell_instances = SERIAL_CELL_INSTANCES

    def _serial(self, platform=None):
        """Word-serial PE: one shared barrel shifter and one shared adder for x and y.

        Pipeline of the op loop (slot plan: :func:`hdl.cordic_schedule.serial_slots`, two slots
        per op, one shifted term each).  The control word of each slot comes from a LUT ROM
        through three registers (`rom_q`, `row_next`, `row`), so that every select is registered
        a cycle before it is used.  The slot's source is loaded into the shift operand register
        `sreg` a cycle ahead -- from the adder when the previous slot writes it in that cycle
        (one LUT5 after the carry chain), else from x, y, xs, ys -- as 2v (the extra bit becomes
        the rounding bit), masked by the term enable and already shifted by the low bit of the
        shift amount.  The *shift stage* shifts `sreg` by the rest (two 4:1 multiplexer levels)
        and XORs the direction in: the term register `a_t` and its carry-in `a_r` hold
        ``(T & en) ^ sub``.  The *add stage*, one cycle later, adds them to the base register
        `a_base` (x, y, 0, or the sum being written when the previous slot wrote the same
        register), flip-flops straight into the carry chain, and writes the slot's destination;
        z has its own adder, fed the same way.  The direction of each op is computed in the
        cycle before its first add; where it depends on the sign of the y being written in that
        cycle (vectoring), every value that depends on it is computed for both signs and
        selected after the chain.  Fold (2 cycles), normalisation (3) and output rounding of z
        take their own cycles around the loop; the correction's Booth multipliers run beside it.
        The control is one-hot (a flip-flop per state); every clock enable and load select of
        the datapath is a flip-flop set a cycle ahead, or one LUT of flip-flops.
        """
        cfg, s = self.config, self.config.schedule
        threads = cfg.threads
        if threads > 1 and self.serial_cell_instances:
            raise ValueError("CordicPE serial_cell_instances needs threads=1 (cell instances "
                             "cannot be C-slowed)")
        # every register of the PE through the C-slow wrapper (threads = 1: plain registers)
        m = CSlowModule(Module(), threads)
        em = _Emit(m, cfg)
        p = self.i.payload
        rnd = cfg.rounding
        cells = platform if self.serial_cell_instances else None    # see SERIAL_CELL_INSTANCES
        w, xw, zw = cfg.width, s.xw, s.zw
        runtime_f = cfg.function == "runtime"
        slots = serial_slots(s.ops, s.functions, s.normalise, "rotation" in cfg.modes)
        nslots = len(slots)
        # linear-only PEs: one slot per micro-rotation (x never changes)
        one_slot_rot = any(sl.zupd and (i + 1 == nslots or slots[i + 1].op != sl.op)
                           for i, sl in enumerate(slots))

        # architectural registers
        R = {"x": Signal(signed(xw), name="x"), "y": Signal(signed(xw), name="y"),
             "z": Signal(signed(zw), name="z"), "inv": Signal(name="inv")}
        if runtime_f:
            R["f"] = Signal(2, name="f")
        if cfg.mode == "runtime":
            R["m"] = Signal(1, name="m")
        if s.normalise:
            R["s"] = Signal(max(1, (w - 2).bit_length()), name="s")
        has_csd = any(op.kind == "csd" for op in s.ops)
        has_corr = any(op.kind == "corr" for op in s.ops)
        if has_csd or has_corr:
            # the compensation's sources (a copy of x, y) and the correction's products
            R["xs"] = Signal(signed(xw), name="xs")
            R["ys"] = Signal(signed(xw), name="ys")
        dec = _Decode(cfg, R.get("f"), R.get("m"))

        # control ROM: one row per (slot, function)
        shbits = max(1, self._max_shift(s), s.guard + (cfg.width - 2 if s.normalise else 0)).bit_length()
        fields = [("src", 3), ("dst", 2), ("sh", shbits), ("en", 1), ("dir", 1), ("inv", 1),
                  ("neg", 1), ("negt", 1), ("rotonly", 1), ("first", 1), ("copy", 1),
                  ("zero", 1), ("mload", 1), ("unnorm", 1), ("zupd", 1), ("zupdv", 1),
                  ("aidx", max(1, (sum(op.kind == "rot" for op in s.ops) - 1).bit_length()))]
        if s.normalise:
            s_out = Signal(shbits, name="s_out")         # guard + s: the output shift of x
        fcodes = list(FUNCTION_CODE.items()) if runtime_f else [(cfg.function, 0)]
        if runtime_f:
            fcodes.append(("hyperbolic", 3))            # code 3 is flagged invalid anyway
        rows = [self._slot_row(sl, fname) for sl in slots for fname, _ in fcodes]
        rows += [self._slot_row(None, None)] * (3 * len(fcodes))   # read ahead past the last slot

        def pack(row):
            v, pos = 0, 0
            for name, wd in fields:
                v |= (row[name] & ((1 << wd) - 1)) << pos
                pos += wd
            return v

        total = sum(wd for _, wd in fields)
        # in LUTs: a block RAM's clock-to-output would sit in front of the shift operand select
        # (stored inverted and inverted again into rom_q: Yosys would otherwise merge rom_q into a
        # synchronous read port, which it maps to LUTs by registering the address instead -- the
        # lookup would then sit in front of every select computed from rom_q)
        mask = (1 << total) - 1
        rom = Memory(shape=unsigned(total), depth=len(rows), init=[pack(r) ^ mask for r in rows],
                     attrs={"rom_style": "logic"})
        m.submodules.rom = rom
        rp = rom.read_port(domain="comb")
        # Three-deep row pipeline: `rom_q` = ROM[slot + 2] (the selects registered a cycle ahead
        # of `sreg`), `row_next` = ROM[slot + 1] (its source selects the shift operand register
        # `sreg`), `row` = ROM[slot] (the shift stage), `a_*` (the add stage).  The ROM's
        # address counter and its LUTs have a cycle of their own.
        sc = Signal(range(nslots + 3), name="slot")      # slot whose row `rom_q` loads
        if threads == 1:
            m.d.comb += rp.addr.eq(Cat(R["f"], sc) if runtime_f else sc)

        def unpack(word):
            out, pos = {}, 0
            for name, wd in fields:
                out[name] = word[pos:pos + wd]
                pos += wd
            return out

        # Selects that are the same in every ROM row are constants: Yosys folds them through
        # plain logic, but not through the select copies and shifter levels that are cell
        # instances on ECP5 (hdl.ecp5.register_copies / mux4 keep a Const as it is).
        unnorm_used = s.normalise and any(r["unnorm"] for r in rows)

        def sh_bit_const(i):
            """bit i of the shift amount the shift stage uses, if constant (else None)"""
            vals = {(r["sh"] >> i) & 1 for r in rows}
            return vals.pop() if len(vals) == 1 and not unnorm_used else None
        sh_const = [sh_bit_const(i) for i in range(shbits)]

        row_next_word = Signal(total, name="row_next")
        row_word = Signal(total, name="row")
        rom_q = Signal(total, name="rom_q")
        if threads == 1:
            m.d.sync += [rom_q.eq(~rp.data), row_next_word.eq(rom_q), row_word.eq(row_next_word)]
        else:
            # two threads: the lookup after registers on the address (slot counter -> ROM LUTs
            # -> rom_q was the two-thread PE's longest path).  (One thread keeps the statements
            # above as they were: with the address assigned here instead, Yosys mapped the serial
            # IK pipeline 1,111 cells larger -- same logic, other statement order.)
            def rom_lookup(*addr):
                m.d.comb += rp.addr.eq(Cat(*addr))
                return ~rp.data
            m.register(rom_q, rom_lookup, *((R["f"], sc) if runtime_f else (sc,)), name="rom_addr")
            m.d.sync += [row_next_word.eq(rom_q), row_word.eq(row_next_word)]
        row_next, row = unpack(row_next_word), unpack(row_word)
        # angle ROM: one row per (micro-rotation, function), addressed by the shift stage's row
        rot_ops = [op for op in s.ops if op.kind == "rot"]
        angles = [op.angle.get(fname, 0) & ((1 << zw) - 1) for op in rot_ops for fname, _ in fcodes]
        arom = Memory(shape=unsigned(zw), depth=len(angles), init=angles,
                      attrs={"rom_style": "logic"})
        m.submodules.angle_rom = arom
        arp = arom.read_port(domain="comb")
        m.d.comb += arp.addr.eq(Cat(R["f"], row["aidx"]) if runtime_f else row["aidx"])

        # add stage registers (the slot shifted in the last cycle): the term and its carry-in
        # arrive already masked and conditionally inverted, the base is a register of its own, so
        # the carry chains are fed by flip-flops directly (no LUT in front of them)
        a_act = Signal(name="a_act")
        a_t = Signal(signed(xw), name="a_t")             # (T & en) ^ sub
        a_r = Signal(name="a_r")                         # (rbit & en) ^ sub: the carry-in
        a_wx = Signal(name="a_wx")                        # the add stage writes x
        a_wy = Signal(name="a_wy")                        # the add stage writes y
        a_base = Signal(signed(xw), name="a_base")       # x, y or 0
        a_angle = Signal(signed(zw), name="a_angle")     # (angle & zupd) ^ pos
        a_zc = Signal(name="a_zc")                       # pos: the z carry-in
        pos_hold = Signal(name="pos_hold")
        # Control: one flip-flop per state (one-hot, explicit: every enable and select below is
        # a flip-flop or one LUT of flip-flops -- inside the IK pipeline a decoded state cost a
        # long wire per LUT level).  The transitions are at the end of this method.
        states = ["IDLE", "FOLD1", "FOLD2"] + (["NORM1", "NORM2", "NORM3"] if s.normalise else []) + \
            ["PRIME", "RUN", "DRAIN", "OUT2", "HOLD"]
        st = {k: Signal(init=int(k == "IDLE"), name=f"st_{k.lower()}") for k in states}
        run = st["RUN"]                                  # the shift stage holds a slot

        # ---- add stage: dst (+/-)= en & term; z (-/+)= angle ----------------------------------
        # On ECP5 (hdl.ecp5 CCU2C add/sub: the XOR with the direction inside the carry cells)
        # the direction is a register of its own and the term and its rounding bit arrive raw:
        # no XOR level after the shifter, and the sign of a y being written (vectoring) selects
        # one register instead of every term bit.  Elsewhere a LUT would sit in front of the
        # chain: the term is registered XORed with the direction.
        tech = is_ecp5(platform) or self.serial_sub_in_adder
        # With two threads the adders run a cycle early, on the registers' next values, and end
        # in a register (CSlowModule.retimed): the same sums in the same cycles, and the loop
        # through the adder and the select after it gets a register in the middle.
        if tech:
            a_sub = Signal(name="a_sub")
            # behavioural off ECP5 (serial_sub_in_adder: the tests simulate this structure)
            total_sum = m.retimed(lambda b, t, d, r: add_sub(m, platform, b, t, sub=d, cin=r,
                                                             width=xw, name="sum"),
                                  a_base, a_t, a_sub, a_r, name="sum_q")
        else:
            total_sum = m.retimed(lambda b, t, r: em.sig(signed(xw), "sum", b + t + r),
                                  a_base, a_t, a_r, name="sum_q")
        if tech:
            # the angle arrives raw with its enable (the z update slot) and direction registered:
            # enable and direction inside the carry cells, no LUT level after the angle ROM
            a_zen = Signal(name="a_zen")
            z_sum = m.retimed(lambda z, a, d, e: add_sub(m, platform, z, a, sub=d, en=e, width=zw,
                                                         name="z_sum"),
                              R["z"], a_angle, a_zc, a_zen, name="z_sum_q")
        else:
            z_sum = m.retimed(lambda z, a, c: em.sig(signed(zw), "z_sum", z + a + c),
                              R["z"], a_angle, a_zc, name="z_sum_q")
        wx, wy = a_wx, a_wy
        # the values the registers hold at the end of this cycle
        xn = em.sig(signed(xw), "x_after", Mux(wx, total_sum, R["x"]))
        yn = em.sig(signed(xw), "y_after", Mux(wy, total_sum, R["y"]))
        zn = em.sig(signed(zw), "z_after", Mux(a_act, z_sum, R["z"]))
        # register inputs: the adder, else a load in a control state (a separate cone, so that
        # the adder's output sees one LUT before the register); the clock enable is a flip-flop
        # of its own (set a cycle ahead: the add stage writes, or a load state follows)
        ld = {k: Signal.like(R[k], name=f"ld_{k}") for k in ("x", "y", "z")}
        ce = {k: Signal(name=f"{k}_ce") for k in ("x", "y", "z")}
        # the write selects in copies, each driving a group of bits (as the operand selects)
        nwr = _fanout_copies(xw)
        wsel = {"x": register_copies(m, cells, run & (row["dst"] == 1), nwr, name="x_write"),
                "y": register_copies(m, cells, run & (row["dst"] == 2), nwr, name="y_write"),
                "z": [a_act]}
        for key, val in (("x", total_sum), ("y", total_sum), ("z", z_sum)):
            n, wd = len(wsel[key]), len(R[key])
            with m.If(ce[key]):
                m.d.sync += R[key].eq(Cat(*(Mux(wsel[key][i * n // wd], val[i], ld[key][i])
                                            for i in range(wd))))
        loads = {k: [] for k in ("x", "y", "z")}     # (state, value): the loads of each register

        def load(key, state, value):
            loads[key].append((state, value))

        corr = next((op for op in s.ops if op.kind == "corr" and op.part == "add"), None)
        if corr is not None:
            # residual correction: two sequential radix-4 Booth multipliers (MSB first,
            # acc <- 4 acc + d v, one digit of zc per cycle, one short carry chain each; no DSP
            # block, whose combinational delay alone would cap the clock near 140 MHz)
            zbits, t = corr.zbits, corr.t
            ndig = serial_mul_digits(corr)
            vw = xw - t
            pw = zbits + vw
            zsh = Signal(2 * ndig + 1, name="corr_zsh")     # zc << 1, sign-padded to 2 ndig bits
            mcnt = Signal(range(ndig + 1), name="corr_steps")
            mx = Signal(signed(vw), name="corr_x")
            my = Signal(signed(vw), name="corr_y")
            acc_x = Signal(signed(pw), name="corr_px_acc")
            acc_y = Signal(signed(pw), name="corr_py_acc")
            zc = zn[:zbits].as_signed()
            # Pipeline: the operands are loaded in the mload slot's shift cycle; then one cycle
            # per digit registers the digit's multiple d v (inverted when d < 0, the +1 is the
            # carry-in: a LUT5 per bit from registers), and the accumulator steps a cycle behind
            # (acc <- 4 acc + dv + neg: flip-flops straight into the carry chain); the last step
            # writes the products into xs, ys (free until the compensation copies x, y there),
            # so the shift operand selects from four registers.  A product wider than x, y is
            # pre-shifted by a constant (bit-exact, see _corr_preshift); the shifter does the
            # rest of corr.shift.
            pre = self._corr_preshift(corr, xw)
            # The digit register and the accumulators matter only from their load / clear to the
            # last digit, which follow without a gap: they step in every cycle, loaded / cleared
            # without a hold (no clock enable: with two threads a held register costs a select
            # per bit, hdl.cslow; the clear is the flip-flops' synchronous reset).
            acc_last = Signal(name="corr_last")
            if threads == 1:
                acc_clear = Signal(name="corr_clear")
                m.d.sync += [acc_clear.eq(row["mload"]), acc_last.eq(mcnt == 1)]
                clears = {"x": acc_clear, "y": acc_clear}
            else:
                m.d.sync += acc_last.eq(mcnt == 1)
                # two threads: a copy of the clear per accumulator (one flag on both, 144 loads
                # with the rings, ran 6.95 ns across 35 columns in the shared IK)
                clears = {}
                for name in ("x", "y"):
                    clears[name] = Signal(name=f"corr_clear_{name}", attrs={"keep": 1})
                    m.d.sync += clears[name].eq(row["mload"])
            if threads == 1:
                loading = {k: row["mload"] for k in ("zsh", "x", "y")}
            else:
                # two threads: the load flag in a copy per user group (one flag on the digit
                # register, both operands and the count, ~70 loads with the rings, ran 6.0 ns
                # into the digit register in the shared IK); row_next a cycle ahead = row
                loading = {}
                for k in ("zsh", "x", "y"):
                    loading[k] = Signal(name=f"corr_load_{k}", attrs={"keep": 1})
                    m.d.sync += loading[k].eq(row_next["mload"])
            m.d.sync += zsh.eq(Mux(loading["zsh"],
                                   Cat(Const(0, 1), zc, zc[-1].replicate(2 * ndig - zbits)),
                                   zsh << 2))
            if threads == 1:
                with m.If(row["mload"]):
                    m.d.sync += [mx.eq(xn[t:].as_signed()), my.eq(yn[t:].as_signed()), mcnt.eq(ndig)]
                with m.Elif(mcnt != 0):
                    m.d.sync += mcnt.eq(mcnt - 1)
            else:
                with m.If(loading["x"]):
                    m.d.sync += mx.eq(xn[t:].as_signed())
                with m.If(loading["y"]):
                    m.d.sync += my.eq(yn[t:].as_signed())
                with m.If(loading["zsh"]):
                    m.d.sync += mcnt.eq(ndig)
                with m.Elif(mcnt != 0):
                    m.d.sync += mcnt.eq(mcnt - 1)
            bm1, b0, b1 = zsh[-3], zsh[-2], zsh[-1]          # top digit: b1 b0 . bm1
            one = b0 ^ bm1
            two = (b1 & ~b0 & ~bm1) | (~b1 & b0 & bm1)
            neg = b1 & ~(b0 & bm1)
            dneg = Signal(name="corr_dneg")
            m.d.sync += dneg.eq(neg)
            # the digit's multiple |d| v registered as v or 2v with its enable (d != 0) and sign:
            # on ECP5 the enable and the sign act inside the carry cells (one LUT per bit for v
            # or 2v), elsewhere as logic in front of the adder
            den = Signal(name="corr_den")
            m.d.sync += den.eq(one | two)
            for acc, v, name in ((acc_x, mx, "x"), (acc_y, my, "y")):
                dv = Signal(signed(pw), name=f"corr_dv_{name}")
                vx = v.as_signed()
                mag = Mux(two, vx << 1, vx)
                mag = Cat(mag, mag[-1].replicate(pw - len(mag)))        # sign-extended to pw
                m.d.sync += dv.eq(mag)
                acc_sum = m.retimed(
                    lambda a, d, n, e, name=name: add_sub(m, platform, (a << 2)[:pw].as_signed(), d,
                                                          sub=n, en=e, width=pw, name=f"corr_sum_{name}"),
                    acc, dv, dneg, den, name=f"corr_sum_{name}_q")
                m.d.sync += acc.eq(Mux(clears[name], 0, acc_sum))
                with m.If(acc_last):
                    m.d.sync += R["xs" if name == "x" else "ys"].eq(acc_sum >> pre)
        if has_csd:
            # the first compensation term copies its source (x, y as the previous op left them:
            # the slot before never writes it) in its shift cycle
            with m.If(run & row["copy"] & (row["src"] == 0)):
                m.d.sync += R["xs"].eq(R["x"])
            with m.If(run & row["copy"] & (row["src"] == 1)):
                m.d.sync += R["ys"].eq(R["y"])

        # ---- shift operand: the next slot's source as it will be at the end of this cycle ------
        # (a register that the adder writes this cycle comes from the adder; the products go
        # through the shifter too, sign-extended: T(p, shift) is the same either way).  `sreg`
        # holds 2v (the extra LSB becomes the rounding bit), masked by the slot's term enable and
        # already shifted by the low bit of the slot's shift amount: the path from the adder
        # (one LUT5 after the carry chain) has time to spare, the shifter has not.
        held = {0: R["x"], 1: R["y"]}
        if "xs" in R:
            held.update({2: R["xs"], 3: R["ys"]})
        W = xw + 1
        rom_next = unpack(rom_q)
        copies = _fanout_copies(W)
        en_rom = rom_next["en"] & ~(rom_next["rotonly"] & dec.vec)
        sh_rom = Mux(rom_next["unnorm"], s_out, rom_next["sh"]) if s.normalise else rom_next["sh"]
        pre_bit = sh_rom[0] if sh_const[0] is None else Const(sh_const[0], 1)
        # per source, the two pre-shift cases of its select (zero when the term is disabled),
        # registered a cycle ahead from the ROM word of the slot after next (the same timing as
        # row_next): one LUT4 per source and bit, an OR of them (two LUT levels from registers)
        # (copies that synthesis keeps apart: hdl.ecp5.register_copies)
        hit_c = register_copies(m, cells, run & en_rom & (((rom_next["src"] == 0) & (row["dst"] == 1)) |
                                                             ((rom_next["src"] == 1) & (row["dst"] == 2))),
                                copies, name="sreg_hit")
        pre_c = register_copies(m, cells, pre_bit, copies, name="sreg_pre")
        terms = []
        for code, v in held.items():
            if not any(r["src"] == code and r["en"] for r in rows):
                continue                                 # never the source of a term
            v2 = Cat(Const(0, 1), v)
            chosen = (rom_next["src"] == code) & en_rom
            sel = list(zip(register_copies(m, cells, chosen & ~pre_bit, copies, name=f"sreg_sel{code}_0"),
                           register_copies(m, cells, chosen & pre_bit, copies, name=f"sreg_sel{code}_1")))
            tm_ = Signal(W, name=f"sreg_term{code}", attrs={"keep": 1})
            m.d.comb += tm_.eq(Cat(*((v2[i] & sel[i * copies // W][0]) |
                                     (v2[min(i + 1, W - 1)] & sel[i * copies // W][1])
                                     for i in range(W))))
            terms.append(tm_)
        held_pre = Signal(W, name="sreg_held_pre", attrs={"keep": 1})
        acc_or = terms[0]
        for tm_ in terms[1:]:
            acc_or = acc_or | tm_
        m.d.comb += held_pre.eq(acc_or)

        f2 = Cat(Const(0, 1), total_sum)
        sreg = Signal(W, name="sreg")

        def sreg_next(f2, held, *sel):
            hit, pre = sel[:copies], sel[copies:]
            return Cat(*(Mux(hit[i * copies // W],
                             Mux(pre[i * copies // W], f2[min(i + 1, W - 1)], f2[i]), held[i])
                         for i in range(W)))
        # negative-index hyperbolic iterations: the term is v - T(v, shift), exact, for one
        # constant shift (hyperbolic_extension <= 1), beside the barrel shifter (the ROM's shift
        # amount of these slots is 0: sreg holds 2v unshifted)
        neg_shifts = {min(op.shift, xw) for op in s.ops if op.kind == "rot" and op.negative}
        if len(neg_shifts) > 1:
            raise ValueError("internal: the serial PE supports one negative-index shift")
        neg_shift = neg_shifts.pop() if neg_shifts else None

        def neg_term(v2):
            # v - (ct + cr) as one chain (sub = 1: a + ~b + ~cin), no LUT level in front of it
            v = v2[1:].as_signed()
            ct, cr = _term(v, neg_shift, rnd)
            return add_sub(m, platform, v, ct, sub=1, cin=cr, width=xw, name="neg_t")
        # (two threads: the final select in a cycle of its own, after registers on its inputs --
        # the select copies -> operand terms -> OR -> select path was the two-thread PE's longest)
        m.register(sreg, sreg_next, f2, held_pre, *hit_c, *pre_c, name="sreg_sel")
        if threads > 1 and neg_shift is not None:
            # and the negative-index term a cycle early, into a register beside sreg (sreg -> its
            # chain -> the term select ran 5.8 ns in the hyperbolic PE), from copies of sreg's
            # select inputs (shared with sreg's 31 selects, the forwarding flag ran 4.2 ns into
            # this chain in the shared IK).  These slots shift by 0 (no pre-shift bit): sreg is
            # the adder's sum when forwarded, else the held operand.
            neg_reg = Signal(signed(xw), name="neg_t_q")
            m.register(neg_reg, lambda f, h, hit: neg_term(Mux(hit, f, h)), f2, held_pre,
                       hit_c[0], name="neg_sel", keep=True)
        # the adder's base for the next cycle: 0 (the first compensation term, the output
        # rounding), the destination register, or -- when this cycle's add writes that same
        # register -- the sum (one LUT after the carry chain; the selects are registered a cycle
        # ahead from the ROM word of the next slot)
        # (in copies, each driving a group of bits: in the IK pipeline one `base_y` flip-flop
        # fanned out to the 32 bits over 6.2 ns of routing)
        b_zero = register_copies(m, cells, row_next["zero"], nwr, name="base_zero")
        b_y = register_copies(m, cells, row_next["dst"] == 2, nwr, name="base_y")
        b_fwd = register_copies(m, cells, run & (row["dst"] != 0) & (row_next["dst"] == row["dst"]) &
                                ~row_next["zero"], nwr, name="base_fwd")
        base_held = Signal(signed(xw), name="base_held", attrs={"keep": 1})
        m.d.comb += base_held.eq(Cat(*(Mux(b_zero[i * nwr // xw], 0,
                                           Mux(b_y[i * nwr // xw], R["y"][i], R["x"][i]))
                                       for i in range(xw))))
        m.d.sync += a_base.eq(Cat(*(Mux(b_fwd[i * nwr // xw], total_sum[i], base_held[i])
                                    for i in range(xw))))

        # ---- shift stage ------------------------------------------------------------------------
        # The rest of the shift amount, registered with the operand (from the ROM word a cycle
        # ahead, in copies): guard + s in the output slot of x in a normalising PE.
        sh_next = Mux(row_next["unnorm"], s_out, row_next["sh"]) if s.normalise else row_next["sh"]
        sh_var = [i for i in range(shbits) if sh_const[i] is None]
        sh_reg = register_copies(m, cells, Cat(*(sh_next[i] for i in sh_var)), copies,
                                 name="shift_amount") if sh_var else [None] * copies
        sh_c = [Cat(*(Const(sh_const[i], 1) if sh_const[i] is not None else
                      reg[sh_var.index(i)] for i in range(shbits))) for reg in sh_reg]
        tb, rb = _serial_shift(m, sreg, sh_c, rnd, start=1, platform=cells, sh_const=sh_const)
        if neg_shift is not None:
            nt = neg_reg if threads > 1 else neg_term(sreg)
            tb, rb = Mux(row["negt"], nt, tb), rb & ~row["negt"]
        tm = em.sig(signed(xw), "term_masked", tb)
        rm = em.sig(1, "rbit_masked", rb)

        # Direction of the op, from the state it starts from, applied to the term before it is
        # registered (``a_t = T ^ sub``, ``a_r = rbit ^ sub``: the adder then has no LUT in front
        # of its carry chain).  With two slots per micro-rotation z is final a cycle early in
        # rotation (it is updated in an op's first slot), and in vectoring z is updated in the
        # op's second slot, from the registered direction; in linear functions x never changes.
        # Only the sign of y (vectoring) can come from the adder in this cycle.  Every value that
        # depends on it is computed for both values of that sign bit from registers ("keep": a
        # one-LUT select after the carry chain, which ABC, seeing all its inputs at time 0, would
        # otherwise not keep).  Linear-only PEs have one slot per micro-rotation: there the sign
        # of z (rotation) comes from its adder too, and z is updated in the op's only slot.
        late = []
        if "vectoring" in cfg.modes:
            late.append(("ly", total_sum[-1]))
        if one_slot_rot and "rotation" in cfg.modes:
            late.append(("lz", z_sum[-1]))

        def late_value(name, shape, fn):
            """fn(ly, lz) -> value, for each value of the late sign bits (None: not late)."""
            cands = {}
            for bits in itertools.product((0, 1), repeat=len(late)):
                kw = {n: Const(b, 1) for (n, _), b in zip(late, bits)}
                sg = Signal(shape, name=name + "".join(f"_{n}{b}" for (n, _), b in zip(late, bits)),
                            attrs={"keep": 1})
                m.d.comb += sg.eq(fn(kw.get("ly"), kw.get("lz")))
                cands[bits] = sg

            def tree(prefix):
                if len(prefix) == len(late):
                    return cands[prefix]
                return Mux(late[len(prefix)][1], tree(prefix + (1,)), tree(prefix + (0,)))
            return tree(())

        # helper flags registered a cycle ahead (from row_next and the shift stage's row): the
        # add stage writes y next cycle; sub of the next slot for pos = 1 and pos = 0
        sp1 = Signal(name="dir_sub_pos1")
        sp0 = Signal(name="dir_sub_pos0")
        wy_r = a_wy
        m.d.sync += [a_wx.eq(run & (row["dst"] == 1)), a_wy.eq(run & (row["dst"] == 2)),
                     sp1.eq(Mux(row_next["dir"], ~row_next["inv"], row_next["neg"])),
                     sp0.eq(Mux(row_next["dir"], row_next["inv"], row_next["neg"]))]
        xl = dec.is_f["linear"] & R["x"][-1]       # linear vectoring steers by sign(x) ^ sign(y)

        act_r = a_act
        if threads > 1:
            # two threads: the direction's own copies of the add stage's flags (a_act on z's write
            # selects and the direction logic ran 3.7 ns into a linear PE's direction in the
            # shared IK)
            wy_r = Signal(name="a_wy_dir", attrs={"keep": 1})
            act_r = Signal(name="a_act_dir", attrs={"keep": 1})
            m.d.sync += [wy_r.eq(run & (row["dst"] == 2)), act_r.eq(run)]

        def pos_now(ly, lz):
            ysign = R["y"][-1] if ly is None else Mux(wy_r, ly, R["y"][-1])
            zsign = R["z"][-1] if lz is None else Mux(act_r, lz, R["z"][-1])
            return Mux(dec.vec, ysign ^ xl, ~zsign)

        def pos_op(ly, lz, tag):
            tag = f"{tag}_" + "".join("x" if v is None else str(v.value) for v in (ly, lz))
            pn = Signal(name=f"pos_now_{tag}", attrs={"keep": 1})
            m.d.comb += pn.eq(pos_now(ly, lz))
            return Mux(row["first"], pn, pos_hold)

        def sub_of(ly, lz, tag):
            return Mux(pos_op(ly, lz, tag), sp1, sp0)

        # a_t = T ^ sub: one LUT4 per bit after the shifter (T, the late sign, sub for either);
        # sub in copies, each driving a part of the term's bits
        nsub = _fanout_copies(xw + 1)
        if tech:
            tr = Cat(rm, tm)
            m.d.sync += a_sub.eq(late_value("sub", 1, lambda ly, lz: sub_of(ly, lz, "s")))
        else:
            subs = [late_value(f"sub{k}", 1, lambda ly, lz, k=k: sub_of(ly, lz, f"s{k}"))
                    for k in range(nsub)]
            tr = Cat(*((rm if i == 0 else tm[i - 1]) ^ subs[i * nsub // (xw + 1)]
                       for i in range(xw + 1)))
        if one_slot_rot:
            zpos = late_value("zpos", 1, lambda ly, lz: pos_op(ly, lz, "z"))
        else:
            zpos = em.sig(1, "zpos", Mux(dec.vec, pos_hold, ~R["z"][-1]))
        zpos_rep = zpos.replicate(zw)
        zupd = Mux(dec.vec, row["zupdv"], row["zupd"])
        if tech:
            m.d.sync += [a_zen.eq(zupd), a_angle.eq(arp.data)]
        else:
            angle = em.sig(signed(zw), "angle_masked", Mux(zupd, arp.data.as_signed(), 0))
            m.d.sync += a_angle.eq(angle.as_unsigned() ^ zpos_rep)

        # ---- control ------------------------------------------------------------------------
        m.d.sync += [a_act.eq(run), pos_hold.eq(late_value("pos", 1, lambda ly, lz: pos_op(ly, lz, "h"))),
                     a_r.eq(tr[0]), a_t.eq(tr[1:].as_signed()),
                     a_zc.eq(zpos)]

        # fold (two cycles) from the input registers, normalise (three cycles), output (one
        # cycle) from the registers
        raw = {k: Signal(signed(w), name=f"in_{k}") for k in ("x", "y", "z")}
        fold_s1, fold_s2, fold_load, fold_inv, fold_parts = self._serial_fold(m, em, raw, dec,
                                                                               platform)
        if s.normalise:
            # The shift of _Emit.normalise: the OR o of the magnitudes of the folded x, y is
            # registered by FOLD2 (for both fold cases, then selected); then (NORM1) s = 0 if o's
            # top bit is set, else the leading zeros of the rest (= lz(o) - 1 without a
            # subtraction), w - 2 for o = 0.
            g = s.guard
            norm_or = Signal(w, name="norm_or")

            def mag_or(xv, yv, name):
                xi, yi = xv[g:].as_signed(), yv[g:].as_signed()
                a_mag = xi.as_unsigned() ^ xi[-1].replicate(len(xi))
                b_mag = yi.as_unsigned() ^ yi[-1].replicate(len(yi))
                sg = Signal(w, name=name, attrs={"keep": 1})
                m.d.comb += sg.eq((a_mag | b_mag)[:w])
                return sg

            fp = fold_parts
            X_ext = em.sig(signed(xw), "norm_x_in", fp["X"])
            Y_ext = em.sig(signed(xw), "norm_y_in", fp["Y"])
            norm_or_next = mag_or(X_ext, Y_ext, "norm_or_pos")
            lz_rest, rest_zero = _lzc(norm_or[:w - 1])
            cnt = Mux(norm_or[w - 1], 0, Mux(rest_zero, w - 2, lz_rest))
            norm = {"s": em.sig(len(R["s"]), "norm_s", Mux(dec.vec, cnt, 0))}
            # one left shifter on registers of its own, in two pipelined steps (by s[:3], then
            # by s[3:] * 8): x in NORM2 / NORM3, y in NORM3 / PRIME (the first slot reads x)
            nsrc = Signal(signed(xw), name="norm_src")
            nmid = Signal(signed(xw), name="norm_mid")
            nlo = R["s"][:3]
            nhi = R["s"][3:]
            if threads > 1 and len(nhi):
                # two threads: the second step's shift amount in a copy of its own (s on both
                # steps and the output shift ran 4.2 ns of routing into y's load in the shared IK)
                nhi = Signal(len(nhi), name="norm_s_hi", attrs={"keep": 1})
                with m.If(st["NORM1"]):
                    m.d.sync += nhi.eq(norm["s"][3:])
            norm_a = em.sig(signed(xw), "norm_step1", nsrc << nlo)
            if threads > 1 and len(nhi):
                # two threads: the second step a cycle early, ending in a register (its shift
                # levels, the load select and the ring select ran 5.8 ns into x in a vectoring PE)
                norm_b = m.retimed(lambda v, sh: v << Cat(Const(0, 3), sh), nmid, nhi,
                                   name="norm_step2_q", shape=signed(xw))
            else:
                norm_b = em.sig(signed(xw), "norm_step2",
                                (nmid << Cat(Const(0, 3), nhi)) if len(nhi) else nmid)
        # x and y rounded by the loop's last slots: the output stage's rounding of (v << guard)
        # is v itself (no adder), its overflow test is the same on the same bits.  (x written by
        # no slot is the input << guard: its rounding needs no adder either.)
        # (two threads: each rounding chain a cycle early, ending in a register -- chain,
        # overflow test, then the output register's ring select was a two-thread PE's longest path)
        rounded = {sl.src for sl in slots if sl.out}
        out2_in = {k: v for k, v in R.items() if k not in ("x", "y", "z")}
        for key in _nonzero_outputs(cfg):
            out2_in[key] = m.retimed(
                lambda v, key=key: em.output2({key: _guarded(v, s.guard) if key in rounded else v},
                                              "out2")[key],
                R[key], name=f"out2_{key}_q")
        out2 = em.output3(out2_in, "out3")

        # ---- control: the one-hot state register and the flags set a cycle ahead ----------------
        # IDLE -> FOLD1 -> FOLD2 [-> NORM1 -> NORM2 -> NORM3] -> PRIME -> RUN (one cycle per slot)
        # -> DRAIN -> OUT2 -> HOLD (the result is offered) -> IDLE, or FOLD1 when the result is
        # taken and a new sample accepted in the same cycle.
        pre = {"FOLD1": "IDLE", "FOLD2": "FOLD1", "NORM1": "FOLD2", "NORM2": "NORM1",
               "NORM3": "NORM2", "PRIME": "NORM3" if s.normalise else "FOLD2",
               "DRAIN": "RUN", "OUT2": "DRAIN"}
        # the output handshake as this thread sees it: with two threads a result leaves only when
        # it is the older one in flight (results in the order the samples came)
        mine = self._serial_order(m, st) if threads > 1 else Const(1, 1)
        o_ready = self.o.ready & mine
        can_take = st["IDLE"] | (st["HOLD"] & o_ready)
        take = can_take & self.i.valid
        # run_last: the RUN cycle whose shift stage holds the last slot's successor (sc = nslots
        # + 2), registered from sc a cycle before
        run_last = Signal(name="run_last")
        m.d.sync += run_last.eq(run & (sc == nslots + 1))
        nxt = {"IDLE": can_take & ~self.i.valid, "FOLD1": take,
               "RUN": st["PRIME"] | (run & ~run_last), "DRAIN": run & run_last,
               "HOLD": st["OUT2"] | (st["HOLD"] & ~o_ready)}
        for k in states:
            if k not in nxt:
                nxt[k] = st[pre[k]]
            m.d.sync += st[k].eq(nxt[k])
        if nslots < 2:
            raise ValueError("internal: the serial PE needs at least two slots")
        m.d.comb += [self.i.ready.eq(can_take), self.o.valid.eq(st["HOLD"] & mine)]
        if runtime_f or cfg.mode == "runtime":
            with m.If(take):
                if runtime_f:
                    m.d.sync += R["f"].eq(p.function)
                if cfg.mode == "runtime":
                    m.d.sync += R["m"].eq(p.mode)
        # The input registers load in every cycle of IDLE and HOLD (a flag register of its own:
        # IDLE | HOLD, the cycle of the handshake is the last one).
        if threads == 1:
            accepting = Signal(init=1, name="accepting")
            m.d.sync += accepting.eq(nxt["IDLE"] | nxt["HOLD"])
            with m.If(accepting):
                m.d.sync += [raw[key].eq(p[key]) for key in ("x", "y", "z")]
        else:
            # two threads: a copy of the flag per input register (each enable is a select per
            # bit, hdl.cslow; one flag on all 72 ran 6.75 ns of routing in the shared IK)
            for key in ("x", "y", "z"):
                accepting = Signal(init=1, name=f"accepting_{key}", attrs={"keep": 1})
                m.d.sync += accepting.eq(nxt["IDLE"] | nxt["HOLD"])
                with m.If(accepting):
                    m.d.sync += raw[key].eq(p[key])
        # The ROM address `sc` counts from 0 in the state two before PRIME (rom_q = ROM[0] in
        # the cycle before PRIME) through RUN and is 0 elsewhere (address 0 outside the loop).
        counting_states = (["NORM2", "NORM3"] if s.normalise else ["FOLD1", "FOLD2"]) + ["PRIME", "RUN"]
        counting = Signal(name="slot_counting")
        nxt_counting = nxt[counting_states[0]]
        for k in counting_states[1:]:
            nxt_counting = nxt_counting | nxt[k]
        m.d.sync += [counting.eq(nxt_counting), sc.eq(Mux(counting, sc + 1, 0))]
        # The fold's registers follow the input registers in every cycle (those hold the sample
        # from FOLD1 until the result is offered): no enable.
        m.d.sync += fold_s1 + fold_s2
        for key in ("x", "y", "z"):
            load(key, "FOLD2", fold_load[key])
        if s.normalise:
            # norm_or, s_out and the shifter's registers follow their sources; s loads in NORM1
            # (x has been loaded by then and is not written again before the loop)
            m.d.sync += [norm_or.eq(norm_or_next), s_out.eq(R["s"] + s.guard),
                         nsrc.eq(Mux(st["NORM1"], R["x"], R["y"])), nmid.eq(norm_a)]
            with m.If(st["NORM1"]):
                m.d.sync += R["s"].eq(norm["s"])
            load("x", "NORM3", norm_b)
            load("y", "PRIME", norm_b)
        with m.If(st["DRAIN"]):
            m.d.sync += R["inv"].eq(fold_inv)
        # the loads of x, y, z: the value (selected by the state flags) and the clock enable
        # (the adder writes next cycle, or a load state follows)
        wnext = {"x": run & (row["dst"] == 1), "y": run & (row["dst"] == 2), "z": run}
        for key in ("x", "y", "z"):
            val = loads[key][-1][1]
            for state, v in reversed(loads[key][:-1]):
                val = Mux(st[state], v, val)
            m.d.comb += ld[key].eq(val)
            en = wnext[key]
            for state, _ in loads[key]:
                en = en | nxt[state]
            m.d.sync += ce[key].eq(en)
        # The output register follows the output stage in every cycle: x, y, z, inv and the
        # selects do not change from OUT2 until the result is taken (the next sample loads them
        # from FOLD2 on), so it holds the result while it is offered without a clock enable (with
        # two threads a held register costs a select per bit, hdl.cslow).
        m.d.sync += [self.o.payload.x.eq(out2["x"]), self.o.payload.y.eq(out2["y"]),
                     self.o.payload.z.eq(out2["z"]), self.o.payload.invalid.eq(out2["invalid"])]
        m.close()
        return m.raw

    def _serial_order(self, m, st):
        """Two threads (``m`` a :class:`hdl.cslow.CSlowModule`): the flag "this cycle's thread
        holds the older sample in flight", from a register of its own (outside the rings) that
        names the thread of the oldest sample.  A thread's result leaves only with it set; a
        thread takes a new sample whenever it is idle (the new one is the younger)."""
        raw = m.raw
        thread = Signal(name="thread")                    # whose cycle it is (t mod 2)
        oldest = Signal(name="oldest_thread")
        raw.d.sync += thread.eq(~thread)
        mine = Signal(name="thread_is_oldest")
        raw.d.comb += mine.eq(oldest == thread)
        other_busy = ~m.early(st["IDLE"])                 # the other thread's state, this cycle
        leaves = st["HOLD"] & self.o.ready & mine
        enters = self.i.valid & self.i.ready
        with raw.If(leaves):
            # the other thread's sample (if any) is now the oldest, else this thread's new one
            raw.d.sync += oldest.eq(Mux(other_busy, ~thread, thread))
        with raw.Elif(enters & ~other_busy):
            raw.d.sync += oldest.eq(thread)
        return mine

    def _serial_fold(self, m, em, raw, dec, platform=None):
        """The fold of :meth:`_Emit.fold` / :meth:`_Emit.fold2` (the same values, see the model)
        re-timed for the serial PE: every cycle is a register -> [LUT] -> carry chain ->
        [LUT] -> register path at most.

        FOLD1 registers, from the input registers, each comparison of z with a constant, ``z +- pi``,
        whether x, y are negated and the operands of the vectoring checks; FOLD2 loads x, y (the
        input or its negation: one add/sub chain each, its direction a FOLD1 register) and z (a
        select of FOLD1 registers) and registers the parts of ``invalid`` (and the hyperbolic
        ratio differences); a third register stage holds the sign and zero tests of those differences;
        DRAIN loads ``invalid``, which only the output stage reads (every stage follows the input
        registers, which hold the sample until the result is offered).

        Returns ``(stage1, stage2, loads, inv)``: sync assignments of FOLD1 and FOLD2, the values
        FOLD2 loads into x, y, z, and the ``invalid`` value DRAIN loads.
        """
        cfg, s = self.config, self.config.schedule
        g, gz, xw, zw = s.guard, s.zguard, s.xw, s.zw
        x, y, z = raw["x"], raw["y"], raw["z"]
        X, Y, Z = _guarded(x, g), _guarded(y, g), _guarded(z, gz)
        vec, circ, lin, hyp = dec.vec, dec.is_f["circular"], dec.is_f["linear"], dec.is_f["hyperbolic"]
        stage1, stage2 = [], []

        def reg1(name, shape, value):
            r = Signal(shape, name=f"fold_{name}")
            stage1.append(r.eq(value))
            return r

        def reg2(name, shape, value):
            r = Signal(shape, name=f"fold2_{name}")
            stage2.append(r.eq(value))
            return r

        def reg3(name, shape, value):
            # a register of the next stage; like every fold register it follows its sources in
            # every cycle, so it joins the same (unconditional) assignment list
            r = Signal(shape, name=f"fold3_{name}")
            stage2.append(r.eq(value))
            return r

        zc = signed(zw)
        loads = {"x": X, "y": Y, "z": Z}
        rot_circ = "rotation" in cfg.modes and "circular" in cfg.functions
        vec_flip = "vectoring" in cfg.modes and bool(set(cfg.functions) - {"linear"})
        out_r = None
        if rot_circ:
            # |z| > pi/2 as one chain: (z ^ s) + s - (pi/2 + 1) >= 0 for s = sign(z) (bit-exactly
            # "z > pi/2 or z < -pi/2": -z > pi/2 <=> ~z >= pi/2); which of the two is the sign
            # (two threads: the chain a cycle early, ending in a register, as the other fold
            # chains followed by logic)
            mag_test = m.retimed(
                lambda z: add_sub(m, platform, Const(-(s.half_pi_q + 1), signed(zw + 1)),
                                  _guarded(z, gz), sub=z[-1], width=zw + 1,
                                  name="fold_abs_z_test"),
                z, name="fold_abs_z_test_q")
            abs_gt = ~mag_test[-1]
            out_r = reg1("abs_gt_half_pi", 1, abs_gt)
        negv = vec & x[-1] & ~lin
        if rot_circ or vec_flip:
            # (x, y) or (-x, -y) = (v ^ f) + f: one add/sub chain each, the flip flag f its
            # direction (inside the carry cells on ECP5).  With the rotation's comparisons the
            # chains run in FOLD2 from flag registers (the flag of a circular rotation is the
            # |z| > pi/2 chain's: no LUT between it and its register), x's from f, y's from a
            # register holding ~f -- a different net, so that Yosys keeps two flip-flops (in the
            # IK pipeline the one flag fanned out to both chains over 4.3 ns of routing).
            # Without them (vectoring only) the chains run in FOLD1 and FOLD2 loads registers
            # (the x and y selects of a normalising PE have three more inputs).
            if rot_circ:
                flip_now = (~vec & circ & abs_gt) | negv
                f_x = reg1("flip", 1, flip_now)
                f_y_n = reg1("flip_n", 1, ~flip_now)
                # (two threads: the chains a cycle early, ending in a register -- chain, then
                # the register ring's select, was the two-thread PE's longest path)
                for key, v, f, inv in (("x", x, f_x, False), ("y", y, f_y_n, True)):
                    loads[key] = m.retimed(
                        lambda v, f, key=key, inv=inv: add_sub(
                            m, platform, Const(0, signed(xw)), _guarded(v, g),
                            sub=f, sub_inv=inv, width=xw, name=f"fold_{key}_load"),
                        v, f, name=f"fold_{key}_load_q")
            else:
                for key, v in (("x", X), ("y", Y)):
                    neg_v = add_sub(m, platform, Const(0, signed(xw)), v, sub=negv, width=xw,
                                    name=f"fold_{key}_neg")
                    loads[key] = reg1(f"{key}_load", signed(xw), neg_v)
        if "circular" in cfg.functions:
            # z + zadd: zadd = -pi (big), +pi (small, circular vectoring with x < 0 <= y), -pi
            # (circular vectoring with x, y < 0), else 0
            zp = reg1("z_plus_pi", zc, Z + s.pi_q)
            zm = reg1("z_minus_pi", zc, Z - s.pi_q)
            # big: |z| > pi/2 and z > 0 (rotation; small: z < 0); the select from the fold's
            # registers and the input registers (the raw x, y, z)
            regs = [z, x, y, zp, zm] + ([out_r] if rot_circ else []) + \
                [r for r in (dec.f, dec.m) if r is not None]

            def z_load(z, x, y, zp, zm, *rest):
                rest = list(rest)
                o_r = rest.pop(0) if rot_circ else None
                d = _Decode(cfg, rest.pop(0) if dec.f is not None else None,
                            rest.pop(0) if dec.m is not None else None)
                vec, circ, lin = d.vec, d.is_f["circular"], d.is_f["linear"]
                big = ~vec & circ & o_r & ~z[-1] if rot_circ else Const(0, 1)
                small = ~vec & circ & o_r & z[-1] if rot_circ else Const(0, 1)
                negv = vec & x[-1] & ~lin
                plus = small | (negv & circ & ~y[-1])
                minus = negv & circ
                return Mux(big, zm, Mux(plus, zp, Mux(minus, zm, _guarded(z, gz))))
            if cfg.threads == 1:
                loads["z"] = z_load(*regs)
            else:
                # two threads: the select a cycle early, ending in a register (the input sign
                # tests -> the select -> z's load and ring select ran 6-7 ns in the shared IK)
                loads["z"] = m.retimed(z_load, *regs, name="fold_z_load_q", shape=zc)
        inv = dec.code3
        inv2 = Const(0, 1)
        if "rotation" in cfg.modes:
            # |z after the fold| > zlim  <=>  |z| > zlim + pi (circular; zlim > pi/2), |z| > zlim
            rl = Const(0, 1)
            for fn in cfg.functions:
                lim = s.zlim[fn] + (s.pi_q if fn == "circular" else 0)
                over = [m.retimed(lambda z, test=test: test(_guarded(z, gz)), z,
                                  name=f"fold_zlim_{fn}_{k}_q")
                        for k, test in enumerate((lambda v: v > lim, lambda v: v < -lim))]
                out = reg1(f"zlim_{fn}", 1, over[0] | over[1])
                rl = rl | (dec.is_f[fn] & out)
            inv = inv | (~vec & rl)
        if "vectoring" in cfg.modes:
            x0 = reg1("x_zero", 1, x == 0)
            if "circular" in cfg.functions:
                y0 = reg1("y_zero", 1, y == 0)
                inv = inv | (vec & circ & x0 & y0)

            def ratio_ok(e1, e2, name):
                """sign cases of e1 = p - q, e2 = p + q (p has the sign of x): |q| <= |p|.  The
                sign and zero tests of e1, e2 are registered once more (stage 3: the wide zero
                tests and the select were the hyperbolic PE's longest path): ``invalid`` is
                loaded in DRAIN, when every stage holds the sample."""
                le = [reg3(f"{name}_le{k}", 1, e <= 0) for k, e in enumerate((e1, e2))]
                ge = [reg3(f"{name}_ge{k}", 1, e >= 0) for k, e in enumerate((e1, e2))]
                return Mux(X[-1], le[0] & le[1], ge[0] & ge[1])

            if "linear" in cfg.functions:
                # 2|x| >= |y|
                d1 = reg1("lin_d1", signed(xw + 2), 2 * X - Y)
                d2 = reg1("lin_d2", signed(xw + 2), 2 * X + Y)
                inv2 = inv2 | (vec & lin & (x0 | ~ratio_ok(d1, d2, "lin")))
            if "hyperbolic" in cfg.functions:
                a, b = s.hyp_ratio          # a = 2^p (+-) 2^q, b likewise: one adder each
                ax = reg1("ax", signed(xw + a.bit_length() + 1), _times_const(X, a))
                by = reg1("by", signed(xw + b.bit_length() + 1), _times_const(Y, b))
                wd = max(len(ax), len(by)) + 1
                e1 = reg2("hyp_e1", signed(wd), ax - by)
                e2 = reg2("hyp_e2", signed(wd), ax + by)
                inv = inv | (vec & hyp & x0)
                inv2 = inv2 | (vec & hyp & ~ratio_ok(e1, e2, "hyp"))
        parts = {"X": loads["x"], "Y": loads["y"]}
        # (the terms from FOLD2 registers join in DRAIN)
        return stage1, stage2, loads, reg2("inv", 1, inv) | inv2, parts

    @staticmethod
    def _max_shift(s):
        best = 1
        for op in s.ops:
            if op.kind in ("rot", "scale"):
                best = max(best, op.shift)
            elif op.kind == "corr":
                continue
            else:
                best = max(best, max(k for k, _ in op.term.values()))
        return min(best, s.xw)

    @staticmethod
    def _corr_preshift(corr, xw):
        """Constant right shift k of the correction products so that they fit the x/y width:
        ``T(p, s) == T(p >> k, s - k)`` for ``k < s`` (same bits above s, same rounding bit)."""
        k = max(0, corr.zbits + xw - corr.t - xw)
        if k >= corr.shift:
            raise ValueError(f"internal: correction product of {corr.zbits + xw - corr.t} bits "
                             f"does not fit the {xw}-bit serial datapath")
        return k

    _SRC = {None: 0, "x": 0, "y": 1, "xs": 2, "ys": 3, "px": 2, "py": 3}
    _DST = {None: 0, "x": 1, "y": 2}

    def _slot_row(self, slot, fname):
        """ROM row of one serial slot (:class:`hdl.cordic_schedule.SerialSlot`) for one function;
        ``en = 0``: the term is zero (the op is inactive for that function, or a no-op slot)."""
        s = self.config.schedule
        row = {"src": 0, "dst": 0, "sh": 0, "en": 0, "dir": 0, "inv": 0, "neg": 0, "negt": 0,
               "rotonly": 0, "first": 0, "copy": 0, "zero": 0, "mload": 0, "unnorm": 0,
               "zupd": 0, "zupdv": 0, "aidx": 0}
        if slot is None or slot.op < 0 and not slot.out:
            return row
        if slot.out:                # v = 0 + T(v, guard), x: T(x, guard + s) when normalising
            row.update(src=self._SRC[slot.src], dst=self._DST[slot.dst], first=int(slot.first),
                       zero=1, en=1, sh=s.guard)
            if slot.src == "x" and s.normalise:
                row["unnorm"] = 1
            return row
        op = s.ops[slot.op]
        row.update(src=self._SRC[slot.src], dst=self._DST[slot.dst], first=int(slot.first),
                   copy=int(slot.copy), zero=int(slot.zero), mload=int(slot.mload),
                   zupd=int(slot.zupd), zupdv=int(slot.zupd_vec))
        if slot.zupd or slot.zupd_vec:
            row["aidx"] = sum(o.kind == "rot" for o in s.ops[:slot.op])
        if op.kind == "rot":
            # a negative-index iteration's term has a constant shift of its own (sreg unshifted)
            row["sh"] = 0 if op.negative else min(op.shift, s.xw)
            row["negt"] = int(op.negative)
            if fname in op.angle:
                if slot.dst == "x":     # x -= m sigma T(y): m = 0 (linear) writes nothing
                    row.update(en=int(fname != "linear"), dir=1, inv=int(fname != "circular"))
                else:                   # y += sigma T(x)
                    row.update(en=1, dir=1, inv=1)
        elif op.kind == "corr" and op.part == "add":
            # the (pre-shifted) product goes through the shifter
            row.update(rotonly=1, sh=op.shift - self._corr_preshift(op, s.xw))
            if slot.dst == "x":         # x -= m T(zc y)
                row.update(en=int(fname != "linear"), neg=int(fname == "circular"))
            else:                       # y += T(zc x)
                row.update(en=1)
        elif op.kind == "scale":
            row["sh"] = min(op.shift, s.xw)
            gm = op.gamma.get(fname, 0)
            row.update(en=int(gm != 0), neg=int(gm < 0))
        elif op.kind == "csd":
            k, sg = op.term.get(fname, (0, 0))
            row.update(sh=min(k, s.xw), en=int(sg != 0), neg=int(sg < 0))
        if row["dst"] == 0:
            row["en"] = 0
        return row
