"""Homogeneous linear recurrences as data, three solvers, and their traces (the SIMD schedule).

Lee & Chang (section 3, eq. 14) rewrite every recursion of Newton-Euler in base coordinates as
``x(i) = x(i-1) * a(i)`` with an associative operator ``*`` (matrix product or vector sum).  Here a
recurrence is data — :class:`Recurrence` (name, operator, direction, elements) — and it is solved by
executing a :class:`Trace`, which says at every time step which processor combines which elements.
The three solvers differ only in the trace they generate:

- ``serial``   one processor, ``L - 1`` steps;
- ``doubling`` recursive doubling (Hillis-Steele / Kogge-Stone), ``ceil(log2 L)`` steps on ``L - 1``
  processors (fewer processors fold each step, Brent's scheme);
- ``pfp``      the p-fold parallel algorithm, steps P1-P5, for any ``1 <= p`` (``p <= L - 1`` useful).

Element positions and segments
------------------------------
A recurrence has ``L`` elements ``e[0] .. e[L-1]`` in position order.  Its solutions are

- forward:  ``x[k] = e[0] * e[1] * ... * e[k]``      (prefix products, ``0R_k = 0R_1 1R_2 ... k-1R_k``)
- backward: ``x[k] = e[k] * e[k+1] * ... * e[L-1]``  (suffix products, ``f_i = F_i + ... + F_n + f_{n+1}``)

Every value a solver computes is a *segment product* ``P(lo, hi) = e[lo] * ... * e[hi]`` (inclusive,
always multiplied in position order, lower positions on the left, so non-commutative operators are safe
in both directions).  ``P(i, i)`` is element ``i``; every segment is computed at most once (single
assignment), so a value is named by its segment.

Trace format (``robocordic.trace/1``, stable)
---------------------------------------------
``Trace.to_dict()`` gives (JSON-serialisable)::

    {"format": "robocordic.trace/1",
     "algorithm": "serial" | "doubling" | "pfp",
     "processors": p,                 # PEs the schedule may use, numbered 0 .. p-1
     "length": L,                     # number of elements
     "direction": "forward" | "backward",
     "steps": [                       # one entry per time step, executed in order
        {"phase": "P3",               # serial | D<k> (doubling round k, 1-based) | P3 | P4 | P5
         "ops": [{"pe": 0, "out": [lo, hi], "left": [lo, m], "right": [m + 1, hi]}, ...]},
        ...],
     "outputs": [[lo, hi], ...]}      # outputs[k] = segment holding x[k]

Rules every trace obeys (checked by :func:`validate_trace`): within a step each PE does at most one
operation; an operation reads only segments that exist before its step (elements, or outputs of earlier
steps); ``left.hi + 1 == right.lo`` and ``out == [left.lo, right.hi]``; no segment is produced twice;
every ``x[k]`` is available at the end, and every element is read by some operation or is an output.
Time = number of steps; one step = one application of the operator per busy PE.
"""

from dataclasses import dataclass
import json
import math

from . import vec3

__all__ = ["OPERATORS", "DIRECTIONS", "ALGORITHMS", "TRACE_FORMAT", "Op", "Step", "Trace", "Recurrence",
           "serial_trace", "doubling_trace", "pfp_trace", "make_trace", "validate_trace", "execute",
           "solve", "solve_serial", "solve_doubling", "solve_pfp", "pfp_paper_time", "TraceError"]

TRACE_FORMAT = "robocordic.trace/1"
DIRECTIONS = ("forward", "backward")
ALGORITHMS = ("serial", "doubling", "pfp")


def _vector_sum(u, v):
    return vec3.add(u, v)


def _matrix_product(a, b):
    return vec3.matmul(a, b)


def _scalar_sum(u, v):
    return u + v


def _scalar_product(u, v):
    return u * v


#: Associative operators by name: ``combine(left, right)`` with ``left`` the lower positions.
OPERATORS = {
    "vector_sum": _vector_sum,        # 3-vectors (tuples), eqs. 18, 20, 22, 28, 30
    "matrix_product": _matrix_product,  # 3 x 3 matrices (row tuples), eq. 15
    "scalar_sum": _scalar_sum,
    "scalar_product": _scalar_product,
}


class TraceError(ValueError):
    """A trace violates the rules of the format."""


@dataclass(frozen=True)
class Op:
    """Processor ``pe`` computes ``P(out) = P(left) * P(right)`` (segments are ``(lo, hi)`` tuples)."""
    pe: int
    out: tuple
    left: tuple
    right: tuple

    def to_dict(self):
        return {"pe": self.pe, "out": list(self.out), "left": list(self.left), "right": list(self.right)}


@dataclass(frozen=True)
class Step:
    phase: str
    ops: tuple

    def to_dict(self):
        return {"phase": self.phase, "ops": [op.to_dict() for op in self.ops]}


@dataclass(frozen=True)
class Trace:
    """The schedule of one recurrence solve; see the module docstring for the format."""
    algorithm: str
    processors: int
    length: int
    direction: str
    steps: tuple
    outputs: tuple

    @property
    def n_steps(self):
        return len(self.steps)

    @property
    def n_ops(self):
        return sum(len(s.ops) for s in self.steps)

    def phase_steps(self):
        """``{phase: number of steps}`` in order of first appearance."""
        out = {}
        for s in self.steps:
            out[s.phase] = out.get(s.phase, 0) + 1
        return out

    def to_dict(self):
        return {"format": TRACE_FORMAT, "algorithm": self.algorithm, "processors": self.processors,
                "length": self.length, "direction": self.direction,
                "steps": [s.to_dict() for s in self.steps], "outputs": [list(o) for o in self.outputs]}

    def to_json(self, **kw):
        return json.dumps(self.to_dict(), **kw)

    @classmethod
    def from_dict(cls, d):
        if d.get("format") != TRACE_FORMAT:
            raise TraceError(f"trace format must be {TRACE_FORMAT!r}, not {d.get('format')!r}")
        steps = tuple(Step(s["phase"], tuple(Op(o["pe"], tuple(o["out"]), tuple(o["left"]), tuple(o["right"]))
                                             for o in s["ops"])) for s in d["steps"])
        return cls(d["algorithm"], d["processors"], d["length"], d["direction"], steps,
                   tuple(tuple(o) for o in d["outputs"]))


# ------------------------------------------------------------------------------------------------
# Trace generators.  Each is written for the forward direction; backward traces are its mirror image
# (position i <-> L-1-i, operands swapped so the lower positions stay on the left).


def _check_length(length):
    if not isinstance(length, int) or length < 1:
        raise ValueError(f"recurrence length must be an integer >= 1, not {length!r}")


def _check_direction(direction):
    if direction not in DIRECTIONS:
        raise ValueError(f"direction must be one of {DIRECTIONS}, not {direction!r}")


def _forward_outputs(length):
    return tuple((0, k) for k in range(length))


def _mirror(trace):
    last = trace.length - 1

    def m(seg):
        return (last - seg[1], last - seg[0])

    steps = tuple(Step(s.phase, tuple(Op(o.pe, m(o.out), m(o.right), m(o.left)) for o in s.ops))
                  for s in trace.steps)
    outputs = tuple(m(trace.outputs[last - k]) for k in range(trace.length))
    return Trace(trace.algorithm, trace.processors, trace.length, "backward", steps, outputs)


def _finish(trace, direction):
    return trace if direction == "forward" else _mirror(trace)


def serial_trace(length, direction="forward"):
    """One processor: ``x[k] = x[k-1] * e[k]``, ``L - 1`` steps."""
    _check_length(length)
    _check_direction(direction)
    steps = tuple(Step("serial", (Op(0, (0, k), (0, k - 1), (k, k)),)) for k in range(1, length))
    return _finish(Trace("serial", 1, length, "forward", steps, _forward_outputs(length)), direction)


def _fold(phase, ops, processors, renumber=False):
    """Split one logical round into steps of at most ``processors`` ops (Brent); PE = slot in step.

    A round that fits keeps its PE numbers (when they are in range) unless ``renumber``.
    """
    if len(ops) <= processors and not renumber and all(o.pe < processors for o in ops):
        return [Step(phase, tuple(ops))]
    return [Step(phase, tuple(Op(k, o.out, o.left, o.right) for k, o in enumerate(ops[i:i + processors])))
            for i in range(0, len(ops), processors)]


def _doubling_rounds(starts, ends, pe_of):
    """Hillis-Steele rounds over consecutive blocks ``[starts[j], ends[j]]`` (block j's segment).

    Returns a list of rounds (lists of ops).  After round r block j holds ``P(starts[max(0, j-2^r+1)],
    ends[j])``; after ``ceil(log2 len)`` rounds every block holds the prefix ``P(starts[0], ends[j])``.
    """
    nb = len(starts)
    held = [(starts[j], ends[j]) for j in range(nb)]
    rounds = []
    dist = 1
    while dist < nb:
        ops = []
        new = list(held)
        for j in range(dist, nb):
            left, right = held[j - dist], held[j]
            new[j] = (left[0], right[1])
            ops.append(Op(pe_of(j), new[j], left, right))
        rounds.append(ops)
        held = new
        dist *= 2
    return rounds


def doubling_trace(length, processors=None, direction="forward"):
    """Recursive doubling: ``ceil(log2 L)`` rounds; unfolded, processor ``k-1`` computes every value
    ending at ``x[k]`` (forward), processor ``L-2-k`` every value starting at ``x[k]`` (backward).

    Parameters
    ----------
    processors : int, optional
        Default ``max(1, L - 1)`` (the most any round needs).  Fewer processors fold each round into
        ``ceil(ops / p)`` steps.
    """
    _check_length(length)
    _check_direction(direction)
    full = max(1, length - 1)
    p = full if processors is None else processors
    if not isinstance(p, int) or p < 1:
        raise ValueError(f"processors must be an integer >= 1, not {processors!r}")
    rounds = _doubling_rounds(list(range(length)), list(range(length)), lambda j: j - 1)
    steps = []
    for r, ops in enumerate(rounds, start=1):
        steps += _fold(f"D{r}", ops, p)
    return _finish(Trace("doubling", p, length, "forward", tuple(steps), _forward_outputs(length)), direction)


def pfp_trace(length, processors, direction="forward", blocks="paper"):
    """The p-fold parallel algorithm (Lee & Chang, steps P1-P5).

    P1/P2: ``s = ceil(L / p)``; block j (processor j) holds positions ``j*s .. min((j+1)*s, L) - 1``
    (the paper pads to ``m = p s`` with identities; padding is simply absent here, and so are blocks
    that would hold only padding).  P3: every processor forms the prefixes of its block serially
    (``s - 1`` steps); block 0's prefixes are final outputs.  P4: the block totals form a recurrence of
    size p' (non-empty blocks), solved by recursive doubling in ``ceil(log2 p')`` steps, giving
    ``y(j) = x[end of block j]``.  P5: every remaining ``x`` inside block j >= 1 is
    ``y(j-1) * (prefix inside block j)``; these are spread over the p processors,
    ``ceil(count / p)`` steps.

    ``blocks="balanced"`` (not in the paper) sizes the blocks ``ceil(L/p)`` or ``floor(L/p)`` so that no
    block is empty; with the paper's blocking, ``p (s - 1) >= L`` leaves empty blocks and idle
    processors (e.g. L = 15, p = 7: five blocks of 3).
    """
    _check_length(length)
    _check_direction(direction)
    p = processors
    if not isinstance(p, int) or p < 1:
        raise ValueError(f"processors must be an integer >= 1, not {processors!r}")
    s = -(-length // p)
    if blocks == "paper":
        starts = [j * s for j in range(p) if j * s < length]
        ends = [min(b + s, length) - 1 for b in starts]
    elif blocks == "balanced":
        q, r = divmod(length, p)
        sizes = [q + 1 if j < r else q for j in range(p)]
        starts = [sum(sizes[:j]) for j in range(p) if sizes[j]]
        ends = [b + sz - 1 for b, sz in zip(starts, [z for z in sizes if z])]
    else:
        raise ValueError(f"blocks must be 'paper' or 'balanced', not {blocks!r}")
    steps = []
    # P3: serial prefixes inside each block, processor j on block j.
    for i in range(1, s):
        ops = tuple(Op(j, (b, b + i), (b, b + i - 1), (b + i, b + i))
                    for j, (b, e) in enumerate(zip(starts, ends)) if b + i <= e)
        if ops:
            steps.append(Step("P3", ops))
    # P4: recursive doubling over the block totals.
    for ops in _doubling_rounds(starts, ends, lambda j: j):
        steps.append(Step("P4", tuple(ops)))
    # P5: the intermediate outputs of blocks 1 .. p'-1.
    ops = [Op(0, (0, k), (0, b - 1), (b, k))
           for b, e in zip(starts[1:], ends[1:]) for k in range(b, e)]
    steps += _fold("P5", ops, p, renumber=True)
    steps = [st for st in steps if st.ops]
    return _finish(Trace("pfp", p, length, "forward", tuple(steps), _forward_outputs(length)), direction)


def make_trace(length, algorithm="serial", processors=None, direction="forward", blocks="paper"):
    """Trace of ``algorithm`` for a recurrence of ``length`` elements (see the solvers).

    ``blocks`` applies to ``pfp`` only (see :func:`pfp_trace`).
    """
    if algorithm == "serial":
        if processors not in (None, 1):
            raise ValueError(f"the serial solver uses exactly 1 processor, not {processors!r}")
        return serial_trace(length, direction)
    if algorithm == "doubling":
        return doubling_trace(length, processors, direction)
    if algorithm == "pfp":
        if processors is None:
            raise ValueError("the pfp solver needs a processor count (processors >= 1)")
        return pfp_trace(length, processors, direction, blocks)
    raise ValueError(f"algorithm must be one of {ALGORITHMS}, not {algorithm!r}")


def pfp_paper_time(n, p):
    """Lee & Chang's T_p for a recurrence of size n + 1 on p processors (their formula, for comparison)."""
    s = -(-(n + 1) // p)
    log = math.ceil(math.log2(p)) if p > 1 else 0
    if (n + 1) % p:
        return s + -(-(n - p - s + 3) // p) + log - 1
    return s + -(-(n - p - s + 2) // p) + log - 1


def validate_trace(trace):
    """Check every rule of the trace format; raise :class:`TraceError` naming the first violation.

    Returns ``{"reads": {segment: count}, "produced": {segment: step}}`` for further checks.
    """
    L = trace.length
    available = {(i, i): -1 for i in range(L)}
    reads = {}
    for t, step in enumerate(trace.steps):
        pes = [op.pe for op in step.ops]
        if len(set(pes)) != len(pes):
            raise TraceError(f"step {t}: a processor does two operations: {pes}")
        new = {}
        for op in step.ops:
            if not 0 <= op.pe < trace.processors:
                raise TraceError(f"step {t}: pe {op.pe} outside 0..{trace.processors - 1}")
            for seg in (op.left, op.right):
                if seg not in available:
                    raise TraceError(f"step {t}: operand {seg} is not available")
                reads[seg] = reads.get(seg, 0) + 1
            if op.left[1] + 1 != op.right[0] or op.out != (op.left[0], op.right[1]):
                raise TraceError(f"step {t}: {op.left} * {op.right} does not give {op.out}")
            if op.out in available or op.out in new:
                raise TraceError(f"step {t}: segment {op.out} produced twice")
            new[op.out] = t
        available.update(new)
    expected = _forward_outputs(L) if trace.direction == "forward" else tuple((k, L - 1) for k in range(L))
    if tuple(trace.outputs) != expected:
        raise TraceError(f"outputs {trace.outputs} are not the {trace.direction} solutions {expected}")
    for seg in trace.outputs:
        if seg not in available:
            raise TraceError(f"output {seg} is never computed")
    for i in range(L):
        if (i, i) not in reads and (i, i) not in trace.outputs:
            raise TraceError(f"element {i} is never used")
    return {"reads": reads, "produced": available}


# ------------------------------------------------------------------------------------------------
# Recurrences and their execution


@dataclass
class Recurrence:
    """A homogeneous linear recurrence as data.

    Attributes
    ----------
    name : str
        e.g. ``"rotation"``, ``"omega"``, ``"force"``.
    operator : str
        A key of :data:`OPERATORS`.
    direction : str
        ``"forward"`` (prefix products) or ``"backward"`` (suffix products).
    elements : list
        ``e[0] .. e[L-1]`` (vectors / matrices in :mod:`robocordic.sim.golden.vec3` form).
    solution : list or None
        ``x[0] .. x[L-1]`` once solved.
    trace : Trace or None
        The trace that solved it.
    """
    name: str
    operator: str
    direction: str
    elements: list
    solution: list | None = None
    trace: Trace | None = None
    meaning: str = ""

    def __post_init__(self):
        if self.operator not in OPERATORS:
            raise ValueError(f"operator must be one of {tuple(OPERATORS)}, not {self.operator!r}")
        _check_direction(self.direction)

    @property
    def length(self):
        return len(self.elements)


def execute(recurrence, trace, phase_prefix=None):
    """Solve ``recurrence`` by running ``trace``; returns ``[x[0], ..., x[L-1]]``.

    Operations are attributed to phase ``f"{phase_prefix}/{step index}"`` and the op's PE when an
    operation counter is active (so parallel time is measured from the same execution).
    """
    if trace.length != recurrence.length or trace.direction != recurrence.direction:
        raise TraceError(f"trace for {trace.length} {trace.direction} elements used on recurrence "
                         f"{recurrence.name!r} of {recurrence.length} {recurrence.direction} elements")
    combine = OPERATORS[recurrence.operator]
    values = {(i, i): e for i, e in enumerate(recurrence.elements)}
    prefix = phase_prefix or recurrence.name
    for t, step in enumerate(trace.steps):
        new = {}
        for op in step.ops:
            with vec3.at(f"{prefix}/{t:03d}", op.pe):
                new[op.out] = combine(values[op.left], values[op.right])
        values.update(new)
    return [values[seg] for seg in trace.outputs]


def solve(recurrence, algorithm="serial", processors=None):
    """Solve in place with one of the three solvers; sets ``solution`` and ``trace``; returns solution."""
    trace = make_trace(recurrence.length, algorithm, processors, recurrence.direction)
    recurrence.solution = execute(recurrence, trace)
    recurrence.trace = trace
    return recurrence.solution


def solve_serial(recurrence):
    return solve(recurrence, "serial")


def solve_doubling(recurrence, processors=None):
    return solve(recurrence, "doubling", processors)


def solve_pfp(recurrence, processors):
    return solve(recurrence, "pfp", processors)
