"""Pinocchio (the ``.[ref]`` extra, PyPI ``pin``) as an independent reference: a robot description as a
Pinocchio model, and the time of its ``rnea`` per torque set on this machine.

* :func:`pinocchio_model` - the robot's standard-DH chain as a :class:`pinocchio.Model`;
* :func:`rnea_timing` - seconds per ``pinocchio.rnea`` call from a Python call loop (best of a few
  repetitions), the software rate ``bench dynamics`` compares the hardware with.

Pinocchio is optional: :func:`pinocchio_available` says whether it is importable, and the functions
raise :class:`robocordic.hdl.errors.RobocordicError` naming the extra when it is not.
"""

import importlib.util
import time

import numpy as np

from robocordic.gen.testrobots import random_states
from robocordic.hdl.errors import RobocordicError

__all__ = ["pinocchio_available", "pinocchio_model", "rnea_timing"]

_MISSING = "Pinocchio is not installed (pip install 'robocordic[ref]', the PyPI package 'pin')"


def pinocchio_available():
    """True when ``import pinocchio`` would succeed."""
    return importlib.util.find_spec("pinocchio") is not None


def _pinocchio():
    try:
        import pinocchio                     # optional dependency (the ref extra)
    except ImportError:
        raise RobocordicError(_MISSING) from None
    return pinocchio


def pinocchio_model(robot):
    """The standard-DH chain of ``robot`` as a Pinocchio model.

    Joint ``i`` rotates (revolute) or slides (prismatic) about z of frame ``i - 1``; the body of link
    ``i`` sits in frame ``i`` = joint frame x ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``, its centre of mass
    and inertia (given in frame ``i``) moved into the joint frame; gravity is ``robot.gravity``.
    """
    pin = _pinocchio()
    model = pin.Model()
    model.gravity = pin.Motion(np.asarray(robot.gravity, dtype=float), np.zeros(3))
    parent = 0
    placement = pin.SE3.Identity()
    for i, lk in enumerate(robot.links):
        joint = pin.JointModelRZ() if lk.joint == "revolute" else pin.JointModelPZ()
        jid = model.addJoint(parent, joint, placement, f"j{i + 1}")
        ct, st = np.cos(lk.theta), np.sin(lk.theta)
        ca, sa = np.cos(lk.alpha), np.sin(lk.alpha)
        rz = np.array([[ct, -st, 0], [st, ct, 0], [0, 0, 1]])
        rx = np.array([[1, 0, 0], [0, ca, -sa], [0, sa, ca]])
        to_link = pin.SE3(rz @ rx, rz @ np.array([lk.a, 0.0, 0.0]) + np.array([0.0, 0.0, lk.d]))
        inertia = pin.Inertia(lk.mass, to_link.rotation @ lk.com + to_link.translation,
                              to_link.rotation @ lk.inertia @ to_link.rotation.T)
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        placement = to_link
        parent = jid
    return model


def rnea_timing(robot, calls=20000, repeats=3, seed=0):
    """Seconds per ``pinocchio.rnea`` torque set from a Python loop over ``calls`` states (distinct
    random states, :func:`robocordic.gen.testrobots.random_states`, cycled), the best of ``repeats``
    loops.  The time is the process's CPU time (``time.process_time``), so that other jobs sharing
    the machine's cores do not lengthen it; the wall-clock time is reported beside it.

    Returns ``{"seconds_per_call", "calls_per_s", "wall_seconds_per_call", "calls", "repeats", "clock",
    "version"}``."""
    if calls < 1 or repeats < 1:
        raise RobocordicError(f"Pinocchio timing: calls and repeats must be >= 1, not {calls}, {repeats}")
    pin = _pinocchio()
    model = pinocchio_model(robot)
    data = model.createData()
    q, qd, qdd = random_states(robot, min(calls, 1000), seed=seed)
    rows = [(q[k], qd[k], qdd[k]) for k in range(len(q))]
    args = [rows[k % len(rows)] for k in range(calls)]
    rnea = pin.rnea
    best, best_wall = float("inf"), float("inf")
    for _ in range(repeats):
        t0, w0 = time.process_time(), time.perf_counter()
        for a, b, c in args:
            rnea(model, data, a, b, c)
        best, best_wall = min(best, time.process_time() - t0), min(best_wall, time.perf_counter() - w0)
    per_call = max(best, 1e-9 * calls) / calls
    return {"seconds_per_call": per_call, "calls_per_s": 1.0 / per_call, "wall_seconds_per_call": best_wall / calls,
            "calls": calls, "repeats": repeats, "clock": "CPU time of this process (time.process_time)",
            "version": getattr(pin, "__version__", "unknown")}
