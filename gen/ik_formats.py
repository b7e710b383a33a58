"""Fixed-point formats of the IK pipeline, chosen from value ranges over the robot's workspace.

Every value in the pipeline is a two's-complement word of the PE width ``W``.  A CORDIC PE has one
z format (:attr:`hdl.cordic_config.CordicConfig.fmt`: angles and multipliers, at least 3 integer
bits so that pi fits) and, because every CORDIC operation is homogeneous in (x, y) -- scaling both
by 2^k scales the x, y outputs by 2^k, bit for bit, in every function and mode -- an x/y format of
its own (:attr:`hdl.pipeline.PlanNode.xy_fmt`) at whatever binary point the values allow.  An edge
carries its producer's format and the consumer re-scales it to its own
(:func:`hdl.pipeline.convert_code`: exact left shift, or right shift rounded to nearest; an
overflow raises the pose's ``invalid`` flag).  Formats are chosen as follows:

1. Sample the workspace: random joint vectors (uniform within the joint limits, or
   ``[-pi, pi]``), their hand poses by forward kinematics, the configuration indicators of the
   joint vector, so every sample is a reachable pose in one of the 8 configurations; poses near
   singularities are kept (they bound the ranges too).
2. Evaluate the task graph in float64 (each CCM by the golden CORDIC function,
   :func:`sim.golden.cordic.cordic_golden`) and record, per CCM, ``max |v|`` over its x and y
   operands and outputs, and over its z operand and output; per switch over its value (metres for
   lengths, radians for angles, dimensionless for direction cosines and products).
   The z operand of a circular rotation is taken modulo 2 pi (the edge conversion wraps it into
   [-pi, pi], :func:`hdl.pipeline.convert_code`), so a rotation by ``theta1`` in (-2 pi, 2 pi)
   keeps ``Q3``.
3. Integer bits ``I = max(I_min, floor(log2(margin * max|v|)) + 2)`` (sign included), ``I_min`` 3
   for z, 1 for x/y and switches; fraction bits ``W - I``.  ``margin`` (default 1.25) covers poses
   the sample missed and CORDIC output error.
4. The input pose uses one format for all of ``n, s, a, p``: ``Q2.(W-2)`` (direction cosines in
   [-1, 1], positions within +-2 m); joint angles leave in the format of the PE port that computes
   them.

For the PUMA 560 at 24 bits: positions, direction cosines and their products in ``Q2.22``, the
elbow square-root chain (``w +- c``, ``W``, ``sK``, ``K2``: values below 0.4) in ``Q1.23``, angles
in ``Q3.21`` (``Q4.20`` up to 2 pi: ``theta1``, ``theta23``; ``Q5.19`` for ``theta2``, up to 3 pi).
"""

import math

import numpy as np

from robocordic.gen.graph import apply_switch
from robocordic.hdl.fixed import FixedFormat

__all__ = ["INPUT_INT_BITS", "input_format", "float_evaluate", "port_ranges", "node_int_bits",
           "share_pes", "choose_formats", "sample_workspace", "boundary_margins", "puma_geometry",
           "DEFAULT_MEMORY_THRESHOLD", "build_ik_plan", "joint_error_bound", "NONSINGULAR_MARGIN",
           "graph_plan_nodes", "pose_inputs_float", "POSE_FIELDS"]

#: Delay lines of at least this many stages are built from block RAM (LUT RAM on ECP5 for the
#: short ones): a 24-bit register stage costs 24 flip-flops, a RAM word almost nothing.
DEFAULT_MEMORY_THRESHOLD = 8

#: Integer bits (sign included) of every input pose field.
INPUT_INT_BITS = 2
#: Integer bits (sign included) at least on a z port (pi must fit: the PE's rule) ...
MIN_INT_BITS = 3
#: ... and on x/y ports and switch outputs (just the sign).
MIN_XY_INT_BITS = 1


def input_format(width):
    """Format of the input pose fields: ``Q2.(width-2)`` (direction cosines in [-1, 1],
    positions within +-2 m)."""
    return FixedFormat(width, width - INPUT_INT_BITS)


def float_evaluate(plan_nodes, inputs):
    """Float64 evaluation of the pipeline's nodes (golden CORDIC per CCM).

    Parameters
    ----------
    plan_nodes : dict of str -> hdl.pipeline.PlanNode
        In topological order; operands may carry ``const`` as a float in ``const_value``.
    inputs : dict
        Real-valued input fields (arrays (N,)) and ``config``: dict of 0/1 arrays.

    Returns
    -------
    dict
        ``{(node, port): array}`` for every producer port, and ``{(node, "in:" + port): array}``
        for every operand as the node receives it.
    """
    from robocordic.sim.golden.cordic import cordic_golden
    from robocordic.hdl.pipeline import CONFIG_BITS
    vals = {}
    n = None

    def operand(node, port):
        op = node.operands[port]
        if op.source is None:
            v = np.full(n, float(getattr(op, "const_value", op.const)))
        else:
            v = vals[tuple(op.source)]
        if node.kind == "ccm" and port == "z" and tuple(node.op) == ("circular", "rotation"):
            v = np.mod(v + math.pi, 2 * math.pi) - math.pi        # the edge conversion wraps it
        vals[(node.name, "in:" + port)] = v
        return v

    for node in plan_nodes.values():
        if node.kind == "input":
            for port in node.outputs:
                v = inputs["config"][port] if port in CONFIG_BITS else inputs[port]
                v = np.asarray(v, dtype=np.float64)
                n = len(v)
                vals[(node.name, port)] = v
        elif node.kind == "ccm":
            function, mode = (node.config.function, node.config.mode) if node.config else node.op
            x, y, z = (operand(node, p) for p in ("x", "y", "z"))
            with np.errstate(all="ignore"):
                ox, oy, oz = cordic_golden(function, mode, x, y, z)
            vals[(node.name, "x")], vals[(node.name, "y")], vals[(node.name, "z")] = ox, oy, oz
        elif node.kind == "switch":
            ins = {p: operand(node, p) for p in node.operands}
            out = apply_switch(node.op, ins, node.name)
            vals[(node.name, "out")] = out
        elif node.kind == "output":
            for port in node.operands:
                operand(node, port)
    return vals


def port_ranges(plan_nodes, inputs):
    """Value ranges per node (NaN ignored): ``{ccm: {"xy": max|v|, "z": max|v|}}`` over the
    CCM's x, y operands and outputs and its z operand and output, ``{switch: {"out": max|v|}}``."""
    vals = float_evaluate(plan_nodes, inputs)

    def vmax(keys):
        m = 0.0
        for k in keys:
            if k in vals:
                v = np.abs(np.asarray(vals[k], dtype=np.float64))
                v = v[np.isfinite(v)]
                if v.size:
                    m = max(m, float(v.max()))
        return m

    ranges = {}
    for node in plan_nodes.values():
        if node.kind == "ccm":
            xy = [(node.name, "in:x"), (node.name, "in:y")] + \
                [(node.name, p) for p in ("x", "y") if p in node.outputs]
            z = [(node.name, "in:z")] + ([(node.name, "z")] if "z" in node.outputs else [])
            ranges[node.name] = {"xy": vmax(xy), "z": vmax(z)}
        elif node.kind == "switch":
            keys = [(node.name, "in:" + p) for p in node.operands if p not in ("bit", "sign")]
            ranges[node.name] = {"out": vmax(keys + [(node.name, "out")])}
    return ranges


def node_int_bits(max_abs, width, margin=1.25, min_bits=None):
    """Integer bits (sign included) for values up to ``max_abs``: at least ``min_bits`` (default
    3, for a z port: pi must fit), at most ``width - 1``."""
    min_bits = MIN_INT_BITS if min_bits is None else min_bits
    need = margin * max_abs
    bits = min_bits if need < 2 ** (min_bits - 1) else math.floor(math.log2(need)) + 2
    bits = max(min_bits, bits)
    if bits > width - 1:
        raise ValueError(f"values up to {max_abs:g} need {bits} integer bits: width={width} "
                         f"is too small")
    return bits


def choose_formats(ranges, width, margin=1.25):
    """Formats from :func:`port_ranges`: ``(xy, z)`` per CCM, one per switch (module docstring).

    z ports keep at least 3 integer bits (the PE's rule); x/y ports and switch outputs at least
    :data:`MIN_XY_INT_BITS`.
    """
    def fmt(r, min_bits):
        return FixedFormat(width, width - node_int_bits(r, width, margin, min_bits))
    out = {}
    for name, r in ranges.items():
        if "xy" in r:
            out[name] = (fmt(r["xy"], MIN_XY_INT_BITS), fmt(r["z"], MIN_INT_BITS))
        else:
            out[name] = fmt(r["out"], MIN_XY_INT_BITS)
    return out


#: Boundary margin of the accuracy figures: every :func:`boundary_margins` ratio above 0.1
#: (wrist: |sin theta5| > 0.1, i.e. theta5 at least 5.7 degrees from the singularity).
NONSINGULAR_MARGIN = 0.1


def joint_error_bound(width):
    """Documented maximum joint error (rad) of the IK pipeline with ``width``-bit PEs.

    ``2**(10 - width)`` rad = 128 LSB of ``Q3.(width-3)``, for reachable poses with all
    :func:`boundary_margins` above :data:`NONSINGULAR_MARGIN` (others may be flagged).  Measured
    (``robocordic bench ik``, 10,000 poses): 36-71 LSB for widths 16-32; 2.0e-5 rad at 24 bits.
    The error of theta4 and theta6 grows as ``1 / |sin theta5|`` towards the wrist singularity
    (they are the largest at the 0.1 margin); theta1, 2, 3, 5 stay below 5e-6 rad at 24 bits.
    """
    return 2.0 ** (10 - width)


def puma_geometry(robot):
    """``(d2, a2, a3, d4, d6)`` in metres from a robot of PUMA geometry (Lee's table)."""
    L = robot.links
    if robot.n != 6:
        raise ValueError(f"robot {robot.name!r} has {robot.n} links; the IK pipeline needs the "
                         f"6-link PUMA geometry")
    return L[1].d, L[1].a, L[2].a, L[3].d, L[5].d


def boundary_margins(robot, q, T):
    """Distance of poses from the IK's boundaries, each as a ratio in [0, 1] (0: on it).

    ``shoulder`` ``1 - d2 / r`` (r: wrist-centre distance from the base z axis),
    ``elbow`` ``1 - |K| / sqrt(a3^2 + d4^2)`` (fully stretched or folded arm),
    ``wrist`` ``|sin theta5|`` (theta5 = 0: wrist singularity).
    """
    d2, a2, a3, d4, d6 = puma_geometry(robot)
    p = T[:, :3, 3] - d6 * T[:, :3, 2]
    r = np.hypot(p[:, 0], p[:, 1])
    K = ((p ** 2).sum(axis=1) - a2 ** 2 - a3 ** 2 - d2 ** 2 - d4 ** 2) / (2 * a2)
    with np.errstate(divide="ignore", invalid="ignore"):
        shoulder = np.where(r > 0, 1 - abs(d2) / r, -1.0)
    elbow = 1 - np.abs(K) / math.hypot(a3, d4)
    wrist = np.abs(np.sin(q[:, 4]))
    return {"shoulder": shoulder, "elbow": elbow, "wrist": wrist}


def sample_workspace(robot, n, rng, *, nonsingular=0.0, margin_rad=0.0):
    """Random reachable hand poses with the configuration of the joint vector that reached them.

    Parameters
    ----------
    robot : gen.robot.Robot
    n : int
        Number of poses.
    rng : numpy.random.Generator
    nonsingular : float
        Keep only poses whose :func:`boundary_margins` all exceed this (0: keep everything);
        rejection sampling.
    margin_rad : float
        Joint angles are drawn uniformly in ``[lo + margin, hi - margin]`` of each joint's limits
        (``[-pi, pi]`` when it has none).

    Returns
    -------
    (q, T, configs)
        Joint vectors (n, 6) rad, poses (n, 4, 4) m, indicators (n, 4) of +-1 (ARM, ELBOW,
        WRIST, FLIP) of ``q`` (:func:`sim.golden.kinematics.config_indicators`), half of them in
        the equivalent FLIP = +1 encoding.
    """
    from robocordic.sim.golden import kinematics as kin
    lo = np.array([(l.qlim[0] if l.qlim else -math.pi) for l in robot.links]) + margin_rad
    hi = np.array([(l.qlim[1] if l.qlim else math.pi) for l in robot.links]) - margin_rad
    qs, Ts = [], []
    have = 0
    for _attempt in range(100):
        q = lo + (hi - lo) * rng.random((max(2 * (n - have), 16), robot.n))
        T = np.asarray(kin.fkine(robot, q))
        if nonsingular > 0:
            m = boundary_margins(robot, q, T)
            keep = (m["shoulder"] > nonsingular) & (m["elbow"] > nonsingular) & \
                (m["wrist"] > nonsingular)
            q, T = q[keep], T[keep]
        qs.append(q)
        Ts.append(T)
        have += len(q)
        if have >= n:
            break
    q = np.concatenate(qs)[:n]
    T = np.concatenate(Ts)[:n]
    configs = np.asarray(kin.config_indicators(robot, q)).astype(np.int64)
    # (WRIST, FLIP = -1) and (-WRIST, FLIP = +1) name the same solution: use both encodings so
    # that all 16 indicator combinations (8 distinct solutions) occur.
    flip = rng.random(len(q)) < 0.5
    configs[flip, 2] *= -1
    configs[flip, 3] = 1
    return q, T, configs


# --- the plan of the PUMA IK pipeline -------------------------------------------------------------

POSE_FIELDS = tuple(c + ax for c in "nsap" for ax in "xyz")


def pose_inputs_float(T, configs):
    """Real-valued input fields (``nx`` .. ``pz``) and config bits of poses, for float evaluation."""
    from robocordic.hdl.pipeline import CONFIG_BITS
    cols = {"n": 0, "s": 1, "a": 2, "p": 3}
    axes = {"x": 0, "y": 1, "z": 2}
    out = {f: T[:, axes[f[1]], cols[f[0]]] for f in POSE_FIELDS}
    out["config"] = {b: (np.asarray(configs)[:, k] > 0).astype(np.int64)
                     for k, b in enumerate(CONFIG_BITS)}
    return out


#: Residual-angle budget (output LSB of each CCM) of the IK's automatic iteration counts.
IK_ANGLE_LSB = 1.0


def build_ik_plan(robot="puma560", *, arch="unrolled", base_config=None,
                  memory_threshold=DEFAULT_MEMORY_THRESHOLD, samples=4000, seed=1, margin=1.25,
                  singular_log2=10, hyperbolic_extension=1, angle_lsb=IK_ANGLE_LSB, share=1):
    """The :class:`hdl.pipeline.PipelinePlan` of a robot's IK pipeline (cached).

    Parameters
    ----------
    robot : str or gen.robot.Robot
        Preset name or TOML path of a PUMA-geometry robot.
    arch : str
        ``serial`` or ``unrolled``.
    base_config : hdl.cordic_config.CordicConfig, optional
        PE options of every CCM (width, iterations, guard, compensation, rounding, ...); function,
        mode, frac and architecture are set per node.  Default: 24-bit, 24 iterations.
    memory_threshold : int or None
        Delay lines of at least this many stages use block RAM.
    samples, seed, margin
        Workspace samples for the value ranges, their seed, the range margin.
    singular_log2 : int
        Singularity threshold ``2**-singular_log2`` of a vectoring CCM's input.
    hyperbolic_extension : int
        ``CordicConfig.hyperbolic_extension`` of the hyperbolic CCMs (the square roots): 1 widens
        hyperbolic vectoring from ``|y/x| <= 3/4`` to ``0.965``, so that ``rho = hyp(r, d2)``
        reaches down to ``r = d2 / 0.965`` (15.5 cm from the joint-1 axis instead of 20 cm) for
        one more stage and two adders per square root.  ``None`` keeps ``base_config``'s value.
    angle_lsb : float
        Where ``base_config`` leaves ``guard`` / ``iterations`` automatic (``None``): each CCM
        gets the fewest guard bits whose rounding contribution, then the fewest micro-rotations
        whose residual-angle term, is at most this many LSB of its own output format
        (:func:`hdl.cordic_schedule.auto_iterations`).  The pipeline's joint error is set by the
        wrist singularity and the format changes between CCMs, not by the last LSB of a CCM, so
        the IK uses a looser budget (:data:`IK_ANGLE_LSB`) than a stand-alone PE (1/4 LSB
        rounding, 1/8 LSB angle).
    share : int
        CCMs per PE: 1 (one PE per CCM, the paper's structure) or 2 (serial pipelines of two-thread
        PEs only: two CCMs of the same configuration on the two threads of one PE, the period
        doubled -- :func:`share_pes` pairs them, the schedule gives each pair starts of opposite
        parity).
    """
    from robocordic.hdl.pipeline import check_share
    check_share(share, arch, base_config)
    # a Robot (eq=False) hashes by identity; the key keeps it alive, so its id is never reused
    key = (robot, arch, base_config, memory_threshold, samples, seed, margin, singular_log2,
           hyperbolic_extension, angle_lsb, share)
    if key not in _PLAN_CACHE:
        _PLAN_CACHE[key] = _build_ik_plan(robot, arch, base_config, memory_threshold, samples,
                                          seed, margin, singular_log2, hyperbolic_extension,
                                          angle_lsb, share)
    return _PLAN_CACHE[key]


_PLAN_CACHE = {}


def share_pes(configs, start):
    """PE groups of CCMs that share a two-thread PE: ``{ccm: PE name}``.

    ``configs`` maps every CCM to its resolved :class:`~hdl.cordic_config.CordicConfig`, ``start``
    to its start in an unshared schedule.  CCMs of one configuration are paired in the order of
    their starts (neighbours in time: the fewest buffer cycles to give a pair opposite
    parities); an odd one out keeps a PE of its own (one thread idle).  The PE of a pair is
    named ``first__second``.
    """
    by_config = {}
    for name, cfg in configs.items():
        by_config.setdefault(cfg, []).append(name)
    groups = {}
    for names in by_config.values():
        names = sorted(names, key=lambda n: (start[n], n))
        for k in range(0, len(names), 2):
            members = names[k:k + 2]
            for n in members:
                groups[n] = "__".join(members)
    return groups


def _build_ik_plan(robot, arch, base_config, memory_threshold, samples, seed, margin,
                   singular_log2, hyperbolic_extension, angle_lsb, share):
    from robocordic.gen.robot import load_robot
    from robocordic.gen.puma_ik import puma_ik_graph
    from robocordic.gen.schedule import assign_buffers
    from robocordic.hdl.cordic_config import CordicConfig
    from robocordic.hdl.pipeline import CONFIG_BITS, make_plan, node_latency, pe_config
    if isinstance(robot, str):
        robot = load_robot(robot)
    if base_config is None:
        base_config = CordicConfig()
    width = base_config.width
    graph = puma_ik_graph(robot)
    nodes, edge_of, output_names = graph_plan_nodes(graph)
    # value ranges over the workspace (near-singular poses included: they bound the ranges)
    rng = np.random.default_rng(seed)
    _q, T, configs = sample_workspace(robot, samples, rng)
    ranges = port_ranges(nodes, pose_inputs_float(T, configs))
    formats = choose_formats(ranges, width, margin)
    fmt_in = input_format(width)
    used_fields = [p for p in nodes[_input_name(nodes)].outputs if p in POSE_FIELDS]
    overrides = {}
    if hyperbolic_extension is not None:
        overrides = {name: {"hyperbolic_extension": hyperbolic_extension}
                     for name, node in nodes.items()
                     if node.kind == "ccm" and node.op[0] == "hyperbolic"}
    if base_config.iterations is None or base_config.guard is None:
        for name, node in nodes.items():
            if node.kind == "ccm":
                own = overrides.setdefault(name, {})
                own.update(_ik_pe_budget(pe_config(base_config, node.op, formats[name][1].frac,
                                                   arch, own), angle_lsb))
    # the PEs make_plan resolves (the same call), for the schedule's latencies and the sharing
    configs = {name: pe_config(base_config, node.op, formats[name][1].frac, arch,
                               overrides.get(name))
               for name, node in nodes.items() if node.kind == "ccm"}
    latency = {name: node_latency(node.kind, configs.get(name), arch=arch)
               for name, node in nodes.items()}
    # minimise buffer register bits: every real-valued operand is one PE word, a config bit 1 bit
    weight = {p: (1 if p[1] in CONFIG_BITS and p[0] == _input_name(nodes) else width)
              for p in graph.consumers()}
    schedule = assign_buffers(graph, latency, weight=weight)
    groups = None
    if share > 1:
        groups = share_pes(configs, schedule.start)
        pairs = {}
        for name, group in groups.items():
            pairs.setdefault(group, []).append(name)
        schedule = assign_buffers(graph, latency, weight=weight,
                                  odd_pairs=[tuple(m) for m in pairs.values() if len(m) == 2])
    start = dict(schedule.start)
    buffer = {key: int(schedule.buffer[key]) for key in edge_of}
    out_name = graph.output_node.name
    for b in CONFIG_BITS:                  # the configuration echo (input start 0, latency 0)
        buffer[(out_name, b)] = start[out_name] - start[graph.input_node.name]
    depth = graph.depth()
    return make_plan(nodes, arch=arch, base_config=base_config, start=start, buffer=buffer,
                     formats=formats, input_formats={f: fmt_in for f in used_fields},
                     output_names=output_names, memory_threshold=memory_threshold,
                     singular_log2=singular_log2, depth=depth, pe_overrides=overrides,
                     pe_groups=groups)


def _ik_pe_budget(cfg, lsb):
    """``iterations`` / ``guard`` for an IK CCM whose config leaves them automatic: the fewest
    guard bits whose rounding contribution is at most ``lsb`` output LSB, then the fewest
    micro-rotations whose residual-angle term is at most ``lsb`` (a stand-alone PE uses 1/4 and
    1/8 LSB)."""
    from robocordic.hdl.cordic_schedule import auto_guard, auto_iterations
    out = {}
    auto_g, auto_n = cfg.guard is None, cfg.iterations is None
    if auto_g:
        out["guard"] = auto_guard(cfg.replace(iterations=cfg.n_iterations), lsb)
        cfg = cfg.replace(guard=out["guard"])
    if auto_n:
        out["iterations"] = _dsp18_iterations(cfg, auto_iterations(cfg, lsb))
        # the rounding contribution depends on the op list (the iteration count, the
        # compensation factors chosen for its gain): settle the guard on the final count
        for _ in range(3):
            if not auto_g:
                break
            g = auto_guard(cfg.replace(guard=None, iterations=out["iterations"]), lsb)
            if g == out["guard"]:
                break
            out["guard"] = g
            cfg = cfg.replace(guard=g)
            out["iterations"] = _dsp18_iterations(cfg, auto_iterations(cfg, lsb))
    return out


def _dsp18_iterations(cfg, n, extra=3):
    """The fewest micro-rotations ``>= n`` (at most ``n + extra``) whose residual-angle correction
    multiplies operands of at most :data:`hdl.ecp5.MULT18_BITS` bits (``n`` when none does, the CCM
    has no correction, or its PE is serial: its multiplier is a radix-4 Booth loop): one more micro-rotation halves the residual angle, which takes a bit off
    both operands.  A wider product is no single DSP multiplier: Yosys splits it over DSPs and
    fabric adders, unregistered -- the IK's circular CCMs (Q3.21, guard 5) ran 85.9 MHz at 13
    micro-rotations (19 x 19-bit products) and 234.4 MHz, with fewer cells, at 14
    (`robocordic synth cordic --frac 21 --guard 5 --iterations 13|14 --flow-control none --io shell`)."""
    from robocordic.hdl.ecp5 import MULT18_BITS
    if cfg.architecture != "unrolled":
        return n
    for k in range(n, n + extra + 1):
        try:
            sched = cfg.replace(iterations=k).schedule
        except ValueError:           # beyond the configuration's iteration range
            break
        bits = sched.correction_operand_bits
        if bits is None:
            return n
        if max(bits) <= MULT18_BITS:
            return k
    return n


def graph_plan_nodes(graph):
    """Translate a :class:`gen.graph.TaskGraph` into :class:`hdl.pipeline.PlanNode` objects.

    Returns ``(nodes, edges, output_names)``: nodes in the graph's (topological) order,
    ``{(consumer, port): Edge}``, and the output node's operand names (``theta1`` ...).
    """
    from robocordic.hdl.pipeline import Operand, PlanNode
    nodes = {}
    for name, node in graph.nodes.items():
        operands = {}
        for port, op in node.operands.items():
            if op.is_const:
                new = Operand(port=port)
                object.__setattr__(new, "const_value", float(op.const_value))
            else:
                new = Operand(port=port, source=tuple(op.source))
            operands[port] = new
        nodes[name] = PlanNode(name=name, kind=node.kind, op=node.op, operands=operands,
                               outputs={p: None for p in node.outputs}, doc=node.doc,
                               angle_used=node.angle_used, flags=dict(node.flags))
    edges = {e.consumer: e for e in graph.edges}
    output_names = tuple(graph.output_node.operands)
    # the configuration is echoed with the angles: wires from the input to the output node
    # (not in the task graph; their delay is the output's start)
    out, inp = graph.output_node.name, graph.input_node.name
    from robocordic.hdl.pipeline import CONFIG_BITS
    for b in CONFIG_BITS:
        nodes[out].operands[b] = Operand(port=b, source=(inp, b))
    return nodes, edges, output_names


def _input_name(nodes):
    return next(n for n, v in nodes.items() if v.kind == "input")
