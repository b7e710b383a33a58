"""Bit-exact numpy model of the CORDIC front end of the dynamics unit (:mod:`robocordic.hdl.simd_dynamics`).

:func:`front_end_model` turns the unit's joint-state codes into the SIMD array's input codes exactly
as the RTL does (angle ``theta0 + q`` folded once into ``[-pi, pi]``, the CORDIC PE's cos/sin,
``d0 + q`` for prismatic joints); :func:`robocordic.sim.bitexact.simd.run` then gives the torque codes.
"""

import numpy as np

from robocordic.hdl.simd_dynamics import DYN_INPUTS, N_STATE, angle_constants, element_places, trig_frac
from robocordic.sim.bitexact.cordic import cordic_model

__all__ = ["front_end_model"]


def front_end_model(program, robot, config, codes):
    """State codes ``(N, lanes, 3 * slots)`` -> (array input codes ``(N, lanes, n_inputs)``, CORDIC
    invalid ``(N,)``) for the front end with CORDIC configuration ``config``."""
    layout, places = element_places(program, robot)
    theta0, d0, pi = angle_constants(program, robot)
    codes = np.asarray(codes, dtype=np.int64)
    N = codes.shape[0]
    out = np.zeros((N, program.lanes, DYN_INPUTS * layout.slots), dtype=np.int64)
    invalid = np.zeros(N, dtype=bool)
    one = 1 << trig_frac(program)
    for e, (j, t) in enumerate(places):
        q, qd, qdd = (codes[:, j, N_STATE * t + k] for k in range(3))
        rev = robot.links[e].joint == "revolute"
        theta = theta0[e] + q if rev else np.full(N, theta0[e], dtype=np.int64)
        theta = np.where(theta > pi, theta - 2 * pi, np.where(theta < -pi, theta + 2 * pi, theta))
        x, y, _z, inv = cordic_model(config, np.full(N, one, dtype=np.int64), np.zeros(N, dtype=np.int64), theta)
        invalid |= np.asarray(inv, dtype=bool)
        base = DYN_INPUTS * t
        out[:, j, base + 0] = x
        out[:, j, base + 1] = y
        out[:, j, base + 2] = (d0[e] + q) if not rev else d0[e]
        out[:, j, base + 3] = qd
        out[:, j, base + 4] = qdd
    fmt = program.fmt
    if ((out < fmt.min_int) | (out > fmt.max_int)).any():
        raise ValueError(f"joint offsets d0 + q do not fit {fmt.width} bits")
    return out, invalid
