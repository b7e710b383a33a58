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

Flow control: unrolled -- the whole pipeline advances when ``o.ready | ~o.valid`` (global stall;
``i.ready`` is that signal, a combinational path from ``o.ready``); one sample per cycle, latency
``config.latency`` cycles.  Serial -- a new sample is accepted when the datapath is idle or its
result is being taken; ``config.latency == config.period`` cycles per sample.
"""

from amaranth.hdl import Module, Signal, Const, Cat, Mux, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from hdl.cordic_config import FUNCTION_CODE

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


def _addsub(a, t, rbit, sub):
    """``a + t + rbit`` (sub = 0) or ``a - t - rbit`` (sub = 1) as ONE carry chain:
    ``a + (t ^ sub...sub) + (rbit ^ sub)``."""
    w = len(t)
    return a + (t.as_unsigned() ^ sub.replicate(w)) + (rbit ^ sub)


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


def _var_term(v, sh, rounding):
    """(v >> sh, rounding bit) for a variable shift: one barrel shifter on 2v."""
    w2 = Cat(Const(0, 1), v).as_signed() >> sh
    rbit = w2[0] if rounding == "nearest" else Const(0, 1)
    return w2[1:].as_signed(), rbit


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


def _mask(v, en):
    """v where en else 0 (bitwise AND with en replicated)."""
    return (v.as_unsigned() & en.replicate(len(v))).as_signed()


class _Decode:
    """Per-sample function/mode decode: Python constants when fixed, signals when runtime."""

    def __init__(self, config, f, m):
        one, zero = Const(1, 1), Const(0, 1)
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
            out = out | self.is_f[fn]
        return out

    def select(self, per_function, shape, default=0):
        """Constant per function -> value for the sample's function."""
        out = Const(default, shape)
        for fn, val in per_function.items():
            out = Mux(self.is_f[fn], Const(val, shape), out)
        return out


class _Emit:
    """Builds the combinational logic of each schedule op; shared by both architectures."""

    def __init__(self, m, config):
        self.m = m
        self.cfg = config
        self.s = config.schedule
        self.n = 0

    def sig(self, shape, name, value):
        sg = Signal(shape, name=name)
        self.m.d.comb += sg.eq(value)
        return sg

    # fold: range reduction + domain checks, as two stages of one carry chain each -----------------
    def fold(self, x, y, z, f, mcode, prefix):
        """Stage 1: every comparison on the raw inputs (in parallel), and a*x for the hyperbolic
        vectoring check.  Equivalent, exactly, to checking the folded values (see the model)."""
        s, cfg = self.s, self.cfg
        g, gz, xw, zw = s.guard, s.zguard, s.xw, s.zw
        dec = _Decode(cfg, f, mcode)
        X = Cat(Const(0, g), x).as_signed()
        Y = Cat(Const(0, g), y).as_signed()
        Z = Cat(Const(0, gz), z).as_signed()
        vec, circ, lin, hyp = dec.vec, dec.is_f["circular"], dec.is_f["linear"], dec.is_f["hyperbolic"]
        st = {"x": X, "y": Y, "z": Z}
        big = ~vec & circ & (Z > s.half_pi_q)
        small = ~vec & circ & (Z < -s.half_pi_q)
        negv = vec & x[-1] & ~lin
        st["flip"] = self.sig(1, f"{prefix}_flip", big | small | negv)
        zc = signed(zw)
        zadd = Mux(big, Const(-s.pi_q, zc),
                   Mux(small | (negv & circ & ~y[-1]), Const(s.pi_q, zc),
                       Mux(negv & circ, Const(-s.pi_q, zc), Const(0, zc))))
        st["zadd"] = self.sig(zc, f"{prefix}_zadd", zadd)
        inv = dec.code3
        if "rotation" in cfg.modes:
            # |z after the fold| > zlim  <=>  |z| > zlim + pi (circular; zlim > pi/2), |z| > zlim
            rl = 0
            for fn in cfg.functions:
                lim = s.zlim[fn] + (s.pi_q if fn == "circular" else 0)
                rl = rl | (dec.is_f[fn] & ((Z > lim) | (Z < -lim)))
            inv = inv | (~vec & rl)
        if "vectoring" in cfg.modes:
            if "circular" in cfg.functions:
                inv = inv | (vec & circ & (x == 0) & (y == 0))
            if "linear" in cfg.functions:
                # 2|x| >= |y|: sign cases of 2x - y and 2x + y
                d1, d2 = 2 * X - Y, 2 * X + Y
                ok = Mux(X[-1], (d1 <= 0) & (d2 <= 0), (d1 >= 0) & (d2 >= 0))
                inv = inv | (vec & lin & ((x == 0) | ~ok))
            if "hyperbolic" in cfg.functions:
                a, b = s.hyp_ratio          # a = 2^p (+-) 2^q, b likewise: one adder each
                st["ax"] = self.sig(signed(xw + a.bit_length() + 1), f"{prefix}_ax", a * X)
                st["by"] = self.sig(signed(xw + b.bit_length() + 1), f"{prefix}_by", b * Y)
                inv = inv | (vec & hyp & (x == 0))
        st["inv"] = self.sig(1, f"{prefix}_inv", inv)
        if cfg.function == "runtime":
            st["f"] = f
        if cfg.mode == "runtime":
            st["m"] = mcode
        return st

    def fold2(self, st, prefix):
        """Stage 2: negation of x, y and z +- pi (in parallel); hyperbolic ratio check."""
        s, cfg = self.s, self.cfg
        dec = self.decode(st)
        X, Y, Z, flip = st["x"], st["y"], st["z"], st["flip"]
        out = {k: v for k, v in st.items() if k not in ("flip", "zadd", "ax", "by")}
        out["x"] = self.sig(signed(s.xw), f"{prefix}_x", Mux(flip, -X, X))
        out["y"] = self.sig(signed(s.xw), f"{prefix}_y", Mux(flip, -Y, Y))
        out["z"] = self.sig(signed(s.zw), f"{prefix}_z", Z + st["zadd"])
        if "ax" in st:
            e1, e2 = st["ax"] - st["by"], st["ax"] + st["by"]
            ok = Mux(X[-1], (e1 <= 0) & (e2 <= 0), (e1 >= 0) & (e2 >= 0))
            out["inv"] = self.sig(1, f"{prefix}_inv", st["inv"] | (dec.vec & dec.is_f["hyperbolic"] & ~ok))
        return out

    def fold_all(self, x, y, z, f, mcode, prefix):
        """Both fold stages combinationally (serial PE)."""
        return self.fold2(self.fold(x, y, z, f, mcode, prefix), prefix + "2")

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
        lz, zero = _lzc(o)                 # log-depth leading-zero count
        sbits = max(1, (w - 2).bit_length())
        cnt = Mux(zero, w - 2, Mux(lz == 0, 0, lz - 1))
        out = dict(st)
        out["s"] = self.sig(sbits, f"{prefix}_s", Mux(dec.vec, cnt, 0))
        return out

    def normalise2(self, st, prefix):
        s = self.s
        out = dict(st)
        out["x"] = self.sig(signed(s.xw), f"{prefix}_x", st["x"] << st["s"])
        out["y"] = self.sig(signed(s.xw), f"{prefix}_y", st["y"] << st["s"])
        return out

    def normalise_all(self, st, prefix):
        return self.normalise2(self.normalise(st, prefix), prefix + "2")

    # one op with constant parameters (unrolled) ------------------------------------------------
    def op(self, op, st, prefix):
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
                ty = self.sig(signed(xw), f"{prefix}_ny", Y - _addsub(Const(0, signed(xw)), ty, ry, Const(0, 1)))
                tx = self.sig(signed(xw), f"{prefix}_nx", X - _addsub(Const(0, signed(xw)), tx, rx, Const(0, 1)))
                ry = rx = Const(0, 1)
            xen = dec.any_of([f for f in op.angle if f != "linear"]) & active
            subx = Mux(dec.is_f["circular"], pos, ~pos)
            out["x"] = self.sig(signed(xw), f"{prefix}_x",
                                _addsub(X, _mask(ty, xen), ry & xen, subx))
            out["y"] = self.sig(signed(xw), f"{prefix}_y",
                                _addsub(Y, _mask(tx, active), rx & active, ~pos))
            ang = dec.select(op.angle, signed(op.z_width + 1))
            out["z"] = self.sig(signed(op.z_width), f"{prefix}_z", _addsub(Z, ang, Const(0, 1), pos))
        elif op.kind == "corr" and op.part == "mul":
            zc = Z[:op.zbits].as_signed()
            for key, SRC in (("x", Y), ("y", X)):
                out["p" + key] = self.sig(signed(op.zbits + xw - op.t), f"{prefix}_p{key}",
                                          zc * SRC[op.t:].as_signed())
        elif op.kind == "corr":
            rot = ~dec.vec
            xen = rot & ~dec.is_f["linear"]
            for key, V, en, sub in (("x", X, xen, dec.is_f["circular"]), ("y", Y, rot, Const(0, 1))):
                t, r = _term(out.pop("p" + key), op.shift, rnd)
                tt = self.sig(signed(xw), f"{prefix}_t{key}", t)
                out[key] = self.sig(signed(xw), f"{prefix}_{key}", _addsub(V, _mask(tt, en), r & en, sub))
        elif op.kind == "scale":
            en = dec.any_of([f for f, gm in op.gamma.items() if gm])
            sub = dec.any_of([f for f, gm in op.gamma.items() if gm < 0])
            for key, V in (("x", X), ("y", Y)):
                t, r = _term(V, op.shift, rnd)
                out[key] = self.sig(signed(xw), f"{prefix}_{key}", _addsub(V, _mask(t, en), r & en, sub))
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
                out[key] = self.sig(signed(xw), f"{prefix}_{key}", _addsub(base, _mask(t, en), r & en, sub))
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
        the next stage's, on the rounded values)."""
        s, rnd = self.s, self.cfg.rounding
        out = {k: v for k, v in st.items() if k not in ("x", "y", "z")}
        for key, k in (("x", s.guard), ("y", s.guard), ("z", s.zguard)):
            if key == "y" and "rotation" not in self.cfg.modes:
                continue
            if key == "z" and "vectoring" not in self.cfg.modes:
                continue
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

    def output_all(self, st, prefix):
        if "vectoring" in self.cfg.modes:
            st = self.output(st, prefix)
        return self.output3(self.output2(st, prefix + "2"), prefix + "3")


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
        unrolled; else 0): a sample holds its credit from its input handshake to its output
        handshake, ``latency + 1`` cycles at full rate, so that many keep one sample per cycle
        flowing while the consumer takes every result."""
        cfg = self.config
        if cfg.architecture != "unrolled" or cfg.flow_control != "credit":
            return 0
        return cfg.latency + 1

    @property
    def fifo_depth(self):
        """Entries of the output FIFO: one per credit, plus one because
        :class:`~amaranth.lib.fifo.SyncFIFOBuffered` refuses a write while its memory is full
        even in the cycle it moves an entry to its output register."""
        return self.credits + 1 if self.credits else 0

    @property
    def latency(self):
        return self.config.latency

    @property
    def period(self):
        return self.config.period

    def elaborate(self, platform):
        if self.config.architecture == "unrolled":
            return self._unrolled()
        return self._serial()

    # ---------------------------------------------------------------------------------------------
    def _unrolled(self):
        m = Module()
        cfg, s = self.config, self.config.schedule
        em = _Emit(m, cfg)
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
            credits = self.credits
            fields = self._stored_fields()
            fifo = m.submodules.out_fifo = SyncFIFOBuffered(
                width=sum(len(self.o.payload[k]) for k in fields), depth=self.fifo_depth)
            used = Signal(range(credits + 1), name="credits_used")
            take_in = self.i.valid & self.i.ready
            take_out = self.o.valid & self.o.ready
            m.d.comb += self.i.ready.eq(used != credits)
            m.d.sync += used.eq(used + take_in - take_out)
            m.d.comb += [self.o.valid.eq(fifo.r_rdy), fifo.r_en.eq(self.o.ready)]
            pos = 0
            for k in fields:
                wd = len(self.o.payload[k])
                m.d.comb += self.o.payload[k].eq(fifo.r_data[pos:pos + wd])
                pos += wd
        f = p.function if cfg.function == "runtime" else None
        mc = p.mode if cfg.mode == "runtime" else None
        st = None
        valid_prev = self.i.valid & self.i.ready if fc == "credit" else self.i.valid
        for k, stage in enumerate(s.stages):
            pre = f"st{k}"
            if stage == "fold":
                st = em.fold(p.x, p.y, p.z, f, mc, pre)
            elif stage in ("fold2", "normalise", "normalise2", "output", "output2"):
                st = getattr(em, stage)(st, pre)
            elif stage == "output3":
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
                for idx in stage:
                    st = em.op(s.ops[idx], st, f"{pre}_op{idx}")
            regs = {}
            v = Signal(name=f"{pre}_valid")
            with m.If(en):
                m.d.sync += v.eq(valid_prev)
                for key, val in st.items():
                    r = Signal(val.shape(), name=f"{pre}_r_{key}")
                    m.d.sync += r.eq(val)
                    regs[key] = r
            st, valid_prev = regs, v
        return m

    def _stored_fields(self):
        """Output fields that are not constant for this PE (what the output FIFO must hold): y is
        0 in vectoring and z is 0 in rotation, so a fixed-mode PE stores one of them."""
        modes = self.config.modes
        return ["x"] + (["y"] if "rotation" in modes else []) + \
            (["z"] if "vectoring" in modes else []) + ["invalid"]

    # ---------------------------------------------------------------------------------------------
    def _serial(self):
        m = Module()
        cfg, s = self.config, self.config.schedule
        em = _Emit(m, cfg)
        p = self.i.payload
        rnd = cfg.rounding
        xw, zw = s.xw, s.zw
        nops = len(s.ops)
        runtime_f = cfg.function == "runtime"
        f_in = p.function if runtime_f else None
        m_in = p.mode if cfg.mode == "runtime" else None

        # architectural registers
        R = {"x": Signal(signed(xw), name="x"), "y": Signal(signed(xw), name="y"),
             "z": Signal(signed(zw), name="z"), "inv": Signal(name="inv")}
        if runtime_f:
            R["f"] = Signal(2, name="f")
        if cfg.mode == "runtime":
            R["m"] = Signal(1, name="m")
        if s.normalise:
            R["s"] = Signal(max(1, (cfg.width - 2).bit_length()), name="s")
        has_csd = any(op.kind == "csd" for op in s.ops)
        if has_csd:
            R["xs"] = Signal(signed(xw), name="xs")
            R["ys"] = Signal(signed(xw), name="ys")
        cnt = Signal(range(max(2, nops)), name="step")

        # control/angle ROM: one row per (step, function); packed fields
        shbits = max(1, self._max_shift(s)).bit_length()
        fields = [("kind", 3), ("sh", shbits), ("en", 1), ("xen", 1), ("xcirc", 1), ("neg", 1),
                  ("negt", 1), ("angle", zw)]
        fcodes = list(FUNCTION_CODE.items()) if runtime_f else [(cfg.function, 0)]
        rows = []
        for op in s.ops:
            for fname, _ in (fcodes + ([("hyperbolic", 3)] if runtime_f else [])):
                rows.append(self._rom_row(op, fname))
        total = sum(wd for _, wd in fields)

        def pack(row):
            v, pos = 0, 0
            for name, wd in fields:
                v |= (row[name] & ((1 << wd) - 1)) << pos
                pos += wd
            return v

        depth = len(rows)
        rom = Memory(shape=unsigned(total), depth=depth, init=[pack(r) for r in rows])
        m.submodules.rom = rom
        rp = rom.read_port(domain="comb")
        nf = 4 if runtime_f else 1
        addr = cnt * nf + (R["f"] if runtime_f else 0)
        m.d.comb += rp.addr.eq(addr)
        word = rp.data
        fv, pos = {}, 0
        for name, wd in fields:
            fv[name] = word[pos:pos + wd]
            pos += wd
        angle = fv["angle"].as_signed()

        # the one shift-add datapath
        dec = _Decode(cfg, R.get("f"), R.get("m"))
        kind, sh = fv["kind"], fv["sh"]
        # sigma = +1: z >= 0 (rotation); y < 0, or y >= 0 with x < 0 in linear vectoring
        pos_dir = Mux(dec.vec, R["y"][-1] ^ (dec.is_f["linear"] & R["x"][-1]), ~R["z"][-1])
        is_rot = kind == 0
        is_scale = kind == 1
        is_first = kind == 2
        bx = Mux(is_rot, R["y"], Mux(is_scale | is_first, R["x"], R["xs"] if has_csd else R["x"]))
        by = Mux(is_rot, R["x"], Mux(is_scale | is_first, R["y"], R["ys"] if has_csd else R["y"]))
        ax = Mux(is_first, 0, R["x"])
        ay = Mux(is_first, 0, R["y"])
        tx, rx = _var_term(em.sig(signed(xw), "bx", bx), sh, rnd)
        ty, ry = _var_term(em.sig(signed(xw), "by", by), sh, rnd)
        if any(op.kind == "rot" and op.negative for op in s.ops):
            # negative-index hyperbolic iterations: the term is B - T(B, sh), exact
            negt = fv["negt"]
            nx = em.sig(signed(xw), "neg_tx", bx - (tx + rx))
            ny = em.sig(signed(xw), "neg_ty", by - (ty + ry))
            tx, rx = Mux(negt, nx, tx), rx & ~negt
            ty, ry = Mux(negt, ny, ty), ry & ~negt
        corr = next((op for op in s.ops if op.kind == "corr" and op.part == "add"), None)
        is_corr = kind == 4
        if corr is not None:
            # residual correction: the two small multipliers feed the same adders
            zc = R["z"][:corr.zbits].as_signed()
            for src, name in ((R["y"], "x"), (R["x"], "y")):
                prod = em.sig(signed(corr.zbits + xw - corr.t), f"corr_p{name}",
                              zc * src[corr.t:].as_signed())
                pt, pr = _term(prod, corr.shift, rnd)
                pt = em.sig(signed(xw), f"corr_t{name}", pt)
                if name == "x":
                    tx, rx = Mux(is_corr, pt, tx), Mux(is_corr, pr, rx)
                else:
                    ty, ry = Mux(is_corr, pt, ty), Mux(is_corr, pr, ry)
        rot_ok = ~is_corr | ~dec.vec
        enx = Mux(is_rot | is_corr, fv["xen"], fv["en"]) & rot_ok
        eny = fv["en"] & rot_ok
        subx = Mux(is_rot, Mux(fv["xcirc"], pos_dir, ~pos_dir), Mux(is_corr, fv["xcirc"], fv["neg"]))
        suby = Mux(is_rot, ~pos_dir, Mux(is_corr, 0, fv["neg"]))
        x_next = em.sig(signed(xw), "x_next", _addsub(ax, _mask(tx, enx), rx & enx, subx))
        y_next = em.sig(signed(xw), "y_next", _addsub(ay, _mask(ty, eny), ry & eny, suby))
        z_next = em.sig(signed(zw), "z_next",
                        _addsub(R["z"], _mask(angle, is_rot & fv["en"]), Const(0, 1), pos_dir))

        # fold at the input, normalise and output on the registers
        fold = em.fold_all(p.x, p.y, p.z, f_in, m_in, "fold")
        norm = em.normalise_all(R, "norm") if s.normalise else None
        out = em.output_all(R, "out")

        accept = Signal()
        m.d.comb += self.i.ready.eq(0)
        with m.FSM(name="ctl"):
            def take_input():
                m.d.comb += self.i.ready.eq(1)
                with m.If(self.i.valid):
                    m.d.comb += accept.eq(1)
                    for key, val in fold.items():
                        m.d.sync += R[key].eq(val)
                    if s.normalise:
                        m.d.sync += R["s"].eq(0)
                    m.d.sync += cnt.eq(0)
                    m.next = "NORM" if s.normalise else "RUN"

            with m.State("IDLE"):
                take_input()
            if s.normalise:
                with m.State("NORM"):
                    m.d.sync += [R["x"].eq(norm["x"]), R["y"].eq(norm["y"]), R["s"].eq(norm["s"])]
                    m.next = "RUN"
            with m.State("RUN"):
                m.d.sync += [R["x"].eq(x_next), R["y"].eq(y_next), R["z"].eq(z_next), cnt.eq(cnt + 1)]
                if has_csd:
                    with m.If(is_first):
                        m.d.sync += [R["xs"].eq(R["x"]), R["ys"].eq(R["y"])]
                with m.If(cnt == nops - 1):
                    m.next = "OUT"
            with m.State("OUT"):
                m.d.sync += [self.o.payload.x.eq(out["x"]), self.o.payload.y.eq(out["y"]),
                             self.o.payload.z.eq(out["z"]), self.o.payload.invalid.eq(out["invalid"]),
                             self.o.valid.eq(1)]
                m.next = "HOLD"
            with m.State("HOLD"):
                with m.If(self.o.ready):
                    m.d.sync += self.o.valid.eq(0)
                    m.next = "IDLE"
                    take_input()
        return m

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

    def _rom_row(self, op, fname):
        """ROM row of one op for one function (inactive -> en = 0)."""
        s = self.config.schedule
        row = {"kind": 0, "sh": 0, "en": 0, "xen": 0, "xcirc": 0, "neg": 0, "negt": 0, "angle": 0}
        if op.kind == "rot":
            row["sh"] = min(op.shift, s.xw)
            row["negt"] = int(op.negative)
            if fname in op.angle:
                row.update(en=1, xen=int(fname != "linear"), xcirc=int(fname == "circular"),
                           angle=op.angle[fname])
        elif op.kind == "corr" and op.part == "mul":
            pass                     # a no-op cycle: the products are combinational here
        elif op.kind == "corr":
            row.update(kind=4, en=1, xen=int(fname != "linear"), xcirc=int(fname == "circular"))
        elif op.kind == "scale":
            row.update(kind=1, sh=min(op.shift, s.xw))
            gm = op.gamma.get(fname, 0)
            row.update(en=int(gm != 0), neg=int(gm < 0))
        else:
            k, sg = op.term.get(fname, (0, 0))
            row.update(kind=2 if op.first else 3, sh=min(k, s.xw), en=int(sg != 0), neg=int(sg < 0))
        return row
