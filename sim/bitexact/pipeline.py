"""Bit-exact model of the IK pipeline: the PE bit-exact models composed over the same plan.

:func:`pipeline_model` evaluates a :class:`robocordic.hdl.pipeline_plan.PipelinePlan` on integer input codes
with :func:`robocordic.sim.bitexact.cordic.cordic_model` for every CCM, the same edge conversions
(:func:`robocordic.hdl.pipeline_plan.convert_code`), switch operations (:func:`robocordic.hdl.pipeline_plan.apply_switch`)
and flag rules as the hardware, so the RTL
output of every valid pose equals it bit for bit (``tests/test_pipeline.py``).  Timing is not
modelled (the model is per pose); the hardware's latency and throughput are the schedule's.

:func:`encode_poses` and :func:`decode_angles` convert between hand poses / joint angles (metres,
radians) and the integer codes of the pipeline's stream payloads.
"""

import numpy as np

from robocordic.hdl.normalise import out_of_reach
from robocordic.hdl.pipeline_plan import CONFIG_BITS, apply_switch, convert_code
from robocordic.sim.bitexact.cordic import cordic_model

__all__ = ["pipeline_model", "encode_poses", "rounded_poses", "decode_angles", "configs_to_bits",
           "pose_range_fields", "SAFE_POSE"]

#: The pose that stands in for an out-of-range one (identity; its results are discarded).
SAFE_POSE = np.eye(4)

_COLS = {"n": 0, "s": 1, "a": 2, "p": 3}
_AXES = {"x": 0, "y": 1, "z": 2}


def configs_to_bits(configs):
    """(N, 4) array of +-1 indicators (ARM, ELBOW, WRIST, FLIP) -> dict of 0/1 int64 arrays."""
    c = np.asarray(configs)
    if c.ndim != 2 or c.shape[1] != 4 or not np.isin(c, (-1, 1)).all():
        raise ValueError("configs must be an (N, 4) array of +1/-1 (ARM, ELBOW, WRIST, FLIP)")
    return {b: (c[:, k] > 0).astype(np.int64) for k, b in enumerate(CONFIG_BITS)}


def _field(plan, T, name):
    """Pose field ``name`` of poses ``T`` in the plan's units (positions in ``2**length_log2`` m)."""
    value = T[:, _AXES[name[1]], _COLS[name[0]]]
    return value * 2.0 ** -plan.length_log2 if name[0] == "p" else value


def pose_range_fields(plan, poses):
    """Which poses fit the pipeline's input formats.

    Parameters
    ----------
    plan : PipelinePlan
    poses : array (N, 4, 4)
        Hand poses (metres).

    Returns
    -------
    numpy.ndarray of object (N,)
        ``""`` where every field fits :attr:`PipelinePlan.input_formats` after rounding, else the
        first field that does not, as ``"px = 5 m (the input format holds [-2, 1.9999998])"``
        (in metres for positions).
    """
    T = np.asarray(poses, dtype=np.float64)
    out = np.full(len(T), "", dtype=object)
    for name, fmt in plan.input_formats.items():
        value = _field(plan, T, name)
        bad = ~fmt.holds(value) & (out == "")
        unit, scale = (" m", 2.0 ** plan.length_log2) if name[0] == "p" else ("", 1.0)
        for i in np.nonzero(bad)[0]:
            out[i] = (f"{name} = {float(value[i] * scale):.8g}{unit} (the input format holds "
                      f"[{float(fmt.min_value * scale):.8g}, {float(fmt.max_value * scale):.8g}])")
    return out


def encode_poses(plan, poses, configs):
    """Input payload codes for hand poses.

    Parameters
    ----------
    plan : PipelinePlan
    poses : array (N, 4, 4)
        Homogeneous hand transforms ``[n s a p; 0 0 0 1]`` (metres; the positions are encoded
        in units of ``2**plan.length_log2`` m).
    configs : array (N, 4)
        +-1 indicators ARM, ELBOW, WRIST, FLIP.

    Returns
    -------
    dict
        ``{field: int64 (N,)}`` for each of ``plan.input_formats`` (``nx`` .. ``pz``: element of
        ``T`` named by its column letter and axis) and ``config``: dict of 0/1 arrays.
        Values outside a field's format raise ``ValueError`` naming the field (:func:`pose_range_fields`
        finds them first).
    """
    T = np.asarray(poses, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"poses must be an N x 4 x 4 array, not shape {T.shape}")
    out = {}
    for name, fmt in plan.input_formats.items():
        out[name] = fmt.to_int(_field(plan, T, name), name=f"pose field {name}")
    out["config"] = configs_to_bits(configs)
    return out


def rounded_poses(plan, poses):
    """Hand poses (N, 4, 4), metres, as the pipeline receives them: each field of
    :func:`encode_poses` decoded back from its code (rounded to its input format)."""
    T = np.asarray(poses, dtype=np.float64)
    codes = encode_poses(plan, T, np.ones((len(T), 4)))
    out = T.copy()
    for name, fmt in plan.input_formats.items():
        scale = 2.0 ** plan.length_log2 if name[0] == "p" else 1.0
        out[:, _AXES[name[1]], _COLS[name[0]]] = fmt.to_float(codes[name]) * scale
    return out


def decode_angles(plan, outputs):
    """(N, 6) joint angles in radians from the model's (or the RTL's) output codes."""
    return np.stack([plan.output_formats[name].to_float(np.asarray(outputs[name]))
                     for name in plan.output_names], axis=1)


def pipeline_model(plan, inputs, *, pe_model=None):
    """Evaluate the pipeline on input codes.

    Parameters
    ----------
    plan : PipelinePlan
    inputs : dict
        As returned by :func:`encode_poses`.
    pe_model : callable, optional
        ``pe_model(config, x, y, z) -> (x, y, z, invalid)``; default
        :func:`robocordic.sim.bitexact.cordic.cordic_model`.

    Returns
    -------
    dict
        ``theta1`` .. ``theta6`` (int64 codes), ``config`` (dict of 0/1 arrays, echoed),
        ``unreachable``, ``singular``, ``invalid`` (bool arrays).
    """
    if pe_model is None:
        pe_model = cordic_model
    values = {}
    n = None
    flags = {"unreachable": [], "singular": [], "invalid": []}

    def operand(node, port):
        op = node.operands[port]
        if op.source is None:
            return np.full(n, op.const, dtype=np.int64)
        v = values[tuple(op.source)]
        if op.fmt is None:
            return v
        code, overflow = convert_code(v, op.src_fmt, op.fmt, op.wrap_angle)
        if op.src_fmt != op.fmt or op.wrap_angle:
            flags["invalid"].append(overflow)
        return code

    for node in plan.nodes.values():
        if node.kind == "input":
            for port in node.outputs:
                if port in CONFIG_BITS:
                    v = np.asarray(inputs["config"][port], dtype=np.int64)
                else:
                    v = np.asarray(inputs[port], dtype=np.int64)
                n = len(v) if n is None else n
                values[(node.name, port)] = v
        elif node.kind == "ccm":
            cfg = node.config
            x, y, z = (operand(node, p) for p in ("x", "y", "z"))
            ox, oy, oz, invalid = pe_model(cfg, x, y, z)
            values[(node.name, "x")] = np.asarray(ox, dtype=np.int64)
            values[(node.name, "y")] = np.asarray(oy, dtype=np.int64)
            values[(node.name, "z")] = np.asarray(oz, dtype=np.int64)
            flags["invalid"].append(np.asarray(invalid, dtype=bool))
            if node.flags_unreachable:
                flags["unreachable"].append(np.abs(y) >= x)
            if node.flags_singular:
                limit = 1 << max(0, node.xy_fmt.frac - plan.singular_log2)
                flags["singular"].append((np.abs(x) < limit) & (np.abs(y) < limit))
        elif node.kind == "switch":
            ins = {p: operand(node, p) for p in node.operands}
            fmt = node.outputs["out"]
            ref = node.operands.get("ref")
            out = apply_switch(node.op, ins, node.name, fmt=fmt, ref_fmt=ref.src_fmt if ref else None)
            values[(node.name, "out")] = fmt.wrap(out)
            if node.flags_unreachable:
                flags["unreachable"].append(out_of_reach(ins["ref"], ref.src_fmt))
        elif node.kind == "output":
            result = {name: operand(node, name) for name in plan.output_names}
            result["config"] = {b: operand(node, b) for b in CONFIG_BITS}
    for flag, terms in flags.items():
        acc = np.zeros(n, dtype=bool)
        for t in terms:
            acc |= np.asarray(t, dtype=bool)
        result[flag] = acc
    return result
