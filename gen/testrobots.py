"""Test robots for the dynamics models: random n-link chains and the Stanford arm (prismatic joint 3).

:func:`chain` differs from :func:`robocordic.gen.robot.chain` in what it randomises: the twist ``alpha`` may be
*general* (any angle, so no DH matrix entry is a structural 0 or 1 — the case the published operation
counts assume), the inertia tensor is full (products of inertia non-zero) and physically consistent,
and which joints are prismatic is chosen explicitly.
"""

import numpy as np

from robocordic.gen.robot import Robot, Link, DEFAULT_GRAVITY, load_robot

__all__ = ["chain", "stanford", "random_states"]


def _joint_kinds(n, prismatic, rng):
    if prismatic is None or prismatic is False:
        return ["revolute"] * n
    if prismatic is True:
        return ["prismatic"] * n
    if prismatic == "mixed":
        kinds = [str(k) for k in rng.choice(["revolute", "prismatic"], size=n)]
        return kinds
    idx = set(int(i) for i in prismatic)
    bad = [i for i in idx if not 0 <= i < n]
    if bad:
        raise ValueError(f"chain: prismatic joint indices must be in 0..{n - 1} (0-based), not {sorted(bad)}")
    return ["prismatic" if i in idx else "revolute" for i in range(n)]


def chain(n, seed=0, prismatic=None, alpha="general", gravity=DEFAULT_GRAVITY):
    """A random n-link chain with full, physically consistent rigid-body data.

    Parameters
    ----------
    n : int
        Links, >= 1.
    seed : int
        Same seed, same robot.
    prismatic : None, bool, "mixed" or iterable of int
        Which joints are prismatic: none, all, random, or these 0-based indices.
    alpha : {"general", "right"}
        ``general``: twists uniform in (-pi, pi) avoiding multiples of pi/2; ``right``: from
        {-pi/2, 0, pi/2} like industrial arms (structural zeros in the rotation matrices).
    """
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"chain: n must be an integer >= 1, not {n!r}")
    if alpha not in ("general", "right"):
        raise ValueError(f"chain: alpha must be 'general' or 'right', not {alpha!r}")
    rng = np.random.default_rng(seed)
    kinds = _joint_kinds(int(n), prismatic, rng)
    links = []
    for kind in kinds:
        if alpha == "general":
            tw = float(rng.uniform(0.1, 1.4) * rng.choice([-1, 1]) + rng.choice([0.0, np.pi / 2]))
        else:
            tw = float(rng.choice([-np.pi / 2, 0.0, np.pi / 2]))
        box = rng.uniform(0.02, 0.4, size=3)      # half-extents of a solid box, m
        mass = float(rng.uniform(0.5, 8.0))
        principal = mass / 3.0 * np.array([box[1] ** 2 + box[2] ** 2, box[0] ** 2 + box[2] ** 2,
                                           box[0] ** 2 + box[1] ** 2])
        rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        inertia = rot @ np.diag(principal) @ rot.T
        links.append(Link(joint=kind, alpha=tw, a=float(rng.uniform(-0.5, 0.5)),
                          d=float(rng.uniform(-0.3, 0.3)), theta=float(rng.uniform(-np.pi, np.pi)),
                          mass=mass, com=rng.uniform(-0.2, 0.2, size=3), inertia=(inertia + inertia.T) / 2))
    label = "" if prismatic is None else f", prismatic={prismatic!r}"
    return Robot(name=f"testchain{n}-s{seed}", gravity=np.array(gravity, dtype=float), links=links,
                 source=f"gen.testrobots.chain({n}, seed={seed}{label}, alpha={alpha!r})")


def stanford():
    """The Stanford arm preset (``gen/robots/stanford.toml``), joint 3 prismatic."""
    return load_robot("stanford")


def random_states(robot, count, seed=0, scale=1.0):
    """``(q, qd, qdd)`` each ``(count, n)``: angles in (-pi, pi), prismatic joints inside qlim (or
    +-0.5 m), velocities and accelerations normal with standard deviation ``scale``."""
    rng = np.random.default_rng(seed)
    n = robot.n
    q = rng.uniform(-np.pi, np.pi, size=(count, n))
    for i, lk in enumerate(robot.links):
        if lk.joint == "prismatic":
            lo, hi = lk.qlim if lk.qlim is not None else (-0.5, 0.5)
            q[:, i] = rng.uniform(lo, hi, size=count)
    qd = rng.normal(scale=scale, size=(count, n))
    qdd = rng.normal(scale=scale, size=(count, n))
    return q, qd, qdd
