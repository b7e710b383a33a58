"""Modulo list scheduling of a straight-line program onto a few functional units.

The operations of one sample are placed cycle by cycle (list scheduling, the ready operation with
the longest latency-weighted path to the end first) onto ``units[class]`` units, each unit slot
``time mod ii`` taken at most once: the same schedule then repeats every ``ii`` cycles for the next
sample without conflict, and since samples are independent (no loop-carried dependence) every
placement succeeds -- an operation waits at most ``ii - 1`` cycles for a free slot of its class.
The initiation interval defaults to the resource bound ``max(ceil(ops of a class / its units))``.
Units of the two classes with the same index form a pair (a multiplier and an adder side by side);
among the free units an operation goes to the one, or the partner of the one, that made one of its
operands, if any: fewer values cross the core (shorter wires, smaller operand multiplexers).
"""

import math

from robocordic.hdl.dataflow_plan import LATENCY, REMOTE_DELAY, UNIT_CLASS, cluster_of

__all__ = ["resource_ii", "modulo_schedule", "best_schedule", "WINDOWS", "PATIENCE"]

#: The hold-back windows :func:`best_schedule` tries (cycles before an operation's latest start).
WINDOWS = (None, 96, 64, 48, 32, 24, 16, 12, 8, 4)
#: The patiences :func:`best_schedule` tries with clusters (slack an operation keeps before it
#: goes to a cluster none of its operands is in).
PATIENCE = (None, 0, 2)


def resource_ii(kinds, units):
    """The smallest initiation interval the unit counts allow: ``max(ceil(n_class / units_class))``."""
    need = {}
    for k in kinds:
        need[UNIT_CLASS[k]] = need.get(UNIT_CLASS[k], 0) + 1
    for cls, n in need.items():
        if units.get(cls, 0) < 1:
            raise ValueError(f"the program has {n} {cls} operations but no {cls} unit")
    return max([math.ceil(n / units[cls]) for cls, n in need.items()] + [1])


def modulo_schedule(kinds, operands, units, ii=None, window=None, cluster=0, reads_input=None, patience=None,
                    affinity=None, offsets=None):
    """``(times, unit bindings, ii)`` for operations ``kinds[k]`` reading ``operands[k]`` (indices of
    earlier operations; anything else is ready at cycle 0).  ``offsets[k][i]``: the cycles after its
    issue in which operation ``k`` reads ``operands[k][i]`` (default 0; a multiply-add's addend
    :data:`~robocordic.hdl.dataflow_plan.ADDEND_READ`).

    ``units``: ``{"mul": M, "add": A}``; ``ii`` >= :func:`resource_ii` (default: equal to it).
    ``window``: an operation with slack is held back until ``window`` cycles before its latest
    start on the critical path (``None``: placed as soon as it is ready).  A slot taken early by an
    operation that could wait recurs every ``ii`` cycles and may be the one a critical operation
    needs; :func:`best_schedule` tries several windows.
    ``cluster``: unit pairs per cluster (0: one cluster), or as
    :func:`~robocordic.hdl.dataflow_plan.cluster_of` takes it.  With clusters, an operand made in
    another cluster (or an input word, ``reads_input[k]``) is read through an import register
    of the reading cluster, one cycle later (:data:`~robocordic.hdl.dataflow_plan.REMOTE_DELAY`):
    no long wire ends in an operand multiplexer.
    ``patience``: with clusters, an operation none of whose operands' clusters has a unit free
    waits (rather than going to another cluster, where its users would read it a cycle late)
    while its slack on the critical path is more than ``patience`` cycles (``None``: never waits).
    ``affinity``: with clusters, ``affinity[k]`` is the tuple of clusters operation ``k`` may run
    in (a partition made beforehand, e.g. by link); ``None`` lets the scheduler choose.
    """
    floor = resource_ii(kinds, units)
    if ii is None:
        ii = floor
    elif not isinstance(ii, int) or ii < floor:
        raise ValueError(f"ii must be an integer >= {floor} (the resource bound of {units}), not {ii!r}")
    n = len(kinds)
    if offsets is None:
        offsets = [[0] * len(ops) for ops in operands]
    users = [[] for _ in range(n)]            # (reader, its read offset)
    for k, ops in enumerate(operands):
        for o, off in zip(ops, offsets[k]):
            users[o].append((k, off))
    height = [0] * n
    for k in range(n - 1, -1, -1):
        height[k] = LATENCY[kinds[k]] + max([height[u] - off for u, off in users[k]] + [0])
    span = max(height + [0])
    hold = [-1] * n if window is None else [span - height[k] - window for k in range(n)]
    waiting = [len(ops) for ops in operands]
    earliest = [0] * n
    ready = {cls: [] for cls in units}
    for k in range(n):
        if waiting[k] == 0:
            ready[UNIT_CLASS[kinds[k]]].append(k)
    busy = {cls: [[False] * ii for _ in range(units[cls])] for cls in units}
    times, bound = [None] * n, [None] * n
    home = lambda u, k: cluster_of(u, cluster, UNIT_CLASS[kinds[k]])       # of unit u of k's class
    late = [0] * n if not cluster or reads_input is None else [REMOTE_DELAY if r else 0 for r in reads_input]

    def allowed(k, u, t):
        """``u`` may take ``k`` in cycle ``t``: every operand is there (remote ones a cycle later)."""
        if t < late[k] or affinity is not None and home(u, k) not in affinity[k]:
            return False
        return all(home(bound[o], o) == home(u, k) or t + off >= times[o] + LATENCY[kinds[o]] + REMOTE_DELAY
                   for o, off in zip(operands[k], offsets[k])) if cluster else True
    t, done = 0, 0
    while done < n:
        for cls, cand in ready.items():
            now = sorted((k for k in cand if earliest[k] <= t and hold[k] <= t), key=lambda k: (-height[k], k))
            free = [u for u in range(units[cls]) if not busy[cls][u][t % ii]]
            for k in now:
                if not free:
                    break
                # the unit (or, of the other class, the unit with the same index: a multiplier and
                # an adder side by side) that made one of the operands, when free: fewer values
                # are wired across the core; then one of the operands' cluster
                ok = [u for u in free if allowed(k, u, t)]
                if not ok:
                    continue
                mine = [bound[o] for o in operands[k] if bound[o] in ok]
                near = [u for u in ok if any(home(u, k) == home(bound[o], o) for o in operands[k])]
                # (a ready operation's operands are all placed)
                if patience is not None and affinity is None and operands[k] and not near \
                        and span - height[k] - t > patience:
                    continue
                u = mine[0] if mine else near[0] if near else ok[0]
                free.remove(u)
                busy[cls][u][t % ii] = True
                times[k], bound[k] = t, u
                cand.remove(k)
                done += 1
                for v, off in users[k]:
                    earliest[v] = max(earliest[v], t + LATENCY[kinds[k]] - off)
                    waiting[v] -= 1
                    if waiting[v] == 0:
                        ready[UNIT_CLASS[kinds[v]]].append(v)
        t += 1
    return times, bound, ii


def best_schedule(kinds, operands, units, ii=None, cluster=0, reads_input=None, affinity=None, offsets=None):
    """The :func:`modulo_schedule` over :data:`WINDOWS` (and, with clusters chosen by the
    scheduler, :data:`PATIENCE`) whose last result is earliest."""
    best = None
    patiences = PATIENCE if cluster and affinity is None else (None,)
    for w, p in [(w, p) for w in WINDOWS for p in patiences]:
        times, bound, ii_ = modulo_schedule(kinds, operands, units, ii, window=w, cluster=cluster,
                                            reads_input=reads_input, patience=p, affinity=affinity,
                                            offsets=offsets)
        end = max(t + LATENCY[k] for t, k in zip(times, kinds)) if times else 0
        if best is None or end < best[0]:
            best = (end, times, bound, ii_)
    return best[1:]
