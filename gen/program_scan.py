"""Associative operators on the SIMD array and the scan that solves a recurrence with them.

A first-order linear recurrence ``x_e = x_{e-1} (op) a_e`` (forward; backward ``x_e = a_e (op)
x_{e+1}``) of ``n`` elements laid out as :class:`robocordic.hdl.simd_isa.Layout` says is solved by
:func:`scan` with :func:`combine` (one application of the operator) in the schedule (forward;
backward is the mirror image):

  P3  in-lane serial: ``x[t] = x[t-1] * a[t]`` for ``t = 1 .. s-1``;
  P4  recursive doubling across lanes on slot ``s-1``: step ``k`` lane ``j >= 2**k`` takes
      ``x_{j-2**k}`` through the network (:func:`robocordic.hdl.shuffle.doubling_sources`);
  P5  fix-up: ``x[t] = y_{j-1} * x[t]`` for ``t < s-1`` with ``y_{j-1}`` the last slot of lane j-1.

Time in operator applications: ``(s - 1) + ceil(log2 L) + (s - 1)`` (the paper's T_p).
:func:`trace_dict` is the schedule in the ``robocordic.trace/1`` format of :mod:`robocordic.sim.golden.recurrence`.
"""

import math

from robocordic.hdl.shuffle import doubling_sources, shift_sources

__all__ = ["OPS", "remote", "combine", "scan", "trace_dict"]

#: operator name -> (components per element, kind)
#: ``rotprod`` is the matrix product for rotation matrices (det +1): the third column of a product is
#: computed as the cross product of its first two (6 MACs instead of 9), exact in real arithmetic.
OPS = {"vecsum": (3, "sum"), "matsum": (9, "sum"), "matprod": (9, "product"), "rotprod": (9, "rotation")}


def remote(value, src):
    """An operand ``value`` read through the network with route ``src`` (``None``: local)."""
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


class _Scan:
    """The state of one scan: the solution so far per slot and, per ``(lane, slot)``, the segment of
    element positions it covers (for the trace)."""

    def __init__(self, b, layout, x, op, trace):
        self.b, self.layout, self.trace = b, layout, trace
        self.kind = OPS[op][1]
        self.s, self.L, self.P = layout.slots, layout.used_lanes, layout.lanes
        self.x = [list(c) for c in x]
        self.seg = {(j, t): (e, e) for j in range(self.P) for t in range(self.s)
                    if (e := layout.element(j, t)) is not None}
        self.steps = max(0, math.ceil(math.log2(self.L))) if self.L > 1 else 0

    def record(self, phase, updates):
        if self.trace is not None and updates:
            self.trace.append((phase, updates))

    def lanes_of(self, mask):
        return [j for j in range(self.P) if (mask >> j) & 1]

    def combine(self, left, right, mask, fallback, left_src=None, right_src=None):
        return combine(self.b, self.kind, left, right, mask, fallback, left_src=left_src, right_src=right_src)

    def update(self, phase, t, ups):
        """Record the segments ``ups`` of slot ``t`` after one operator step."""
        for j, out, _, _ in ups:
            self.seg[j, t] = out
        self.record(phase, ups)

    def forward(self):
        x, seg, layout, s, L, P = self.x, self.seg, self.layout, self.s, self.L, self.P
        for t in range(1, s):                                    # P3
            mask = layout.mask(t)
            x[t] = self.combine(x[t - 1], x[t], mask, x[t])
            self.update("P3", t, [(j, (seg[j, t - 1][0], seg[j, t][1]), seg[j, t - 1], seg[j, t])
                                  for j in self.lanes_of(mask)])
        last = s - 1
        for k in range(self.steps):                              # P4
            src = doubling_sources(P, k, "forward")
            mask = 0
            for j in range(1 << k, L):
                if layout.element(j, last) is not None:
                    mask |= 1 << j
            x[last] = self.combine(x[last], x[last], mask, x[last], left_src=src)
            self.update(f"D{k + 1}", last, [(j, (seg[src[j], last][0], seg[j, last][1]), seg[src[j], last],
                                             seg[j, last]) for j in self.lanes_of(mask)])
        src1 = shift_sources(P, 1)
        for t in range(s - 1):                                   # P5
            mask = 0
            for j in range(1, L):
                if layout.element(j, t) is not None:
                    mask |= 1 << j
            if not mask:
                continue
            x[t] = self.combine(x[last], x[t], mask, x[t], left_src=src1)
            self.update("P5", t, [(j, (seg[j - 1, last][0], seg[j, t][1]), seg[j - 1, last], seg[j, t])
                                  for j in self.lanes_of(mask)])

    def backward(self):
        x, seg, layout, s, L, P = self.x, self.seg, self.layout, self.s, self.L, self.P
        for t in range(s - 2, -1, -1):                           # P3
            mask = layout.mask(t + 1)
            x[t] = self.combine(x[t], x[t + 1], mask, x[t])
            self.update("P3", t, [(j, (seg[j, t][0], seg[j, t + 1][1]), seg[j, t], seg[j, t + 1])
                                  for j in self.lanes_of(mask)])
        for k in range(self.steps):                              # P4
            src = doubling_sources(P, k, "backward")
            mask = 0
            for j in range(L - (1 << k)):
                mask |= 1 << j
            x[0] = self.combine(x[0], x[0], mask, x[0], right_src=src)
            self.update(f"D{k + 1}", 0, [(j, (seg[j, 0][0], seg[src[j], 0][1]), seg[j, 0], seg[src[j], 0])
                                         for j in self.lanes_of(mask)])
        srcm = shift_sources(P, -1)
        for t in range(1, s):                                    # P5
            mask = 0
            for j in range(L - 1):
                if layout.element(j, t) is not None:
                    mask |= 1 << j
            if not mask:
                continue
            x[t] = self.combine(x[t], x[0], mask, x[t], right_src=srcm)
            self.update("P5", t, [(j, (seg[j, t][0], seg[j + 1, 0][1]), seg[j, t], seg[j + 1, 0])
                                  for j in self.lanes_of(mask)])


def scan(b, layout, x, op, direction, trace=None):
    """Solve a recurrence: ``x`` is a list over slots of component lists; returns the solution.

    ``trace`` (a list) receives one entry per operator step ``(phase, [(lane, out, left, right)])``
    with segments of element positions, in the format of :mod:`robocordic.sim.golden.recurrence`.
    """
    st = _Scan(b, layout, x, op, trace)
    if direction == "forward":
        st.forward()
    elif direction == "backward":
        st.backward()
    else:
        raise ValueError(f"direction must be 'forward' or 'backward', not {direction!r}")
    if trace is not None:
        trace.append(("outputs", [st.seg[layout.place(e)] for e in range(layout.n)]))
    return st.x


def trace_dict(layout, direction, trace):
    """The schedule :func:`scan` emitted, in the ``robocordic.trace/1`` format (for validation)."""
    steps = [{"phase": ph, "ops": [{"pe": j, "out": list(o), "left": list(l), "right": list(r)}
                                   for j, o, l, r in ups]} for ph, ups in trace if ph != "outputs"]
    outputs = [list(o) for o in trace[-1][1]]
    algorithm = "doubling" if layout.slots == 1 else "pfp"
    return {"format": "robocordic.trace/1", "algorithm": algorithm, "processors": layout.lanes,
            "length": layout.n, "direction": direction, "steps": steps, "outputs": outputs}
