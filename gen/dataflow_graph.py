"""Scalar dataflow graphs traced from the models, and their fixed-point formats.

A :class:`Graph` records the multiplications, additions and subtractions a model performs when it
runs on :class:`Ref` scalars (the models of :mod:`robocordic.sim.golden` are written on ``+ - *``
only, see :mod:`robocordic.sim.golden.vec3`).  As a generator for a given robot would, the tracer
folds what is known at generation time: operations on two constants, a constant factor 0 or +-1,
a constant term 0, a constant factor of a product by a constant (``(v * c1) * c2 = v * (c1 c2)``); negations are free (a sign on the reference, absorbed by the next addition or
subtraction); identical operations are made once.  Run-time values are the graph's inputs.

:func:`choose_formats` gives every node a fraction position from its range on sampled inputs: the
operands and result of an addition share one format (union-find over the additions), a
multiplication's product is rounded into its consumer group's format, a constant factor gets the
most fraction bits its value allows.
"""

import math

import numpy as np

__all__ = ["Graph", "Ref", "Angle", "choose_formats", "const_code", "Formats", "reassociate", "critical_path",
           "link_stages"]


class Graph:
    """Nodes ``(kind, a, b)``: ``("input", name, None)``, ``("const", value, None)``, ``("mul" | "add"
    | "sub", a, b)`` with ``a``, ``b`` node indices; nodes are created after their operands."""

    def __init__(self):
        self.nodes = []
        self._index = {}

    def node(self, kind, a, b=None):
        if kind in ("mul", "add") and b is not None and a > b:
            a, b = b, a                         # commutative: one node for a*b and b*a
        key = (kind, a, b)
        if key not in self._index:
            self._index[key] = len(self.nodes)
            self.nodes.append(key)
        return self._index[key]

    def input(self, name):
        return Ref(self, self.node("input", name), 1)

    def const(self, value):
        return Ref(self, None, 1, float(value))

    def evaluate(self, inputs):
        """Float64 values of every node for ``inputs`` (``{name: (N,) array}``); list by node."""
        vals = []
        for kind, a, b in self.nodes:
            if kind == "input":
                vals.append(np.asarray(inputs[a], dtype=np.float64))
            elif kind == "const":
                vals.append(np.float64(a))
            elif kind == "mul":
                vals.append(vals[a] * vals[b])
            elif kind == "add":
                vals.append(vals[a] + vals[b])
            else:
                vals.append(vals[a] - vals[b])
        return vals

    def used(self, outputs):
        """Indices of the nodes the ``outputs`` (node indices) depend on, in order."""
        keep = set()
        stack = list(outputs)
        while stack:
            k = stack.pop()
            if k in keep:
                continue
            keep.add(k)
            kind, a, b = self.nodes[k]
            if kind in ("mul", "add", "sub"):
                stack += [a, b]
        return sorted(keep)


class Ref:
    """A signed reference ``sign * node`` into a :class:`Graph`, or a constant ``value`` (``node`` None)."""

    __slots__ = ("g", "node", "sign", "value")

    def __init__(self, g, node, sign, value=None):
        self.g, self.node, self.sign, self.value = g, node, sign, value

    def _lift(self, x):
        return x if isinstance(x, Ref) else Ref(self.g, None, 1, float(x))

    @property
    def is_const(self):
        return self.node is None

    def _cnode(self):
        return self.g.node("const", self.value)

    def _constant_factor(self, node):
        """``(v, c)`` when ``node`` is the product of node ``v`` and the constant ``c``, else None."""
        kind, a, b = self.g.nodes[node]
        if kind != "mul":
            return None
        for v, k in ((a, b), (b, a)):
            if self.g.nodes[k][0] == "const":
                return v, self.g.nodes[k][1]
        return None

    def __neg__(self):
        return Ref(self.g, None, 1, -self.value) if self.is_const else Ref(self.g, self.node, -self.sign)

    def __pos__(self):
        return self

    def __mul__(self, other):
        x, y = self, self._lift(other)
        if x.is_const and y.is_const:
            return Ref(self.g, None, 1, x.value * y.value)
        if x.is_const:
            x, y = y, x
        if y.is_const:
            if y.value == 0.0:
                return Ref(self.g, None, 1, 0.0)
            if abs(y.value) == 1.0:
                return Ref(self.g, x.node, x.sign * int(y.value))
            inner = self._constant_factor(x.node)
            if inner is not None:               # (v * c1) * c = v * (c1 * c): one product
                v, c1 = inner
                return Ref(self.g, v, 1) * (c1 * y.value * x.sign)
            c = Ref(self.g, None, 1, y.value * x.sign)
            return Ref(self.g, self.g.node("mul", x.node, c._cnode()), 1)
        return Ref(self.g, self.g.node("mul", x.node, y.node), x.sign * y.sign)

    __rmul__ = __mul__

    def __add__(self, other):
        x, y = self, self._lift(other)
        if x.is_const and y.is_const:
            return Ref(self.g, None, 1, x.value + y.value)
        if x.is_const:
            x, y = y, x
        if y.is_const:
            if y.value == 0.0:
                return x
            if x.sign > 0:
                return Ref(self.g, self.g.node("add", x.node, y._cnode()), 1)
            return Ref(self.g, self.g.node("sub", y._cnode(), x.node), 1)
        if x.sign == y.sign:
            return Ref(self.g, self.g.node("add", x.node, y.node), x.sign)
        pos, neg = (x, y) if x.sign > 0 else (y, x)
        return Ref(self.g, self.g.node("sub", pos.node, neg.node), 1)

    __radd__ = __add__

    def __sub__(self, other):
        return self + (-self._lift(other))

    def __rsub__(self, other):
        return self._lift(other) + (-self)


class Angle:
    """A joint angle whose cosine and sine are run-time inputs (computed in front of the graph):
    ``angle + offset`` stays an angle, :meth:`cos_sin` returns the two inputs."""

    def __init__(self, c, s):
        self.c, self.s = c, s

    def __add__(self, offset):
        return self

    __radd__ = __add__

    def cos_sin(self):
        return self.c, self.s


def const_code(value, width):
    """``(code, frac)``: the most fraction bits with which ``value`` rounds into a ``width``-bit word."""
    top = (1 << (width - 1)) - 1
    frac = width - 1 - (math.floor(math.log2(abs(value))) + 1) if value else width - 1
    while frac > -width and abs(round(value * 2.0 ** frac)) > top:
        frac -= 1
    return int(round(value * 2.0 ** frac)), frac


class Formats:
    """The fraction bits of every used node (``frac[node]``); constants of additions take their
    group's format (``frac[node]`` of the addition)."""

    def __init__(self, frac, peaks, groups):
        self.frac, self.peaks, self.groups = frac, peaks, groups


def choose_formats(graph, used, values, width, headroom=4.0):
    """Fraction bits per node from ``values`` (:meth:`Graph.evaluate` on sampled inputs): groups of
    additions share ``I = 1 + ceil(log2(headroom * peak))`` (at least 2) integer bits."""
    parent = {k: k for k in used}

    def find(k):
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    nodes = graph.nodes
    for k in used:
        kind, a, b = nodes[k]
        if kind in ("add", "sub"):
            for o in (a, b):
                if nodes[o][0] != "const":
                    parent[find(o)] = find(k)
    peak = {}
    for k in used:
        if nodes[k][0] != "const":
            r = find(k)
            peak[r] = max(peak.get(r, 0.0), float(np.max(np.abs(values[k]))))
    frac, groups = {}, {}
    for k in used:
        if nodes[k][0] == "const":
            continue
        r = find(k)
        ib = max(2, 1 + math.ceil(math.log2(max(headroom * peak[r], 1e-300))))
        if ib >= width:
            raise ValueError(f"width {width} leaves no fraction bits for values up to {peak[r]:.3g} "
                             f"(x{headroom:g} headroom); use a wider word")
        frac[k] = width - ib
        groups.setdefault(r, []).append(k)
    return Formats(frac, peak, groups)


def critical_path(graph, outputs, latency):
    """Cycles from the inputs to the last of ``outputs`` (node indices) with ``latency`` cycles per
    node kind (inputs and constants at 0): no schedule can make them earlier."""
    time = []
    for kind, a, b in graph.nodes:
        time.append(0 if kind in ("input", "const") else max(time[a], time[b]) + latency[kind])
    return max(time[o] for o in outputs)


def link_stages(graph, used, outputs, joint_of):
    """The link each used node belongs to, from the graph alone: ``min(the highest joint whose
    input it reads, the highest joint whose torque it feeds)``, at least 1.

    ``outputs[i]`` is the node of joint ``i + 1``'s torque; ``joint_of(name)`` the joint of an input
    word.  A serial chain's recursions make this the link of the equations: a forward value of
    link ``i`` (its velocities, accelerations, force and moment) reads joints ``1..i`` and feeds
    the torques up to ``n``; a backward value of link ``i`` (its force and moment sums, the
    rotations into its frame) reads every joint and feeds the torques ``1..i``."""
    nodes = graph.nodes
    high = {}
    for k in used:
        kind, a, b = nodes[k]
        high[k] = joint_of(a) if kind == "input" else 0 if kind == "const" else max(high[a], high[b])
    fed = dict.fromkeys(used, 0)
    for i, t in enumerate(outputs):
        fed[t] = max(fed[t], i + 1)
    for k in reversed(used):
        kind, a, b = nodes[k]
        if kind in ("mul", "add", "sub"):
            fed[a], fed[b] = max(fed[a], fed[k]), max(fed[b], fed[k])
    return {k: max(1, min(high[k], fed[k])) for k in used}


def reassociate(graph, outputs, latency):
    """A new graph computing ``outputs`` (node indices) with every sum re-associated for time:
    a tree of additions and subtractions whose inner results have no other use is flattened into
    its signed terms and rebuilt by adding the two earliest-available terms first (``latency``:
    cycles per node kind, inputs and constants at 0), so a term that arrives late -- the value a
    recursion carries from the previous link -- is added last.  Exact in real arithmetic; the
    integers follow the new graph.  Returns ``(new graph, new output indices)``."""
    nodes = graph.nodes
    uses = [0] * len(nodes)
    for kind, a, b in nodes:
        if kind in ("mul", "add", "sub"):
            uses[a] += 1
            uses[b] += 1
    for o in outputs:
        uses[o] += 1
    g = Graph()
    new, time = {}, {}

    def terms(k, sign, root):
        kind, a, b = nodes[k]
        if kind in ("add", "sub") and (k == root or uses[k] == 1):
            return terms(a, sign, root) + terms(b, sign if kind == "add" else -sign, root)
        return [(sign, k)]

    def build(k):
        if k in new:
            return new[k]
        kind, a, b = nodes[k]
        if kind in ("input", "const"):
            new[k] = g.node(kind, a)
            time[new[k]] = 0
        elif kind == "mul":
            x, y = build(a), build(b)
            new[k] = g.node("mul", x, y)
            time[new[k]] = max(time[x], time[y]) + latency["mul"]
        else:
            pool = sorted(((time[build(t)], s, build(t)) for s, t in terms(k, 1, k)), key=lambda e: e[0])
            while len(pool) > 1:
                (t1, s1, n1), (t2, s2, n2) = pool[0], pool[1]
                if s1 == s2:
                    v, s = g.node("add", n1, n2), s1
                else:
                    v, s = g.node("sub", *((n1, n2) if s1 > 0 else (n2, n1))), 1
                time[v] = max(t1, t2) + latency["add"]
                pool = sorted(pool[2:] + [(time[v], s, v)], key=lambda e: e[0])
            t, s, v = pool[0]
            if s < 0:
                v = g.node("sub", g.node("const", 0.0), v)
                time[v] = t + latency["add"]
            new[k] = v
        return new[k]

    return g, [build(o) for o in outputs]
