"""The task graph (the paper's ADDG): CORDIC computational modules, switching nodes, one edge per operand.

A :class:`TaskGraph` holds nodes in topological order (a node may only use values of nodes added before
it, so the graph is acyclic by construction):

``input``
    One node; its output ports are the pose fields (``nx`` ... ``pz``, real-valued) and the configuration
    bits (``arm``, ``elbow``, ``wrist``, ``flip``; value 1 means indicator +1, 0 means -1).
``ccm``
    One CORDIC operation: ``op = (function, mode)`` with function ``circular|linear|hyperbolic`` and mode
    ``rotation|vectoring``; operands ``x``, ``y``, ``z`` each an edge or a constant; ``outputs`` lists
    the used output ports (``x``, ``y``, ``z``).  Its value is :func:`robocordic.sim.golden.cordic.cordic_golden`.
``switch``
    Routing and negation, no arithmetic; output port ``out``.  ``op`` is one of

    - ``("pass",)``: ``out = in``
    - ``("neg",)``: ``out = -in``
    - ``("neg_if", polarity)``: ``out = -in`` where the 1-bit operand ``bit`` equals ``polarity``
    - ``("neg_if_negative",)``: ``out = -in`` where the operand ``sign`` is negative (its sign bit)
    - ``("select",)``: ``out = in1`` where ``bit`` is 1, else ``in0``
``output``
    One node; its operands are the results (``theta1`` ... ``theta6``).

Edges are derived from the operands: one :class:`Edge` per operand that is not a constant, from a
producer ``(node, port)`` to a consumer ``(node, port)``.  Several edges from the same producer port
are a fan-out; the scheduler gives them one shared tapped delay line.

CCM domains (the PE's, :mod:`robocordic.hdl.cordic_schedule`) are checked by :func:`evaluate`:
hyperbolic vectoring ``|y| <= 4/5 x`` (``hdl.cordic_schedule.HYP_RATIO``, the standard PE; a PE with
``CordicConfig.hyperbolic_extension=1`` reaches ``|y| <= 31/32 x``); linear rotation ``|z| <= 2``; linear vectoring
``|y| <= 2 |x|``; hyperbolic rotation ``|z| <= 1.118``; circular rotation ``|z| <= pi + 1.743`` (the PE
folds ``|z| > pi/2`` by one half turn, then the micro-rotations reach ``sum atan 2^-i = 1.743``); circular
vectoring has full range (a zero vector has no angle: reported as singular).
"""

from dataclasses import dataclass, field

import numpy as np

from robocordic.hdl.cordic_config import FUNCTIONS, MODES
from robocordic.hdl.cordic_schedule import HYP_RATIO
from robocordic.hdl.normalise import out_of_reach
from robocordic.hdl.pipeline_plan import SWITCH_OPS, SWITCH_PORTS, apply_switch
from robocordic.sim.golden.cordic import cordic_golden

__all__ = ["Operand", "Node", "Edge", "TaskGraph", "Evaluation", "evaluate", "domain_use", "DOMAIN",
           "GraphError"]

# The CCM functions and modes (hdl.cordic_config) and the switch operations (hdl.pipeline_plan,
# with their numpy evaluation apply_switch) are the hardware's own: one definition each.

#: The PE's hyperbolic-vectoring ratio (:data:`robocordic.hdl.cordic_schedule.HYP_RATIO`).
_HYP_RATIO = HYP_RATIO[0] / HYP_RATIO[1]

#: Domain limits used by :func:`evaluate` (the PE's documented convergence domains).
DOMAIN = {
    "hyperbolic_vectoring_ratio": _HYP_RATIO,     # |y| <= ratio * x
    "linear_rotation_z": 2.0,                     # |z| <= 2 (shifts 0..n-1: sum 2^-i < 2)
    "linear_vectoring_ratio": 2.0,                # |y| <= 2 |x|
    "hyperbolic_rotation_z": 1.1182,              # |z| <= sum of atanh(2^-i) with repeats
    "circular_rotation_z": np.pi + 1.7432866,     # one fold by pi, then sum of atan(2^-i)
}


class GraphError(ValueError):
    """A malformed graph (unknown node or port, wrong operands)."""


@dataclass(frozen=True)
class Operand:
    """An operand: an edge from ``source = (node, port)`` or a constant ``const_value`` (float)."""

    source: tuple | None = None
    const_value: float | None = None

    @property
    def const(self):
        return self.const_value

    @property
    def is_const(self):
        return self.source is None


@dataclass(frozen=True)
class Edge:
    """One operand movement: ``src.port`` -> ``dst.dst_port``."""

    src: str
    port: str
    dst: str
    dst_port: str

    @property
    def producer(self):
        return (self.src, self.port)

    @property
    def consumer(self):
        return (self.dst, self.dst_port)


@dataclass
class Node:
    """A node of the task graph (see the module docstring for the kinds)."""

    name: str
    kind: str
    op: tuple = None
    operands: dict = field(default_factory=dict)
    outputs: tuple = ()
    doc: str = ""
    eq: str = ""
    flags: dict = field(default_factory=dict)
    bound: float = None

    @property
    def angle_used(self):
        """A circular-vectoring CCM whose angle (z) output is used (singular if its vector is zero)."""
        return self.kind == "ccm" and self.op == ("circular", "vectoring") and "z" in self.outputs

    def ref(self, port):
        if port not in self.outputs:
            raise GraphError(f"node {self.name!r} has no output port {port!r} (has {list(self.outputs)})")
        return (self.name, port)

    def __getattr__(self, port):
        # n.x, n.y, n.z, n.out, n.px ... as producer references
        outputs = self.__dict__.get("outputs", ())
        if port in outputs:
            return (self.__dict__["name"], port)
        raise AttributeError(port)


class TaskGraph:
    """A directed acyclic data-dependency graph of CCMs (see the module docstring).

    Parameters
    ----------
    name : str
    """

    def __init__(self, name="graph"):
        self.name = name
        self.nodes = {}
        self.meta = {}

    # Construction ------------------------------------------------------------------------------

    def _operand(self, value, where):
        if isinstance(value, Operand):
            value = value.source if value.source is not None else value.const_value
        if isinstance(value, tuple):
            if len(value) != 2 or value[0] not in self.nodes:
                raise GraphError(f"{where}: unknown producer {value!r}")
            producer = self.nodes[value[0]]
            if value[1] not in producer.outputs:
                raise GraphError(f"{where}: node {value[0]!r} has no output {value[1]!r}")
            return Operand(source=tuple(value))
        if isinstance(value, (int, float, np.floating)) and not isinstance(value, bool):
            if not np.isfinite(value):
                raise GraphError(f"{where}: constant must be finite, not {value!r}")
            return Operand(const_value=float(value))
        raise GraphError(f"{where}: operand must be a (node, port) reference or a number, not {value!r}")

    def _add(self, node):
        if node.name in self.nodes:
            raise GraphError(f"duplicate node name {node.name!r}")
        if node.kind == "input" and self.input_node is not None:
            raise GraphError("a task graph has one input node")
        if node.kind == "output" and self.output_node is not None:
            raise GraphError("a task graph has one output node")
        if self.output_node is not None:
            raise GraphError(f"node {node.name!r} added after the output node")
        self.nodes[node.name] = node
        return node

    def add_input(self, name, ports):
        """The input node with output ``ports``."""
        return self._add(Node(name=name, kind="input", outputs=tuple(ports)))

    def add_ccm(self, name, function, mode, x, y, z, outputs, doc="", eq="", flags=None, bound=None):
        """A CCM: one CORDIC operation; ``x, y, z`` are references or constants; ``bound`` a
        proven bound on ``|x|, |y|`` (operands and outputs) from the geometry, which the formats
        use instead of the sampled range and its margin."""
        if function not in FUNCTIONS:
            raise GraphError(f"CCM {name!r}: function must be one of {FUNCTIONS}, not {function!r}")
        if mode not in MODES:
            raise GraphError(f"CCM {name!r}: mode must be one of {MODES}, not {mode!r}")
        outputs = tuple(outputs)
        if not outputs or set(outputs) - {"x", "y", "z"}:
            raise GraphError(f"CCM {name!r}: outputs must be a non-empty subset of x, y, z, not {outputs}")
        ops = {p: self._operand(v, f"CCM {name!r} operand {p}") for p, v in (("x", x), ("y", y), ("z", z))}
        return self._add(Node(name=name, kind="ccm", op=(function, mode), operands=ops, outputs=outputs,
                              doc=doc, eq=eq, flags=dict(flags or {}), bound=bound))

    def add_switch(self, name, op, doc="", flags=None, **operands):
        """A switching node; ``op`` a tuple from :data:`SWITCH_OPS`, operands by port name;
        ``flags`` as a CCM's (a ``denormalise`` switch may carry the ``unreachable_*`` test of its
        square root: its ``ref`` out of reach)."""
        op = tuple(op)
        if not op or op[0] not in SWITCH_OPS:
            raise GraphError(f"switch {name!r}: op must start with one of {SWITCH_OPS}, not {op!r}")
        if set(operands) != set(SWITCH_PORTS[op[0]]):
            raise GraphError(f"switch {name!r} ({op[0]}): operands must be {SWITCH_PORTS[op[0]]}, "
                             f"not {tuple(operands)}")
        if op[0] == "neg_if" and (len(op) != 2 or op[1] not in (0, 1)):
            raise GraphError(f"switch {name!r}: neg_if needs a polarity 0 or 1, not {op!r}")
        if flags and (op[0] != "denormalise" or not all(f.startswith("unreachable") for f in flags)):
            raise GraphError(f"switch {name!r}: only a denormalise switch carries a flag "
                             f"(unreachable_*), not {op[0]} with {sorted(flags)}")
        ops = {p: self._operand(v, f"switch {name!r} operand {p}") for p, v in operands.items()}
        return self._add(Node(name=name, kind="switch", op=op, operands=ops, outputs=("out",), doc=doc,
                              flags=dict(flags or {})))

    def add_output(self, name, **operands):
        ops = {p: self._operand(v, f"output operand {p}") for p, v in operands.items()}
        if any(o.is_const for o in ops.values()):
            raise GraphError("output operands must be edges")
        return self._add(Node(name=name, kind="output", operands=ops, outputs=()))

    # Queries ------------------------------------------------------------------------------------

    @property
    def input_node(self):
        return next((n for n in self.nodes.values() if n.kind == "input"), None)

    @property
    def output_node(self):
        return next((n for n in self.nodes.values() if n.kind == "output"), None)

    @property
    def ccms(self):
        return [n for n in self.nodes.values() if n.kind == "ccm"]

    @property
    def switches(self):
        return [n for n in self.nodes.values() if n.kind == "switch"]

    @property
    def edges(self):
        """Every non-constant operand as an :class:`Edge`, consumers in node order."""
        return [Edge(op.source[0], op.source[1], node.name, port)
                for node in self.nodes.values() for port, op in node.operands.items() if not op.is_const]

    def consumers(self):
        """``{(producer node, port): [Edge, ...]}``."""
        out = {}
        for e in self.edges:
            out.setdefault(e.producer, []).append(e)
        return out

    def depth(self, latency=None):
        """Longest input-to-output path; ``latency(node) -> number`` (default: 1 per CCM, 0 otherwise)."""
        lat = latency or (lambda node: 1 if node.kind == "ccm" else 0)
        finish = {}
        for node in self.nodes.values():
            start = max((finish[op.source[0]] for op in node.operands.values() if not op.is_const),
                        default=0)
            finish[node.name] = start + lat(node)
        return max(finish.values(), default=0)

    def validate(self):
        """Check the graph (one input, one output, every CCM output used, operands resolved)."""
        if self.input_node is None or self.output_node is None:
            raise GraphError(f"graph {self.name!r} needs one input and one output node")
        used = {e.producer for e in self.edges}
        for node in self.nodes.values():
            if node.kind in ("ccm", "switch"):
                for port in node.outputs:
                    if (node.name, port) not in used:
                        raise GraphError(f"node {node.name!r} output {port!r} is declared used but has "
                                         f"no consumer")
        return self

    def summary(self):
        return {"ccms": len(self.ccms), "switches": len(self.switches), "edges": len(self.edges),
                "depth": self.depth()}


# ------------------------------------------------------------------------------------------------
# Float evaluation


@dataclass
class Evaluation:
    """Result of :func:`evaluate`.

    Attributes
    ----------
    values : dict
        ``{(node, port): array (N,)}`` for every producer port, and ``{(node, "in:" + port): array}``
        for every operand as its consumer receives it (constants broadcast).
    outputs : dict
        ``{name: array (N,)}`` of the output node's operands.
    domain : dict
        ``{ccm name: bool array (N,)}``: True where the CCM's inputs are outside the PE's domain.
    flags : dict
        ``{flag name: bool array (N,)}`` from the CCMs' ``flags`` annotations
        (``unreachable``/``singular``), plus ``domain`` (any CCM out of domain).
    """

    values: dict
    outputs: dict
    domain: dict
    flags: dict


def domain_use(function, mode, x, y, z):
    """How much of its PE's domain a CCM's operands use: ``(quantity, values, limit)`` with the
    quantity's description, its values and the :data:`DOMAIN` limit (``limit`` None: full range;
    ``values`` then the vector length, 0 at a singular input)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        if function == "hyperbolic" and mode == "vectoring":
            return "|y| / x", np.abs(y) / x, DOMAIN["hyperbolic_vectoring_ratio"]
        if function == "linear" and mode == "rotation":
            return "|z|", np.abs(z), DOMAIN["linear_rotation_z"]
        if function == "linear" and mode == "vectoring":
            return "|y / x|", np.abs(y / x), DOMAIN["linear_vectoring_ratio"]
        if function == "hyperbolic" and mode == "rotation":
            return "|z|", np.abs(z), DOMAIN["hyperbolic_rotation_z"]
        if function == "circular" and mode == "rotation":
            return "|z| (rad)", np.abs(z), DOMAIN["circular_rotation_z"]
    return "|(x, y)|", np.hypot(x, y), None


def _domain_violation(function, mode, x, y, z):
    if function == "hyperbolic" and mode == "vectoring":
        return ~(np.abs(y) <= DOMAIN["hyperbolic_vectoring_ratio"] * x)
    if function == "linear" and mode == "rotation":
        return ~(np.abs(z) <= DOMAIN["linear_rotation_z"])
    if function == "linear" and mode == "vectoring":
        return ~(np.abs(y) <= DOMAIN["linear_vectoring_ratio"] * np.abs(x))
    if function == "hyperbolic" and mode == "rotation":
        return ~(np.abs(z) <= DOMAIN["hyperbolic_rotation_z"])
    if function == "circular" and mode == "rotation":
        return ~(np.abs(z) <= DOMAIN["circular_rotation_z"])
    return ~np.isfinite(x + y + z)


def evaluate(graph, inputs, singular_tol=1e-9):
    """Evaluate ``graph`` in float64, each CCM by :func:`robocordic.sim.golden.cordic.cordic_golden`.

    Parameters
    ----------
    graph : TaskGraph
    inputs : dict
        Arrays ``(N,)`` (or scalars) for every input port; configuration bits as 0/1.
    singular_tol : float
        A CCM flagged ``singular`` (circular vectoring) is singular where ``hypot(x, y) < singular_tol``;
        one flagged ``unreachable`` (hyperbolic vectoring) where ``|y| >= x``.

    Returns
    -------
    Evaluation
    """
    inode = graph.input_node
    missing = [p for p in inode.outputs if p not in inputs]
    if missing:
        raise GraphError(f"evaluate: missing input(s) {missing}")
    arrays = {p: np.atleast_1d(np.asarray(inputs[p], dtype=np.float64)) for p in inode.outputs}
    N = max(a.shape[0] for a in arrays.values())
    values = {(inode.name, p): np.broadcast_to(a, (N,)).astype(np.float64) for p, a in arrays.items()}
    domain, flags = {}, {}

    def operand(node, port):
        op = node.operands[port]
        v = np.full(N, op.const_value) if op.is_const else values[op.source]
        values[(node.name, "in:" + port)] = v
        return v

    with np.errstate(invalid="ignore", divide="ignore"):
        for node in graph.nodes.values():
            if node.kind == "ccm":
                x, y, z = (operand(node, p) for p in ("x", "y", "z"))
                function, mode = node.op
                out = cordic_golden(function, mode, x, y, z)
                for port, v in zip(("x", "y", "z"), out):
                    if port in node.outputs:
                        values[(node.name, port)] = v
                domain[node.name] = _domain_violation(function, mode, x, y, z)
                for flag in node.flags:
                    if flag.startswith("unreachable"):
                        hit = ~(np.abs(y) < x)
                    else:
                        hit = np.hypot(x, y) < singular_tol
                    flags[flag] = flags.get(flag, np.zeros(N, bool)) | hit
            elif node.kind == "switch":
                ins = {p: operand(node, p) for p in node.operands}
                out = apply_switch(node.op, ins, node.name)
                values[(node.name, "out")] = out
                for flag in node.flags:
                    flags[flag] = flags.get(flag, np.zeros(N, bool)) | out_of_reach(ins["ref"])
            elif node.kind == "output":
                for p in node.operands:
                    operand(node, p)
    onode = graph.output_node
    outputs = {p: values[(onode.name, "in:" + p)] for p in onode.operands}
    flags["domain"] = np.any(np.stack(list(domain.values())), axis=0) if domain else np.zeros(N, bool)
    return Evaluation(values=values, outputs=outputs, domain=domain, flags=flags)
