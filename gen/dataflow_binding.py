"""Binding a scheduled dataflow plan's operations to units for small operand multiplexers.

The modulo scheduler fixes when each operation issues and in which cluster; which unit of its
class and cluster it takes in its slot, and which operand of a ``mul`` or ``add`` goes to which
port, are still free: any one-to-one choice among the cluster's units free in that slot keeps
every timing rule (:class:`robocordic.hdl.dataflow_plan.DataflowPlan` checks them).  What the
choice changes is the hardware: every distinct register a unit's port reads over the interval is
one more input of that port's multiplexer, ``width`` wires from wherever that register is
(:meth:`~robocordic.hdl.dataflow_plan.DataflowPlan.operand_sources`).  A port that reads the same
unit's result register in several slots needs it once.

:func:`bind_operands` goes through the operations in issue order (an operand's maker is bound
before its reader) and, cycle by cycle, gives each operation the free unit and the port order that
add the fewest new multiplexer inputs (ties: the scheduler's unit), then improves the whole
binding by moves and swaps within a slot while the total falls.  The total also counts each
multiplier's rounding shifts (:data:`SHIFT_WEIGHT`: inputs of its shift multiplexer) and the import
registers between clusters (:data:`IMPORT_WEIGHT`: long wires).
"""

import dataclasses

from robocordic.hdl.dataflow_plan import UNIT_CLASS, operand_reads

__all__ = ["bind_operands", "multiplexer_inputs", "shift_options"]

#: Operations whose operands ``a`` and ``b`` may be exchanged between the ports.
COMMUTATIVE = ("mul", "add", "muladd", "mulsub")
#: The cost of one more rounding shift on a multiplier against one more operand multiplexer
#: input: a shift is an input of the multiplier's shift multiplexer, ``2 * width + 1`` bits wide
#: against an operand's ``width``.
SHIFT_WEIGHT = 2.0
#: The cost of one more import register (a long wire between clusters, :meth:`~robocordic.hdl.
#: dataflow_plan.DataflowPlan.imports`) beside the multiplexer inputs it feeds.
IMPORT_WEIGHT = 1.0
#: The cost of one unit pair of distance between a value's maker and its reader (unit indices:
#: neighbouring pairs are placed side by side).
SPREAD = 0.1


def multiplexer_inputs(plan):
    """Operand multiplexer inputs in all (constants left out: a LUT absorbs them)."""
    return sum(len(v) for v in plan.operand_sources().values())


def shift_options(plan):
    """Rounding shifts in all, over the multipliers (each an input of its shift multiplexer)."""
    return len({(op.unit, op.shift) for op in plan.ops if UNIT_CLASS[op.kind] == "mul"})


def _scratch(plan):
    """A copy of ``plan`` whose ``ops`` is a list the search rewrites in place (the plan's
    timing methods read ``ops`` on each call; the result is checked as a new plan at the end)."""
    scratch = dataclasses.replace(plan)
    object.__setattr__(scratch, "ops", list(plan.ops))
    return scratch


def _variants(op, unit):
    yield dataclasses.replace(op, unit=unit)
    if op.kind in COMMUTATIVE and op.a != op.b:
        yield dataclasses.replace(op, unit=unit, a=op.b, b=op.a)


def _slots(plan):
    """``{(class, cluster, slot): [op indices]}`` and ``{(class, cluster): [units]}``."""
    groups, units = {}, {}
    for k, op in enumerate(plan.ops):
        cls = UNIT_CLASS[op.kind]
        groups.setdefault((cls, plan.home_of(op), op.time % plan.ii), []).append(k)
    for cls, n in plan.units.items():
        for u in range(n):
            units.setdefault((cls, plan.home(u, cls)), []).append(u)
    return groups, units


def _greedy(plan, scratch, order, spread):
    """First pass: in issue order, each operation to the free unit and port order adding the
    fewest new inputs to the multiplexers built so far."""
    _, units = _slots(plan)
    seen = {}                       # (class, unit, port) -> sources of the operations bound so far
    taken = set()                   # (class, unit, slot)
    for k in order:
        op = scratch.ops[k]
        cls = UNIT_CLASS[op.kind]
        best = None
        for u in units[(cls, plan.home_of(op))]:
            if (cls, u, op.time % plan.ii) in taken:
                continue
            for cand in _variants(op, u):
                scratch.ops[k] = cand
                srcs = [(port, scratch.source(src, cand, t)) for port, src, t in operand_reads(cand)
                        if src[0] != "const"]
                cost = sum(s not in seen.get((cls, u, port), ()) for port, s in srcs) + spread * sum(
                    abs(u - scratch.ops[src[1]].unit) for _, src, _ in operand_reads(cand) if src[0] == "op")
                if cls == "mul" and ("shift", cand.shift) not in seen.get((cls, u, "shift"), ()):
                    cost += SHIFT_WEIGHT
                key = (cost, u != op.unit, cand.a != op.a)
                if best is None or key < best[0]:
                    best = (key, cand, srcs)
        _, cand, srcs = best
        scratch.ops[k] = cand
        taken.add((cls, cand.unit, cand.time % plan.ii))
        for port, s in srcs + ([("shift", ("shift", cand.shift))] if cls == "mul" else []):
            seen.setdefault((cls, cand.unit, port), set()).add(s)


class _Tally:
    """The operand multiplexers' inputs, kept up to date as operations are rebound: per port a
    count of each source, so a change is costed by taking out and putting back only the
    operations it touches (the rebound ones and the readers of their results)."""

    def __init__(self, scratch, spread):
        self.scratch, self.spread = scratch, spread
        self.count, self.inputs, self.shifts, self.distance, self.imports = {}, 0, 0, 0, 0
        self.streams = {}               # (cluster, place) -> reads needing that import register
        self.readers = [[] for _ in scratch.ops]
        for k, op in enumerate(scratch.ops):
            for _, src, _ in operand_reads(op):
                if src[0] == "op":
                    self.readers[src[1]].append(k)
        for k in range(len(scratch.ops)):
            self._add(k, 1)

    def _add(self, k, sign):
        op = self.scratch.ops[k]
        if UNIT_CLASS[op.kind] == "mul":
            c = self.count.setdefault(("mul", op.unit, "shift"), {})
            before = c.get(op.shift, 0)
            c[op.shift] = before + sign
            self.shifts += (c[op.shift] > 0) - (before > 0)
        for port, src, t in operand_reads(op):
            if src[0] == "const":
                continue
            c = self.count.setdefault((UNIT_CLASS[op.kind], op.unit, port), {})
            s = self.scratch.source(src, op, t)
            before = c.get(s, 0)
            c[s] = before + sign
            self.inputs += (c[s] > 0) - (before > 0)
            if s[0] == "import":
                sc = self.scratch
                key = s[1:] if len(s) == 3 else (s[1], sc.place(src, sc.ready(src)))
                before = self.streams.get(key, 0)
                self.streams[key] = before + sign
                self.imports += (before + sign > 0) - (before > 0)
            if src[0] == "op":
                self.distance += sign * abs(op.unit - self.scratch.ops[src[1]].unit)

    @property
    def total(self):
        """Multiplexer inputs, :data:`SHIFT_WEIGHT` per rounding shift, :data:`IMPORT_WEIGHT` per
        import register and ``spread`` per unit pair between a value's maker and reader."""
        return (self.inputs + SHIFT_WEIGHT * self.shifts + IMPORT_WEIGHT * self.imports
                + self.spread * self.distance)

    def change(self, new):
        """Replace ``scratch.ops[k]`` by ``new[k]`` for each ``k`` of ``new``; returns the old ones."""
        touched = set(new)
        for k in new:
            touched.update(self.readers[k])
        for k in touched:
            self._add(k, -1)
        old = {k: self.scratch.ops[k] for k in new}
        for k, op in new.items():
            self.scratch.ops[k] = op
        for k in touched:
            self._add(k, 1)
        return old


def _improve(plan, scratch, rounds, spread):
    """Moves and swaps within a slot (and port exchanges), each kept when the total falls."""
    groups, units = _slots(plan)
    tally = _Tally(scratch, spread)
    for _ in range(rounds):
        before = tally.total
        for (cls, cluster, _slot), ks in sorted(groups.items()):
            for k in ks:
                for u in units[(cls, cluster)]:
                    op = scratch.ops[k]
                    other = next((j for j in ks if j != k and scratch.ops[j].unit == u), None)
                    for cand in _variants(op, u):
                        if cand == op:
                            continue
                        new = {k: cand}
                        if other is not None:
                            new[other] = dataclasses.replace(scratch.ops[other], unit=op.unit)
                        total = tally.total
                        old = tally.change(new)
                        if tally.total < total:
                            break
                        tally.change(old)
        if tally.total >= before:
            break


def bind_operands(plan, rounds=2, spread=SPREAD):
    """``plan`` with every operation's unit (within its cluster and slot) and, for ``mul`` and
    ``add``, its port order chosen for fewer operand multiplexer inputs
    (:func:`multiplexer_inputs`); times, clusters and arithmetic unchanged, so the results are
    the same bit for bit.  ``rounds``: passes of the improvement search after the first binding."""
    scratch = _scratch(plan)
    order = sorted(range(len(plan.ops)), key=lambda k: (plan.ops[k].time, k))
    _greedy(plan, scratch, order, spread)
    _improve(plan, scratch, rounds, spread)
    return dataclasses.replace(plan, ops=tuple(scratch.ops))
