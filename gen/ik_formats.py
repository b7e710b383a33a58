"""Fixed-point formats of the IK pipeline, chosen from value ranges over the robot's workspace.

Every value inside the pipeline is a two's-complement word of the word width ``W`` (every PE's
width: the port width plus the plan's internal bits, :data:`robocordic.gen.ik_plan.DEFAULT_INTERNAL_BITS`).  A CORDIC PE has one
z format (:attr:`robocordic.hdl.cordic_config.CordicConfig.fmt`: angles and multipliers, at least 3 integer
bits so that pi fits) and, because every CORDIC operation is homogeneous in (x, y) -- scaling both
by 2^k scales the x, y outputs by 2^k, bit for bit, in every function and mode -- an x/y format of
its own (:attr:`robocordic.hdl.pipeline_plan.PlanNode.xy_fmt`) at whatever binary point the values allow.  An edge
carries its producer's format and the consumer re-scales it to its own
(:func:`robocordic.hdl.pipeline_plan.convert_code`: exact left shift, or right shift rounded to nearest; an
overflow raises the pose's ``invalid`` flag).  Formats are chosen as follows:

1. Sample the workspace (:func:`robocordic.gen.ik_workspace.sample_workspace`): random joint vectors (uniform within the joint limits, or
   ``[-pi, pi]``), their hand poses by forward kinematics, the configuration indicators of the
   joint vector, so every sample is a reachable pose in one of the 8 configurations; poses near
   singularities are kept (they bound the ranges too).
2. Evaluate the task graph in float64 (each CCM by the golden CORDIC function,
   :func:`robocordic.sim.golden.cordic.cordic_golden`) and record, per CCM, ``max |v|`` over its x and y
   operands and outputs, and over its z operand and output; per switch over its value (metres for
   lengths, radians for angles, dimensionless for direction cosines and products).
   The z operand of a circular rotation is taken modulo 2 pi (the edge conversion wraps it into
   [-pi, pi], :func:`robocordic.hdl.pipeline_plan.convert_code`), so a rotation by ``theta1`` in (-2 pi, 2 pi)
   keeps ``Q3``.
3. Integer bits ``I = max(I_min, floor(log2(margin * max|v|)) + 2)`` (sign included), ``I_min`` 3
   for z, 1 for x/y and switches; fraction bits ``W - I``.  ``margin`` (default 1.25) covers poses
   the sample missed and CORDIC output error.
4. The input pose uses one format for all of ``n, s, a, p``: ``Q2.(P-2)`` at the port width ``P``
   (direction cosines in [-1, 1], positions within +-2 m); joint angles leave with the integer
   bits of the PE port that computes them, rounded to ``P`` bits.

For the PUMA 560 at 24-bit words: positions, direction cosines and their products in ``Q2.22``, the
elbow square-root chain (``w +- c``, ``W``, ``sK``, ``K2``: values below 0.4) in ``Q1.23``, angles
in ``Q3.21`` (``Q4.20`` up to 2 pi: ``theta1``, ``theta23``; ``Q5.19`` for ``theta2``, up to 3 pi).
"""


import math

import numpy as np

from robocordic.gen.puma_ik import POSE_PORTS
from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.pipeline_plan import CONFIG_BITS, RAW_PORTS, apply_switch
from robocordic.sim.golden.cordic import cordic_golden

__all__ = ["INPUT_INT_BITS", "MIN_INT_BITS", "MIN_XY_INT_BITS", "reach_bound", "length_log2", "input_format", "float_evaluate",
           "port_ranges", "node_int_bits", "choose_formats", "pose_inputs_float"]

#: Integer bits (sign included) of every input pose field.
INPUT_INT_BITS = 2
#: Integer bits (sign included) at least on a z port (pi must fit: the PE's rule) ...
MIN_INT_BITS = 3
#: ... and on x/y ports and switch outputs (just the sign).
MIN_XY_INT_BITS = 1


def reach_bound(geom):
    """Largest distance (metres) of the hand from the base origin of a PUMA-geometry arm:
    ``sqrt(d2^2 + (|a2| + L)^2) + |d6|`` (wrist centre at full stretch, then the tool offset), a
    bound on every position field of a reachable pose."""
    return math.hypot(geom.d2, abs(geom.a2) + geom.L) + abs(geom.d6)


def length_log2(reach):
    """The length unit ``2**k`` metres of the IK pipeline's positions for an arm of ``reach`` metres
    (:func:`reach_bound`): the ``k`` that puts the reach in [0.5, 1) units, the PUMA 560's scale
    (0.93 m: ``k = 0``, metres)."""
    return math.floor(math.log2(reach)) + 1


def input_format(width):
    """Format of the input pose fields: ``Q2.(width-2)`` (direction cosines in [-1, 1],
    positions within +-2 length units, :func:`length_log2`)."""
    return FixedFormat(width, width - INPUT_INT_BITS)


def float_evaluate(plan_nodes, inputs):
    """Float64 evaluation of the pipeline's nodes (golden CORDIC per CCM).

    Parameters
    ----------
    plan_nodes : dict of str -> hdl.pipeline_plan.PlanNode
        In topological order; operands may carry ``const`` as a float in ``const_value``.
    inputs : dict
        Real-valued input fields (arrays (N,)) and ``config``: dict of 0/1 arrays.

    Returns
    -------
    dict
        ``{(node, port): array}`` for every producer port, and ``{(node, "in:" + port): array}``
        for every operand as the node receives it.
    """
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
            keys = [(node.name, "in:" + p) for p in node.operands if p not in RAW_PORTS]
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


def pose_inputs_float(T, configs):
    """Real-valued input fields (``nx`` .. ``pz``) and config bits of poses, for :func:`float_evaluate`.

    ``T`` are hand poses (N, 4, 4) in metres, ``configs`` (N, 4) indicators of +-1; the fields are
    the elements of ``T`` named by column letter and axis, the config bits 0/1 arrays."""
    cols = {"n": 0, "s": 1, "a": 2, "p": 3}
    axes = {"x": 0, "y": 1, "z": 2}
    out = {f: T[:, axes[f[1]], cols[f[0]]] for f in POSE_PORTS}
    out["config"] = {b: (np.asarray(configs)[:, k] > 0).astype(np.int64)
                     for k, b in enumerate(CONFIG_BITS)}
    return out
