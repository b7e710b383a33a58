"""The plan of a modulo-scheduled dataflow pipeline: operations bound to units and cycles.

A *dataflow plan* is a straight-line program of fixed-point operations (``mul``, ``add``, ``sub``)
on ``width``-bit signed words, each bound to a functional unit of its class and to an issue cycle
``time`` counted from the start of its sample.  A new sample starts every ``ii`` cycles (the
*initiation interval*); since operation ``o`` of every sample issues at ``time mod ii`` of the
cycle counter, no two operations share a unit slot when their ``time mod ii`` differ on each unit
(checked here).  Samples are independent, so the schedule has no loop-carried dependences.

It is the one definition read by the hardware (:class:`robocordic.hdl.dataflow.DataflowCore`),
the bit-exact model (:mod:`robocordic.sim.bitexact.dataflow`) and the generator that makes it
(:mod:`robocordic.gen.modulo_schedule`).

Arithmetic (bit for bit; two's complement ``width``-bit words, ``wrap`` = the low ``width`` bits,
flagging an overflow when the exact result does not fit):

- ``mul``: ``p = a * b`` exact; ``r = p`` for ``shift == 0``, else ``floor((p + 2**(shift-1)) / 2**shift)``
  (round half up); result ``wrap(r)``.
- ``add`` / ``sub``: ``wrap(a + b)`` / ``wrap(a - b)`` (operands in the same format: nothing to round).
- ``muladd`` / ``mulsub`` (a multiply-add, :data:`FUSED`): ``p = wrap(r)`` of the ``mul`` of ``a``,
  ``b`` and ``shift``, then ``wrap(p + c)`` / ``wrap(p - c)``; it flags an overflow when either
  step does -- bit for bit the ``mul`` followed by the ``add`` / ``sub`` it replaces, without the
  product ever leaving the multiplier.

Operands (``a``, ``b`` and, of a multiply-add, ``c``) are ``("op", k)`` (the result of operation
``k``, an earlier one), ``("input", k)`` (word ``k`` of the sample) or ``("const", code)`` (a
constant word).

Timing: an operation issues in cycle ``time`` (its operands are selected and registered then; a
multiply-add's addend ``c`` :data:`ADDEND_READ` cycles later, when its product is there); its result
can be read from cycle ``time + LATENCY[kind]`` on (:meth:`DataflowPlan.ready`).  The inputs of a
sample are readable from its cycle 0.

Clusters (``cluster`` > 0 unit pairs each, or a tuple of the pair counts of consecutive clusters;
a multiplier and the adder of the same index are a pair; or ``{"mul": tuple, "add": tuple}``, the
units of each class per cluster): a unit's operand multiplexers see only its own cluster's
registers.  An input word, or a
result made in another cluster, reaches them through an *import register* of the reading cluster
(loaded every cycle), so it is read :data:`REMOTE_DELAY` cycles after it is readable where it is
made (:meth:`DataflowPlan.delay`): every long wire ends in a register, none in a multiplexer.
"""

from dataclasses import dataclass, field
from itertools import accumulate

__all__ = ["ADDEND_READ", "DataflowOp", "DataflowPlan", "FUSED", "LATENCY", "KINDS", "REMOTE_DELAY", "RESULT_OF",
           "UNIT_CLASS", "cluster_of", "operand_reads"]

#: Cycles from an operation's issue to its readable result: mul = the split 18 x 18 product
#: (:func:`robocordic.hdl.ecp5.split_multiply`: DSP input registers, the partial sums), then the
#: final sum, the rounding shift and the overflow test into the result register; add/sub = the
#: operand multiplexers and the sum into the sum + overflow register; a multiply-add = the mul,
#: then its addend's multiplexer and the sum into a second result register of the multiplier.
LATENCY = {"mul": 3, "add": 1, "sub": 1, "muladd": 4, "mulsub": 4}
KINDS = tuple(LATENCY)
#: The multiply-adds: ``round(a * b) +- c`` in a multiplier.
FUSED = ("muladd", "mulsub")
#: Cycles after a multiply-add's issue in which it reads its addend ``c``: when its product is in
#: the multiplier's result register.
ADDEND_READ = LATENCY["mul"]
#: Cycles an operand made in another cluster of units (or an input word) takes to reach an operand
#: multiplexer: one import register in the reading cluster.
REMOTE_DELAY = 1
#: The unit class of each kind (add and sub share the adders, the multiply-adds are multipliers').
UNIT_CLASS = {"mul": "mul", "add": "add", "sub": "add", "muladd": "mul", "mulsub": "mul"}
#: The result register each kind writes: a multiplier's product or sum register, an adder's.
RESULT_OF = {"mul": "mul", "add": "add", "sub": "add", "muladd": "mac", "mulsub": "mac"}


def cluster_of(unit, cluster, cls="mul"):
    """The cluster of unit ``unit`` of class ``cls`` with ``cluster`` pairs per cluster (0: one
    cluster; a multiplier and the adder of the same index are one pair), with ``cluster[c]`` pairs
    in cluster ``c`` (a tuple, clusters in unit order), or with ``cluster[cls][c]`` units of
    class ``cls`` in cluster ``c`` (a dict of such tuples)."""
    if isinstance(cluster, dict):
        cluster = cluster[cls]
    if isinstance(cluster, tuple):
        return next((c for c, end in enumerate(accumulate(cluster)) if unit < end), len(cluster))
    return unit // cluster if cluster else 0


@dataclass(frozen=True)
class DataflowOp:
    """One operation: ``kind`` (:data:`KINDS`) of operands ``a``, ``b`` and, for a multiply-add,
    the addend ``c``; ``shift`` (mul and multiply-adds, >= 0) the rounding right shift of the exact
    product; bound to ``unit`` of its class, issued at ``time``."""
    kind: str
    a: tuple
    b: tuple
    shift: int
    unit: int
    time: int
    c: tuple = None


def operand_reads(op):
    """``(port, source, cycle)`` of each operand of ``op``: ``a`` and ``b`` in its issue cycle, a
    multiply-add's ``c`` :data:`ADDEND_READ` cycles later."""
    reads = (("a", op.a, op.time), ("b", op.b, op.time))
    return reads + (("c", op.c, op.time + ADDEND_READ),) if op.kind in FUSED else reads


@dataclass(frozen=True)
class DataflowPlan:
    """A modulo-scheduled dataflow program (module docstring).

    ``outputs`` are operand references (as ``DataflowOp.a``); ``input_names`` / ``input_fracs`` and
    ``output_names`` / ``output_fracs`` name the words and give their fraction bits (the formats of
    the stream payloads); ``units`` the number of units of each class (``{"mul": M, "add": A}``).
    """
    name: str
    width: int
    ii: int
    ops: tuple
    units: dict
    input_names: tuple
    input_fracs: tuple
    outputs: tuple
    output_names: tuple
    output_fracs: tuple
    cluster: int = 0
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        if not isinstance(self.width, int) or not 8 <= self.width <= 32:
            raise ValueError(f"DataflowPlan width must be an integer in 8..32 (the 64-bit model), not {self.width!r}")
        if not isinstance(self.ii, int) or self.ii < 1:
            raise ValueError(f"DataflowPlan ii must be an integer >= 1, not {self.ii!r}")
        if isinstance(self.cluster, dict):
            if set(self.cluster) != set(self.units) or any(
                    not isinstance(t, tuple) or len(t) != len(self.cluster["mul"])
                    or not all(isinstance(c, int) and c >= 0 for c in t) or sum(t) != self.units[cls]
                    for cls, t in self.cluster.items()):
                raise ValueError(f"DataflowPlan cluster as a dict must give, per unit class of {self.units}, a tuple "
                                 f"of the units of each cluster (as many clusters in each, adding up to the "
                                 f"class's units), not {self.cluster!r}")
        elif isinstance(self.cluster, tuple):
            if not self.cluster or not all(isinstance(c, int) and c >= 1 for c in self.cluster) \
                    or sum(self.cluster) < max(self.units.values(), default=0):
                raise ValueError(f"DataflowPlan cluster as a tuple must give every cluster's unit pairs (integers "
                                 f">= 1, {max(self.units.values(), default=0)} or more in all), not {self.cluster!r}")
        elif not isinstance(self.cluster, int) or self.cluster < 0:
            raise ValueError(f"DataflowPlan cluster must be an integer >= 0 (unit pairs per cluster; 0: one) "
                             f"or a tuple of pair counts, not {self.cluster!r}")
        if len(self.input_names) != len(self.input_fracs) or len(self.outputs) != len(self.output_fracs) \
                or len(self.outputs) != len(self.output_names):
            raise ValueError("DataflowPlan names and fractions must match the inputs and outputs")
        busy = {}
        for k, op in enumerate(self.ops):
            if op.kind not in LATENCY:
                raise ValueError(f"operation {k}: kind must be one of {KINDS}, not {op.kind!r}")
            cls = UNIT_CLASS[op.kind]
            if not 0 <= op.unit < self.units.get(cls, 0):
                raise ValueError(f"operation {k}: unit {op.unit} outside 0..{self.units.get(cls, 0) - 1} ({cls})")
            if UNIT_CLASS[op.kind] != "mul" and op.shift != 0 or op.shift < 0:
                raise ValueError(f"operation {k}: shift {op.shift} (mul, multiply-adds: >= 0; add, sub: 0)")
            if (op.c is None) == (op.kind in FUSED):
                raise ValueError(f"operation {k}: a {op.kind} " + ("needs an addend c" if op.kind in FUSED
                                                                   else f"has no addend c, not {op.c!r}"))
            key = (cls, op.unit, op.time % self.ii)
            if key in busy:
                raise ValueError(f"operations {busy[key]} and {k} share {cls} unit {op.unit} at slot {key[2]}")
            busy[key] = k
            for port, src, cycle in operand_reads(op):
                self._check_source(src, k)
                if self.ready(src) + self.delay(src, op) > cycle:
                    raise ValueError(f"operation {k} reads {src} at cycle {cycle} (port {port}), readable there "
                                     f"only from cycle {self.ready(src) + self.delay(src, op)}")
        for src in self.outputs:
            self._check_source(src, len(self.ops))

    def _check_source(self, src, k):
        kind, idx = src
        if kind == "op" and not 0 <= idx < k:
            raise ValueError(f"operation {k}: operand ('op', {idx}) must be an earlier operation")
        if kind == "input" and not 0 <= idx < len(self.input_names):
            raise ValueError(f"operation {k}: input {idx} outside 0..{len(self.input_names) - 1}")
        if kind == "const" and not -(1 << (self.width - 1)) <= idx < (1 << (self.width - 1)):
            raise ValueError(f"operation {k}: constant {idx} does not fit {self.width} bits")
        if kind not in ("op", "input", "const"):
            raise ValueError(f"operation {k}: operand kind {kind!r}")

    # derived timing --------------------------------------------------------------------------
    def home(self, unit, cls="mul"):
        """The cluster of unit ``unit`` of class ``cls`` (:func:`cluster_of`)."""
        return cluster_of(unit, self.cluster, cls)

    def home_of(self, op):
        """The cluster of the unit operation ``op`` is bound to."""
        return cluster_of(op.unit, self.cluster, UNIT_CLASS[op.kind])

    def delay(self, src, op):
        """Cycles operation ``op`` reads ``src`` after it is readable where it is made:
        :data:`REMOTE_DELAY` through an import register of ``op``'s cluster for an input word or
        another cluster's result (with clusters), else 0."""
        if not self.cluster or src[0] == "const":
            return 0
        if src[0] == "input" or self.home_of(self.ops[src[1]]) != self.home_of(op):
            return REMOTE_DELAY
        return 0

    def place(self, src, cycle):
        """Where a sample's value of ``src`` is in its cycle ``cycle`` (in the hardware of
        :class:`robocordic.hdl.dataflow.DataflowCore`): ``("const", code)``, ``("result", class,
        unit)`` / ``("input", k)`` (the register that holds it in its ready cycle) or ``("history",
        src, j)`` (``j`` samples back in its history).  Equal places are one register."""
        if src[0] == "const":
            return src
        d = cycle - self.ready(src)
        if d > 0:
            return ("history", src, (d - 1) // self.ii)
        if src[0] == "op":
            op = self.ops[src[1]]
            return ("result", RESULT_OF[op.kind], op.unit)
        return src

    def source(self, src, op, cycle=None):
        """Where operation ``op`` finds ``src`` in cycle ``cycle`` (default: its issue cycle; that
        of the port, :func:`operand_reads`): its :meth:`place`, or, from
        another cluster (or an input word, with clusters), a register of ``op``'s cluster:
        ``("import", cluster, place)``, the import of the register that holds the value in its
        ready cycle (a unit's result register or the input register: loaded every cycle, it
        carries all that register's values, each :data:`REMOTE_DELAY` cycles late), or
        ``("import", cluster, src, j)``, ``j`` samples back in the value's history in the reading
        cluster (:meth:`import_history`).  One input of ``op``'s unit's operand multiplexer."""
        cycle = op.time if cycle is None else cycle
        d = self.delay(src, op)
        if d == 0:
            return self.place(src, cycle)
        e = cycle - d - self.ready(src)
        if e == 0:
            return ("import", self.home_of(op), self.place(src, self.ready(src)))
        return ("import", self.home_of(op), src, (e - 1) // self.ii)

    def operand_sources(self):
        """``{(class, unit, port): set of sources}`` (``port`` ``"a"`` / ``"b"`` / ``"c"``;
        :meth:`source`, constants left out): the inputs of every operand multiplexer."""
        out = {}
        for op in self.ops:
            for port, src, cycle in operand_reads(op):
                if src[0] != "const":
                    out.setdefault((UNIT_CLASS[op.kind], op.unit, port), set()).add(self.source(src, op, cycle))
        return out

    def ready(self, src):
        """First cycle (from the sample's start) in which operand ``src`` can be read."""
        if src[0] == "op":
            op = self.ops[src[1]]
            return op.time + LATENCY[op.kind]
        return 0

    @property
    def initiation_interval(self):
        """Cycles between the starts of two samples at full rate."""
        return self.ii

    @property
    def output_time(self):
        """The cycle of a sample in which its outputs (and the overflow flags of all its
        operations) are collected: one after the last result is readable."""
        last = max([self.ready(("op", k)) for k in range(len(self.ops))] +
                   [self.ready(s) for s in self.outputs] + [0])
        return last + 1

    def reads(self):
        """Every operand read ``(reader, port, source, cycle)``: operations in their read cycles
        (:func:`operand_reads`; ``port`` 0 / 1 / 2 = a / b / c), outputs (``reader`` = ``"out"``,
        ``port`` = output index) at
        :attr:`output_time`.  ``cycle`` is when the source's register is read: for a read through
        an import register (:meth:`delay`) the cycle the import register loads it."""
        out = []
        for k, op in enumerate(self.ops):
            out += [(k, i, src, t - self.delay(src, op)) for i, (_, src, t) in enumerate(operand_reads(op))]
        t = self.output_time
        out += [("out", i, s, t) for i, s in enumerate(self.outputs)]
        return out

    @property
    def read_inputs(self):
        """Names of the input words some operation or output reads (the others are never used)."""
        return frozenset(self.input_names[src[1]] for _, _, src, _ in self.reads() if src[0] == "input")

    def history(self):
        """For every op/input source: the number of past samples' values the hardware keeps where
        it is made (``1 + max floor((cycle - ready - 1) / ii)`` over its reads in its own cluster
        and by the outputs after its ready cycle; 0 when it is only read in its ready cycle)."""
        need = {}
        for reader, port, src, t in self.reads():
            if src[0] == "const":
                continue
            need.setdefault(src, 0)
            if reader != "out" and self.delay(src, self.ops[reader]):
                continue                            # read through an import (:meth:`import_history`)
            d = t - self.ready(src)
            if d >= 1:
                need[src] = max(need[src], (d - 1) // self.ii + 1)
        return need

    def import_history(self):
        """``{(cluster, src): depth}`` for every value another cluster reads later than its import
        register holds it: ``depth`` registers there, shifted once every ``ii`` cycles from the
        import in the value's slot, keep it for those reads."""
        need = {}
        for op in self.ops:
            for _, src, cycle in operand_reads(op):
                key = self.source(src, op, cycle)
                if key[0] == "import" and len(key) == 4:          # ("import", cluster, src, j)
                    need[key[1:3]] = max(need.get(key[1:3], 0), key[3] + 1)
        return need

    def imports(self):
        """The ``(cluster, place)`` import registers: every place another cluster reads in the
        cycle after its value is ready, or from which an :meth:`import_history` is loaded."""
        need = {(c, self.place(src, self.ready(src))) for c, src in self.import_history()}
        for op in self.ops:
            for _, src, cycle in operand_reads(op):
                key = self.source(src, op, cycle)
                if key[0] == "import" and len(key) == 3:
                    need.add(key[1:])
        return need

    @property
    def counts(self):
        """Operations per unit class: ``{"mul": ..., "add": ...}``."""
        c = {cls: 0 for cls in set(UNIT_CLASS.values())}
        for op in self.ops:
            c[UNIT_CLASS[op.kind]] += 1
        return c

    @property
    def multipliers(self):
        return self.units.get("mul", 0)

    @property
    def adders(self):
        return self.units.get("add", 0)

    @property
    def n_mul(self):
        return self.counts["mul"]

    @property
    def n_add(self):
        return self.counts["add"]

    @property
    def n_fused(self):
        """Multiply-adds (counted among the multiplier operations as well)."""
        return sum(op.kind in FUSED for op in self.ops)
