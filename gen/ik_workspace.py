"""The IK pipeline's workspace: random reachable poses, their distance from the IK's boundaries,
and the accuracy figure defined over them.

:func:`sample_workspace` draws the poses that bound the fixed-point value ranges
(:mod:`robocordic.gen.ik_formats`) and that the accuracy benchmarks run; :func:`boundary_margins` measures
how far a pose is from being out of reach or singular; :func:`joint_error_bound` is the documented
joint error for poses whose margins all exceed :data:`NONSINGULAR_MARGIN`.
"""

import math

import numpy as np

from robocordic.sim.golden import kinematics as kin

__all__ = ["NONSINGULAR_MARGIN", "joint_error_bound", "boundary_margins", "sample_workspace",
           "boundary_poses", "uniform_joints"]


#: Boundary margin of the accuracy figures: every :func:`boundary_margins` ratio above 0.1
#: (wrist: |sin theta5| > 0.1, i.e. theta5 at least 5.7 degrees from the singularity).
NONSINGULAR_MARGIN = 0.1


def joint_error_bound(width):
    """Documented maximum joint error (rad) of the IK pipeline with ``width``-bit ports.

    ``2**(10 - width)`` rad = 128 LSB of ``Q3.(width-3)``, for reachable poses with all
    :func:`boundary_margins` above :data:`NONSINGULAR_MARGIN` (others may be flagged).  Measured
    (``robocordic bench ik``, 10,000 poses, the default internal bits): 27-44 LSB for widths
    16-32; 1.4e-5 rad at 24 bits.
    The error of theta4 and theta6 grows as ``1 / |sin theta5|`` towards the wrist singularity
    and theta1's as ``1 / rho`` towards the shoulder-offset cylinder (the largest are at the 0.1
    margins); at 24 bits theta2 and theta3 stay below 6e-6 rad, theta1 and theta5 below 1e-5.
    """
    return 2.0 ** (10 - width)


def boundary_margins(robot, q, T):
    """Distance of poses from the IK's boundaries, each as a ratio in [0, 1] (0: on it).

    ``shoulder`` ``1 - d2 / r`` (r: wrist-centre distance from the base z axis),
    ``elbow`` ``1 - |K| / sqrt(a3^2 + d4^2)`` (fully stretched or folded arm),
    ``wrist`` ``|sin theta5|`` (theta5 = 0: wrist singularity).
    """
    geom = kin.puma_geometry(robot)
    d2, a2, a3, d4, d6 = geom.d2, geom.a2, geom.a3, geom.d4, geom.d6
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
        WRIST, FLIP) of ``q`` (:func:`robocordic.sim.golden.kinematics.config_indicators`), half of them in
        the equivalent FLIP = +1 encoding.
    """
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


def _random_rotations(rng, n):
    """Uniform random rotation matrices (n, 3, 3) from unit quaternions."""
    u = rng.normal(size=(4, n))
    w, x, y, z = u / np.linalg.norm(u, axis=0)
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                     np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                     np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


def boundary_poses(robot, n, rng):
    """``n`` hand poses (n, 4, 4) of a PUMA-geometry ``robot`` on and next to the IK's boundaries, a
    third each: ``theta5`` within 1e-6 .. 1e-2 rad of 0 (from joint vectors); the wrist centre on
    the shoulder-offset cylinder (``rho = sqrt(r^2 - d2^2)`` from 0 to 1 cm); the arm stretched
    (the wrist centre within a relative 1e-6 .. 1e-2 of its reach from the shoulder).  Hand
    orientations are uniform; positions in metres."""
    g = kin.puma_geometry(robot)
    third = n // 3
    q = rng.uniform(-1.5, 1.5, (third, robot.n))
    q[:, 4] = 10 ** rng.uniform(-6, -2, third) * rng.choice([-1, 1], third)
    T_wrist = kin.fkine(robot, q)
    m = n - third
    rho = np.concatenate([rng.uniform(0, 0.01, m // 2), np.full(m - m // 2, np.nan)])
    l_max, l_min = abs(g.a2) + g.L, abs(abs(g.a2) - g.L)     # arm-plane reach from the shoulder
    # the stretched arm; the folded one (the wrist centre within |a2 - L| = 1.7 mm of the
    # shoulder) lies outside the PUMA's joint limits
    l = np.where(np.isnan(rho), l_max * (1 - 10 ** rng.uniform(-6, -2, m)),
                 rng.uniform(l_min + 0.05, l_max - 0.05, m))
    rho = np.where(np.isnan(rho), rng.uniform(0, 1, m) * l, rho)
    z = np.sqrt(np.maximum(l * l - rho * rho, 0)) * rng.choice([-1, 1], m)
    phi = rng.uniform(-np.pi, np.pi, m)
    r = np.hypot(g.d2, rho)
    p = np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)
    T = np.tile(np.eye(4), (m, 1, 1))
    T[:, :3, :3] = _random_rotations(rng, m)
    T[:, :3, 3] = p + g.d6 * T[:, :3, 2]
    return np.concatenate([T_wrist, T])


def uniform_joints(robot, n, rng):
    """``n`` joint vectors drawn uniformly within the joint limits (``[-pi, pi]`` where none), no
    margins: the workspace a user's trajectories cover."""
    lo = np.array([(l.qlim[0] if l.qlim else -math.pi) for l in robot.links])
    hi = np.array([(l.qlim[1] if l.qlim else math.pi) for l in robot.links])
    return lo + (hi - lo) * rng.random((n, robot.n))
