"""List scheduling of a program's operations onto the SIMD array's MAC and ADD slots.

The operations are the blocks of a :class:`robocordic.gen.program_builder.ProgramBuilder`: each one a MAC chain
``rd = (+-add) + sum(sign * a * b)`` (one instruction per term, the terms sharing the accumulator),
some of which the ADD slot can run as well (``x + y`` or ``x``, the same integer result).
:class:`ListScheduler` places them cycle by cycle; :func:`mac_ops` are the MAC-slot instructions of
one chain (before register allocation and formats).
"""

from robocordic.hdl.simd_isa import ACC_ACC, ACC_C, ACC_ZERO, add_stages_for

__all__ = ["ListScheduler", "mac_ops"]

_INF = 1 << 30


def mac_ops(blk, order, zero):
    """The MAC-slot instructions of ``blk`` with its terms in ``order`` (``zero``: the builder's 0 constant)."""
    ops = []
    for idx, (sign, av, src, bv) in enumerate(order):
        first, last = idx == 0, idx == len(order) - 1
        has_add = first and blk.add is not None
        c = blk.add if has_add else (blk.fallback if last and blk.fallback is not None else zero)
        ops.append(dict(a=av, src=src, b=bv, c=c, rd=blk.rd if last else None,
                        acc_src=(ACC_C if blk.add is not None else ACC_ZERO) if first else ACC_ACC,
                        neg=sign < 0, cneg=bool(blk.cneg and has_add), wb=last, mask=blk.mask, blk=blk,
                        c_is_fallback=last and blk.fallback is not None))
    return ops


class ListScheduler:
    """List scheduling of ``blocks`` onto the MAC and ADD slots, cycle by cycle.

    Each cycle the ADD slot takes the ready ADD-slot operation with the longest path to the end
    of the program.  Then, if the MAC slot is free, it takes the MAC chain with the longest such
    path that can start now: with its terms ordered by readiness, every term's operands must be
    ready in the cycle the term issues (the accumulator makes a chain contiguous).  An operand may
    also be the result of a ready ADD-slot operation that the chain then books into a free ADD
    slot in time.  Only when no chain can start does the MAC slot take an ADD-slot operation
    (``x * 1.0 + y``, the same integer result).  A MAC result is readable ``stages`` cycles after
    its last instruction issues, an ADD result ``add_stages`` cycles after it issues
    (:func:`robocordic.hdl.simd_isa.add_stages_for`: 1 for the compact PEs, 3 for the pipelined one).

    Parameters
    ----------
    blocks : list of gen.program_builder.Block
        The operations, in program order (``index`` set).
    stages : int
        The PE pipeline (:data:`robocordic.hdl.simd_isa.PE_PIPELINES`).
    adder : bool
        ``False`` leaves the ADD slot unused (every operation on the MAC, the machine without the adder).
    outputs : set of int
        Temp indices of the program's outputs: none is written by the ADD slot in the first
        ``stages - add_stages`` cycles (the previous sample's outputs are read then, see
        :class:`robocordic.hdl.simd_isa.SimdProgram`).
    zero : gen.program_builder.Value
        The constant 0 (operand ``c`` of MAC instructions without one).
    """

    def __init__(self, blocks, stages, adder=True, outputs=(), *, zero):
        self.blocks, self.stages, self.outputs, self.zero = blocks, stages, outputs, zero
        self.add_stages = add_stages_for(stages)
        self.early = stages - self.add_stages   # ADD writes of cycles < early land before the previous outputs are read
        self.addable = {id(blk): adder and blk.adder is not None for blk in blocks}
        self.producer = {blk.rd.index: blk for blk in blocks}
        self._dependences()
        self._levels()
        self.ready = {}                          # temp index -> first cycle it can be read
        self.frontier = {id(blk): blk for blk in blocks if self.npred[id(blk)] == 0}
        self.mac_slots, self.add_slots = [], []

    def _dependences(self):
        """Successors and the number of unscheduled predecessors of every block."""
        self.succs = {id(blk): [] for blk in self.blocks}
        self.npred = {}
        for blk in self.blocks:
            preds = {id(self.producer[v.index]) for v in blk.operands()
                     if v.kind == "temp" and v.index in self.producer}
            self.npred[id(blk)] = len(preds)
            for p in preds:
                self.succs[p].append(blk)

    def _levels(self):
        """Longest path (cycles) from every block to the end of the program: the priority."""
        self.level = {}
        for blk in reversed(self.blocks):
            own = self.add_stages if self.addable[id(blk)] else len(blk.terms) + self.stages - 1
            self.level[id(blk)] = own + max((self.level[id(s)] for s in self.succs[id(blk)]), default=0)

    def rt(self, v):
        """The cycle from which ``v`` can be read (0 for constants and inputs)."""
        return 0 if v is None or v.kind != "temp" else self.ready.get(v.index, _INF)

    @staticmethod
    def slot(lst, t):
        while len(lst) <= t:
            lst.append(None)
        return lst[t]

    def done(self, blk):
        del self.frontier[id(blk)]
        for s in self.succs[id(blk)]:
            self.npred[id(s)] -= 1
            if self.npred[id(s)] == 0:
                self.frontier[id(s)] = s

    def put_add(self, blk, t):
        x, xsrc, y, y_en = blk.adder
        self.slot(self.add_slots, t)
        self.add_slots[t] = dict(x=x, src=xsrc, y=y, y_en=y_en, rd=blk.rd, mask=blk.mask, blk=blk)
        self.ready[blk.rd.index] = t + self.add_stages
        self.done(blk)

    def add_ready(self, blk, t):
        """``blk`` can run on the ADD slot at ``t`` (its operands are readable)."""
        return self.rt(blk.adder[0]) <= t and self.rt(blk.adder[2]) <= t

    def mac_plan(self, blk, t):
        """Term order and ADD-slot bookings with which ``blk`` starts on the MAC at ``t``, or None."""
        if self.rt(blk.add) > t:
            return None
        booked = {}

        def when(v):
            r = self.rt(v)
            if r < _INF:
                return r
            pb = self.producer.get(v.index)
            if pb is None or not self.addable[id(pb)] or id(pb) not in self.frontier:
                return _INF
            if id(pb) not in booked:
                c = max(self.rt(pb.adder[0]), self.rt(pb.adder[2]), t + 1)
                if c >= _INF:
                    return _INF
                while (self.slot(self.add_slots, c) is not None or c in booked.values()
                       or (c < self.early and pb.rd.index in self.outputs)):
                    c += 1
                booked[id(pb)] = c
            return booked[id(pb)] + self.add_stages

        timed = sorted(((max(when(term[1]), when(term[3])), i, term) for i, term in enumerate(blk.terms)),
                       key=lambda e: e[:2])
        if any(r > t + i for i, (r, _, _) in enumerate(timed)):
            return None
        if blk.fallback is not None and when(blk.fallback) > t + len(timed) - 1:
            return None
        return [term for _, _, term in timed], booked

    def candidates(self):
        return sorted(self.frontier.values(), key=lambda blk: (-self.level[id(blk)], blk.index))

    def fill_add_slot(self, t, cand):
        """The ADD slot at ``t``: the ready ADD-slot operation of highest priority; returns the
        candidates left."""
        if self.slot(self.add_slots, t) is None:
            pick = next((blk for blk in cand if self.addable[id(blk)] and self.add_ready(blk, t)
                         and not (t < self.early and blk.rd.index in self.outputs)), None)
            if pick is not None:
                self.put_add(pick, t)
                cand = self.candidates()
        return cand

    def fill_mac_slot(self, t, cand):
        """The MAC slot from ``t`` on: the chain of highest priority that can start, else an
        ADD-slot operation; returns the first cycle the MAC slot is free again (or None)."""
        plan = None
        for blk in cand:
            if not self.addable[id(blk)]:
                got = self.mac_plan(blk, t)
                if got is not None:
                    plan = (blk,) + got
                    break
        if plan is None:           # nothing to multiply: help with an addition
            for blk in cand:
                if self.addable[id(blk)] and self.add_ready(blk, t):
                    plan = (blk, blk.terms, {})
                    break
        if plan is None:
            return None
        blk, order, booked = plan
        ops = mac_ops(blk, order, self.zero)
        for i, op in enumerate(ops):
            self.slot(self.mac_slots, t + i)
            self.mac_slots[t + i] = op
        self.ready[blk.rd.index] = t + len(ops) - 1 + self.stages
        self.done(blk)
        for pid, c in booked.items():
            self.put_add(next(b for b in self.blocks if id(b) == pid), c)
        return t + len(ops)

    def run(self):
        """Schedule every block; returns the per-cycle slot contents ``(mac_slots, add_slots)`` (op
        dicts or None) and the program length."""
        t = 0
        mac_free = 0
        while self.frontier:
            cand = self.fill_add_slot(t, self.candidates())
            if t >= mac_free:
                free = self.fill_mac_slot(t, cand)
                if free is not None:
                    mac_free = free
            t += 1
            if t > 100 * (len(self.blocks) + 10):
                raise AssertionError("scheduler made no progress")
        mac_slots, add_slots = self.mac_slots, self.add_slots
        length = max(len(mac_slots), max((i + 1 for i, op in enumerate(add_slots) if op is not None), default=0), 1)
        mac_slots += [None] * (length - len(mac_slots))
        add_slots += [None] * (length - len(add_slots))
        return mac_slots, add_slots, length
