"""Optimal buffer assignment (the paper's balancing of the ADDG) by integer linear programming.

Problem
-------
Every node ``v`` gets a start time ``t_v`` (integer, in the latency unit); the input node starts at 0.
A node's outputs appear ``lat_v`` after its start.  An edge ``e = (u.port -> v)`` must hold its value
``b_e = t_v - t_u - lat_u >= 0`` time units, so every multi-input node receives all operands in the same
cycle (maximum pipelining: one new pose per time unit, no stalls).  The output node's start is the
initial delay; by default it is fixed to its minimum, the longest path (``min_latency=True``), and
among those schedules the storage is minimised.

All edges leaving one producer port carry the same value, so they share one tapped delay line of
length ``l_P = max_e b_e`` (each consumer taps it at ``b_e``): the cost is ``sum_P w_P l_P``, with
``w_P`` the operand's bit width when ``weight`` is given (register bits), 1 otherwise (stages).
The ILP is::

    minimise   sum_P w_P l_P
    subject to t_v - t_u - l_P            <= -lat_u    for every edge (u.port -> v) of port P
               t_u - t_v                  <= -lat_u    (b_e >= 0)
               t_input = 0,  t_output = longest path (or free when min_latency=False)
               t, l integer >= 0

solved with :func:`scipy.optimize.milp` (HiGHS).  The constraint matrix is that of a network
(difference constraints), so the LP relaxation is already integral; the MILP call makes it explicit.

Shared PEs (``odd_pairs``): two CCMs ``a``, ``b`` on the two threads of one C-slowed PE
(:mod:`robocordic.hdl.cslow`: thread ``t mod 2`` owns cycle ``t``) must start in cycles of opposite parity,
``t_b - t_a = 2 k_ab + 1`` with ``k_ab`` a free integer: these rows break the network structure, so
the integrality is real.  Where no schedule of the minimum latency satisfies them, the output's
start is moved one unit later at a time (``initial_delay`` reports it).

Latency units: ``"stage"`` (every CCM 1, the paper's unit; switching, input and output nodes 0) or
``"cycle"`` (the clock cycles of the generated pipeline, :func:`robocordic.hdl.pipeline_plan.node_latency`: a CCM
its PE's ``CordicConfig(...).latency`` plus its registered input conversions, a switch 2, input and
output 0).
"""

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp

from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.pipeline_plan import node_latency

__all__ = ["Schedule", "DelayLine", "assign_buffers", "node_latencies", "UNITS"]

UNITS = ("stage", "cycle")


@dataclass
class DelayLine:
    """The delay line of one producer port: ``length`` and the tap of every consumer."""

    producer: tuple
    length: int
    taps: dict                    # {(consumer node, consumer port): tap}
    weight: float = 1.0

    @property
    def tapped(self):
        """A tapped delay line: at least two distinct tap positions in use on a line of length > 0."""
        return self.length > 0 and len(set(self.taps.values())) >= 2


@dataclass
class Schedule:
    """Result of :func:`assign_buffers`.

    Attributes
    ----------
    start : dict
        ``{node: start time}``.
    latency : dict
        ``{node: latency}`` used.
    buffer : dict
        ``{(consumer node, consumer port): b_e}`` for every edge.
    lines : dict
        ``{(producer node, port): DelayLine}`` for every producer port with consumers.
    cost : float
        ``sum_P w_P l_P`` (register bits with weights, stages without).
    initial_delay : int
        Start of the output node (the pipeline's fill latency in the unit).
    unit : str
    """

    start: dict
    latency: dict
    buffer: dict
    lines: dict
    cost: float
    initial_delay: int
    unit: str = "stage"
    solver: dict = field(default_factory=dict)

    @property
    def buffer_stages(self):
        """Total delay-line length (shared lines counted once, by their longest tap)."""
        return int(sum(line.length for line in self.lines.values()))

    @property
    def tapped_delay_lines(self):
        return sum(1 for line in self.lines.values() if line.tapped)

    @property
    def delay_lines(self):
        """Lines of length > 0."""
        return sum(1 for line in self.lines.values() if line.length > 0)

    @property
    def unshared_buffer_stages(self):
        """Total if every edge had its own buffer (what sharing saves)."""
        return int(sum(self.buffer.values()))

    def check(self, graph):
        """Every operand arrives exactly at its consumer's start; raises ``ValueError`` otherwise."""
        for e in graph.edges:
            arrival = self.start[e.src] + self.latency[e.src] + self.buffer[(e.dst, e.dst_port)]
            if arrival != self.start[e.dst]:
                raise ValueError(f"edge {e.src}.{e.port} -> {e.dst}.{e.dst_port} arrives at {arrival}, "
                                 f"node starts at {self.start[e.dst]}")
            if self.buffer[(e.dst, e.dst_port)] < 0:
                raise ValueError(f"edge {e.src}.{e.port} -> {e.dst}.{e.dst_port} has a negative buffer")
        return True


def node_latencies(graph, unit="stage", config=None):
    """``{node: latency}``: ``stage`` 1 per CCM; ``cycle`` :func:`robocordic.hdl.pipeline_plan.node_latency` (the
    PE latency for the CCM's function/mode plus its input conversion register; switches 2).

    ``config`` is the base :class:`robocordic.hdl.cordic_config.CordicConfig` for ``cycle`` (default
    ``CordicConfig()``); function and mode are set per CCM.
    """
    if unit not in UNITS:
        raise ValueError(f"unit must be one of {UNITS}, not {unit!r}")
    if unit == "cycle":
        base = config or CordicConfig()
        cache = {}
        out = {}
        for node in graph.nodes.values():
            if node.kind == "ccm":
                if node.op not in cache:
                    cache[node.op] = node_latency(
                        "ccm", base.replace(function=node.op[0], mode=node.op[1]))
                out[node.name] = int(cache[node.op])
            else:
                out[node.name] = node_latency(node.kind, arch=base.architecture)
        return out
    return {name: (1 if node.kind == "ccm" else 0) for name, node in graph.nodes.items()}


def _weights(graph, weight):
    cons = graph.consumers()
    if weight is None:
        return {p: 1.0 for p in cons}
    out = {}
    for p, edges in cons.items():
        if callable(weight):
            w = max(float(weight(e)) for e in edges)
        elif p in weight:
            w = float(weight[p])
        else:
            ws = [float(weight[e.consumer]) for e in edges if e.consumer in weight]
            if not ws:
                raise ValueError(f"weight: no width for producer {p} or any of its consumers")
            w = max(ws)
        if not w > 0:
            raise ValueError(f"weight of {p} must be > 0, not {w}")
        out[p] = w
    return out


def assign_buffers(graph, latency="stage", weight=None, min_latency=True, time_limit=10.0,
                   odd_pairs=()):
    """Start times and buffers of minimum total storage (see the module docstring).

    Parameters
    ----------
    graph : gen.graph.TaskGraph
    latency : str or dict or callable
        ``"stage"`` / ``"cycle"`` (see :func:`node_latencies`), ``{node: latency}``, or ``f(node)``.
    weight : None, dict or callable
        Bit width per operand: ``{(producer node, port): w}``, ``{(consumer node, port): w}`` (a shared
        line takes the widest of its consumers) or ``f(edge)``; None counts stages.
    min_latency : bool
        Fix the output's start to the longest path (the minimum initial delay); with
        ``odd_pairs``, to the first later start at which they can be met.
    odd_pairs : sequence of (str, str)
        CCM pairs that share a two-thread PE: their starts must differ by an odd number of
        units.
    time_limit : float
        Seconds the MILP solver may take per try.

    Returns
    -------
    Schedule
        Checked (:meth:`Schedule.check`): every operand arrives at its consumer's start.
    """
    graph.validate()
    unit = latency if isinstance(latency, str) else "custom"
    lat = _node_latency_map(graph, latency)
    odd_pairs = [tuple(p) for p in odd_pairs]
    _check_odd_pairs(graph, odd_pairs)
    ilp = _BufferILP(graph, lat, _weights(graph, weight), odd_pairs)
    res = ilp.solve(min_latency, time_limit)
    start, buffer, lines = ilp.schedule(res)
    sched = Schedule(start=start, latency=lat, buffer=buffer, lines=lines,
                     cost=float(sum(ilp.w[p] * lines[p].length for p in ilp.ports)),
                     initial_delay=start[graph.output_node.name], unit=unit,
                     solver={"status": res.message, "objective": float(res.fun)})
    sched.check(graph)
    return sched


def _node_latency_map(graph, latency):
    """``{node: latency}`` from the ``latency`` argument of :func:`assign_buffers`."""
    if isinstance(latency, str):
        lat = node_latencies(graph, latency)
    elif callable(latency):
        lat = {name: int(latency(node)) for name, node in graph.nodes.items()}
    else:
        lat = {name: int(latency[name]) for name in graph.nodes}
    if any(v < 0 for v in lat.values()):
        raise ValueError("node latencies must be >= 0")
    return lat


def _check_odd_pairs(graph, odd_pairs):
    for a, b in odd_pairs:
        for n in (a, b):
            if n not in graph.nodes:
                raise ValueError(f"odd_pairs: no node {n!r} in the graph")
        if a == b:
            raise ValueError(f"odd_pairs: node {a!r} cannot share a PE with itself")


class _BufferILP:
    """The ILP of the module docstring: variables ``t_v`` (node starts), ``l_P`` (line lengths)
    and ``k_ab`` (the odd-pair multiples), in that order."""

    def __init__(self, graph, lat, w, odd_pairs):
        self.graph, self.lat, self.w = graph, lat, w
        self.names = list(graph.nodes)
        self.index = {n: i for i, n in enumerate(self.names)}
        self.cons = graph.consumers()
        self.ports = list(self.cons)
        self.pindex = {p: len(self.names) + k for k, p in enumerate(self.ports)}
        self.kindex = {pair: len(self.names) + len(self.ports) + k
                       for k, pair in enumerate(odd_pairs)}
        self.nv = len(self.names) + len(self.ports) + len(odd_pairs)

    def _rows(self):
        """The constraint rows and their bounds ``(rows, lb, ub)``."""
        index, pindex, lat, nv = self.index, self.pindex, self.lat, self.nv
        rows, lb, ub = [], [], []
        for p, edges in self.cons.items():
            u = index[p[0]]
            for e in edges:
                v = index[e.dst]
                r = np.zeros(nv)
                r[v], r[u], r[pindex[p]] = 1, -1, -1        # t_v - t_u - l_P <= -lat_u
                rows.append(r), lb.append(-np.inf), ub.append(-lat[p[0]])
                r = np.zeros(nv)
                r[u], r[v] = 1, -1                           # t_u - t_v <= -lat_u
                rows.append(r), lb.append(-np.inf), ub.append(-lat[p[0]])
        for (a, b), k in self.kindex.items():
            r = np.zeros(nv)
            r[index[b]], r[index[a]], r[k] = 1, -1, -2      # t_b - t_a - 2 k = 1
            rows.append(r), lb.append(1), ub.append(1)
        return rows, lb, ub

    def solve(self, min_latency, time_limit):
        """The :func:`scipy.optimize.milp` result (``RuntimeError`` when it fails)."""
        graph, index, nv = self.graph, self.index, self.nv
        c = np.zeros(nv)
        for p in self.ports:
            c[self.pindex[p]] = self.w[p]
        rows, lb, ub = self._rows()
        depth = graph.depth(lambda node: self.lat[node.name])
        lo = np.zeros(nv)
        hi = np.full(nv, np.inf)
        for k in self.kindex.values():
            lo[k] = -np.inf
        lo[index[graph.input_node.name]] = hi[index[graph.input_node.name]] = 0
        # with odd pairs the minimum latency may have no schedule: the next starts are tried (one
        # unit later per pair is always enough: delaying one CCM of a pair by one unit fixes it)
        tries = range(depth, depth + 2 * len(self.kindex) + 1) if min_latency else [None]
        for t_out in tries:
            if t_out is not None:
                lo[index[graph.output_node.name]] = hi[index[graph.output_node.name]] = t_out
            res = milp(c, constraints=LinearConstraint(np.array(rows), lb, ub),
                       integrality=np.ones(nv), bounds=Bounds(lo, hi),
                       options={"time_limit": time_limit})
            if res.status == 0 and res.x is not None:
                break
        if res.status != 0 or res.x is None:
            raise RuntimeError(f"buffer-assignment ILP failed: {res.message}")
        return res

    def schedule(self, res):
        """``(start, buffer, lines)`` of a solved ILP."""
        x = np.round(res.x).astype(int)
        start = {n: int(x[self.index[n]]) for n in self.names}
        buffer, lines = {}, {}
        for p, edges in self.cons.items():
            taps = {}
            for e in edges:
                b = start[e.dst] - start[e.src] - self.lat[e.src]
                buffer[e.consumer] = b
                taps[e.consumer] = b
            lines[p] = DelayLine(producer=p, length=max(taps.values()), taps=taps,
                                 weight=self.w[p])
        return start, buffer, lines
