"""The program builder of the SIMD array: operations on virtual registers, then one program.

A generator (:mod:`robocordic.gen.program`, :mod:`robocordic.gen.newton_euler_program`) creates constants and inputs
(:class:`Value`) and operations (:class:`Block`: one MAC chain ``rd = (+-add) + sum(sign * a * b)``
in the ``mask`` lanes, merging ``fallback`` elsewhere) with :meth:`ProgramBuilder.chain`;
:meth:`ProgramBuilder.finish` turns them into a :class:`robocordic.hdl.simd_isa.SimdProgram` in stages:
copy outputs that are inputs, schedule (:mod:`robocordic.gen.program_schedule`), choose formats per quantity
(:mod:`robocordic.gen.program_formats`), assemble (:mod:`robocordic.gen.program_assemble`: constants, shifts, register
allocation, routes, instruction words).
"""

from robocordic.gen.program_assemble import Assembler
from robocordic.gen.program_formats import QuantityFormats
from robocordic.gen.program_schedule import ListScheduler
from robocordic.hdl.simd_isa import ACC_GUARD_BITS

__all__ = ["Value", "Block", "ProgramBuilder"]


class Value:
    """A virtual register: ``kind`` const | input | temp, its ``index`` among its kind, and for a
    constant its real ``values`` (one per lane), for an input its name."""
    __slots__ = ("kind", "index", "values")

    def __init__(self, kind, index, values=None):
        self.kind, self.index, self.values = kind, index, values

    def __repr__(self):
        return f"<{self.kind}{self.index}>"


class Block:
    """One operation ``rd = (+-add) + sum(sign * a * b)`` in the ``mask`` lanes, ``fallback`` elsewhere.

    ``terms`` are ``(sign, a, sources, b)``: the MAC slot runs them as a chain of instructions that
    share the accumulator (any order: the accumulator sum is exact).  ``adder`` is ``(x, x_sources,
    y, y_en)`` when the operation is also an ADD-slot operation (``x + y`` or ``x``, merge ``y``) with
    the same integer result; the scheduler then puts it in either slot.
    """
    __slots__ = ("terms", "add", "cneg", "mask", "fallback", "rd", "adder", "index")

    def __init__(self, **kw):
        for k, v in kw.items():
            setattr(self, k, v)

    def operands(self):
        vals = [v for _, a, _, b in self.terms for v in (a, b)] + [self.add, self.fallback]
        if self.adder is not None:
            vals += [self.adder[0], self.adder[2]]
        return [v for v in vals if v is not None]


class ProgramBuilder:
    """Collects the operations of a program on virtual registers; :meth:`finish` schedules them onto
    the MAC and ADD slots (:class:`robocordic.gen.program_schedule.ListScheduler`), chooses formats
    (:class:`robocordic.gen.program_formats.QuantityFormats`), allocates registers and emits the program
    (:class:`robocordic.gen.program_assemble.Assembler`).

    Operands ``a`` may be ``(value, sources)`` tuples: the value is read through the network with
    lane ``j`` receiving lane ``sources[j]`` (``None`` = identity).
    """

    def __init__(self, lanes):
        self.lanes = lanes
        self.full = (1 << lanes) - 1
        self._consts = {}
        self.const_list = []
        self.inputs = []
        self.blocks = []
        self._temps = 0
        self._copies = {}
        self.zero = self.const([0.0] * lanes)
        self.one = self.const([1.0] * lanes)

    # values ---------------------------------------------------------------------------------------
    def const(self, values):
        """A per-lane constant (real values, one per lane); deduplicated."""
        key = tuple(float(v) for v in values)
        if len(key) != self.lanes:
            raise ValueError(f"constant needs {self.lanes} lane values, not {len(key)}")
        if key not in self._consts:
            v = Value("const", len(self.const_list), key)
            self._consts[key] = v
            self.const_list.append(v)
        return self._consts[key]

    def input(self, name):
        v = Value("input", len(self.inputs), name)
        self.inputs.append(v)
        return v

    def _temp(self):
        self._temps += 1
        return Value("temp", self._temps - 1)

    def is_zero(self, v):
        return v.kind == "const" and all(x == 0.0 for x in v.values)

    # operations -----------------------------------------------------------------------------------
    def chain(self, terms, add=None, cneg=False, mask=None, fallback=None):
        """``rd = (+-add) + sum(sign * a * b)`` in enabled lanes, ``fallback`` elsewhere; returns rd.

        ``terms``: ``(sign, a, b)`` with ``a`` a value or ``(value, sources)``.  Terms with a zero
        constant operand are dropped at generation time.
        """
        mask = self.full if mask is None else mask
        if add is not None and self.is_zero(add):
            add = None
        kept = []
        for sign, a, b in terms:
            av, src = a if isinstance(a, tuple) else (a, None)
            if self.is_zero(av) or self.is_zero(b):
                continue
            kept.append((sign, av, None if src is None else tuple(src), b))
        if fallback is None:
            fallback = self.zero
        if not kept:
            if add is not None and not cneg and (mask == self.full or fallback is add):
                return add
            if add is None and (mask == self.full or self.is_zero(fallback)):
                return self.zero
        adder = None
        if add is None or not cneg:
            if not kept:
                adder = (add if add is not None else self.zero, None, fallback, False)
            elif len(kept) == 1 and kept[0][0] > 0:
                _, av, src, bv = kept[0]
                v = (av, src) if bv is self.one else (bv, None) if av is self.one else None
                if v is not None and add is None:
                    adder = (v[0], v[1], fallback, False)
                elif v is not None and (mask == self.full or fallback is add):
                    adder = (v[0], v[1], add, True)
        if not kept:
            kept = [(1, self.zero, None, self.zero)]
        if len(kept) == 1 and add is not None and fallback is not add and mask != self.full:
            kept.append((1, self.zero, None, self.zero))   # the merge operand must be the fallback
        rd = self._temp()
        self.blocks.append(Block(terms=kept, add=add, cneg=bool(cneg and add is not None), mask=mask,
                                  fallback=fallback if mask != self.full else None, rd=rd, adder=adder,
                                  index=len(self.blocks)))
        return rd

    def _with_output_copies(self, outputs):
        """The blocks and outputs of the program: an output that is an input is copied to a working
        register (the next sample overwrites the inputs)."""
        blocks = list(self.blocks)
        outputs = list(outputs)
        for i, v in enumerate(outputs):
            if v.kind == "input":
                if v.index not in self._copies:
                    rd = self._temp()
                    self._copies[v.index] = Block(terms=[(1, v, None, self.one)], add=None, cneg=False,
                                                  mask=self.full, fallback=None, rd=rd,
                                                  adder=(v, None, self.zero, False), index=None)
                blk = self._copies[v.index]
                blocks.append(blk)
                outputs[i] = blk.rd
        for i, blk in enumerate(blocks):
            blk.index = i
        return blocks, outputs

    def finish(self, fmt, outputs, name="program", meta=None, stages=1, adder=True, peaks=None, headroom=4.0):
        """Schedule, allocate registers and produce the :class:`SimdProgram` for format ``fmt``.

        ``stages`` is the PE pipeline (:data:`robocordic.hdl.simd_isa.PE_PIPELINES`): 2 schedules for two-stage
        PEs (MAC results one cycle later), :data:`robocordic.hdl.simd_isa.PIPELINED_STAGES` for the fully
        registered PE (MAC results 7, ADD results 3 cycles after their instruction, see
        :class:`robocordic.hdl.simd_isa.SimdProgram`); ``adder=False`` for a program that leaves the ADD slot
        unused (every addition on the MAC: same integer results, more cycles).  ``peaks`` (the
        ``(input peaks, per-instruction peaks)`` of a provisional run of this builder, see
        :func:`robocordic.sim.bitexact.simd.run_float`) selects formats per quantity
        (:class:`robocordic.gen.program_formats.QuantityFormats`) with ``fmt.width`` bits; ``None`` = ``fmt``
        for every register.
        """
        blocks, outputs = self._with_output_copies(outputs)
        schedule = ListScheduler(blocks, stages, adder, {v.index for v in outputs if v.kind == "temp"},
                                 zero=self.zero).run()
        formats = None
        if peaks is not None:
            W = fmt.width
            formats = QuantityFormats(blocks, schedule[0], schedule[1], peaks, W, 2 * W + ACC_GUARD_BITS, headroom)
        return Assembler(self, outputs, schedule, fmt, stages, formats).program(name, meta)
