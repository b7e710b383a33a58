"""Assembly of a scheduled SIMD program: constant registers, operand formats and alignment shifts,
register allocation, the route table, and the instruction words of the :class:`robocordic.hdl.simd_isa.SimdProgram`.

:class:`Assembler` takes the schedule of :class:`robocordic.gen.program_schedule.ListScheduler` (op dicts on
virtual registers, per cycle and slot) and the formats (one for every register, or
:class:`robocordic.gen.program_formats.QuantityFormats`), and emits the program.
"""

import heapq

from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.shuffle import route as shuffle_route
from robocordic.hdl.simd_isa import ACC_C, Instruction, SimdProgram, add_stages_for

__all__ = ["Assembler"]

_SHIFTS = ("pshl", "pshr", "cshl", "rsh")


class Assembler:
    """One scheduled program on its way to a :class:`robocordic.hdl.simd_isa.SimdProgram`.

    Parameters
    ----------
    builder : gen.program_builder.ProgramBuilder
        Supplies the lanes, the constants (``zero``, ``one``, the constant list) and the inputs.
    outputs : list of gen.program_builder.Value
        The program's outputs (inputs already copied to working registers).
    schedule : tuple
        ``(mac_slots, add_slots, length)``.
    fmt : hdl.fixed.FixedFormat
        The format of every register, or (with ``formats``) its width.
    stages : int
        The PE pipeline.
    formats : gen.program_formats.QuantityFormats or None
        Formats per quantity; ``None``: ``fmt`` everywhere.
    """

    def __init__(self, builder, outputs, schedule, fmt, stages, formats=None):
        self.b, self.outputs, self.fmt, self.stages, self.formats = builder, outputs, fmt, stages, formats
        self.mac_slots, self.add_slots, self.length = schedule
        self.W, self.F = fmt.width, fmt.frac
        self.n_in = len(builder.inputs)
        if formats is not None:
            self.frac_of, self.const_frac, self.f_acc = formats.frac_of, formats.const_frac, formats.f_acc
        else:
            F = self.F
            self.frac_of = lambda v: F
            self.const_frac = lambda values: F
            self.f_acc = None         # 2F for every chain
        self.const_rows, self.const_addr = [], {}
        self.routes = [SimdProgram.identity_route(builder.lanes)]
        self.route_index = {None: 0}

    @property
    def uniform(self):
        return self.formats is None

    def chain_frac(self, blk):
        """The accumulator fraction position of MAC chain ``blk``."""
        return 2 * self.F if self.uniform else self.f_acc[id(blk)]

    # constants -----------------------------------------------------------------------------------
    def caddr(self, v, frac):
        """The constant register holding ``v`` with ``frac`` fraction bits (allocated on first use)."""
        if self.b.is_zero(v):
            frac = self.F if self.uniform else self.W - 1
        k = (v.index, frac)
        if k not in self.const_addr:
            self.const_addr[k] = len(self.const_rows)
            self.const_rows.append((v.values, frac))
        return self.const_addr[k]

    def constants(self):
        """Constant registers: one per (constant, format) in use; with one format, all in order."""
        self.caddr(self.b.zero, self.F)
        if self.uniform:
            for v in self.b.const_list:
                self.caddr(v, self.F)

    def use_addr_frac(self, v, frac=None):
        """Address of ``v`` as an operand and the fraction bits it carries there; ``frac`` forces
        the format of a constant (merges and additions take their result's format)."""
        if v.kind == "const":
            f = self.const_frac(v.values) if frac is None else frac
            return ("const", self.caddr(v, f)), f
        return (v.kind, v.index), self.frac_of(v)

    # operand formats -----------------------------------------------------------------------------
    def operand_formats(self):
        """Pass 1: every operand's register (constants allocated in the format they are used in) and
        every MAC instruction's alignment shifts."""
        self.emitted = []
        for t in range(self.length):
            mac, add = self.mac_slots[t], self.add_slots[t]
            e = {}
            if mac is not None:
                blk = mac["blk"]
                rd_frac = self.frac_of(blk.rd)
                fa = self.chain_frac(blk)
                (ka, fa_), (kb, fb_) = self.use_addr_frac(mac["a"]), self.use_addr_frac(mac["b"])
                kc, fc = self.use_addr_frac(mac["c"], rd_frac if mac["c_is_fallback"] else None)
                shift = fa_ + fb_ - fa
                e["mac"] = dict(a=ka, b=kb, c=kc, pshl=max(0, -shift), pshr=max(0, shift),
                                cshl=fa - fc if mac["acc_src"] == ACC_C else fa - rd_frac, rsh=fa - rd_frac)
            if add is not None:
                rd_frac = self.frac_of(add["rd"])
                e["add"] = dict(x=self.use_addr_frac(add["x"], rd_frac)[0],
                                y=self.use_addr_frac(add["y"], rd_frac)[0])
            self.emitted.append(e)
        self.n_const = len(self.const_rows)

    # registers -----------------------------------------------------------------------------------
    def _lifetimes(self):
        """Cycle of every temp's write (end of cycle) and of its last read."""
        write, last_read = {}, {}
        for t in range(self.length):
            mac, add = self.mac_slots[t], self.add_slots[t]
            reads = []
            if mac is not None:
                reads += [mac["a"], mac["b"], mac["c"]]
                if mac["rd"] is not None:
                    write[mac["rd"].index] = t + self.stages - 1
            if add is not None:
                reads += [add["x"], add["y"]]
                write[add["rd"].index] = t + add_stages_for(self.stages) - 1
            for v in reads:
                if v.kind == "temp":
                    last_read[v.index] = max(last_read.get(v.index, -1), t)
        return write, last_read

    def allocate_registers(self):
        """Register allocation over cycles: a temp occupies its register from its write (end of
        cycle w) through its last read; outputs get registers of their own (they stay readable
        until the next sample's program writes them, at its end)."""
        write, last_read = self._lifetimes()
        out_temps = []
        for v in self.outputs:
            if v.kind == "temp" and v.index not in out_temps:
                out_temps.append(v.index)
        phys = {tmp: k for k, tmp in enumerate(out_temps)}
        n_phys = len(out_temps)
        busy = []            # (free from cycle, register)
        free = []
        held = {}            # register -> the cycles in which the writes of its temps land
        for tmp in sorted((tmp for tmp in write if tmp not in phys), key=lambda tmp: (write[tmp], tmp)):
            w = write[tmp]
            while busy and busy[0][0] <= w:
                heapq.heappush(free, heapq.heappop(busy)[1])
            until = max(last_read.get(tmp, w + 1), w + 1)
            reg = self._free_register(free, held, w)
            if reg is None:
                reg, n_phys = n_phys, n_phys + 1
            phys[tmp] = reg
            held.setdefault(reg, []).append(w)
            heapq.heappush(busy, (until, reg))
        self.phys, self.n_phys = phys, n_phys

    def _free_register(self, free, held, w):
        """The lowest register of ``free`` that a temp written at the end of cycle ``w`` can take, or None.

        A write landing after the last instruction lands in the next sample's program (it follows
        without a gap), so it must not share its register with a write landing in the same cycle
        modulo the program length (the two slots' writes of one cycle have no order)."""
        if w < self.length:
            return heapq.heappop(free) if free else None
        rejected, reg = [], None
        while free:
            cand = heapq.heappop(free)
            if all((w - other) % self.length for other in held.get(cand, ())):
                reg = cand
                break
            rejected.append(cand)
        for r in rejected:
            heapq.heappush(free, r)
        return reg

    def addr(self, v):
        """Register address of a value, or of a ``(kind, index)`` operand of :meth:`operand_formats`."""
        if isinstance(v, tuple):
            kind, index = v
            if kind == "const":
                return index
        else:
            if v.kind == "const":
                return self.caddr(v, self.F if self.uniform else self.const_frac(v.values))
            kind, index = v.kind, v.index
        if kind == "input":
            return self.n_const + index
        return self.n_const + self.n_in + self.phys[index]

    def route_of(self, src):
        """Index of the route that gives lane ``j`` the value of lane ``src[j]`` (``None``: identity)."""
        if src not in self.route_index:
            self.route_index[src] = len(self.routes)
            self.routes.append(shuffle_route(list(src)))
        return self.route_index[src]

    # emission ------------------------------------------------------------------------------------
    def _mac_fields(self, mac, e):
        m = e["mac"]
        b = self.b
        fields = dict(a=self.addr(m["a"]), b=self.addr(m["b"]), c=self.addr(m["c"]),
                      rd=self.addr(mac["rd"]) if mac["rd"] is not None else 0, route=self.route_of(mac["src"]),
                      acc_src=mac["acc_src"], neg=mac["neg"], cneg=mac["cneg"], wb=mac["wb"], mask=mac["mask"])
        trivial = b.is_zero(mac["a"]) or b.is_zero(mac["b"]) or mac["a"] is b.one or mac["b"] is b.one
        return fields, {k: m[k] for k in _SHIFTS}, trivial

    def emit(self):
        """The instruction words and the cycle breakdown."""
        code = []
        counts = {"multiply": 0, "mac_add_or_merge": 0, "mac_idle": 0, "adder": 0}
        shifts = dict(pshl=0, pshr=0, cshl=self.F, rsh=self.F)
        for t in range(self.length):
            mac, add = self.mac_slots[t], self.add_slots[t]
            e = self.emitted[t]
            fields = {"a": 0, "b": 0}          # an idle MAC slot: 0 * 0, no write
            if mac is not None:
                mac_fields, shifts, trivial = self._mac_fields(mac, e)
                fields.update(mac_fields)
                counts["mac_add_or_merge" if trivial else "multiply"] += 1
            else:
                counts["mac_idle"] += 1
            fields.update(shifts)              # an idle slot repeats the shifts (no shifter for it)
            if add is not None:
                fields.update(add_x=self.addr(e["add"]["x"]), add_y=self.addr(e["add"]["y"]),
                              add_rd=self.addr(add["rd"]), add_route=self.route_of(add["src"]),
                              add_y_en=add["y_en"], add_wb=True, add_mask=add["mask"])
                counts["adder"] += 1
            code.append(Instruction(**fields))
        return code, counts

    def _format_fields(self, meta):
        """The per-quantity fraction bits of the program (and their summary in ``meta``)."""
        if self.uniform:
            return {}
        b, W = self.b, self.W
        extra = dict(const_fracs=tuple(frac for _, frac in self.const_rows),
                     input_fracs=tuple(self.frac_of(v) for v in b.inputs),
                     output_fracs=tuple(self.frac_of(v) if v.kind != "const" else
                                        (W - 1 if b.is_zero(v) else self.const_frac(v.values))
                                        for v in self.outputs))
        fr = extra["input_fracs"] + extra["output_fracs"] + extra["const_fracs"]
        meta["formats"] = {"mode": "per-quantity", "width": W, "frac_min": min(fr), "frac_max": max(fr),
                           "inputs": list(extra["input_fracs"]), "outputs": list(extra["output_fracs"])}
        return extra

    def program(self, name, meta):
        """All stages: constants, operand formats, registers, instruction words -> the program."""
        self.constants()
        self.operand_formats()
        self.allocate_registers()
        code, counts = self.emit()
        b, W = self.b, self.W
        constants = tuple(tuple(int(FixedFormat(W, frac).to_int(values[j], name="program constant"))
                                for values, frac in self.const_rows) for j in range(b.lanes))
        meta = dict(meta or {})
        counts["instructions"] = self.length
        meta["cycle_breakdown"] = counts
        extra = self._format_fields(meta)
        program = SimdProgram(lanes=b.lanes, fmt=self.fmt, constants=constants, n_inputs=self.n_in,
                              n_temps=max(1, self.n_phys), outputs=tuple(self.addr(v) for v in self.outputs),
                              routes=tuple(self.routes), code=tuple(code), name=name, meta=meta,
                              stages=self.stages, **extra)
        # cycles per sample = multiply + MAC slot adding/merging + MAC idle + input/output
        counts["io"] = program.period - self.length
        counts["overhead"] = program.period - counts["multiply"]
        return program
