"""The word-serial CORDIC PE: one shared barrel shifter and one shared adder for x and y.

Pipeline of the op loop (slot plan: :func:`robocordic.hdl.cordic_schedule.serial_slots`, two slots per op,
one shifted term each).  The control word of each slot comes from a LUT ROM through three
registers (``rom_q``, ``row_next``, ``row``), so that every select is registered a cycle before it
is used.  The slot's source is loaded into the shift operand register ``sreg`` a cycle ahead --
from the adder when the previous slot writes it in that cycle (one LUT5 after the carry chain),
else from x, y, xs, ys -- as 2v (the extra bit becomes the rounding bit), masked by the term
enable and already shifted by the low bit of the shift amount.  The *shift stage* shifts ``sreg``
by the rest (two 4:1 multiplexer levels) and XORs the direction in: the term register ``a_t`` and
its carry-in ``a_r`` hold ``(T & en) ^ sub``.  The *add stage*, one cycle later, adds them to the
base register ``a_base`` (x, y, 0, or the sum being written when the previous slot wrote the same
register), flip-flops straight into the carry chain, and writes the slot's destination; z has its
own adder, fed the same way.  The direction of each op is computed in the cycle before its first
add; where it depends on the sign of the y being written in that cycle (vectoring), every value
that depends on it is computed for both signs and selected after the chain.  Fold (2 cycles),
normalisation (3) and output rounding of z take their own cycles around the loop; the
correction's Booth multipliers run beside it.  The control is one-hot (a flip-flop per state);
every clock enable and load select of the datapath is a flip-flop set a cycle ahead, or one LUT of
flip-flops.

With ``config.threads == 2`` every register goes through :class:`robocordic.hdl.cslow.CSlowModule`: two
samples interleaved cycle by cycle, results in the order the samples came.
:class:`robocordic.hdl.cordic.CordicPE` is the component; its ``elaborate`` calls :func:`build_serial`.
"""

import itertools

from amaranth.hdl import Module, Signal, Const, Cat, Mux, Value, signed, unsigned
from amaranth.lib.memory import Memory

from robocordic.hdl.cordic_datapath import DatapathEmitter, Decode, guarded, leading_zeros, \
    nonzero_outputs, shift_term, times_const
from robocordic.hdl.cordic_functions import FUNCTION_CODE
from robocordic.hdl.cordic_schedule import serial_mul_digits, serial_slots
from robocordic.hdl.cslow import CSlowModule
from robocordic.hdl.ecp5 import add_sub, is_ecp5, mux4, register_copies

__all__ = ["build_serial", "SerialBuilder", "serial_shift", "slot_row", "max_shift",
           "corr_preshift"]


#: Largest number of shifter bits one copy of a registered select drives.  64: one copy (the
#: widest serial datapath is 38 bits), since in the serial IK pipeline separate copies spread the
#: PE's loop more than their shorter select nets gain.
SELECT_FANOUT = 64


def fanout_copies(width):
    """Copies of a registered select that drives ``width`` bits (at most SELECT_FANOUT each)."""
    return max(1, -(-width // SELECT_FANOUT))


def serial_shift(m, v2, sh, rounding, start=0, platform=None, sh_const=None):
    """(T(v, sh), rounding bit) for a variable shift of ``v2 = 2v >> sh[:start]`` (the low
    ``start`` bits of the shift already applied): a barrel shifter as levels of 4:1 multiplexers
    (one LUT4 pair and a PFUMX each on ECP5, instantiated: :func:`robocordic.hdl.ecp5.mux4`; elsewhere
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


def max_shift(s):
    """Largest constant shift amount of the schedule ``s``'s ops (at most the x/y width)."""
    best = 1
    for op in s.ops:
        if op.kind in ("rot", "scale"):
            best = max(best, op.shift)
        elif op.kind == "corr":
            continue
        else:
            best = max(best, max(k for k, _ in op.term.values()))
    return min(best, s.xw)


def corr_preshift(corr, xw):
    """Constant right shift k of the correction products so that they fit the x/y width:
    ``T(p, s) == T(p >> k, s - k)`` for ``k < s`` (same bits above s, same rounding bit)."""
    k = max(0, corr.zbits + xw - corr.t - xw)
    if k >= corr.shift:
        raise ValueError(f"internal: correction product of {corr.zbits + xw - corr.t} bits "
                         f"does not fit the {xw}-bit serial datapath")
    return k


#: ROM codes of a slot's source (shift operand) and destination registers.
SLOT_SRC = {None: 0, "x": 0, "y": 1, "xs": 2, "ys": 3, "px": 2, "py": 3}
SLOT_DST = {None: 0, "x": 1, "y": 2}


def slot_row(s, slot, fname):
    """ROM row of one serial slot (:class:`robocordic.hdl.cordic_schedule.SerialSlot`) of the schedule ``s``
    for one function; ``en = 0``: the term is zero (the op is inactive for that function, or a
    no-op slot)."""
    row = {"src": 0, "dst": 0, "sh": 0, "en": 0, "dir": 0, "inv": 0, "neg": 0, "negt": 0,
           "rotonly": 0, "first": 0, "copy": 0, "zero": 0, "mload": 0, "unnorm": 0,
           "zupd": 0, "zupdv": 0, "aidx": 0}
    if slot is None or slot.op < 0 and not slot.out:
        return row
    if slot.out:                # v = 0 + T(v, guard), x: T(x, guard + s) when normalising
        row.update(src=SLOT_SRC[slot.src], dst=SLOT_DST[slot.dst], first=int(slot.first),
                   zero=1, en=1, sh=s.guard)
        if slot.src == "x" and s.normalise:
            row["unnorm"] = 1
        return row
    op = s.ops[slot.op]
    row.update(src=SLOT_SRC[slot.src], dst=SLOT_DST[slot.dst], first=int(slot.first),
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
        row.update(rotonly=1, sh=op.shift - corr_preshift(op, s.xw))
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


def build_serial(pe, platform=None):
    """The module of the serial PE ``pe`` (a :class:`robocordic.hdl.cordic.CordicPE`; its ``sub_in_adder``
    and ``cell_instances`` choose the structure, see there)."""
    return SerialBuilder(pe, platform).build()


class SerialBuilder:
    """Builds the word-serial PE of ``pe`` in named stages (see the module docstring); the stages
    run in the order of :meth:`build`, which is also the order of the emitted statements."""

    def __init__(self, pe, platform=None):
        cfg = self.cfg = pe.config
        s = self.s = cfg.schedule
        self.pe = pe
        self.platform = platform
        self.threads = cfg.threads
        if self.threads > 1 and pe.cell_instances:
            raise ValueError("CordicPE cell_instances needs threads=1 (cell instances "
                             "cannot be C-slowed)")
        # every register of the PE through the C-slow wrapper (threads = 1: plain registers)
        self.m = CSlowModule(Module(), self.threads)
        self.em = DatapathEmitter(self.m, cfg)
        self.p = pe.i.payload
        self.rnd = cfg.rounding
        self.cells = platform if pe.cell_instances else None    # see CordicPE cell_instances
        self.w, self.xw, self.zw = cfg.width, s.xw, s.zw
        self.runtime_f = cfg.function == "runtime"
        self.slots = serial_slots(s.ops, s.functions, s.normalise, "rotation" in cfg.modes)
        self.nslots = len(self.slots)
        # linear-only PEs: one slot per micro-rotation (x never changes)
        self.one_slot_rot = any(sl.zupd and (i + 1 == self.nslots or self.slots[i + 1].op != sl.op)
                                for i, sl in enumerate(self.slots))

    def build(self):
        self._registers()
        self._control_rom()
        self._row_pipeline()
        self._angle_rom()
        self._add_stage_registers()
        self._adders()
        self._write_back()
        self._correction()
        self._csd_copy()
        self._shift_operand()
        self._adder_base()
        self._shift_stage()
        self._direction()
        self._fold()
        self._normaliser()
        self._output_rounding()
        self._fsm()
        self._input_registers()
        self._slot_counter()
        self._sequence_loads()
        self._load_selects()
        self._output_register()
        self.m.close()
        return self.m.raw

    # ---- registers and the control ROM ----------------------------------------------------------
    def _registers(self):
        """The architectural registers: x, y, z, inv, the decoded function / mode, the
        normalisation shift, and the compensation's sources / correction products."""
        cfg, s, xw, zw, w = self.cfg, self.s, self.xw, self.zw, self.w
        R = self.R = {"x": Signal(signed(xw), name="x"), "y": Signal(signed(xw), name="y"),
                      "z": Signal(signed(zw), name="z"), "inv": Signal(name="inv")}
        if self.runtime_f:
            R["f"] = Signal(2, name="f")
        if cfg.mode == "runtime":
            R["m"] = Signal(1, name="m")
        if s.normalise:
            R["s"] = Signal(max(1, (w - 2).bit_length()), name="s")
        self.has_csd = any(op.kind == "csd" for op in s.ops)
        has_corr = any(op.kind == "corr" for op in s.ops)
        if self.has_csd or has_corr:
            # the compensation's sources (a copy of x, y) and the correction's products
            R["xs"] = Signal(signed(xw), name="xs")
            R["ys"] = Signal(signed(xw), name="ys")
        self.dec = Decode(cfg, R.get("f"), R.get("m"))

    def _control_rom(self):
        """The control ROM: one row per (slot, function), in LUTs."""
        cfg, s, m = self.cfg, self.s, self.m
        shbits = self.shbits = max(1, max_shift(s), s.guard + (cfg.width - 2 if s.normalise else 0)
                                   ).bit_length()
        fields = self.fields = [
            ("src", 3), ("dst", 2), ("sh", shbits), ("en", 1), ("dir", 1), ("inv", 1),
            ("neg", 1), ("negt", 1), ("rotonly", 1), ("first", 1), ("copy", 1),
            ("zero", 1), ("mload", 1), ("unnorm", 1), ("zupd", 1), ("zupdv", 1),
            ("aidx", max(1, (sum(op.kind == "rot" for op in s.ops) - 1).bit_length()))]
        if s.normalise:
            self.s_out = Signal(shbits, name="s_out")         # guard + s: the output shift of x
        fcodes = list(FUNCTION_CODE.items()) if self.runtime_f else [(cfg.function, 0)]
        if self.runtime_f:
            fcodes.append(("hyperbolic", 3))            # code 3 is flagged invalid anyway
        self.fcodes = fcodes
        rows = [slot_row(s, sl, fname) for sl in self.slots for fname, _ in fcodes]
        rows += [slot_row(s, None, None)] * (3 * len(fcodes))   # read ahead past the last slot
        self.rows = rows

        def pack(row):
            v, pos = 0, 0
            for name, wd in fields:
                v |= (row[name] & ((1 << wd) - 1)) << pos
                pos += wd
            return v

        total = self.total = sum(wd for _, wd in fields)
        # in LUTs: a block RAM's clock-to-output would sit in front of the shift operand select
        # (stored inverted and inverted again into rom_q: Yosys would otherwise merge rom_q into a
        # synchronous read port, which it maps to LUTs by registering the address instead -- the
        # lookup would then sit in front of every select computed from rom_q)
        mask = (1 << total) - 1
        rom = Memory(shape=unsigned(total), depth=len(rows), init=[pack(r) ^ mask for r in rows],
                     attrs={"rom_style": "logic"})
        m.submodules.rom = rom
        self.rp = rom.read_port(domain="comb")

    def _unpack(self, word):
        """The named fields of a ROM word."""
        out, pos = {}, 0
        for name, wd in self.fields:
            out[name] = word[pos:pos + wd]
            pos += wd
        return out

    def _row_pipeline(self):
        """The three-deep row pipeline: ``rom_q`` = ROM[slot + 2] (the selects registered a cycle
        ahead of ``sreg``), ``row_next`` = ROM[slot + 1] (its source selects the shift operand
        register ``sreg``), ``row`` = ROM[slot] (the shift stage), ``a_*`` (the add stage).  The
        ROM's address counter and its LUTs have a cycle of their own."""
        m, rp, total, R = self.m, self.rp, self.total, self.R
        sc = self.sc = Signal(range(self.nslots + 3), name="slot")   # slot whose row `rom_q` loads
        if self.threads == 1:
            m.d.comb += rp.addr.eq(Cat(R["f"], sc) if self.runtime_f else sc)
        # Selects that are the same in every ROM row are constants: Yosys folds them through
        # plain logic, but not through the select copies and shifter levels that are cell
        # instances on ECP5 (hdl.ecp5.register_copies / mux4 keep a Const as it is).
        unnorm_used = self.s.normalise and any(r["unnorm"] for r in self.rows)

        def sh_bit_const(i):
            """bit i of the shift amount the shift stage uses, if constant (else None)"""
            vals = {(r["sh"] >> i) & 1 for r in self.rows}
            return vals.pop() if len(vals) == 1 and not unnorm_used else None
        self.sh_const = [sh_bit_const(i) for i in range(self.shbits)]

        row_next_word = Signal(total, name="row_next")
        row_word = Signal(total, name="row")
        rom_q = self.rom_q = Signal(total, name="rom_q")
        if self.threads == 1:
            m.d.sync += [rom_q.eq(~rp.data), row_next_word.eq(rom_q), row_word.eq(row_next_word)]
        else:
            # two threads: the lookup after registers on the address (slot counter -> ROM LUTs
            # -> rom_q is the two-thread PE's longest path otherwise).  One thread keeps the
            # address assignment above: Yosys maps the serial IK pipeline larger with it here.
            def rom_lookup(*addr):
                m.d.comb += rp.addr.eq(Cat(*addr))
                return ~rp.data
            m.register(rom_q, rom_lookup, *((R["f"], sc) if self.runtime_f else (sc,)),
                       name="rom_addr")
            m.d.sync += [row_next_word.eq(rom_q), row_word.eq(row_next_word)]
        self.row_next, self.row = self._unpack(row_next_word), self._unpack(row_word)

    def _angle_rom(self):
        """The angle ROM: one row per (micro-rotation, function), addressed by the shift stage's
        row."""
        m, s, zw, R = self.m, self.s, self.zw, self.R
        rot_ops = [op for op in s.ops if op.kind == "rot"]
        angles = [op.angle.get(fname, 0) & ((1 << zw) - 1) for op in rot_ops
                  for fname, _ in self.fcodes]
        arom = Memory(shape=unsigned(zw), depth=len(angles), init=angles,
                      attrs={"rom_style": "logic"})
        m.submodules.angle_rom = arom
        arp = self.arp = arom.read_port(domain="comb")
        m.d.comb += arp.addr.eq(Cat(R["f"], self.row["aidx"]) if self.runtime_f
                                else self.row["aidx"])

    def _add_stage_registers(self):
        """The add stage's registers (the slot shifted in the last cycle) and the one-hot state.

        The term and its carry-in arrive already masked and conditionally inverted, the base is a
        register of its own, so the carry chains are fed by flip-flops directly (no LUT in front
        of them).  One flip-flop per state: every enable and select is then a flip-flop or one
        LUT of flip-flops (inside the IK pipeline a decoded state costs a long wire per LUT
        level).
        """
        xw, zw = self.xw, self.zw
        self.a_act = Signal(name="a_act")
        self.a_t = Signal(signed(xw), name="a_t")             # (T & en) ^ sub
        self.a_r = Signal(name="a_r")                         # (rbit & en) ^ sub: the carry-in
        self.a_wx = Signal(name="a_wx")                        # the add stage writes x
        self.a_wy = Signal(name="a_wy")                        # the add stage writes y
        self.a_base = Signal(signed(xw), name="a_base")       # x, y or 0
        self.a_angle = Signal(signed(zw), name="a_angle")     # (angle & zupd) ^ pos
        self.a_zc = Signal(name="a_zc")                       # pos: the z carry-in
        self.pos_hold = Signal(name="pos_hold")
        self.states = ["IDLE", "FOLD1", "FOLD2"] + \
            (["NORM1", "NORM2", "NORM3"] if self.s.normalise else []) + \
            ["PRIME", "RUN", "DRAIN", "OUT2", "HOLD"]
        self.st = {k: Signal(init=int(k == "IDLE"), name=f"st_{k.lower()}") for k in self.states}
        self.run = self.st["RUN"]                              # the shift stage holds a slot

    # ---- add stage: dst (+/-)= en & term; z (-/+)= angle ----------------------------------------
    def _adders(self):
        """The x/y adder and the z adder.

        On ECP5 (:func:`robocordic.hdl.ecp5.add_sub`: the XOR with the direction inside the carry cells) the
        direction is a register of its own and the term and its rounding bit arrive raw: no XOR
        level after the shifter, and the sign of a y being written (vectoring) selects one
        register instead of every term bit.  Elsewhere a LUT would sit in front of the chain: the
        term is registered XORed with the direction.  With two threads the adders run a cycle
        early, on the registers' next values, and end in a register (``CSlowModule.retimed``):
        the same sums in the same cycles, with a register in the middle of the loop.
        """
        m, R = self.m, self.R
        tech = self.tech = is_ecp5(self.platform) or self.pe.sub_in_adder
        if tech:
            self.a_sub = Signal(name="a_sub")
            # behavioural off ECP5 (sub_in_adder: the tests simulate this structure)
            self.total_sum = m.retimed(self._xy_add_sub, self.a_base, self.a_t, self.a_sub,
                                       self.a_r, name="sum_q")
        else:
            self.total_sum = m.retimed(self._xy_add, self.a_base, self.a_t, self.a_r, name="sum_q")
        if tech:
            # the angle arrives raw with its enable (the z update slot) and direction registered:
            # enable and direction inside the carry cells, no LUT level after the angle ROM
            self.a_zen = Signal(name="a_zen")
            self.z_sum = m.retimed(self._z_add_sub, R["z"], self.a_angle, self.a_zc, self.a_zen,
                                   name="z_sum_q")
        else:
            self.z_sum = m.retimed(self._z_add, R["z"], self.a_angle, self.a_zc, name="z_sum_q")

    def _xy_add_sub(self, base, term, sub, rbit):
        """``base +- (term + rbit)``, the direction inside the carry chain."""
        return add_sub(self.m, self.platform, base, term, sub=sub, cin=rbit, width=self.xw,
                       name="sum")

    def _xy_add(self, base, term_xor_sub, carry):
        """``base + (term ^ sub) + (rbit ^ sub)``: the direction applied before the register."""
        return self.em.sig(signed(self.xw), "sum", base + term_xor_sub + carry)

    def _z_add_sub(self, z, angle, sub, en):
        """``z -+ angle`` where ``en`` (the z update slot), direction and enable in the chain."""
        return add_sub(self.m, self.platform, z, angle, sub=sub, en=en, width=self.zw,
                       name="z_sum")

    def _z_add(self, z, angle_xor_pos, carry):
        """``z + ((angle & zupd) ^ pos) + pos``."""
        return self.em.sig(signed(self.zw), "z_sum", z + angle_xor_pos + carry)

    def _write_back(self):
        """x, y, z written by the adders, else by a load of a control state.

        The register inputs are the adder, else a load (a separate cone, so that the adder's
        output sees one LUT before the register); the clock enable is a flip-flop of its own,
        set a cycle ahead (the add stage writes, or a load state follows)."""
        m, em, R, xw, zw, row, run = self.m, self.em, self.R, self.xw, self.zw, self.row, self.run
        wx, wy = self.a_wx, self.a_wy
        # the values the registers hold at the end of this cycle
        self.xn = em.sig(signed(xw), "x_after", Mux(wx, self.total_sum, R["x"]))
        self.yn = em.sig(signed(xw), "y_after", Mux(wy, self.total_sum, R["y"]))
        self.zn = em.sig(signed(zw), "z_after", Mux(self.a_act, self.z_sum, R["z"]))
        ld = self.ld = {k: Signal.like(R[k], name=f"ld_{k}") for k in ("x", "y", "z")}
        ce = self.ce = {k: Signal(name=f"{k}_ce") for k in ("x", "y", "z")}
        # the write selects in copies, each driving a group of bits (as the operand selects)
        nwr = self.nwr = fanout_copies(xw)
        wsel = {"x": register_copies(m, self.cells, run & (row["dst"] == 1), nwr, name="x_write"),
                "y": register_copies(m, self.cells, run & (row["dst"] == 2), nwr, name="y_write"),
                "z": [self.a_act]}
        for key, val in (("x", self.total_sum), ("y", self.total_sum), ("z", self.z_sum)):
            n, wd = len(wsel[key]), len(R[key])
            with m.If(ce[key]):
                m.d.sync += R[key].eq(Cat(*(Mux(wsel[key][i * n // wd], val[i], ld[key][i])
                                            for i in range(wd))))
        self.loads = {k: [] for k in ("x", "y", "z")}   # (state, value): the loads of each register

    def _load(self, key, state, value):
        self.loads[key].append((state, value))

    # ---- residual correction: two sequential radix-4 Booth multipliers -------------------------
    def _correction(self):
        """The residual correction's products z_n y, z_n x beside the loop.

        MSB first, ``acc <- 4 acc + d v``, one digit of zc per cycle, one short carry chain each
        (no DSP block, whose combinational delay alone would cap the clock near 140 MHz).  The
        operands are loaded in the mload slot's shift cycle; then one cycle per digit registers
        the digit's multiple d v (inverted when d < 0, the +1 is the carry-in: a LUT5 per bit from
        registers), and the accumulator steps a cycle behind (flip-flops straight into the carry
        chain); the last step writes the products into xs, ys (free until the compensation copies
        x, y there), so the shift operand selects from four registers.  A product wider than x, y
        is pre-shifted by a constant (bit-exact, see :func:`corr_preshift`); the shifter does the
        rest of corr.shift.
        """
        m, s, xw, row = self.m, self.s, self.xw, self.row
        corr = next((op for op in s.ops if op.kind == "corr" and op.part == "add"), None)
        if corr is None:
            return
        zbits, t = corr.zbits, corr.t
        ndig = serial_mul_digits(corr)
        vw = xw - t
        zsh = Signal(2 * ndig + 1, name="corr_zsh")     # zc << 1, sign-padded to 2 ndig bits
        mcnt = Signal(range(ndig + 1), name="corr_steps")
        mx = Signal(signed(vw), name="corr_x")
        my = Signal(signed(vw), name="corr_y")
        acc_x = Signal(signed(zbits + vw), name="corr_px_acc")
        acc_y = Signal(signed(zbits + vw), name="corr_py_acc")
        zc = self.zn[:zbits].as_signed()
        pre = corr_preshift(corr, xw)
        # The digit register and the accumulators matter only from their load / clear to the
        # last digit, which follow without a gap: they step in every cycle, loaded / cleared
        # without a hold (no clock enable: with two threads a held register costs a select per
        # bit, hdl.cslow; the clear is the flip-flops' synchronous reset).
        acc_last = Signal(name="corr_last")
        clears, loading = self._correction_flags(acc_last, mcnt)
        m.d.sync += zsh.eq(Mux(loading["zsh"],
                               Cat(Const(0, 1), zc, zc[-1].replicate(2 * ndig - zbits)),
                               zsh << 2))
        if self.threads == 1:
            with m.If(row["mload"]):
                m.d.sync += [mx.eq(self.xn[t:].as_signed()), my.eq(self.yn[t:].as_signed()),
                             mcnt.eq(ndig)]
            with m.Elif(mcnt != 0):
                m.d.sync += mcnt.eq(mcnt - 1)
        else:
            with m.If(loading["x"]):
                m.d.sync += mx.eq(self.xn[t:].as_signed())
            with m.If(loading["y"]):
                m.d.sync += my.eq(self.yn[t:].as_signed())
            with m.If(loading["zsh"]):
                m.d.sync += mcnt.eq(ndig)
            with m.Elif(mcnt != 0):
                m.d.sync += mcnt.eq(mcnt - 1)
        self._booth_accumulators(zsh, ((acc_x, mx, "x"), (acc_y, my, "y")), clears, acc_last, pre)

    def _correction_flags(self, acc_last, mcnt):
        """The accumulators' clear and the operands' load flags (a copy per user group with two
        threads: one flag fanning out to every ring select is too slow in the shared IK)."""
        m, row, row_next = self.m, self.row, self.row_next
        if self.threads == 1:
            acc_clear = Signal(name="corr_clear")
            m.d.sync += [acc_clear.eq(row["mload"]), acc_last.eq(mcnt == 1)]
            clears = {"x": acc_clear, "y": acc_clear}
        else:
            m.d.sync += acc_last.eq(mcnt == 1)
            clears = {}
            for name in ("x", "y"):
                clears[name] = Signal(name=f"corr_clear_{name}", attrs={"keep": 1})
                m.d.sync += clears[name].eq(row["mload"])
        if self.threads == 1:
            loading = {k: row["mload"] for k in ("zsh", "x", "y")}
        else:
            # row_next a cycle ahead = row
            loading = {}
            for k in ("zsh", "x", "y"):
                loading[k] = Signal(name=f"corr_load_{k}", attrs={"keep": 1})
                m.d.sync += loading[k].eq(row_next["mload"])
        return clears, loading

    def _booth_accumulators(self, zsh, accs, clears, acc_last, pre):
        """The top radix-4 digit of ``zsh`` and, per product, ``acc <- 4 acc +- |d| v``; the last
        step writes the (pre-shifted) product into xs / ys."""
        m, platform, R = self.m, self.platform, self.R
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
        for acc, v, name in accs:
            pw = len(acc)
            dv = Signal(signed(pw), name=f"corr_dv_{name}")
            vx = v.as_signed()
            mag = Mux(two, vx << 1, vx)
            mag = Cat(mag, mag[-1].replicate(pw - len(mag)))        # sign-extended to pw
            m.d.sync += dv.eq(mag)
            acc_sum = m.retimed(
                lambda a, d, n, e, name=name, pw=pw: add_sub(
                    m, platform, (a << 2)[:pw].as_signed(), d, sub=n, en=e, width=pw,
                    name=f"corr_sum_{name}"),
                acc, dv, dneg, den, name=f"corr_sum_{name}_q")
            m.d.sync += acc.eq(Mux(clears[name], 0, acc_sum))
            with m.If(acc_last):
                m.d.sync += R["xs" if name == "x" else "ys"].eq(acc_sum >> pre)

    def _csd_copy(self):
        """The first compensation term copies its source (x, y as the previous op left them: the
        slot before never writes it) in its shift cycle."""
        if not self.has_csd:
            return
        m, R, row, run = self.m, self.R, self.row, self.run
        with m.If(run & row["copy"] & (row["src"] == 0)):
            m.d.sync += R["xs"].eq(R["x"])
        with m.If(run & row["copy"] & (row["src"] == 1)):
            m.d.sync += R["ys"].eq(R["y"])

    # ---- shift operand: the next slot's source as it will be at the end of this cycle ----------
    def _shift_operand(self):
        """``sreg``: the next slot's source, 2v (the extra LSB becomes the rounding bit), masked
        by the slot's term enable and already shifted by the low bit of the slot's shift amount.

        A register that the adder writes this cycle comes from the adder; the products go through
        the shifter too, sign-extended (T(p, shift) is the same either way).  The pre-shift sits
        here because the path from the adder (one LUT5 after the carry chain) has time to spare
        and the shifter has not.
        """
        m, s, R, cells, run, row = self.m, self.s, self.R, self.cells, self.run, self.row
        held = {0: R["x"], 1: R["y"]}
        if "xs" in R:
            held.update({2: R["xs"], 3: R["ys"]})
        W = self.W = self.xw + 1
        rom_next = self._unpack(self.rom_q)
        copies = self.copies = fanout_copies(W)
        en_rom = rom_next["en"] & ~(rom_next["rotonly"] & self.dec.vec)
        sh_rom = Mux(rom_next["unnorm"], self.s_out, rom_next["sh"]) if s.normalise else \
            rom_next["sh"]
        pre_bit = sh_rom[0] if self.sh_const[0] is None else Const(self.sh_const[0], 1)
        # per source, the two pre-shift cases of its select (zero when the term is disabled),
        # registered a cycle ahead from the ROM word of the slot after next (the same timing as
        # row_next): one LUT4 per source and bit, an OR of them (two LUT levels from registers)
        # (copies that synthesis keeps apart: hdl.ecp5.register_copies)
        hit_c = register_copies(m, cells, run & en_rom & (
            ((rom_next["src"] == 0) & (row["dst"] == 1)) |
            ((rom_next["src"] == 1) & (row["dst"] == 2))), copies, name="sreg_hit")
        pre_c = register_copies(m, cells, pre_bit, copies, name="sreg_pre")
        terms = []
        for code, v in held.items():
            if not any(r["src"] == code and r["en"] for r in self.rows):
                continue                                 # never the source of a term
            v2 = Cat(Const(0, 1), v)
            chosen = (rom_next["src"] == code) & en_rom
            sel = list(zip(
                register_copies(m, cells, chosen & ~pre_bit, copies, name=f"sreg_sel{code}_0"),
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
        f2 = Cat(Const(0, 1), self.total_sum)
        self.sreg = Signal(W, name="sreg")
        self._negative_index_shift()
        # (two threads: the final select in a cycle of its own, after registers on its inputs:
        # the select copies -> operand terms -> OR -> select path is the two-thread PE's longest)
        m.register(self.sreg, self._sreg_next, f2, held_pre, *hit_c, *pre_c, name="sreg_sel")
        if self.threads > 1 and self.neg_shift is not None:
            # and the negative-index term a cycle early, into a register beside sreg (sreg -> its
            # chain -> the term select is too slow in the hyperbolic PE), from copies of sreg's
            # select inputs.  These slots shift by 0 (no pre-shift bit): sreg is the adder's sum
            # when forwarded, else the held operand.
            self.neg_reg = Signal(signed(self.xw), name="neg_t_q")
            m.register(self.neg_reg, lambda f, h, hit: self._neg_term(Mux(hit, f, h)), f2,
                       held_pre, hit_c[0], name="neg_sel", keep=True)

    def _sreg_next(self, f2, held, *sel):
        """The shift operand: the adder's sum (pre-shifted or not) when forwarded, else the held
        source's term."""
        copies, W = self.copies, self.W
        hit, pre = sel[:copies], sel[copies:]
        return Cat(*(Mux(hit[i * copies // W],
                         Mux(pre[i * copies // W], f2[min(i + 1, W - 1)], f2[i]), held[i])
                     for i in range(W)))

    def _negative_index_shift(self):
        """Negative-index hyperbolic iterations: the term is v - T(v, shift), exact, for one
        constant shift (hyperbolic_extension <= 1), beside the barrel shifter (the ROM's shift
        amount of these slots is 0: sreg holds 2v unshifted)."""
        xw = self.xw
        neg_shifts = {min(op.shift, xw) for op in self.s.ops if op.kind == "rot" and op.negative}
        if len(neg_shifts) > 1:
            raise ValueError("internal: the serial PE supports one negative-index shift")
        self.neg_shift = neg_shifts.pop() if neg_shifts else None

    def _neg_term(self, v2):
        """v - (ct + cr) as one chain (sub = 1: a + ~b + ~cin), no LUT level in front of it."""
        v = v2[1:].as_signed()
        ct, cr = shift_term(v, self.neg_shift, self.rnd)
        return add_sub(self.m, self.platform, v, ct, sub=1, cin=cr, width=self.xw, name="neg_t")

    def _adder_base(self):
        """The adder's base for the next cycle: 0 (the first compensation term, the output
        rounding), the destination register, or -- when this cycle's add writes that same
        register -- the sum (one LUT after the carry chain; the selects are registered a cycle
        ahead from the ROM word of the next slot, in copies, each driving a group of bits, as
        one flip-flop fanning out to every bit is slow in the IK pipeline)."""
        m, R, cells, nwr, xw = self.m, self.R, self.cells, self.nwr, self.xw
        row, row_next, run = self.row, self.row_next, self.run
        b_zero = register_copies(m, cells, row_next["zero"], nwr, name="base_zero")
        b_y = register_copies(m, cells, row_next["dst"] == 2, nwr, name="base_y")
        b_fwd = register_copies(m, cells, run & (row["dst"] != 0) &
                                (row_next["dst"] == row["dst"]) & ~row_next["zero"], nwr,
                                name="base_fwd")
        base_held = Signal(signed(xw), name="base_held", attrs={"keep": 1})
        m.d.comb += base_held.eq(Cat(*(Mux(b_zero[i * nwr // xw], 0,
                                           Mux(b_y[i * nwr // xw], R["y"][i], R["x"][i]))
                                       for i in range(xw))))
        m.d.sync += self.a_base.eq(Cat(*(Mux(b_fwd[i * nwr // xw], self.total_sum[i],
                                             base_held[i]) for i in range(xw))))

    # ---- shift stage --------------------------------------------------------------------------
    def _shift_stage(self):
        """The barrel shifter on ``sreg`` by the rest of the shift amount, registered with the
        operand (from the ROM word a cycle ahead, in copies; guard + s in the output slot of x in
        a normalising PE), and the negative-index term beside it."""
        m, s, cells, copies, sh_const = self.m, self.s, self.cells, self.copies, self.sh_const
        row, row_next = self.row, self.row_next
        sh_next = Mux(row_next["unnorm"], self.s_out, row_next["sh"]) if s.normalise else \
            row_next["sh"]
        sh_var = [i for i in range(self.shbits) if sh_const[i] is None]
        sh_reg = register_copies(m, cells, Cat(*(sh_next[i] for i in sh_var)), copies,
                                 name="shift_amount") if sh_var else [None] * copies
        sh_c = [Cat(*(Const(sh_const[i], 1) if sh_const[i] is not None else
                      reg[sh_var.index(i)] for i in range(self.shbits))) for reg in sh_reg]
        tb, rb = serial_shift(m, self.sreg, sh_c, self.rnd, start=1, platform=cells,
                              sh_const=sh_const)
        if self.neg_shift is not None:
            nt = self.neg_reg if self.threads > 1 else self._neg_term(self.sreg)
            tb, rb = Mux(row["negt"], nt, tb), rb & ~row["negt"]
        self.tm = self.em.sig(signed(self.xw), "term_masked", tb)
        self.rm = self.em.sig(1, "rbit_masked", rb)

    # ---- direction ----------------------------------------------------------------------------
    def _direction(self):
        """The op's direction, from the state it starts from, applied to the term before it is
        registered (``a_t = T ^ sub``, ``a_r = rbit ^ sub``: no LUT in front of the carry chain).

        With two slots per micro-rotation z is final a cycle early in rotation (it is updated in
        an op's first slot), and in vectoring z is updated in the op's second slot, from the
        registered direction; in linear functions x never changes.  Only the sign of y
        (vectoring) can come from the adder in this cycle: every value that depends on it is
        computed for both values of that sign bit from registers (:meth:`_late_value`).
        Linear-only PEs have one slot per micro-rotation: there the sign of z (rotation) comes
        from its adder too, and z is updated in the op's only slot.
        """
        m, cfg, R, row, row_next, run = self.m, self.cfg, self.R, self.row, self.row_next, self.run
        self.late = []
        if "vectoring" in cfg.modes:
            self.late.append(("ly", self.total_sum[-1]))
        if self.one_slot_rot and "rotation" in cfg.modes:
            self.late.append(("lz", self.z_sum[-1]))
        # helper flags registered a cycle ahead (from row_next and the shift stage's row): the
        # add stage writes y next cycle; sub of the next slot for pos = 1 and pos = 0
        self.sp1 = Signal(name="dir_sub_pos1")
        self.sp0 = Signal(name="dir_sub_pos0")
        self.wy_r = self.a_wy
        m.d.sync += [self.a_wx.eq(run & (row["dst"] == 1)), self.a_wy.eq(run & (row["dst"] == 2)),
                     self.sp1.eq(Mux(row_next["dir"], ~row_next["inv"], row_next["neg"])),
                     self.sp0.eq(Mux(row_next["dir"], row_next["inv"], row_next["neg"]))]
        # linear vectoring steers by sign(x) ^ sign(y)
        self.xl = self.dec.is_f["linear"] & R["x"][-1]
        self.act_r = self.a_act
        if self.threads > 1:
            # two threads: the direction's own copies of the add stage's flags (a_act on z's
            # write selects and the direction logic is too slow together in the shared IK)
            self.wy_r = Signal(name="a_wy_dir", attrs={"keep": 1})
            self.act_r = Signal(name="a_act_dir", attrs={"keep": 1})
            m.d.sync += [self.wy_r.eq(run & (row["dst"] == 2)), self.act_r.eq(run)]
        tr, zpos = self._apply_direction()
        m.d.sync += [self.a_act.eq(run),
                     self.pos_hold.eq(self._late_value("pos", 1,
                                                       lambda ly, lz: self._pos_op(ly, lz, "h"))),
                     self.a_r.eq(tr[0]), self.a_t.eq(tr[1:].as_signed()),
                     self.a_zc.eq(zpos)]

    def _apply_direction(self):
        """The term with its direction (``tr``: carry-in and term bits) and z's direction
        ``zpos``; the angle register."""
        m, em, R, row, xw, zw, dec = self.m, self.em, self.R, self.row, self.xw, self.zw, self.dec
        rm, tm = self.rm, self.tm
        # a_t = T ^ sub: one LUT4 per bit after the shifter (T, the late sign, sub for either);
        # sub in copies, each driving a part of the term's bits
        nsub = fanout_copies(xw + 1)
        if self.tech:
            tr = Cat(rm, tm)
            m.d.sync += self.a_sub.eq(self._late_value("sub", 1,
                                                       lambda ly, lz: self._sub_of(ly, lz, "s")))
        else:
            subs = [self._late_value(f"sub{k}", 1,
                                     lambda ly, lz, k=k: self._sub_of(ly, lz, f"s{k}"))
                    for k in range(nsub)]
            tr = Cat(*((rm if i == 0 else tm[i - 1]) ^ subs[i * nsub // (xw + 1)]
                       for i in range(xw + 1)))
        if self.one_slot_rot:
            zpos = self._late_value("zpos", 1, lambda ly, lz: self._pos_op(ly, lz, "z"))
        else:
            zpos = em.sig(1, "zpos", Mux(dec.vec, self.pos_hold, ~R["z"][-1]))
        zpos_rep = zpos.replicate(zw)
        zupd = Mux(dec.vec, row["zupdv"], row["zupd"])
        if self.tech:
            m.d.sync += [self.a_zen.eq(zupd), self.a_angle.eq(self.arp.data)]
        else:
            angle = em.sig(signed(zw), "angle_masked", Mux(zupd, self.arp.data.as_signed(), 0))
            m.d.sync += self.a_angle.eq(angle.as_unsigned() ^ zpos_rep)
        return tr, zpos

    def _late_value(self, name, shape, fn):
        """``fn(ly, lz)`` for each value of the late sign bits (``None``: not late), selected by
        them after the carry chain ("keep": a one-LUT select, which ABC, seeing all its inputs at
        time 0, would otherwise not keep)."""
        m, late = self.m, self.late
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

    def _pos_now(self, ly, lz):
        """The direction (1: positive) from the current signs of y (vectoring) or z (rotation)."""
        R = self.R
        ysign = R["y"][-1] if ly is None else Mux(self.wy_r, ly, R["y"][-1])
        zsign = R["z"][-1] if lz is None else Mux(self.act_r, lz, R["z"][-1])
        return Mux(self.dec.vec, ysign ^ self.xl, ~zsign)

    def _pos_op(self, ly, lz, tag):
        """The op's direction: decided in its first slot, held for the second."""
        tag = f"{tag}_" + "".join("x" if v is None else str(v.value) for v in (ly, lz))
        pn = Signal(name=f"pos_now_{tag}", attrs={"keep": 1})
        self.m.d.comb += pn.eq(self._pos_now(ly, lz))
        return Mux(self.row["first"], pn, self.pos_hold)

    def _sub_of(self, ly, lz, tag):
        """Whether the slot subtracts its term."""
        return Mux(self._pos_op(ly, lz, tag), self.sp1, self.sp0)

    # ---- fold ---------------------------------------------------------------------------------
    def _fold(self):
        """The fold of :meth:`DatapathEmitter.fold` / :meth:`DatapathEmitter.fold2` (the same
        values, see the model) re-timed for the serial PE: every cycle is a register -> [LUT] ->
        carry chain -> [LUT] -> register path at most.

        FOLD1 registers, from the input registers ``in_x``, ``in_y``, ``in_z``, each comparison
        of z with a constant, ``z +- pi``, whether x, y are negated and the operands of the
        vectoring checks; FOLD2 loads x, y (the input or its negation: one add/sub chain each,
        its direction a FOLD1 register) and z (a select of FOLD1 registers) and registers the
        parts of ``invalid`` (and the hyperbolic ratio differences); a third register stage holds
        the sign and zero tests of those differences; DRAIN loads ``invalid``, which only the
        output stage reads (every stage follows the input registers, which hold the sample until
        the result is offered).
        """
        s = self.s
        raw = self.raw = {k: Signal(signed(self.w), name=f"in_{k}") for k in ("x", "y", "z")}
        x, y, z = raw["x"], raw["y"], raw["z"]
        self.fold_s1, self.fold_s2 = [], []
        X, Y, Z = guarded(x, s.guard), guarded(y, s.guard), guarded(z, s.zguard)
        self.fold_load = {"x": X, "y": Y, "z": Z}
        out_r = self._fold_negation(x, y, z, X, Y)
        if "circular" in self.cfg.functions:
            self._fold_z(x, y, z, Z, out_r)
        inv, inv2 = self._fold_invalid(x, y, z, X, Y)
        self.fold_parts = {"X": self.fold_load["x"], "Y": self.fold_load["y"]}
        # (the terms from FOLD2 registers join in DRAIN)
        self.fold_inv = self._fold_reg(2, "inv", 1, inv) | inv2

    def _fold_reg(self, stage, name, shape, value):
        """A fold register of stage 1, 2 or 3; like every fold register it follows its sources in
        every cycle, so stages 2 and 3 join the same (unconditional) assignment list."""
        r = Signal(shape, name=f"fold{'' if stage == 1 else stage}_{name}")
        (self.fold_s1 if stage == 1 else self.fold_s2).append(r.eq(value))
        return r

    def _fold_negation(self, x, y, z, X, Y):
        """x, y or -x, -y into FOLD2's loads; the |z| > pi/2 test (rotation, circular), whose
        register it returns (else None)."""
        m, cfg, s, platform, dec = self.m, self.cfg, self.s, self.platform, self.dec
        g, gz, xw, zw = s.guard, s.zguard, s.xw, s.zw
        vec, circ, lin = dec.vec, dec.is_f["circular"], dec.is_f["linear"]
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
                                  guarded(z, gz), sub=z[-1], width=zw + 1,
                                  name="fold_abs_z_test"),
                z, name="fold_abs_z_test_q")
            abs_gt = ~mag_test[-1]
            out_r = self._fold_reg(1, "abs_gt_half_pi", 1, abs_gt)
        negv = vec & x[-1] & ~lin
        if not (rot_circ or vec_flip):
            return out_r
        # (x, y) or (-x, -y) = (v ^ f) + f: one add/sub chain each, the flip flag f its direction
        # (inside the carry cells on ECP5).  With the rotation's comparisons the chains run in
        # FOLD2 from flag registers (the flag of a circular rotation is the |z| > pi/2 chain's: no
        # LUT between it and its register), x's from f, y's from a register holding ~f -- a
        # different net, so that Yosys keeps two flip-flops (in the IK pipeline one flag fanning
        # out to both chains is slow).  Without them (vectoring only) the chains run in FOLD1 and
        # FOLD2 loads registers (the x and y selects of a normalising PE have three more inputs).
        if rot_circ:
            flip_now = (~vec & circ & abs_gt) | negv
            f_x = self._fold_reg(1, "flip", 1, flip_now)
            f_y_n = self._fold_reg(1, "flip_n", 1, ~flip_now)
            # (two threads: the chains a cycle early, ending in a register: chain, then the
            # register ring's select, is the two-thread PE's longest path otherwise)
            for key, v, f, inv in (("x", x, f_x, False), ("y", y, f_y_n, True)):
                self.fold_load[key] = m.retimed(
                    lambda v, f, key=key, inv=inv: add_sub(
                        m, platform, Const(0, signed(xw)), guarded(v, g),
                        sub=f, sub_inv=inv, width=xw, name=f"fold_{key}_load"),
                    v, f, name=f"fold_{key}_load_q")
        else:
            for key, v in (("x", X), ("y", Y)):
                neg_v = add_sub(m, platform, Const(0, signed(xw)), v, sub=negv, width=xw,
                                name=f"fold_{key}_neg")
                self.fold_load[key] = self._fold_reg(1, f"{key}_load", signed(xw), neg_v)
        return out_r

    def _fold_z(self, x, y, z, Z, out_r):
        """z + zadd into FOLD2's load of z: zadd = -pi (big), +pi (small, circular vectoring with
        x < 0 <= y), -pi (circular vectoring with x, y < 0), else 0."""
        m, cfg, s, dec = self.m, self.cfg, self.s, self.dec
        gz, zc = s.zguard, signed(s.zw)
        rot_circ = out_r is not None
        zp = self._fold_reg(1, "z_plus_pi", zc, Z + s.pi_q)
        zm = self._fold_reg(1, "z_minus_pi", zc, Z - s.pi_q)
        # big: |z| > pi/2 and z > 0 (rotation; small: z < 0); the select from the fold's
        # registers and the input registers (the raw x, y, z)
        regs = [z, x, y, zp, zm] + ([out_r] if rot_circ else []) + \
            [r for r in (dec.f, dec.m) if r is not None]

        def z_load(z, x, y, zp, zm, *rest):
            rest = list(rest)
            o_r = rest.pop(0) if rot_circ else None
            d = Decode(cfg, rest.pop(0) if dec.f is not None else None,
                       rest.pop(0) if dec.m is not None else None)
            vec, circ, lin = d.vec, d.is_f["circular"], d.is_f["linear"]
            big = ~vec & circ & o_r & ~z[-1] if rot_circ else Const(0, 1)
            small = ~vec & circ & o_r & z[-1] if rot_circ else Const(0, 1)
            negv = vec & x[-1] & ~lin
            plus = small | (negv & circ & ~y[-1])
            minus = negv & circ
            return Mux(big, zm, Mux(plus, zp, Mux(minus, zm, guarded(z, gz))))
        if cfg.threads == 1:
            self.fold_load["z"] = z_load(*regs)
        else:
            # two threads: the select a cycle early, ending in a register (the input sign tests
            # -> the select -> z's load and ring select are too slow in the shared IK)
            self.fold_load["z"] = m.retimed(z_load, *regs, name="fold_z_load_q", shape=zc)

    def _fold_invalid(self, x, y, z, X, Y):
        """The parts of ``invalid``: (registered in FOLD2, joined in DRAIN)."""
        m, cfg, s, dec = self.m, self.cfg, self.s, self.dec
        gz, xw = s.zguard, s.xw
        vec, circ, lin, hyp = dec.vec, dec.is_f["circular"], dec.is_f["linear"], dec.is_f["hyperbolic"]
        inv = dec.code3
        inv2 = Const(0, 1)
        if "rotation" in cfg.modes:
            # |z after the fold| > zlim  <=>  |z| > zlim + pi (circular; zlim > pi/2), |z| > zlim
            rl = Const(0, 1)
            for fn in cfg.functions:
                lim = s.zlim[fn] + (s.pi_q if fn == "circular" else 0)
                over = [m.retimed(lambda z, test=test: test(guarded(z, gz)), z,
                                  name=f"fold_zlim_{fn}_{k}_q")
                        for k, test in enumerate((lambda v: v > lim, lambda v: v < -lim))]
                out = self._fold_reg(1, f"zlim_{fn}", 1, over[0] | over[1])
                rl = rl | (dec.is_f[fn] & out)
            inv = inv | (~vec & rl)
        if "vectoring" in cfg.modes:
            x0 = self._fold_reg(1, "x_zero", 1, x == 0)
            if "circular" in cfg.functions:
                y0 = self._fold_reg(1, "y_zero", 1, y == 0)
                inv = inv | (vec & circ & x0 & y0)
            if "linear" in cfg.functions:
                # 2|x| >= |y|
                d1 = self._fold_reg(1, "lin_d1", signed(xw + 2), 2 * X - Y)
                d2 = self._fold_reg(1, "lin_d2", signed(xw + 2), 2 * X + Y)
                inv2 = inv2 | (vec & lin & (x0 | ~self._ratio_ok(X, d1, d2, "lin")))
            if "hyperbolic" in cfg.functions:
                a, b = s.hyp_ratio          # a = 2^p (+-) 2^q, b likewise: one adder each
                ax = self._fold_reg(1, "ax", signed(xw + a.bit_length() + 1), times_const(X, a))
                by = self._fold_reg(1, "by", signed(xw + b.bit_length() + 1), times_const(Y, b))
                wd = max(len(ax), len(by)) + 1
                e1 = self._fold_reg(2, "hyp_e1", signed(wd), ax - by)
                e2 = self._fold_reg(2, "hyp_e2", signed(wd), ax + by)
                inv = inv | (vec & hyp & x0)
                inv2 = inv2 | (vec & hyp & ~self._ratio_ok(X, e1, e2, "hyp"))
        return inv, inv2

    def _ratio_ok(self, X, e1, e2, name):
        """Sign cases of e1 = p - q, e2 = p + q (p has the sign of x): |q| <= |p|.  The sign and
        zero tests of e1, e2 are registered once more (stage 3: the wide zero tests and the
        select are the hyperbolic PE's longest path otherwise): ``invalid`` is loaded in DRAIN,
        when every stage holds the sample."""
        le = [self._fold_reg(3, f"{name}_le{k}", 1, e <= 0) for k, e in enumerate((e1, e2))]
        ge = [self._fold_reg(3, f"{name}_ge{k}", 1, e >= 0) for k, e in enumerate((e1, e2))]
        return Mux(X[-1], le[0] & le[1], ge[0] & ge[1])

    # ---- normaliser (vectoring) and output rounding -------------------------------------------
    def _normaliser(self):
        """The shift of :meth:`DatapathEmitter.normalise`: the OR o of the magnitudes of the
        folded x, y is registered by FOLD2 (for both fold cases, then selected); then (NORM1) s =
        0 if o's top bit is set, else the leading zeros of the rest (= lz(o) - 1 without a
        subtraction), w - 2 for o = 0.  One left shifter on registers of its own, in two
        pipelined steps (by s[:3], then by s[3:] * 8): x in NORM2 / NORM3, y in NORM3 / PRIME
        (the first slot reads x)."""
        s = self.s
        if not s.normalise:
            return
        m, em, R, w, xw, g = self.m, self.em, self.R, self.w, self.xw, s.guard
        norm_or = self.norm_or = Signal(w, name="norm_or")

        def mag_or(xv, yv, name):
            xi, yi = xv[g:].as_signed(), yv[g:].as_signed()
            a_mag = xi.as_unsigned() ^ xi[-1].replicate(len(xi))
            b_mag = yi.as_unsigned() ^ yi[-1].replicate(len(yi))
            sg = Signal(w, name=name, attrs={"keep": 1})
            m.d.comb += sg.eq((a_mag | b_mag)[:w])
            return sg

        X_ext = em.sig(signed(xw), "norm_x_in", self.fold_parts["X"])
        Y_ext = em.sig(signed(xw), "norm_y_in", self.fold_parts["Y"])
        self.norm_or_next = mag_or(X_ext, Y_ext, "norm_or_pos")
        lz_rest, rest_zero = leading_zeros(norm_or[:w - 1])
        cnt = Mux(norm_or[w - 1], 0, Mux(rest_zero, w - 2, lz_rest))
        self.norm_s = em.sig(len(R["s"]), "norm_s", Mux(self.dec.vec, cnt, 0))
        self.nsrc = Signal(signed(xw), name="norm_src")
        nmid = self.nmid = Signal(signed(xw), name="norm_mid")
        nlo = R["s"][:3]
        nhi = R["s"][3:]
        if self.threads > 1 and len(nhi):
            # two threads: the second step's shift amount in a copy of its own (s on both steps
            # and the output shift is too much routing into y's load in the shared IK)
            nhi = Signal(len(nhi), name="norm_s_hi", attrs={"keep": 1})
            with m.If(self.st["NORM1"]):
                m.d.sync += nhi.eq(self.norm_s[3:])
        self.norm_a = em.sig(signed(xw), "norm_step1", self.nsrc << nlo)
        if self.threads > 1 and len(nhi):
            # two threads: the second step a cycle early, ending in a register (its shift levels,
            # the load select and the ring select are too slow into x in a vectoring PE)
            self.norm_b = m.retimed(lambda v, sh: v << Cat(Const(0, 3), sh), nmid, nhi,
                                    name="norm_step2_q", shape=signed(xw))
        else:
            self.norm_b = em.sig(signed(xw), "norm_step2",
                                 (nmid << Cat(Const(0, 3), nhi)) if len(nhi) else nmid)

    def _output_rounding(self):
        """The output stage: x and y are rounded by the loop's last slots, so the rounding of
        (v << guard) is v itself (no adder) and its overflow test the same on the same bits (x
        written by no slot is the input << guard: no adder either); z is rounded here.  With two
        threads each rounding chain runs a cycle early, ending in a register."""
        m, em, R, s = self.m, self.em, self.R, self.s
        rounded = {sl.src for sl in self.slots if sl.out}
        out2_in = {k: v for k, v in R.items() if k not in ("x", "y", "z")}
        for key in nonzero_outputs(self.cfg):
            out2_in[key] = m.retimed(
                lambda v, key=key: em.output2({key: guarded(v, s.guard) if key in rounded else v},
                                              "out2")[key],
                R[key], name=f"out2_{key}_q")
        self.out2 = em.output3(out2_in, "out3")

    # ---- control: the one-hot FSM and the flags set a cycle ahead -----------------------------
    def _fsm(self):
        """IDLE -> FOLD1 -> FOLD2 [-> NORM1 -> NORM2 -> NORM3] -> PRIME -> RUN (one cycle per
        slot) -> DRAIN -> OUT2 -> HOLD (the result is offered) -> IDLE, or FOLD1 when the result
        is taken and a new sample accepted in the same cycle."""
        m, s, st, run, pe = self.m, self.s, self.st, self.run, self.pe
        pre = {"FOLD1": "IDLE", "FOLD2": "FOLD1", "NORM1": "FOLD2", "NORM2": "NORM1",
               "NORM3": "NORM2", "PRIME": "NORM3" if s.normalise else "FOLD2",
               "DRAIN": "RUN", "OUT2": "DRAIN"}
        # the output handshake as this cycle's thread sees it (two threads: _thread_order)
        order = self._thread_order() if self.threads > 1 else None
        o_ready = order["o_ready"] if order else pe.o.ready
        can_take = st["IDLE"] | (st["HOLD"] & o_ready)
        take = can_take & pe.i.valid
        # run_last: the RUN cycle whose shift stage holds the last slot's successor (sc = nslots
        # + 2), registered from sc a cycle before
        run_last = Signal(name="run_last")
        m.d.sync += run_last.eq(run & (self.sc == self.nslots + 1))
        nxt = self.nxt = {"IDLE": can_take & ~pe.i.valid, "FOLD1": take,
                          "RUN": st["PRIME"] | (run & ~run_last), "DRAIN": run & run_last,
                          "HOLD": st["OUT2"] | (st["HOLD"] & ~o_ready)}
        for k in self.states:
            if k not in nxt:
                nxt[k] = st[pre[k]]
            m.d.sync += st[k].eq(nxt[k])
        if self.nslots < 2:
            raise ValueError("internal: the serial PE needs at least two slots")
        m.d.comb += pe.i.ready.eq(can_take)
        if order:
            self._oldest_update(order)
        else:
            m.d.comb += pe.o.valid.eq(st["HOLD"])
        if self.runtime_f or self.cfg.mode == "runtime":
            with m.If(take):
                if self.runtime_f:
                    m.d.sync += self.R["f"].eq(self.p.function)
                if self.cfg.mode == "runtime":
                    m.d.sync += self.R["m"].eq(self.p.mode)

    def _thread_order(self):
        """Two threads (``m`` a :class:`robocordic.hdl.cslow.CSlowModule`): the output offers the
        oldest sample's result in every cycle from its thread's first cycle in HOLD until it is
        taken, whichever thread's cycle it is.  A register of its own (outside the rings) names
        the thread of the oldest sample; ``mine`` ("this cycle's thread holds it") selects
        ``o.valid`` and ``o.payload`` from this thread's registers or from the other thread's (the
        ring stage visible next cycle, unchanged while the result waits), with ``o.valid`` from a
        flag registered in the other thread's cycle (its result waits: the same cycles as one
        thread offering its result alone when the consumer is always ready).  A result taken in
        the other thread's cycle is remembered (``taken_early``) until its own cycle, in which
        its FSM sees the handshake.  Returns the flags :meth:`_oldest_update` needs and
        ``o_ready``: this thread's result is taken (now, or in the cycle before)."""
        m, st, pe = self.m, self.st, self.pe
        raw = m.raw
        thread = Signal(name="thread")                    # whose cycle it is (t mod 2)
        oldest = Signal(name="oldest_thread")
        raw.d.sync += thread.eq(~thread)
        mine = Signal(name="thread_is_oldest")
        taken = Signal(name="taken_early")                # this thread's result left last cycle
        waiting = Signal(name="other_waiting")            # the other thread's result waits
        raw.d.comb += mine.eq(oldest == thread)
        o_ready = (pe.o.ready & mine) | taken
        raw.d.comb += pe.o.valid.eq(Mux(mine, st["HOLD"] & ~taken, waiting))
        transfer = pe.o.valid & pe.o.ready
        raw.d.sync += [taken.eq(transfer & ~mine), waiting.eq(st["HOLD"] & ~o_ready)]
        return {"thread": thread, "oldest": oldest, "mine": mine, "transfer": transfer,
                "o_ready": o_ready}

    def _oldest_update(self, order):
        """The register naming the oldest sample's thread: when a result leaves, the other
        thread's sample (if it holds or takes one) is the oldest; a sample entering while the
        other thread is idle is the oldest."""
        m, st, pe, nxt = self.m, self.st, self.pe, self.nxt
        raw, thread, oldest = m.raw, order["thread"], order["oldest"]
        other_busy = ~m.early(st["IDLE"])                 # the other thread's state, this cycle
        with raw.If(order["transfer"] & order["mine"]):
            raw.d.sync += oldest.eq(Mux(other_busy, ~thread, thread))
        with raw.Elif(order["transfer"]):
            # the other thread's result left: this thread's sample, if it keeps or takes one
            raw.d.sync += oldest.eq(Mux(nxt["IDLE"], ~thread, thread))
        with raw.Elif(pe.i.valid & pe.i.ready & ~other_busy):
            raw.d.sync += oldest.eq(thread)
        self.mine = order["mine"]

    def _input_registers(self):
        """The input registers load in every cycle of IDLE and HOLD (a flag register of its own:
        IDLE | HOLD, the cycle of the handshake is the last one)."""
        m, nxt, raw, p = self.m, self.nxt, self.raw, self.p
        if self.threads == 1:
            accepting = Signal(init=1, name="accepting")
            m.d.sync += accepting.eq(nxt["IDLE"] | nxt["HOLD"])
            with m.If(accepting):
                m.d.sync += [raw[key].eq(p[key]) for key in ("x", "y", "z")]
        else:
            # two threads: a copy of the flag per input register (each enable is a select per
            # bit, hdl.cslow; one flag on all of them is too much routing in the shared IK)
            for key in ("x", "y", "z"):
                accepting = Signal(init=1, name=f"accepting_{key}", attrs={"keep": 1})
                m.d.sync += accepting.eq(nxt["IDLE"] | nxt["HOLD"])
                with m.If(accepting):
                    m.d.sync += raw[key].eq(p[key])

    def _slot_counter(self):
        """The ROM address ``sc`` counts from 0 in the state two before PRIME (rom_q = ROM[0] in
        the cycle before PRIME) through RUN and is 0 elsewhere (address 0 outside the loop)."""
        m, nxt, sc = self.m, self.nxt, self.sc
        counting_states = (["NORM2", "NORM3"] if self.s.normalise else ["FOLD1", "FOLD2"]) + \
            ["PRIME", "RUN"]
        counting = Signal(name="slot_counting")
        nxt_counting = nxt[counting_states[0]]
        for k in counting_states[1:]:
            nxt_counting = nxt_counting | nxt[k]
        m.d.sync += [counting.eq(nxt_counting), sc.eq(Mux(counting, sc + 1, 0))]

    def _sequence_loads(self):
        """The fold's, the normaliser's and ``invalid``'s registers and loads.  The fold's
        registers follow the input registers in every cycle (those hold the sample from FOLD1
        until the result is offered): no enable."""
        m, s, R, st = self.m, self.s, self.R, self.st
        m.d.sync += self.fold_s1 + self.fold_s2
        for key in ("x", "y", "z"):
            self._load(key, "FOLD2", self.fold_load[key])
        if s.normalise:
            # norm_or, s_out and the shifter's registers follow their sources; s loads in NORM1
            # (x has been loaded by then and is not written again before the loop)
            m.d.sync += [self.norm_or.eq(self.norm_or_next), self.s_out.eq(R["s"] + s.guard),
                         self.nsrc.eq(Mux(st["NORM1"], R["x"], R["y"])),
                         self.nmid.eq(self.norm_a)]
            with m.If(st["NORM1"]):
                m.d.sync += R["s"].eq(self.norm_s)
            self._load("x", "NORM3", self.norm_b)
            self._load("y", "PRIME", self.norm_b)
        with m.If(st["DRAIN"]):
            m.d.sync += R["inv"].eq(self.fold_inv)

    def _load_selects(self):
        """The loads of x, y, z: the value (selected by the state flags) and the clock enable
        (the adder writes next cycle, or a load state follows)."""
        m, st, nxt, run, row = self.m, self.st, self.nxt, self.run, self.row
        wnext = {"x": run & (row["dst"] == 1), "y": run & (row["dst"] == 2), "z": run}
        for key in ("x", "y", "z"):
            loads = self.loads[key]
            val = loads[-1][1]
            for state, v in reversed(loads[:-1]):
                val = Mux(st[state], v, val)
            m.d.comb += self.ld[key].eq(val)
            en = wnext[key]
            for state, _ in loads:
                en = en | nxt[state]
            m.d.sync += self.ce[key].eq(en)

    def _output_register(self):
        """The output register follows the output stage in every cycle: x, y, z, inv and the
        selects do not change from OUT2 until the result is taken (the next sample loads them
        from FOLD2 on), so it holds the result while it is offered without a clock enable (with
        two threads a held register costs a select per bit, hdl.cslow).  Two threads: the port
        shows the oldest sample's thread's register (one 2:1 select after the flip-flops)."""
        o, out2 = self.pe.o, self.out2
        q = o.payload if self.threads == 1 else Signal(o.payload.shape(), name="out_q")
        self.m.d.sync += [q.x.eq(out2["x"]), q.y.eq(out2["y"]),
                          q.z.eq(out2["z"]), q.invalid.eq(out2["invalid"])]
        if self.threads > 1:
            reg = Value.cast(q)
            self.m.raw.d.comb += o.payload.eq(Mux(self.mine, reg, self.m.early(reg)))
