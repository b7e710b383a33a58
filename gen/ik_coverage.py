"""How much of the workspace the IK pipeline covers: the share of the closed form's results it
returns within a joint tolerance, and where the rest lie.

:func:`coverage` runs uniformly random joint vectors of the robot (no margins, every configuration)
through the closed form and the pipeline (bit-exact model, or RTL) and sorts each closed-form result:

``covered``
    the pipeline answers within ``tol`` rad on every joint (where either side is wrist-singular,
    theta4 and theta6 are compared as their sum: only the sum is determined);
``wrist label``
    the answer is the closed form's other wrist solution (Lee's WRIST indicator changes sign with
    ``Omega = S5 C6``, so within rounding of ``C6 = 0`` the two wrist solutions swap names: a correct
    pose, a joint difference of ~pi);
``refused``
    the pipeline flags the pose (unreachable, out of range, a CCM outside its domain): no answer;
``inaccurate``
    an answer further than ``tol``, with where it lies: ``shoulder`` (the wrist centre within 1 cm of
    the shoulder-offset cylinder), ``elbow`` (the arm within 1 % of full stretch), ``wrist``
    (``|sin theta5| < 0.1``), ``elsewhere``.

Every answer the pipeline gives is also checked against the pose itself (forward kinematics).

The pipeline takes the pose in ``W``-bit fields, rounded (:attr:`PipelinePlan.input_formats`).  Near
the boundaries that rounding alone moves the closed form's answer by more than ``tol``: so the count
also gives ``input_limited``, the results where the closed form of the *rounded* pose misses the
closed form of the pose by more than ``tol`` (a floor no IK of the rounded pose is held to), and
``covered_own_input``, the pipeline's answers within ``tol`` of the closed form of the rounded pose
(the pipeline's own error).
"""

import numpy as np

from robocordic.gen.ik_eval import golden_solutions, pipeline_solutions
from robocordic.gen.ik_workspace import boundary_margins, uniform_joints
from robocordic.sim.bitexact.pipeline import rounded_poses
from robocordic.sim.golden import kinematics as kin

__all__ = ["REGIONS", "coverage", "joint_differences"]

#: Where an inaccurate answer lies, tested in this order: (name, margin of
#: :func:`robocordic.gen.ik_workspace.boundary_margins`, below which).  The shoulder margin
#: ``1 - d2 / r`` of 2.2e-3 is a wrist centre 1 cm from the shoulder-offset cylinder.
REGIONS = (("shoulder", "shoulder", 2.2e-3), ("elbow", "elbow", 1e-2), ("wrist", "wrist", 0.1))


def joint_differences(q, q_ref, singular):
    """``|q - q_ref|`` per joint (wrapped), with theta4 and theta6 compared as their sum where
    ``singular`` (then theta4's own difference is 0)."""
    d = np.abs(kin.wrap_angle(q - q_ref))
    s = np.abs(kin.wrap_angle((q[..., 3] + q[..., 5]) - (q_ref[..., 3] + q_ref[..., 5])))
    d[..., 3] = np.where(singular, 0.0, d[..., 3])
    d[..., 5] = np.where(singular, s, d[..., 5])
    return d


def coverage(plan, robot, n, *, seed=0, tol=1e-4, backend="model"):
    """The pipeline against the closed form on ``n`` uniformly random joint vectors.

    Parameters
    ----------
    plan : hdl.pipeline_plan.PipelinePlan
    robot : gen.robot.Robot
        The plan's robot (metres).
    n : int
        Joint vectors (each pose in all 8 configurations).
    seed : int
    tol : float
        Joint tolerance, rad.
    backend : {"model", "rtl", "verilator"}

    Returns
    -------
    dict
        ``results`` (closed-form results), ``covered``, ``share`` (covered / results),
        ``input_limited`` and ``covered_own_input`` (module docstring), the counts of
        ``wrist_label``, ``refused`` (by status name) and ``inaccurate`` (by region), ``per_config``
        (share covered per configuration, in the order of ``kin.CONFIGS``), ``max_error_rad`` of the
        covered and of the inaccurate, ``max_fk_position_mm`` and ``max_fk_orientation`` (rotation
        matrix entries) of every answer given.
    """
    rng = np.random.default_rng(seed)
    q = uniform_joints(robot, n, rng)
    T = kin.fkine(robot, q)
    configs = np.array(kin.CONFIGS, dtype=np.float64)
    q_ref, s_ref = golden_solutions(robot, T)
    q_hw, s_hw = pipeline_solutions(plan, T, configs, backend)
    # a rotation rounded to the input format is orthonormal to about its LSB
    lsb = max(2.0 ** -f.frac for f in plan.input_formats.values())
    q_in, s_in = golden_solutions(robot, rounded_poses(plan, T), pose_tol=max(1e-6, 4 * lsb))
    has_ref = ~np.isin(s_ref, kin.IK_NO_ANSWER)
    answered = ~np.isin(s_hw, kin.IK_NO_ANSWER)
    singular = (s_ref == kin.IK_WRIST_SINGULAR) | (s_hw == kin.IK_WRIST_SINGULAR)
    err = joint_differences(q_hw, q_ref, singular).max(axis=-1)
    covered = has_ref & answered & (err <= tol)
    singular_in = singular | (s_in == kin.IK_WRIST_SINGULAR)
    limited = has_ref & (joint_differences(q_in, q_ref, singular_in).max(axis=-1) > tol)
    own = has_ref & answered & (joint_differences(q_hw, q_in, singular_in).max(axis=-1) <= tol)
    twin = q_ref[:, _twin_order()]
    err_twin = joint_differences(q_hw, twin, singular).max(axis=-1)
    label = has_ref & answered & ~covered & (err_twin <= tol)
    refused = has_ref & ~answered
    inaccurate = has_ref & answered & ~covered & ~label
    return {"robot": robot.name, "width": plan.width, "backend": backend, "tol_rad": tol,
            "joint_vectors": n, "seed": seed, "results": int(has_ref.sum()),
            "covered": int(covered.sum()), "share": float(covered.sum() / max(1, has_ref.sum())),
            "input_limited": int(limited.sum()), "covered_own_input": int(own.sum()),
            "share_own_input": float(own.sum() / max(1, has_ref.sum())),
            "wrist_label": int(label.sum()),
            "refused": {kin.IK_STATUS[k]: int((refused & (s_hw == k)).sum()) for k in kin.IK_NO_ANSWER},
            "inaccurate": _regions(robot, q, T, inaccurate),
            "per_config": [float(covered[:, c].sum() / max(1, has_ref[:, c].sum()))
                           for c in range(len(configs))],
            "max_error_rad": float(err[covered].max()) if covered.any() else 0.0,
            "max_inaccurate_error_rad": float(err[inaccurate].max()) if inaccurate.any() else 0.0,
            **_pose_errors(robot, T, q_hw, answered)}


def _twin_order():
    """For each configuration, the index of the one naming the other wrist solution: FLIP toggled,
    i.e. WRIST negated with FLIP = -1 (``kin.CONFIGS`` has FLIP = -1 throughout)."""
    index = {tuple(c): k for k, c in enumerate(kin.CONFIGS)}
    return [index[(c[0], c[1], -c[2], c[3])] for c in kin.CONFIGS]


def _regions(robot, q, T, inaccurate):
    """Inaccurate results by :data:`REGIONS` (each result in the first region it lies in)."""
    margins = boundary_margins(robot, q, T)
    counts, left = {}, inaccurate.copy()
    for name, key, below in REGIONS:
        here = left & (margins[key] < below)[:, None]
        counts[name] = int(here.sum())
        left &= ~here
    counts["elsewhere"] = int(left.sum())
    return counts


def _pose_errors(robot, T, q_hw, answered):
    """Largest forward-kinematics miss of the answers given: position (mm) and rotation entries."""
    if not answered.any():
        return {"max_fk_position_mm": 0.0, "max_fk_orientation": 0.0}
    n_cfg = q_hw.shape[1]
    T_hw = kin.fkine(robot, q_hw[answered])
    T_ref = np.repeat(T[:, None], n_cfg, axis=1)[answered]
    return {"max_fk_position_mm": float(1000 * np.abs(T_hw[:, :3, 3] - T_ref[:, :3, 3]).max()),
            "max_fk_orientation": float(np.abs(T_hw[:, :3, :3] - T_ref[:, :3, :3]).max())}
