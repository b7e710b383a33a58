"""Bit-exact model of a dataflow plan (:class:`robocordic.hdl.dataflow_plan.DataflowPlan`).

The schedule does not change any value: the model evaluates the operations in order on int64
arrays (``width <= 32``: exact products fit), with the arithmetic of the plan's module docstring,
vectorised over samples.  :class:`robocordic.hdl.dataflow.DataflowCore` gives the same integers
(tests compare them sample by sample).
"""

import numpy as np

from robocordic.hdl.dataflow_plan import FUSED
from robocordic.hdl.dataflow_dynamics import angle_codes, front_end_start, trig_joints
from robocordic.hdl.fixed import fits, wrap
from robocordic.sim.bitexact.cordic import cordic_model

__all__ = ["run", "front_end"]


def run(plan, inputs):
    """Input codes ``(N, n_inputs)`` -> ``(outputs (N, n_outputs) int64, overflow (N,) bool)``."""
    x = np.atleast_2d(np.asarray(inputs, dtype=np.int64))
    n_in = len(plan.input_names)
    if x.shape[1] != n_in:
        raise ValueError(f"inputs must have shape (N, {n_in}), not {x.shape}")
    lo, hi = -(1 << (plan.width - 1)), (1 << (plan.width - 1)) - 1
    if x.size and (x.min() < lo or x.max() > hi):
        raise ValueError(f"input codes must fit {plan.width}-bit signed words ({lo}..{hi})")
    N = x.shape[0]
    vals = []
    ovf = np.zeros(N, dtype=bool)

    def get(src):
        kind, idx = src
        if kind == "op":
            return vals[idx]
        if kind == "input":
            return x[:, idx]
        return np.full(N, idx, dtype=np.int64)

    for op in plan.ops:
        a, b = get(op.a), get(op.b)
        if op.kind in ("add", "sub"):
            r = a + b if op.kind == "add" else a - b
        else:
            r = a * b
            if op.shift:
                r = (r + (np.int64(1) << np.int64(op.shift - 1))) >> np.int64(op.shift)
            if op.kind in FUSED:                # the product wrapped, then the addend
                ovf |= ~fits(r, plan.width)
                r = wrap(r, plan.width)
                r = r + get(op.c) if op.kind == "muladd" else r - get(op.c)
        ovf |= ~fits(r, plan.width)
        vals.append(wrap(r, plan.width))
    out = np.stack([get(s) for s in plan.outputs], axis=-1) if plan.outputs else np.zeros((N, 0), np.int64)
    return out, ovf



def front_end(plan, robot, config, states):
    """The CORDIC front end of :class:`robocordic.hdl.dataflow_dynamics.DataflowDynamics`: state codes
    ``{name: (N,) int}`` -> (input codes ``(N, n_inputs)`` of the core, CORDIC invalid ``(N,)``)."""
    theta0, pi = angle_codes(plan, robot)
    through = set(trig_joints(plan, robot))
    N = len(next(iter(states.values())))
    words, invalid, r = {}, np.zeros(N, dtype=bool), 0
    start = np.full(N, front_end_start(plan), dtype=np.int64)
    for i, lk in enumerate(robot.links):
        j = i + 1
        q = np.asarray(states[f"q{j}"], dtype=np.int64)
        if lk.joint == "revolute" and i not in through:
            r += 1                              # not read: no CORDIC (zero words, never flagged)
            words[f"cos{j}"] = words[f"sin{j}"] = np.zeros(N, dtype=np.int64)
        elif lk.joint == "revolute":
            theta = theta0[r] + q
            r += 1
            theta = np.where(theta > pi, theta - 2 * pi, np.where(theta < -pi, theta + 2 * pi, theta))
            x, y, _z, inv = cordic_model(config, start, np.zeros(N, dtype=np.int64), theta)
            invalid |= np.asarray(inv, dtype=bool)
            words[f"cos{j}"], words[f"sin{j}"] = np.asarray(x), np.asarray(y)
        else:
            words[f"q{j}"] = q
        words[f"qd{j}"], words[f"qdd{j}"] = (np.asarray(states[f"{k}{j}"], dtype=np.int64) for k in ("qd", "qdd"))
    return np.stack([words[nm] for nm in plan.input_names], axis=-1), invalid
