"""The datapath of the CORDIC PE: the logic of each schedule op, shared by both architectures.

:class:`DatapathEmitter` builds the combinational logic of the fold, the normalisation, each op
of :class:`robocordic.hdl.cordic_schedule.CordicSchedule` (micro-rotation, normalisation factor, residual
correction, CSD term, output bias) and the output rounding and overflow test, on a dict of named
values (``x``, ``y``, ``z``, ``inv``, ...); the unrolled PE (:mod:`robocordic.hdl.cordic_unrolled`) registers
that dict after every stage, the serial PE (:mod:`robocordic.hdl.cordic_serial`) uses its fold, rounding and
output stages around its own shift-add loop.  :class:`Decode` gives the per-sample function and
mode flags (Python constants when fixed at elaboration, signals when runtime-selected).
"""

from amaranth.hdl import Signal, Const, Cat, Mux, signed

from robocordic.hdl.cordic_schedule import csd_digits
from robocordic.hdl.ecp5 import add_signed_const, add_sub, greater_than, is_ecp5, less_than, negate_if

__all__ = ["DatapathEmitter", "Decode", "direction", "guarded", "shift_term", "times_const", "leading_zeros",
           "nonzero_outputs", "ratio_ok_of"]




def nonzero_outputs(config):
    """The x, y, z outputs that are not constant 0: y is 0 in vectoring, z in rotation."""
    modes = config.modes
    return ["x"] + (["y"] if "rotation" in modes else []) + (["z"] if "vectoring" in modes else [])


def guarded(v, k):
    """Port value ``v`` in the internal format with ``k`` guard bits: ``v << k``, signed."""
    return Cat(Const(0, k), v).as_signed()


def shift_term(v, s, rounding):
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


def times_const(v, c):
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


def leading_zeros(v):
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


def ratio_ok_of(parts, xneg):
    """``|by| <= |ax|`` from :meth:`DatapathEmitter.ratio_parts` (its zero tests one bit each,
    or words of group flags) and the sign of x."""
    s1, z1, s2, z2 = (parts[k] for k in ("s1", "z1", "s2", "z2"))
    z1, z2 = (z.all() if len(z) > 1 else z for z in (z1, z2))     # (groups' flags: all)
    return Mux(xneg, (s1 | z1) & (s2 | z2), ~s1 & ~s2)


class Decode:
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


def direction(cfg, dec, pos, Y, Z):
    """The direction of a micro-rotation as (source bit, inverted) -- ``pos = dsrc ^ dinv`` -- and the
    x term's subtract flag as (bit, inverted): with a fixed mode and function the inversion is folded
    into the CCU2C INIT on ECP5 (no LUT before the chain).  ``pos`` is the runtime-selected direction,
    ``Y``, ``Z`` the stage's y and z."""
    if cfg.mode == "rotation":
        dsrc, dinv = Z[-1], True
    elif cfg.mode == "vectoring" and "linear" not in cfg.functions:
        dsrc, dinv = Y[-1], False
    else:
        dsrc, dinv = pos, False
    circ = dec.is_f["circular"]
    subx = (dsrc, dinv if circ.value else not dinv) if _is_const(circ) else (Mux(circ, pos, ~pos), False)
    return dsrc, dinv, subx


class DatapathEmitter:
    """Builds the combinational logic of each schedule op; shared by both architectures."""

    def __init__(self, m, config, platform=None, unrolled=False):
        self.m = m
        self.cfg = config
        self.platform = platform
        self.s = config.schedule
        # the unrolled PE builds its fold negation through add_sub on every platform (the same
        # structure as on ECP5: the low bits of the stage registers are then unused either way)
        self.unrolled = unrolled
        # the circular vectoring's zero test in groups of this many bits, registered and ANDed
        # a stage later by the builder (``zero_x``, ``zero_y`` state; the digit PE's two
        # threads), None: tested in the fold's own cycle
        self.zero_groups = None

    def addsub(self, a, t, rbit, sub, en, width, name, sub_inv=False, zero_lsbs=0):
        """``a +- (t + rbit)`` (sub, inverted when sub_inv) where ``en`` (None: always), else
        ``a``: one carry chain, CCU2C-mapped with no LUT in front on ECP5
        (:func:`robocordic.hdl.ecp5.add_sub`); ``zero_lsbs``: low bits of t known to be 0 (the chain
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
        return greater_than(self.m, self.platform, v[zero_lsbs:], c >> zero_lsbs, name=name)

    def lt(self, v, c, name, zero_lsbs=0):
        """``v < c`` for a constant c (see :meth:`gt`): the sign of ``v - c``; with zero low
        bits ``v_hi < ceil(c / 2^L)``."""
        if not is_ecp5(self.platform):
            return v < c
        return less_than(self.m, self.platform, v[zero_lsbs:], -((-c) >> zero_lsbs), name=name)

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
        dec = Decode(cfg, f, mcode)
        X, Y, Z = guarded(x, g), guarded(y, g), guarded(z, gz)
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
        :func:`robocordic.hdl.ecp5.negate_if` straight from the registered compares (the OR is inside the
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
                if self.zero_groups is None:
                    inv = inv | (vec & circ & (x == 0) & (y == 0))
                else:
                    n = self.zero_groups
                    for key, v in (("zero_x", x), ("zero_y", y)):
                        st[key] = self.sig(-(-len(v) // n), f"{prefix}_{key}",
                                           Cat(v[i:i + n] == 0 for i in range(0, len(v), n)))
            if "linear" in cfg.functions:
                # 2|x| >= |y|: the ratio test of 2x against y (as the hyperbolic one)
                ok = self._ratio_ok(X * 2, Y, X[-1], f"{prefix}_lin")
                inv = inv | (vec & lin & ((x == 0) | ~ok))
            if "hyperbolic" in cfg.functions:
                a, b = s.hyp_ratio          # a = 2^p (+-) 2^q, b likewise: one adder each
                st["ax"] = self.sig(signed(xw + a.bit_length() + 1), f"{prefix}_ax", times_const(X, a))
                st["by"] = self.sig(signed(xw + b.bit_length() + 1), f"{prefix}_by", times_const(Y, b))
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
        every i iff a_i ^ b_i equals a_{i-1} | b_{i-1}; exact here, the width holds e2): a compare
        ``e <= 0`` on the chain's sum would be a second chain after the first, the longest path
        of the unrolled IK pipeline."""
        return ratio_ok_of(self.ratio_parts(ax, by, prefix), xneg)

    def ratio_parts(self, ax, by, prefix, groups=None):
        """The sign and zero tests of :meth:`_ratio_ok` before their combination
        (:func:`ratio_ok_of`): ``{"s1", "z1", "s2", "z2"}``, the signs of e1, e2 and ``e1 == 0``,
        ``e2 == 0``; ``groups``: each zero test as a word of flags, one per that many bits
        (the test: all of them)."""
        wd = max(len(ax), len(by)) + 1
        a = self.sig(signed(wd), f"{prefix}_ra", ax)
        b = self.sig(signed(wd), f"{prefix}_rb", by)
        e1 = self.sig(signed(wd), f"{prefix}_e1", a - b)
        e2 = self.sig(signed(wd), f"{prefix}_e2", a + b)
        au, bu = a.as_unsigned(), b.as_unsigned()
        left, right = au ^ bu, Cat(Const(0, 1), (au | bu)[:wd - 1])
        if groups is None:
            return {"s1": e1[-1], "z1": au == bu, "s2": e2[-1], "z2": left == right}
        return {"s1": e1[-1], "s2": e2[-1],
                "z1": Cat(au[i:i + groups] == bu[i:i + groups] for i in range(0, wd, groups)),
                "z2": Cat(left[i:i + groups] == right[i:i + groups] for i in range(0, wd, groups))}

    def decode(self, st):
        return Decode(self.cfg, st.get("f"), st.get("m"))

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
        lz_rest, rest_zero = leading_zeros(o[:w - 1])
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
        be 0 after it (:attr:`robocordic.hdl.cordic_schedule.CordicSchedule.zero_lsbs`), skipped by its
        carry chains."""
        dec = self.decode(st)
        out = dict(st)
        if op.kind == "rot":
            self._rot(op, st, out, dec, prefix, zeros)
        elif op.kind == "corr" and op.part == "mul":
            self._corr_mul(op, st, out, prefix)
        elif op.kind == "corr":
            self._corr_add(op, st, out, dec, prefix)
        elif op.kind == "bias":
            for key in ("x", "y"):
                b = dec.select(op.value, signed(self.s.xw))
                out[key] = self.addsub(st[key], b, 0, 0, None, self.s.xw, f"{prefix}_{key}")
        elif op.kind == "scale":
            self._scale(op, st, out, dec, prefix, zeros)
        else:
            self._csd(op, st, out, dec, prefix)
        return out

    def _rot(self, op, st, out, dec, prefix, zeros):
        """One micro-rotation: x -= m sigma T(y), y += sigma T(x), z -= sigma angle."""
        cfg, rnd, xw = self.cfg, self.cfg.rounding, self.s.xw
        X, Y, Z = st["x"], st["y"], st["z"]
        active = dec.any_of(op.angle)
        pos = Mux(dec.vec, Y[-1] ^ (dec.is_f["linear"] & X[-1]), ~Z[-1])
        ty, ry = shift_term(Y, op.shift, rnd)
        tx, rx = shift_term(X, op.shift, rnd)
        if op.negative:          # Hu's negative-index iteration: v - T(v, s), exact
            ty = self.addsub(Y, ty, ry, 1, None, xw, f"{prefix}_ny")
            tx = self.addsub(X, tx, rx, 1, None, xw, f"{prefix}_nx")
            ry = rx = Const(0, 1)
        xen = _and(dec.any_of([f for f in op.angle if f != "linear"]), active)
        dsrc, dinv, subx = direction(cfg, dec, pos, Y, Z)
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

    def _corr_mul(self, op, st, out, prefix):
        """The residual correction's products z_n y, z_n x (truncated operands)."""
        xw = self.s.xw
        zc = st["z"][:op.zbits].as_signed()
        for key, SRC in (("x", st["y"]), ("y", st["x"])):
            out["p" + key] = self.sig(signed(op.zbits + xw - op.t), f"{prefix}_p{key}",
                                      zc * SRC[op.t:].as_signed())

    def _corr_add(self, op, st, out, dec, prefix):
        """The residual correction's adds: x -= m T(z_n y), y += T(z_n x) (rotation only)."""
        xw = self.s.xw
        rot = _not(dec.vec)
        xen = _and(rot, _not(dec.is_f["linear"]))
        for key, V, en, sub in (("x", st["x"], xen, dec.is_f["circular"]),
                                ("y", st["y"], rot, Const(0, 1))):
            t, r = shift_term(out.pop("p" + key), op.shift, self.cfg.rounding)
            tt = self.sig(signed(xw), f"{prefix}_t{key}", t)
            out[key] = self.addsub(V, tt, r, sub, en, xw, f"{prefix}_{key}")

    def _scale(self, op, st, out, dec, prefix, zeros):
        """One normalisation factor: v += gamma T(v, shift) for x and y."""
        en = dec.any_of([f for f, gm in op.gamma.items() if gm])
        sub = dec.any_of([f for f, gm in op.gamma.items() if gm < 0])
        for key, zk in (("x", zeros[0]), ("y", zeros[1])):
            V = st[key]
            t, r = shift_term(V, op.shift, self.cfg.rounding)
            out[key] = self.addsub(V, t, r, sub, en, self.s.xw, f"{prefix}_{key}", zero_lsbs=zk)

    def _csd(self, op, st, out, dec, prefix):
        """One term of the CSD constant multiply: acc +- T(source, k), the source copied by the
        first term (the term's shift differs per function: a select of the shifted sources)."""
        rnd = self.cfg.rounding
        if op.first:
            out["xs"], out["ys"] = st["x"], st["y"]
        XS, YS = out["xs"], out["ys"]
        en = dec.any_of([f for f, (k, sg) in op.term.items() if sg])
        sub = dec.any_of([f for f, (k, sg) in op.term.items() if sg < 0])
        for key, V, SRC in (("x", st["x"], XS), ("y", st["y"], YS)):
            t, r = None, None
            for f, (k, sg) in op.term.items():
                tf, rf = shift_term(SRC, k, rnd)
                if t is None:
                    t, r = tf, rf
                else:
                    t, r = Mux(dec.is_f[f], tf, t), Mux(dec.is_f[f], rf, r)
            base = Const(0, signed(self.s.xw)) if op.first else V
            out[key] = self.addsub(base, t, r, sub, en, self.s.xw, f"{prefix}_{key}")
        if op.last:
            del out["xs"], out["ys"]

    # output: undo normalisation (stage 1, vectoring), round + overflow (stage 2) ----------------
    def output(self, st, prefix):
        out = {k: v for k, v in st.items() if k not in ("s",)}
        dec = self.decode(st)
        out["x"] = self.sig(signed(self.s.xw), f"{prefix}_xsel", Mux(dec.vec, st["x"] >> st["s"], st["x"]))
        return out

    def output2(self, st, prefix):
        """Round x, y, z to the port's fraction bits (one carry chain each; the overflow test is
        the next stage's, on the rounded values).  Keys of :func:`nonzero_outputs` that ``st``
        lacks are left out (the serial PE rounds its registers one at a time)."""
        s, rnd = self.s, self.cfg.rounding
        out = {k: v for k, v in st.items() if k not in ("x", "y", "z")}
        for key in nonzero_outputs(self.cfg):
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
