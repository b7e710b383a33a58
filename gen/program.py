"""Programs for the SIMD array (:mod:`hdl.simd`), generated from the algorithm and the robot description.

Nothing here is written per robot: :func:`dynamics_program` walks Steps 1-11 of Lee & Chang's
Newton-Euler in base coordinates (the same recurrences as :data:`sim.golden.dynamics.RECURRENCES`)
for whatever links the :class:`gen.robot.Robot` has, and :func:`scan` turns every recurrence into
recursive doubling (``ceil(log2 L)`` network steps when the ``L`` elements fit the ``P`` lanes) or the
p-fold parallel algorithm (PFP, when they do not).

Element layout
--------------
A recurrence of ``n`` elements on ``P`` lanes uses ``s = ceil(n / P)`` *slots* per lane and
``L = ceil(n / s)`` lanes; element ``e`` lives in lane ``e // s``, slot ``e % s`` (PFP block ``j`` =
lane ``j``).  With ``s = 1`` (n <= P) this is one element per PE, the paper's p = n case.
Per-element work (rotation matrices, cross products, inertia products) is issued once per slot;
an element's neighbour (``e - 1`` or ``e + 1``) is in the same lane (slot +- 1) or arrives through the
shuffle network (unit shift) — its boundary lane is masked and takes the boundary value by the merge
rule of :mod:`hdl.simd_isa`.

Scan schedule (forward; backward is the mirror image)
  P3  in-lane serial: ``x[t] = x[t-1] * a[t]`` for ``t = 1 .. s-1``;
  P4  recursive doubling across lanes on slot ``s-1``: step ``k`` lane ``j >= 2**k`` takes
      ``x_{j-2**k}`` through the network (:func:`hdl.shuffle.doubling_sources`);
  P5  fix-up: ``x[t] = y_{j-1} * x[t]`` for ``t < s-1`` with ``y_{j-1}`` the last slot of lane j-1.
Time in operator applications: ``(s - 1) + ceil(log2 L) + (s - 1)`` (the paper's T_p).

sin and cos of the joint angles are **inputs** of the array (computed by the caller, see
:func:`dynamics_inputs`), together with ``d`` (the link offset, the joint variable for prismatic
joints), ``qd`` and ``qdd``.  The CORDIC PE can produce them (circular rotation of (1, 0) by q), but
it is not wired in front of the array yet.

Fixed-point format
------------------
By default all registers share one format ``Q(I, F)`` of ``width`` bits (``formats="per-quantity"``:
each quantity its own, see :func:`dynamics_program` and :meth:`ProgramBuilder._formats`).  :func:`dynamics_program` runs the
generated program in float64 (:func:`sim.bitexact.simd.run_float`) on random states of the robot
(``gen.testrobots.random_states``, angles over the full circle, velocities and accelerations with
standard deviation ``rate_scale``) and sets ``I = 1 + ceil(log2(headroom * peak))``, ``peak`` the
largest magnitude any register takes, ``headroom`` 4 by default; ``F = width - I``.  States far
outside that envelope are flagged by the array's ``overflow`` output, never silently wrong.
"""

from dataclasses import dataclass, replace
import math

import numpy as np

from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.shuffle import doubling_sources, route as shuffle_route, shift_sources
from robocordic.hdl.simd_isa import (ACC_ACC, ACC_C, ACC_GUARD_BITS, ACC_ZERO, Instruction, Layout, SimdProgram,
                                     add_stages_for)

__all__ = ["Layout", "ProgramBuilder", "scan", "OPS", "recurrence_program", "recurrence_inputs",
           "recurrence_outputs", "dynamics_program", "dynamics_inputs", "dynamics_outputs",
           "DEFAULT_WIDTH", "DEFAULT_LANES", "choose_format"]

DEFAULT_WIDTH = 32
DEFAULT_LANES = 8
#: operator name -> (components per element, kind)
#: ``rotprod`` is the matrix product for rotation matrices (det +1): the third column of a product is
#: computed as the cross product of its first two (6 MACs instead of 9), exact in real arithmetic.
OPS = {"vecsum": (3, "sum"), "matsum": (9, "sum"), "matprod": (9, "product"), "rotprod": (9, "rotation")}


class _V:
    """A virtual register: ``kind`` const | input | temp."""
    __slots__ = ("kind", "index", "values")

    def __init__(self, kind, index, values=None):
        self.kind, self.index, self.values = kind, index, values

    def __repr__(self):
        return f"<{self.kind}{self.index}>"


class _Block:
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
    the MAC and ADD slots and allocates registers.

    Operands ``a`` may be ``(value, sources)`` tuples: the value is read through the network with
    lane ``j`` receiving lane ``sources[j]`` (``None`` = identity).
    """

    def __init__(self, lanes):
        self.lanes = lanes
        self.full = (1 << lanes) - 1
        self._consts = {}
        self._const_list = []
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
            v = _V("const", len(self._const_list), key)
            self._consts[key] = v
            self._const_list.append(v)
        return self._consts[key]

    def input(self, name):
        v = _V("input", len(self.inputs), name)
        self.inputs.append(v)
        return v

    def _temp(self):
        self._temps += 1
        return _V("temp", self._temps - 1)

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
        self.blocks.append(_Block(terms=kept, add=add, cneg=bool(cneg and add is not None), mask=mask,
                                  fallback=fallback if mask != self.full else None, rd=rd, adder=adder,
                                  index=len(self.blocks)))
        return rd

    def _mac_ops(self, blk, order):
        """The MAC-slot instructions of ``blk`` with its terms in ``order``."""
        ops = []
        for idx, (sign, av, src, bv) in enumerate(order):
            first, last = idx == 0, idx == len(order) - 1
            has_add = first and blk.add is not None
            c = blk.add if has_add else (blk.fallback if last and blk.fallback is not None else self.zero)
            ops.append(dict(a=av, src=src, b=bv, c=c, rd=blk.rd if last else None,
                            acc_src=(ACC_C if blk.add is not None else ACC_ZERO) if first else ACC_ACC,
                            neg=sign < 0, cneg=bool(blk.cneg and has_add), wb=last, mask=blk.mask, blk=blk,
                            c_is_fallback=last and blk.fallback is not None))
        return ops

    def _schedule(self, blocks, stages, adder=True, outputs=()):
        """List scheduling of ``blocks`` onto the MAC and ADD slots, cycle by cycle.

        Each cycle the ADD slot takes the ready ADD-slot operation with the longest path to the end
        of the program.  Then, if the MAC slot is free, it takes the MAC chain with the longest such
        path that can start now: with its terms ordered by readiness, every term's operands must be
        ready in the cycle the term issues (the accumulator makes a chain contiguous).  An operand may
        also be the result of a ready ADD-slot operation that the chain then books into a free ADD
        slot in time.  Only when no chain can start does the MAC slot take an ADD-slot operation
        (``x * 1.0 + y``, the same integer result).  A MAC result is readable ``stages`` cycles after
        its last instruction issues, an ADD result ``add_stages`` cycles after it issues
        (:func:`hdl.simd_isa.add_stages_for`: 1 for the compact PEs, 3 for the pipelined one).
        Returns the per-cycle slot contents ``(mac_slots, add_slots)`` and the program length.
        ``adder=False`` leaves the ADD slot unused (every operation on the MAC, the machine without
        the adder).  No result in ``outputs`` (temp indices) is written by the ADD slot in the first
        ``stages - add_stages`` cycles (the previous sample's outputs are read then, see
        :class:`hdl.simd_isa.SimdProgram`).
        """
        INF = 1 << 30
        add_stages = add_stages_for(stages)
        early = stages - add_stages       # ADD writes of cycles < early land before the previous outputs are read
        addable = {id(blk): adder and blk.adder is not None for blk in blocks}
        producer = {blk.rd.index: blk for blk in blocks}
        succs = {id(blk): [] for blk in blocks}
        npred = {}
        for blk in blocks:
            preds = {id(producer[v.index]) for v in blk.operands() if v.kind == "temp" and v.index in producer}
            npred[id(blk)] = len(preds)
            for p in preds:
                succs[p].append(blk)
        level = {}
        for blk in reversed(blocks):
            own = add_stages if addable[id(blk)] else len(blk.terms) + stages - 1
            level[id(blk)] = own + max((level[id(s)] for s in succs[id(blk)]), default=0)
        ready = {}
        frontier = {id(blk): blk for blk in blocks if npred[id(blk)] == 0}
        mac_slots, add_slots = [], []

        def rt(v):
            return 0 if v is None or v.kind != "temp" else ready.get(v.index, INF)

        def slot(lst, t):
            while len(lst) <= t:
                lst.append(None)
            return lst[t]

        def done(blk):
            del frontier[id(blk)]
            for s in succs[id(blk)]:
                npred[id(s)] -= 1
                if npred[id(s)] == 0:
                    frontier[id(s)] = s

        def put_add(blk, t):
            x, xsrc, y, y_en = blk.adder
            slot(add_slots, t)
            add_slots[t] = dict(x=x, src=xsrc, y=y, y_en=y_en, rd=blk.rd, mask=blk.mask, blk=blk)
            ready[blk.rd.index] = t + add_stages
            done(blk)

        def mac_plan(blk, t):
            """Term order and ADD-slot bookings with which ``blk`` starts on the MAC at ``t``, or None."""
            if rt(blk.add) > t:
                return None
            booked = {}

            def when(v):
                r = rt(v)
                if r < INF:
                    return r
                pb = producer.get(v.index)
                if pb is None or not addable[id(pb)] or id(pb) not in frontier:
                    return INF
                if id(pb) not in booked:
                    c = max(rt(pb.adder[0]), rt(pb.adder[2]), t + 1)
                    if c >= INF:
                        return INF
                    while (slot(add_slots, c) is not None or c in booked.values()
                           or (c < early and pb.rd.index in outputs)):
                        c += 1
                    booked[id(pb)] = c
                return booked[id(pb)] + add_stages

            timed = sorted(((max(when(term[1]), when(term[3])), i, term) for i, term in enumerate(blk.terms)),
                           key=lambda e: e[:2])
            if any(r > t + i for i, (r, _, _) in enumerate(timed)):
                return None
            if blk.fallback is not None and when(blk.fallback) > t + len(timed) - 1:
                return None
            return [term for _, _, term in timed], booked

        t = 0
        mac_free = 0
        while frontier:
            cand = sorted(frontier.values(), key=lambda blk: (-level[id(blk)], blk.index))
            if slot(add_slots, t) is None:
                pick = next((blk for blk in cand if addable[id(blk)] and rt(blk.adder[0]) <= t
                             and rt(blk.adder[2]) <= t and not (t < early and blk.rd.index in outputs)),
                            None)
                if pick is not None:
                    put_add(pick, t)
                    cand = sorted(frontier.values(), key=lambda blk: (-level[id(blk)], blk.index))
            if t >= mac_free:
                plan = None
                for blk in cand:
                    if not addable[id(blk)]:
                        got = mac_plan(blk, t)
                        if got is not None:
                            plan = (blk,) + got
                            break
                if plan is None:           # nothing to multiply: help with an addition
                    for blk in cand:
                        if addable[id(blk)] and rt(blk.adder[0]) <= t and rt(blk.adder[2]) <= t:
                            plan = (blk, blk.terms, {})
                            break
                if plan is not None:
                    blk, order, booked = plan
                    ops = self._mac_ops(blk, order)
                    for i, op in enumerate(ops):
                        slot(mac_slots, t + i)
                        mac_slots[t + i] = op
                    mac_free = t + len(ops)
                    ready[blk.rd.index] = t + len(ops) - 1 + stages
                    done(blk)
                    for pid, c in booked.items():
                        put_add(next(b for b in blocks if id(b) == pid), c)
            t += 1
            if t > 100 * (len(blocks) + 10):
                raise AssertionError("scheduler made no progress")
        length = max(len(mac_slots), max((i + 1 for i, op in enumerate(add_slots) if op is not None), default=0), 1)
        mac_slots += [None] * (length - len(mac_slots))
        add_slots += [None] * (length - len(add_slots))
        return mac_slots, add_slots, length

    def _formats(self, blocks, mac_slots, add_slots, peaks, width, acc_width, headroom):
        """Formats per quantity from the float peaks of a provisional run of the same schedule.

        Values that a merge or an ADD-slot operation combines without a shift (a result and its
        fallback; ``x``, ``y`` and the result of an addition) share one format (union-find); each
        group gets ``I = 1 + ceil(log2(headroom * peak))`` integer bits (at least 1), ``F = W - I``.
        Constants used as multiplier operands or as a chain's base get a format of their own (the
        most fraction bits their values allow).  Each MAC chain gets the accumulator fraction
        position ``F_acc = acc_width - I_acc`` from the peak of its accumulator (same headroom),
        not beyond what its terms need.  Returns ``(group_frac(value), const_frac(values), f_acc)``.
        """
        reg_peak, pc_peak = peaks
        parent = {}

        def key(v):
            return (v.kind, v.index)

        def find(k):
            parent.setdefault(k, k)
            while parent[k] != k:
                parent[k] = parent[parent[k]]
                k = parent[k]
            return k

        def union(u, v):
            ru, rv = find(u), find(v)
            if ru != rv:
                parent[ru] = rv

        const_need = {}           # value key -> consts whose codes must be in its group's format
        peak = {}
        for t, op in enumerate(mac_slots):
            if op is not None and op["rd"] is not None:
                peak[key(op["rd"])] = pc_peak.get(("mac", t), 0.0)
        for t, op in enumerate(add_slots):
            if op is not None:
                peak[key(op["rd"])] = pc_peak.get(("add", t), 0.0)
        peak.update(reg_peak)     # inputs
        on_add = {id(op["blk"]) for op in add_slots if op is not None}
        for blk in blocks:
            linked = [blk.fallback] if blk.fallback is not None else []
            if id(blk) in on_add:
                linked += [blk.adder[0], blk.adder[2]]
            for v in linked:
                if v.kind == "const":
                    const_need.setdefault(key(blk.rd), []).append(v)
                else:
                    union(key(blk.rd), key(v))
        group_peak = {}
        for k, pk in peak.items():
            r = find(k)
            group_peak[r] = max(group_peak.get(r, 0.0), pk)
        for k, consts in const_need.items():
            r = find(k)
            group_peak[r] = max([group_peak.get(r, 0.0)] + [abs(x) for v in consts for x in v.values])

        def int_bits(top):
            return max(1, 1 + math.ceil(math.log2(headroom * top))) if top > 0 else 1

        def fits(values, frac):
            return all(abs(round(x * 2.0 ** frac)) < (1 << (width - 1)) for x in values)

        group_frac = {}
        for r, top in group_peak.items():
            frac = width - int_bits(top)
            consts = [v for k, cs in const_need.items() if find(k) == r for v in cs]
            while frac > 0 and not all(fits(v.values, frac) for v in consts):
                frac -= 1
            group_frac[r] = frac

        def frac_of(v):
            return group_frac.get(find(key(v)), width - 1)

        def const_frac(values):
            top = max(abs(x) for x in values)
            if top == 0:
                return width - 1
            frac = min(width - 1, width - (2 + math.floor(math.log2(top))))
            while frac > 0 and not fits(values, frac):
                frac -= 1
            return frac

        def use_frac(v):       # a multiplier operand or a chain's base
            return const_frac(v.values) if v.kind == "const" else frac_of(v)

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
            terms = max(use_frac(a) + use_frac(b) for _, a, _, b in blk.terms)
            rd = frac_of(blk.rd)
            base = use_frac(blk.add) if blk.add is not None else 0
            frac = min(acc_width - int_bits(acc_peak[id(blk)]), max(terms, base, rd + 1))
            f_acc[id(blk)] = max(frac, base, rd)
        return frac_of, const_frac, f_acc

    def finish(self, fmt, outputs, name="program", meta=None, stages=1, adder=True, peaks=None, headroom=4.0):
        """Schedule, allocate registers and produce the :class:`SimdProgram` for format ``fmt``.

        ``stages`` is the PE pipeline (:data:`hdl.simd_isa.PE_PIPELINES`): 2 schedules for two-stage
        PEs (MAC results one cycle later), :data:`hdl.simd_isa.PIPELINED_STAGES` for the fully
        registered PE (MAC results 7, ADD results 3 cycles after their instruction, see
        :class:`hdl.simd_isa.SimdProgram`); ``adder=False`` for a program that leaves the ADD slot
        unused (every addition on the MAC: same integer results, more cycles).  ``peaks`` (the
        ``(input peaks, per-instruction peaks)`` of a provisional run of this builder, see
        :func:`sim.bitexact.simd.run_float`) selects formats per quantity (:meth:`_formats`) with
        ``fmt.width`` bits; ``None`` = ``fmt`` for every register.
        """
        blocks = list(self.blocks)
        outputs = list(outputs)
        for i, v in enumerate(outputs):
            if v.kind == "input":      # the next sample overwrites the inputs: copy to a working register
                if v.index not in self._copies:
                    rd = self._temp()
                    self._copies[v.index] = _Block(terms=[(1, v, None, self.one)], add=None, cneg=False,
                                                   mask=self.full, fallback=None, rd=rd,
                                                   adder=(v, None, self.zero, False), index=None)
                blk = self._copies[v.index]
                blocks.append(blk)
                outputs[i] = blk.rd
        for i, blk in enumerate(blocks):
            blk.index = i
        mac_slots, add_slots, length = self._schedule(blocks, stages, adder,
                                                      {v.index for v in outputs if v.kind == "temp"})
        n_in = len(self.inputs)
        W, F = fmt.width, fmt.frac
        acc_width = 2 * W + ACC_GUARD_BITS
        if peaks is not None:
            frac_of, const_frac, f_acc = self._formats(blocks, mac_slots, add_slots, peaks, W, acc_width,
                                                       headroom)
        else:
            frac_of = lambda v: F
            const_frac = lambda values: F
            f_acc = {id(blk): 2 * F for blk in blocks}

        # Constant registers: one per (constant, format) in use; with one format, all in order.
        const_rows, const_addr = [], {}

        def caddr(v, frac):
            if self.is_zero(v):
                frac = F if peaks is None else W - 1
            k = (v.index, frac)
            if k not in const_addr:
                const_addr[k] = len(const_rows)
                const_rows.append((v.values, frac))
            return const_addr[k]

        caddr(self.zero, F)
        if peaks is None:
            for v in self._const_list:
                caddr(v, F)

        def use_addr_frac(v, frac=None):
            """Address of ``v`` as an operand and the fraction bits it carries there; ``frac`` forces
            the format of a constant (merges and additions take their result's format)."""
            if v.kind == "const":
                f = const_frac(v.values) if frac is None else frac
                return ("const", caddr(v, f)), f
            return (v.kind, v.index), frac_of(v)

        # Pass 1: operand formats and shifts, constant registers in use.
        emitted = []
        for t in range(length):
            mac, add = mac_slots[t], add_slots[t]
            e = {}
            if mac is not None:
                blk = mac["blk"]
                rd_frac = frac_of(blk.rd)
                fa = f_acc[id(blk)]
                (ka, fa_), (kb, fb_) = use_addr_frac(mac["a"]), use_addr_frac(mac["b"])
                kc, fc = use_addr_frac(mac["c"], rd_frac if mac["c_is_fallback"] else None)
                shift = fa_ + fb_ - fa
                e["mac"] = dict(a=ka, b=kb, c=kc, pshl=max(0, -shift), pshr=max(0, shift),
                                cshl=fa - fc if mac["acc_src"] == ACC_C else fa - rd_frac, rsh=fa - rd_frac)
            if add is not None:
                rd_frac = frac_of(add["rd"])
                e["add"] = dict(x=use_addr_frac(add["x"], rd_frac)[0], y=use_addr_frac(add["y"], rd_frac)[0])
            emitted.append(e)
        n_const = len(const_rows)

        # Register allocation over cycles: a temp occupies its register from its write (end of
        # cycle w) through its last read; outputs get registers of their own (they stay readable
        # until the next sample's program writes them, at its end).
        write, last_read = {}, {}
        for t in range(length):
            mac, add = mac_slots[t], add_slots[t]
            reads = []
            if mac is not None:
                reads += [mac["a"], mac["b"], mac["c"]]
                if mac["rd"] is not None:
                    write[mac["rd"].index] = t + stages - 1
            if add is not None:
                reads += [add["x"], add["y"]]
                write[add["rd"].index] = t + add_stages_for(stages) - 1
            for v in reads:
                if v.kind == "temp":
                    last_read[v.index] = max(last_read.get(v.index, -1), t)
        out_temps = []
        for v in outputs:
            if v.kind == "temp" and v.index not in out_temps:
                out_temps.append(v.index)
        phys = {tmp: k for k, tmp in enumerate(out_temps)}
        n_phys = len(out_temps)
        import heapq
        busy = []            # (free from cycle, register)
        free = []
        for tmp in sorted((tmp for tmp in write if tmp not in phys), key=lambda tmp: (write[tmp], tmp)):
            w = write[tmp]
            while busy and busy[0][0] <= w:
                heapq.heappush(free, heapq.heappop(busy)[1])
            if free:
                reg = heapq.heappop(free)
            else:
                reg, n_phys = n_phys, n_phys + 1
            phys[tmp] = reg
            heapq.heappush(busy, (max(last_read.get(tmp, w + 1), w + 1), reg))

        def addr(v):
            if isinstance(v, tuple):
                kind, index = v
                if kind == "const":
                    return index
                v = _V(kind, index)
            if v.kind == "const":
                return caddr(v, F if peaks is None else const_frac(v.values))
            if v.kind == "input":
                return n_const + v.index
            return n_const + n_in + phys[v.index]

        routes = [SimdProgram.identity_route(self.lanes)]
        route_index = {None: 0}

        def route_of(src):
            if src not in route_index:
                route_index[src] = len(routes)
                routes.append(shuffle_route(list(src)))
            return route_index[src]

        code = []
        counts = {"multiply": 0, "mac_add_or_merge": 0, "mac_idle": 0, "adder": 0}
        shifts = dict(pshl=0, pshr=0, cshl=F, rsh=F)
        for t in range(length):
            mac, add = mac_slots[t], add_slots[t]
            e = emitted[t]
            fields = {"a": 0, "b": 0}          # an idle MAC slot: 0 * 0, no write
            if mac is not None:
                m = e["mac"]
                shifts = {k: m[k] for k in ("pshl", "pshr", "cshl", "rsh")}
                fields.update(a=addr(m["a"]), b=addr(m["b"]), c=addr(m["c"]),
                              rd=addr(mac["rd"]) if mac["rd"] is not None else 0, route=route_of(mac["src"]),
                              acc_src=mac["acc_src"], neg=mac["neg"], cneg=mac["cneg"], wb=mac["wb"],
                              mask=mac["mask"])
                trivial = (self.is_zero(mac["a"]) or self.is_zero(mac["b"]) or mac["a"] is self.one
                           or mac["b"] is self.one)
                counts["mac_add_or_merge" if trivial else "multiply"] += 1
            else:
                counts["mac_idle"] += 1
            fields.update(shifts)              # an idle slot repeats the shifts (no shifter for it)
            if add is not None:
                fields.update(add_x=addr(e["add"]["x"]), add_y=addr(e["add"]["y"]), add_rd=addr(add["rd"]),
                              add_route=route_of(add["src"]), add_y_en=add["y_en"], add_wb=True,
                              add_mask=add["mask"])
                counts["adder"] += 1
            code.append(Instruction(**fields))
        constants = tuple(tuple(int(FixedFormat(W, frac).to_int(values[j], name="program constant"))
                                for values, frac in const_rows) for j in range(self.lanes))
        meta = dict(meta or {})
        counts["instructions"] = length
        meta["cycle_breakdown"] = counts
        extra = {}
        if peaks is not None:
            extra = dict(const_fracs=tuple(frac for _, frac in const_rows),
                         input_fracs=tuple(frac_of(v) for v in self.inputs),
                         output_fracs=tuple(frac_of(v) if v.kind != "const" else
                                            (W - 1 if self.is_zero(v) else const_frac(v.values)) for v in outputs))
            fr = extra["input_fracs"] + extra["output_fracs"] + extra["const_fracs"]
            meta["formats"] = {"mode": "per-quantity", "width": W, "frac_min": min(fr), "frac_max": max(fr),
                               "inputs": list(extra["input_fracs"]), "outputs": list(extra["output_fracs"])}
        program = SimdProgram(lanes=self.lanes, fmt=fmt, constants=constants, n_inputs=n_in,
                              n_temps=max(1, n_phys), outputs=tuple(addr(v) for v in outputs),
                              routes=tuple(routes), code=tuple(code), name=name, meta=meta, stages=stages,
                              **extra)
        # cycles per sample = multiply + MAC slot adding/merging + MAC idle + input/output
        counts["io"] = program.period - length
        counts["overhead"] = program.period - counts["multiply"]
        return program


# ------------------------------------------------------------------------------------------------
# Associative operators and the scan


def _remote(value, src):
    return value if src is None else (value, src)


def combine(b, kind, left, right, mask, fallback, left_src=None, right_src=None):
    """One application of the operator to component lists (3 or 9 values), in one set of lanes.

    At most one side comes through the network (``*_src``); the result is ``fallback`` in masked lanes.
    """
    if left_src is not None and right_src is not None:
        raise ValueError("only operand a passes through the network")
    if kind == "sum":
        out = []
        for k in range(len(left)):
            if right_src is not None:
                a, add = (right[k], right_src), left[k]
            elif left_src is not None:
                a, add = (left[k], left_src), right[k]
            elif fallback[k] is left[k]:
                a, add = right[k], left[k]
            else:
                a, add = left[k], right[k]
            out.append(b.chain([(1, a, b.one)], add=add, mask=mask, fallback=fallback[k]))
        return out
    out = [None] * 9
    columns = range(2) if kind == "rotation" else range(3)
    for r in range(3):
        for c in columns:
            terms = []
            for k in range(3):
                lv, rv = left[3 * r + k], right[3 * k + c]
                if left_src is not None:
                    terms.append((1, (lv, left_src), rv))
                elif right_src is not None:
                    terms.append((1, (rv, right_src), lv))
                else:
                    terms.append((1, lv, rv))
            out[3 * r + c] = b.chain(terms, mask=mask, fallback=fallback[3 * r + c])
    if kind == "rotation":
        # column 2 = column 0 x column 1 of the product (a rotation); masked lanes merge the fallback
        for r in range(3):
            r1, r2 = (r + 1) % 3, (r + 2) % 3
            out[3 * r + 2] = b.chain([(1, out[3 * r1], out[3 * r2 + 1]), (-1, out[3 * r2], out[3 * r1 + 1])],
                                     mask=mask, fallback=fallback[3 * r + 2])
    return out


def scan(b, layout, x, op, direction, trace=None):
    """Solve a recurrence: ``x`` is a list over slots of component lists; returns the solution.

    ``trace`` (a list) receives one entry per operator step ``(phase, [(lane, out, left, right)])``
    with segments of element positions, in the format of :mod:`sim.golden.recurrence`.
    """
    ncomp, kind = OPS[op]
    s, L, P = layout.slots, layout.used_lanes, layout.lanes
    x = [list(c) for c in x]
    seg = {(j, t): (e, e) for j in range(P) for t in range(s)
           if (e := layout.element(j, t)) is not None}

    def record(phase, updates):
        if trace is not None and updates:
            trace.append((phase, updates))

    def lanes_of(mask):
        return [j for j in range(P) if (mask >> j) & 1]

    steps = max(0, math.ceil(math.log2(L))) if L > 1 else 0
    if direction == "forward":
        for t in range(1, s):
            mask = layout.mask(t)
            x[t] = combine(b, kind, x[t - 1], x[t], mask, x[t])
            ups = []
            for j in lanes_of(mask):
                ups.append((j, (seg[j, t - 1][0], seg[j, t][1]), seg[j, t - 1], seg[j, t]))
            for j, out, _, _ in ups:
                seg[j, t] = out
            record("P3", ups)
        last = s - 1
        for k in range(steps):
            src = doubling_sources(P, k, "forward")
            mask = 0
            for j in range(1 << k, L):
                if layout.element(j, last) is not None:
                    mask |= 1 << j
            x[last] = combine(b, kind, x[last], x[last], mask, x[last], left_src=src)
            ups = [(j, (seg[src[j], last][0], seg[j, last][1]), seg[src[j], last], seg[j, last])
                   for j in lanes_of(mask)]
            for j, out, _, _ in ups:
                seg[j, last] = out
            record(f"D{k + 1}", ups)
        src1 = shift_sources(P, 1)
        for t in range(s - 1):
            mask = 0
            for j in range(1, L):
                if layout.element(j, t) is not None:
                    mask |= 1 << j
            if not mask:
                continue
            x[t] = combine(b, kind, x[last], x[t], mask, x[t], left_src=src1)
            ups = [(j, (seg[j - 1, last][0], seg[j, t][1]), seg[j - 1, last], seg[j, t]) for j in lanes_of(mask)]
            for j, out, _, _ in ups:
                seg[j, t] = out
            record("P5", ups)
    elif direction == "backward":
        for t in range(s - 2, -1, -1):
            mask = layout.mask(t + 1)
            x[t] = combine(b, kind, x[t], x[t + 1], mask, x[t])
            ups = [(j, (seg[j, t][0], seg[j, t + 1][1]), seg[j, t], seg[j, t + 1]) for j in lanes_of(mask)]
            for j, out, _, _ in ups:
                seg[j, t] = out
            record("P3", ups)
        for k in range(steps):
            src = doubling_sources(P, k, "backward")
            mask = 0
            for j in range(L - (1 << k)):
                mask |= 1 << j
            x[0] = combine(b, kind, x[0], x[0], mask, x[0], right_src=src)
            ups = [(j, (seg[j, 0][0], seg[src[j], 0][1]), seg[j, 0], seg[src[j], 0]) for j in lanes_of(mask)]
            for j, out, _, _ in ups:
                seg[j, 0] = out
            record(f"D{k + 1}", ups)
        srcm = shift_sources(P, -1)
        for t in range(1, s):
            mask = 0
            for j in range(L - 1):
                if layout.element(j, t) is not None:
                    mask |= 1 << j
            if not mask:
                continue
            x[t] = combine(b, kind, x[t], x[0], mask, x[t], right_src=srcm)
            ups = [(j, (seg[j, t][0], seg[j + 1, 0][1]), seg[j, t], seg[j + 1, 0]) for j in lanes_of(mask)]
            for j, out, _, _ in ups:
                seg[j, t] = out
            record("P5", ups)
    else:
        raise ValueError(f"direction must be 'forward' or 'backward', not {direction!r}")
    if trace is not None:
        trace.append(("outputs", [seg[layout.place(e)] for e in range(layout.n)]))
    return x


def trace_dict(layout, direction, trace):
    """The schedule :func:`scan` emitted, in the ``robocordic.trace/1`` format (for validation)."""
    steps = [{"phase": ph, "ops": [{"pe": j, "out": list(o), "left": list(l), "right": list(r)}
                                   for j, o, l, r in ups]} for ph, ups in trace if ph != "outputs"]
    outputs = [list(o) for o in trace[-1][1]]
    algorithm = "doubling" if layout.slots == 1 else "pfp"
    return {"format": "robocordic.trace/1", "algorithm": algorithm, "processors": layout.lanes,
            "length": layout.n, "direction": direction, "steps": steps, "outputs": outputs}


# ------------------------------------------------------------------------------------------------
# Formats


def choose_format(peak, width, headroom=4.0):
    """``Q(I, width - I)`` with ``I = 1 + ceil(log2(headroom * peak))`` (at least 2: 1.0 must fit)."""
    if not isinstance(width, int) or not 8 <= width <= 40:
        raise ValueError(f"width must be an integer in 8..40, not {width!r}")
    int_bits = max(2, 1 + math.ceil(math.log2(max(headroom * peak, 1.0))))
    if int_bits >= width:
        raise ValueError(f"width {width} leaves no fraction bits for values up to {peak:.3g}")
    return FixedFormat(width, width - int_bits)


_PROVISIONAL = FixedFormat(62, 30)


# ------------------------------------------------------------------------------------------------
# Standalone recurrences


def _rec_builder(op, direction, n, lanes):
    if op not in OPS:
        raise ValueError(f"op must be one of {tuple(OPS)}, not {op!r}")
    layout = Layout(n, lanes)
    b = ProgramBuilder(lanes)
    ncomp = OPS[op][0]
    x = [[b.input(f"e{t}_{k}") for k in range(ncomp)] for t in range(layout.slots)]
    trace = []
    sol = scan(b, layout, x, op, direction, trace)
    outs = [v for t in range(layout.slots) for v in sol[t]]
    return b, layout, outs, trace


def recurrence_program(op, direction, n, lanes=DEFAULT_LANES, width=DEFAULT_WIDTH, fmt=None, peak=None, stages=1,
                       adder=True):
    """Program solving one recurrence of ``n`` elements (operator ``op``) per sample.

    ``fmt`` default: from ``peak`` (the largest |element| expected; default 1.0) and the worst-case
    growth of the operator over ``n`` elements (x n for sums, unit norm assumed for products).
    """
    b, layout, outs, trace = _rec_builder(op, direction, n, lanes)
    if fmt is None:
        peak = 1.0 if peak is None else float(peak)
        grow = n if OPS[op][1] == "sum" else 3.0
        fmt = choose_format(peak * grow, width, headroom=2.0)
    meta = {"kind": "recurrence", "op": op, "direction": direction, "n": n, "slots": layout.slots,
            "used_lanes": layout.used_lanes, "trace": trace_dict(layout, direction, trace)}
    return b.finish(fmt, outs, name=f"{op}_{direction}_{n}", meta=meta, stages=stages, adder=adder)


def recurrence_inputs(program, elements):
    """Real elements ``(N, n, 3)`` or ``(N, n, 3, 3)`` -> input codes ``(N, lanes, n_inputs)``."""
    op, n = program.meta["op"], program.meta["n"]
    ncomp = OPS[op][0]
    arr = np.asarray(elements, dtype=np.float64)
    want = (n, 3) if ncomp == 3 else (n, 3, 3)
    if arr.ndim != 1 + len(want) or arr.shape[1:] != want:
        raise ValueError(f"elements for {op} must have shape (N, {', '.join(map(str, want))}), not {arr.shape}")
    N = arr.shape[0]
    flat = arr.reshape(N, n, ncomp)
    layout = Layout(n, program.lanes)
    real = np.zeros((N, program.lanes, program.n_inputs))
    for e in range(n):
        j, t = layout.place(e)
        real[:, j, t * ncomp:(t + 1) * ncomp] = flat[:, e, :]
    return program.input_codes(real, name="recurrence element")


def recurrence_outputs(program, outputs):
    """Output codes ``(N, lanes, n_outputs)`` -> real solution in the element shape."""
    op, n = program.meta["op"], program.meta["n"]
    ncomp = OPS[op][0]
    layout = Layout(n, program.lanes)
    outputs = np.asarray(outputs)
    N = outputs.shape[0]
    res = np.zeros((N, n, ncomp))
    for e in range(n):
        j, t = layout.place(e)
        res[:, e, :] = program.output_values(outputs[:, j, :])[:, t * ncomp:(t + 1) * ncomp]
    return res.reshape((N, n, 3) if ncomp == 3 else (N, n, 3, 3))


# ------------------------------------------------------------------------------------------------
# Newton-Euler in base coordinates

#: Input registers per slot, in this order.
DYN_INPUTS = ("cos_theta", "sin_theta", "d", "qd", "qdd")


def _cross_terms(u, v, k, u_src=None):
    """Terms of ``(u x v)_k`` as ``(sign, a, b)`` with ``a`` from ``u`` (possibly remote)."""
    i1, i2 = (k + 1) % 3, (k + 2) % 3
    return [(1, _remote(u[i1], u_src), v[i2]), (-1, _remote(u[i2], u_src), v[i1])]


_OPERATOR_NAMES = {"matrix_product": "matprod", "vector_sum": "vecsum"}


def _recurrence_scan(b, layout, spec_name, elements, schedules):
    """Scan one NE recurrence with the operator and direction of ``sim.golden.dynamics.RECURRENCES``.

    The golden model's ``p_ddot``, ``force`` and ``moment`` have one boundary element more
    (``pdd_0``, ``f_{n+1}``, ``n_{n+1}``); here it is folded into the first / last element, so every
    recurrence has n elements, one per joint.
    """
    from robocordic.sim.golden.dynamics import RECURRENCES
    spec = {r.name: r for r in RECURRENCES}[spec_name]
    trace = []
    # 0R_i are rotations: their products need only two columns multiplied out
    op = "rotprod" if spec_name == "rotation" else _OPERATOR_NAMES[spec.operator]
    out = scan(b, layout, elements, op, spec.direction, trace)
    schedules[spec_name] = trace_dict(layout, spec.direction, trace)
    return out


def _dyn_builder(robot, lanes, external=False):
    n = robot.n
    schedules = {}
    if lanes < 1:
        raise ValueError("lanes must be >= 1")
    layout = Layout(n, lanes)
    s, P = layout.slots, lanes
    b = ProgramBuilder(lanes)
    links = robot.links
    rev = lambda e: links[e].joint == "revolute"
    pri = lambda e: links[e].joint == "prismatic"
    has_pri = any(pri(e) for e in range(n))
    ZERO, ONE = b.zero, b.one
    src_prev, src_next = shift_sources(P, 1), shift_sources(P, -1)

    def lconst(t, fn):
        return b.const([fn(links[e]) if (e := layout.element(j, t)) is not None else 0.0 for j in range(P)])

    def prev(vec, t):
        """``(values, sources)`` of element e-1 for slot t (components list)."""
        return (vec[t - 1], None) if t > 0 else (vec[s - 1], src_prev)

    def nxt(vec, t):
        return (vec[t + 1], None) if t < s - 1 else (vec[0], src_next)

    def hasprev(t):
        return layout.mask(t, lambda e: e > 0)

    def hasnext(t):
        return layout.mask(t, lambda e: e < n - 1)

    inp = [{name: b.input(f"{name}{t}") for name in DYN_INPUTS} for t in range(s)]
    # f_{n+1}, n_{n+1} (the load on the environment, base coordinates): 6 inputs read by the PE
    # holding the last joint; folded into that joint's force and moment elements.
    ext = [b.input(f"ext{k}") for k in range(6)] if external else None
    last_lane, last_slot = layout.place(n - 1)

    def fold_ext(elements, offset):
        if ext is None:
            return elements
        out = [list(c) for c in elements]
        out[last_slot] = [b.chain([(1, ext[offset + k], ONE)], add=elements[last_slot][k], mask=1 << last_lane,
                                  fallback=elements[last_slot][k]) for k in range(3)]
        return out

    # Joint-type split of the rates (skipped for all-revolute robots).
    qd_rev, qdd_rev, qd_pri, qdd_pri = [], [], [], []
    for t in range(s):
        if has_pri:
            mr, mp = layout.mask(t, rev), layout.mask(t, pri)
            qd_rev.append(b.chain([(1, inp[t]["qd"], ONE)], mask=mr) if mr else ZERO)
            qdd_rev.append(b.chain([(1, inp[t]["qdd"], ONE)], mask=mr) if mr else ZERO)
            qd_pri.append(b.chain([(1, inp[t]["qd"], ONE)], mask=mp) if mp else ZERO)
            qdd_pri.append(b.chain([(1, inp[t]["qdd"], ONE)], mask=mp) if mp else ZERO)
        else:
            qd_rev.append(inp[t]["qd"])
            qdd_rev.append(inp[t]["qdd"])
            qd_pri.append(ZERO)
            qdd_pri.append(ZERO)

    # Step 0: link rotation iR_{i-1}... (i-1)R_i = Rz(theta) Rx(alpha), and ip*_i = (a, d sa, d ca).
    Rl, pl = [], []
    for t in range(s):
        c, sn = inp[t]["cos_theta"], inp[t]["sin_theta"]
        ca = lconst(t, lambda lk: math.cos(lk.alpha))
        sa = lconst(t, lambda lk: math.sin(lk.alpha))
        Rl.append([c, b.chain([(-1, sn, ca)]), b.chain([(1, sn, sa)]),
                   sn, b.chain([(1, c, ca)]), b.chain([(-1, c, sa)]),
                   ZERO, sa, ca])
        mp = layout.mask(t, pri)
        p1c = lconst(t, lambda lk: lk.d * math.sin(lk.alpha) if lk.joint == "revolute" else 0.0)
        p2c = lconst(t, lambda lk: lk.d * math.cos(lk.alpha) if lk.joint == "revolute" else 0.0)
        if mp:
            p1 = b.chain([(1, inp[t]["d"], sa)], mask=mp, fallback=p1c)
            p2 = b.chain([(1, inp[t]["d"], ca)], mask=mp, fallback=p2c)
        else:
            p1, p2 = p1c, p2c
        pl.append([lconst(t, lambda lk: lk.a), p1, p2])

    # Step 1: 0R_i (matrix-product recurrence).
    R = _recurrence_scan(b, layout, "rotation", Rl, schedules)
    z = [[R[t][2], R[t][5], R[t][8]] for t in range(s)]

    # Step 2: p*_i, s_i (base coordinates).
    p, sb = [], []
    for t in range(s):
        com = [lconst(t, lambda lk, k=k: float(lk.com[k])) for k in range(3)]
        p.append([b.chain([(1, R[t][3 * r + k], pl[t][k]) for k in range(3)]) for r in range(3)])
        sb.append([b.chain([(1, R[t][3 * r + k], com[k]) for k in range(3)]) for r in range(3)])

    # z_{i-1} as a local value where prismatic joints need it.
    zp = []
    for t in range(s):
        if has_pri:
            zv, src = prev(z, t)
            zp.append([b.chain([(1, _remote(zv[k], src), ONE)], mask=hasprev(t),
                               fallback=(ZERO, ZERO, ONE)[k]) for k in range(3)])
        else:
            zp.append(None)

    # Step 3: omega.
    b3 = []
    for t in range(s):
        if has_pri:
            b3.append([b.chain([(1, zp[t][k], qd_rev[t])]) for k in range(3)])
        else:
            zv, src = prev(z, t)
            b3.append([b.chain([(1, _remote(zv[k], src), qd_rev[t])], mask=hasprev(t),
                               fallback=(ZERO, ZERO, qd_rev[t])[k]) for k in range(3)])
    w = _recurrence_scan(b, layout, "omega", b3, schedules)

    # Step 4: omega dot.
    b4 = []
    for t in range(s):
        wv, wsrc = prev(w, t)
        comps = []
        for k in range(3):
            if has_pri:
                first = (1, zp[t][k], qdd_rev[t])
            else:
                zv, zsrc = prev(z, t)
                first = (1, _remote(zv[k], zsrc), qdd_rev[t])
            terms = [first] + _cross_terms(wv, b3[t], k, wsrc)
            comps.append(b.chain(terms, mask=hasprev(t), fallback=(ZERO, ZERO, qdd_rev[t])[k]))
        b4.append(comps)
    wd = _recurrence_scan(b, layout, "omega_dot", b4, schedules)

    # Step 5: W = [wd]x + [w]x[w]x, linear acceleration.
    Wm = []
    for t in range(s):
        wt, wdt = w[t], wd[t]
        M = [None] * 9
        for k in range(3):
            o1, o2 = (k + 1) % 3, (k + 2) % 3
            M[4 * k] = b.chain([(-1, wt[o1], wt[o1]), (-1, wt[o2], wt[o2])])
        # off-diagonal: W_rc = w_r w_c -+ wd_k ; W_01 = w0 w1 - wd2, W_10 = w0 w1 + wd2, ...
        for (r, c_, k, sign) in ((0, 1, 2, -1), (1, 0, 2, 1), (0, 2, 1, 1), (2, 0, 1, -1),
                                 (1, 2, 0, -1), (2, 1, 0, 1)):
            M[3 * r + c_] = b.chain([(1, wt[r], wt[c_])], add=wdt[k], cneg=sign < 0)
        Wm.append(M)
    b5 = []
    for t in range(s):
        g = [b.const([(-float(robot.gravity[k]) if layout.element(j, t) == 0 else 0.0) for j in range(P)])
             for k in range(3)]
        comps = []
        if has_pri and layout.mask(t, pri):
            qd2 = b.chain([(1, qd_pri[t], ONE)], add=qd_pri[t])
            vpr = [b.chain([(1, zp[t][k], qd2)]) for k in range(3)]
        else:
            vpr = None
        for k in range(3):
            terms = [(1, Wm[t][3 * k + c_], p[t][c_]) for c_ in range(3)]
            if vpr is not None:
                terms += [(1, zp[t][k], qdd_pri[t])] + _cross_terms(w[t], vpr, k)
            comps.append(b.chain(terms, add=g[k]))
        b5.append(comps)
    pdd = _recurrence_scan(b, layout, "p_ddot", b5, schedules)

    # Steps 6-7: centre-of-mass acceleration, force.
    F = []
    for t in range(s):
        m = lconst(t, lambda lk: lk.mass)
        rdd = [b.chain([(1, Wm[t][3 * k + c_], sb[t][c_]) for c_ in range(3)], add=pdd[t][k]) for k in range(3)]
        F.append([b.chain([(1, rdd[k], m)]) for k in range(3)])

    # Step 8: N = R (J iwd + iw x (J iw)), iw = R^T w.
    N = []
    for t in range(s):
        I6 = [lconst(t, lambda lk, k=k: float(lk.inertia6[k])) for k in range(6)]  # xx yy zz xy yz xz
        xx, yy, zz, xy, yz, xz = I6
        J = [xx, xy, xz, xy, yy, yz, xz, yz, zz]
        iw = [b.chain([(1, R[t][3 * r + k], w[t][r]) for r in range(3)]) for k in range(3)]
        iwd = [b.chain([(1, R[t][3 * r + k], wd[t][r]) for r in range(3)]) for k in range(3)]
        h = [b.chain([(1, J[3 * k + c_], iw[c_]) for c_ in range(3)]) for k in range(3)]
        iN = [b.chain([(1, J[3 * k + c_], iwd[c_]) for c_ in range(3)] + _cross_terms(iw, h, k)) for k in range(3)]
        N.append([b.chain([(1, R[t][3 * k + c_], iN[c_]) for c_ in range(3)]) for k in range(3)])

    # Step 9: force recurrence (backward).
    Fe = fold_ext(F, 0)
    f = _recurrence_scan(b, layout, "force", Fe, schedules)

    # Step 10: moment elements and recurrence (backward).  The paper's
    # b_i = N_i + (p*_i + s_i) x F_i + p*_i x f_{i+1} is evaluated as N_i + s_i x F_i + p*_i x f_i
    # (f_i = F_i + f_{i+1} is already solved): the same value, all operands local, 3 fewer cycles.
    b10 = []
    for t in range(s):
        t10 = [b.chain(_cross_terms(sb[t], F[t], k), add=N[t][k]) for k in range(3)]
        b10.append([b.chain(_cross_terms(p[t], f[t], k), add=t10[k]) for k in range(3)])
    b10e = fold_ext(b10, 3)
    nm = _recurrence_scan(b, layout, "moment", b10e, schedules)

    # Step 11: torques / forces.
    tau = []
    for t in range(s):
        if has_pri:
            mr, mp = layout.mask(t, rev), layout.mask(t, pri)
            tr = b.chain([(1, zp[t][k], nm[t][k]) for k in range(3)], mask=mr) if mr else ZERO
            tau.append(b.chain([(1, zp[t][k], f[t][k]) for k in range(3)], mask=mp, fallback=tr) if mp else tr)
        else:
            zv, src = prev(z, t)
            tau.append(b.chain([(1, _remote(zv[k], src), nm[t][k]) for k in range(3)], mask=hasprev(t),
                               fallback=nm[t][2]))
    return b, layout, tau, schedules


def _dyn_inputs_real(robot, layout, q, qd, qdd, f_ext=None, n_ext=None, external=False):
    q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=np.float64)) for a in (q, qd, qdd))
    N, n = q.shape
    base_count = len(DYN_INPUTS) * layout.slots
    vals = np.zeros((N, layout.lanes, base_count + (6 if external else 0)))
    if external:
        j, _ = layout.place(n - 1)
        for off, v in ((0, f_ext), (3, n_ext)):
            if v is not None:
                vals[:, j, base_count + off:base_count + off + 3] = np.broadcast_to(
                    np.asarray(v, dtype=np.float64), (N, 3))
    elif f_ext is not None or n_ext is not None:
        raise ValueError("this program was generated without external-load inputs (external=False)")
    for e, lk in enumerate(robot.links):
        j, t = layout.place(e)
        theta = lk.theta + (q[:, e] if lk.joint == "revolute" else 0.0)
        d = lk.d + (q[:, e] if lk.joint == "prismatic" else 0.0)
        base = t * len(DYN_INPUTS)
        vals[:, j, base + 0] = np.cos(theta)
        vals[:, j, base + 1] = np.sin(theta)
        vals[:, j, base + 2] = d
        vals[:, j, base + 3] = qd[:, e]
        vals[:, j, base + 4] = qdd[:, e]
    return vals


def dynamics_program(robot, lanes=DEFAULT_LANES, width=DEFAULT_WIDTH, fmt=None, rate_scale=1.0,
                     headroom=4.0, samples=512, seed=12345, external=False, load_scale=10.0, stages=1,
                     adder=True, formats="uniform"):
    """The whole Newton-Euler torque computation for ``robot`` on ``lanes`` PEs.

    Parameters
    ----------
    robot : gen.robot.Robot
        Any number of revolute / prismatic links (PFP when ``robot.n > lanes``).
    lanes : int
        ``P``, a power of two.
    width : int
        Register width ``W`` (bits); the format is chosen from the robot's value ranges (module
        docstring) unless ``fmt`` is given.
    rate_scale : float
        Standard deviation of the joint rates / accelerations of the sampled states that set the range.
    external : bool
        Add 6 inputs for the force and moment the last link exerts on the environment
        (``f_{n+1}, n_{n+1}``, base coordinates, moment about the origin of frame n): 6 more cycles.
    load_scale : float
        With ``external``: standard deviation (N, N m) of the random loads used for the range.
    stages : int
        PE pipeline (:data:`hdl.simd_isa.PE_PIPELINES`): 1, 2 (a MAC result is readable one cycle
        later) or :data:`hdl.simd_isa.PIPELINED_STAGES` (the fully registered PE: MAC results 7, ADD
        results 3 cycles after their instruction), which the
        scheduler respects.
    adder : bool
        Schedule additions onto the ADD slot (default); ``False`` runs every operation on the MAC
        (the same integer results: for comparison with the machine without the adder).
    formats : str
        ``"uniform"`` (default): one format ``Q(I, W - I)`` for every register (module docstring).
        ``"per-quantity"``: every quantity gets the fraction bits its own range allows, from the
        same sampled states and headroom (:meth:`ProgramBuilder._formats`); the MAC aligns products
        by per-instruction shifts.  Not with ``fmt``.
    """
    from robocordic.sim.bitexact.simd import run_float
    from robocordic.gen.testrobots import random_states

    b, layout, tau, schedules = _dyn_builder(robot, lanes, external)
    meta = {"kind": "dynamics", "robot": robot.name, "n": robot.n, "slots": layout.slots,
            "used_lanes": layout.used_lanes, "joints": [lk.joint for lk in robot.links],
            "external": external, "schedules": schedules}
    if formats not in ("uniform", "per-quantity"):
        raise ValueError(f"formats must be 'uniform' or 'per-quantity', not {formats!r}")
    if formats == "per-quantity" and fmt is not None:
        raise ValueError("fmt fixes one format for every register; it cannot be combined with formats='per-quantity'")
    if fmt is None:
        prov = b.finish(_PROVISIONAL, tau, name="provisional", stages=stages, adder=adder)
        q, qd, qdd = random_states(robot, samples, seed=seed, scale=rate_scale)
        loads = {}
        if external:
            rng = np.random.default_rng(seed + 1)
            loads = dict(f_ext=rng.normal(scale=load_scale, size=(samples, 3)),
                         n_ext=rng.normal(scale=load_scale, size=(samples, 3)))
        _, peak, per_pc = run_float(prov, _dyn_inputs_real(robot, layout, q, qd, qdd, external=external, **loads),
                                    by_instruction=True)
        fmt = choose_format(float(peak.max()), width, headroom)
        meta.update(peak=float(peak.max()), headroom=headroom, rate_scale=rate_scale, formats=formats)
        if formats == "per-quantity":
            inputs = {("input", k): float(peak[prov.input_base + k]) for k in range(prov.n_inputs)}
            prog = b.finish(fmt, tau, name=f"dynamics_{robot.name}", meta=meta, stages=stages, adder=adder,
                            peaks=(inputs, per_pc), headroom=headroom)
            # the peaks are per instruction of the provisional program: the schedule must be the same
            assert [(i.wb, i.add_wb, i.mask, i.add_mask) for i in prog.code] == \
                [(i.wb, i.add_wb, i.mask, i.add_mask) for i in prov.code]
            nominal = FixedFormat(width, max(1, min(prog.output_fracs)))
            return replace(prog, fmt=nominal)
    return b.finish(fmt, tau, name=f"dynamics_{robot.name}", meta=meta, stages=stages, adder=adder)


def dynamics_inputs(program, robot, q, qd, qdd, f_ext=None, n_ext=None):
    """Joint states -> input codes ``(N, lanes, n_inputs)`` (cos/sin of the joint angles computed here).

    ``f_ext, n_ext`` ((3,) or (N, 3)) need a program generated with ``external=True``.
    """
    layout = Layout(robot.n, program.lanes)
    return program.input_codes(_dyn_inputs_real(robot, layout, q, qd, qdd, f_ext, n_ext,
                                                program.meta.get("external", False)), name="joint state")


def dynamics_outputs(program, robot, outputs):
    """Output codes -> torques ``(N, n)`` (N m or N)."""
    layout = Layout(robot.n, program.lanes)
    outputs = np.asarray(outputs)
    tau = np.zeros((outputs.shape[0], robot.n))
    for e in range(robot.n):
        j, t = layout.place(e)
        tau[:, e] = program.output_values(outputs[:, j, :])[:, t]
    return tau
