"""The IK pipeline on poses: bit-exact model or RTL (Amaranth, Verilator), and its accuracy.

What ``sim/eval/bench ik`` compute, as library functions:

* :func:`run_rtl` - the :class:`robocordic.hdl.pipeline.IKPipeline` of a plan on encoded inputs
  (:func:`robocordic.sim.bitexact.pipeline.encode_poses`), through :func:`robocordic.sim.rows.run_rows`;
* :func:`model_angles` - joint angles of poses in given configurations by the bit-exact model or
  the RTL; :func:`pipeline_solutions` - the same for each pose in each of K configurations, in one
  run, with an IK status per answer (the ``eval ik`` backends ``model``, ``rtl``, ``verilator``);
  :func:`golden_solutions`, :func:`graph_solutions` - the ``golden`` and ``graph`` backends, with the
  same status codes (:data:`robocordic.sim.golden.kinematics.IK_STATUS`);
* :func:`accuracy` - joint and FK errors of the bit-exact model against the golden IK;
* :func:`sample_poses` - reachable, non-singular sample poses (the stimulus of ``sim ik``).
"""

import numpy as np

from robocordic.gen.ik_workspace import NONSINGULAR_MARGIN, sample_workspace
from robocordic.gen.puma_ik import graph_ikine, puma_ik_graph
from robocordic.gen.robot import load_robot
from robocordic.hdl.pipeline import IKPipeline
from robocordic.hdl.pipeline_plan import CONFIG_BITS
from robocordic.sim.bitexact.pipeline import (SAFE_POSE, decode_angles, encode_poses, pipeline_model,
                                               pose_range_fields)
from robocordic.sim.golden import kinematics as kin
from robocordic.sim.rows import payload_rows, run_rows
from robocordic.sim.waveforms import stream_traces

__all__ = ["IK_BACKENDS", "FLAGS", "run_rtl", "model_angles", "pipeline_solutions", "pipeline_status",
           "golden_solutions", "graph_solutions", "answer_angles", "accuracy", "sample_poses"]

#: The backends of :func:`model_angles`: the bit-exact model and the two RTL simulators.
IK_BACKENDS = {"model": None, "rtl": "amaranth", "verilator": "verilator"}

#: The pipeline's per-pose flags.
FLAGS = ("unreachable", "singular", "invalid")


def run_rtl(plan, inputs, *, vcd=None, gtkw=None, in_valid_prob=1.0, out_ready_prob=1.0, seed=0,
            simulator="amaranth"):
    """Simulate the pipeline on encoded inputs; returns ``(outputs dict, StreamRun)``.

    ``inputs``: :func:`robocordic.sim.bitexact.pipeline.encode_poses`' dict (a column per input port, the
    configuration bits under ``config``); the outputs have the same form as
    :func:`robocordic.sim.bitexact.pipeline.pipeline_model`'s.  ``simulator``: ``"amaranth"`` (waveforms,
    the streams grouped) or ``"verilator"`` (the emitted Verilog, no waveform)."""
    dut = IKPipeline(plan)
    columns = {k: v for k, v in inputs.items() if k != "config"}
    columns["config"] = {b: inputs["config"][b] for b in CONFIG_BITS}
    run = run_rows(dut, payload_rows(columns), simulator=simulator, vcd=vcd, gtkw=gtkw,
                   traces=stream_traces, in_valid_prob=in_valid_prob, out_ready_prob=out_ready_prob,
                   seed=seed)
    out = {name: run.column(name) for name in plan.output_names}
    out["config"] = {b: run.column(f"config.{b}") for b in CONFIG_BITS}
    for flag in FLAGS:
        out[flag] = run.column(flag).astype(bool)
    return out, run


def _configs_array(configs, n):
    c = np.asarray(configs, dtype=np.int64)
    if c.ndim == 1:
        c = np.broadcast_to(c, (n, 4))
    if c.shape != (n, 4):
        raise ValueError(f"configs must be 4 indicators or an N x 4 array, not shape {c.shape}")
    return c


def model_angles(plan, poses, configs, backend="model", **rtl_kwargs):
    """Joint angles (N, 6) rad and flags of poses (N, 4, 4) in configurations (N, 4) or (4,);
    ``backend`` ``model`` (bit-exact), ``rtl`` (Amaranth) or ``verilator`` (``rtl_kwargs``:
    :func:`run_rtl`'s), or a callable ``backend(plan, inputs) -> outputs dict`` (outputs as
    :func:`run_rtl`'s).  Returns ``(angles, outputs dict)``."""
    configs = _configs_array(configs, len(poses))
    inputs = encode_poses(plan, poses, configs)
    if callable(backend):                 # another runner of the same pipeline (the host link)
        out = backend(plan, inputs)
    elif backend == "model":
        out = pipeline_model(plan, inputs)
    elif backend in IK_BACKENDS:
        out, _ = run_rtl(plan, inputs, simulator=IK_BACKENDS[backend], **rtl_kwargs)
    else:
        raise ValueError(f"backend must be 'model', 'rtl' or 'verilator', not {backend!r}")
    return decode_angles(plan, out), out


def pipeline_status(out):
    """IK status codes (:data:`robocordic.sim.golden.kinematics.IK_STATUS`) of the pipeline's flags.

    ``singular`` (the theta4 vectoring CCM's input within ``2**-singular_log2`` in both
    coordinates: ``|sin theta5|`` below about 1e-3) is wrist-singular, ``invalid`` (a CCM input
    outside its PE's domain) pe-domain, ``unreachable`` (a square root of a negative number: ``r < d2``
    or ``|K| > sqrt(a3^2 + d4^2)``) unreachable; the most severe wins.  The pipeline has no
    shoulder or elbow boundary flag (its answers there reach the pose).
    """
    ok = kin.IK_OK
    return kin.worst_status(np.where(out["singular"], kin.IK_WRIST_SINGULAR, ok),
                            np.where(out["invalid"], kin.IK_PE_DOMAIN, ok),
                            np.where(out["unreachable"], kin.IK_UNREACHABLE, ok))


def answer_angles(angles, status):
    """Angles as the backends report them: wrapped to (-pi, pi], NaN where ``status`` has no answer
    (:data:`robocordic.sim.golden.kinematics.IK_NO_ANSWER`).  Wrist-singular answers are kept: the
    task graph computes theta6 from theta4 (whatever rounding noise theta4 is there), so the pair
    is a member of the solution family and reaches the pose."""
    q = np.array(kin.wrap_angle(angles), dtype=np.float64)
    q[np.isin(status, kin.IK_NO_ANSWER)] = np.nan
    return q


def pipeline_solutions(plan, poses, configs, backend="model", *, every_pose=None, **rtl_kwargs):
    """The pipeline's answer and status for each pose and configuration.

    Poses outside the plan's input formats (:func:`robocordic.sim.bitexact.pipeline.pose_range_fields`)
    are not computed: they run as :data:`robocordic.sim.bitexact.pipeline.SAFE_POSE`, and their
    answers are replaced by NaN and the out-of-range status; the rest of the batch is unaffected.

    Parameters
    ----------
    plan : hdl.pipeline_plan.PipelinePlan
    poses : array (N, 4, 4)
        Hand poses, metres.
    configs : array (4,), (N, 4) or (K, 4)
        +-1 indicators (ARM, ELBOW, WRIST, FLIP): one for all poses, one per pose, or K
        configurations each applied to every pose.
    backend : {"model", "rtl", "verilator"}
    every_pose : bool, optional
        For a 2-D ``configs``: True applies each of the K rows to every pose, False takes one row
        per pose; None (default) decides by the shape (every pose when K != N).  All
        configurations run through one simulation (the pipeline takes the configuration bits
        per pose: pose ``i`` in configuration ``k`` is sample ``i * K + k``), so one waveform
        holds them all.
    **rtl_kwargs
        :func:`run_rtl`'s (``vcd``, ``gtkw``, ...).

    Returns
    -------
    (angles, status)
        ``angles`` (N, 6) rad in (-pi, pi] for one configuration per pose, or (N, K, 6), as
        :func:`answer_angles` reports them; ``status`` (N,) or (N, K) int64 codes
        (:func:`pipeline_status`, and out-of-range).
    """
    poses = np.asarray(poses, dtype=np.float64)
    n = len(poses)
    fits = pose_range_fields(plan, poses) == ""
    poses = np.where(fits[:, None, None], poses, SAFE_POSE)
    c = np.asarray(configs, dtype=np.int64)
    if every_pose is None:
        every_pose = c.ndim == 2 and c.shape[0] != n
    if not every_pose:
        angles, out = model_angles(plan, poses, c, backend, **rtl_kwargs)
        status = pipeline_status(out)
    else:
        if c.ndim != 2 or c.shape[1] != 4:
            raise ValueError(f"configs must be a K x 4 array of indicators, not shape {c.shape}")
        k = c.shape[0]
        angles, out = model_angles(plan, np.repeat(poses, k, axis=0), np.tile(c, (n, 1)), backend,
                                   **rtl_kwargs)
        angles, status = angles.reshape(n, k, 6), pipeline_status(out).reshape(n, k)
    status[~fits] = kin.IK_OUT_OF_RANGE
    return answer_angles(angles, status), status


def golden_solutions(robot, poses, config=None, pose_tol=1e-6):
    """The closed form's answer and status (``eval ik --backend golden``): ``(q, status)`` shaped as
    :func:`robocordic.sim.golden.kinematics.ikine_puma`'s (N, 6) / (N, 8, 6) and (N,) / (N, 8); its
    wrist-singular answers are members of the solution family (they reach the pose).
    ``pose_tol``: the rotation check's tolerance (``ikine_puma``)."""
    sol = kin.ikine_puma(robot, poses, config, full=True, pose_tol=pose_tol)
    return sol.q, sol.status


def graph_solutions(robot, poses, config=None):
    """The task graph's answer (float64 CORDIC contract) and status (``eval ik --backend graph``).

    The status is the closed form's (:func:`golden_solutions`), made worse where the graph itself
    flags a pose (a negative square root: unreachable; the theta4 vector shorter than 1e-9:
    wrist-singular); angles as :func:`answer_angles` reports them.
    """
    q, flags = graph_ikine(puma_ik_graph(robot), poses, config, full=True)
    _q, status = golden_solutions(robot, poses, config)
    ok = kin.IK_OK
    status = kin.worst_status(status, np.where(flags["unreachable"], kin.IK_UNREACHABLE, ok),
                              np.where(flags["singular"], kin.IK_WRIST_SINGULAR, ok))
    return answer_angles(q, status), status


def accuracy(plan, robot, q, T, configs):
    """Joint and FK position errors of the bit-exact model against the golden IK.

    Poses the pipeline flags (``unreachable``, ``singular``, ``invalid``) are excluded and
    counted.  Lee's WRIST indicator uses ``sign(Omega)``, ``Omega = s . (z3 x a) = S5 C6`` (up to
    sign), which changes where ``C6 = 0`` although the pose is regular: there the two wrist
    solutions swap names, and a pipeline answer within rounding of ``Omega = 0`` may be the other
    one (a correct pose, FK error small, joint error ~pi).  Such answers are counted as
    ``wrist_swaps`` and excluded from the joint error (not from the FK error).

    Returns a dict: ``max_joint_rad``, ``rms_joint_rad``, ``max_fk_mm``, ``rms_fk_mm``,
    ``poses`` (counted), ``flagged``, ``wrist_swaps``, ``outside_graph_domain`` (the float
    graph puts a CCM input outside its PE's domain: flagged ``invalid`` by the hardware),
    ``flagged_inside_domain``.
    """
    angles, out = model_angles(plan, T, configs)
    flagged = out["unreachable"] | out["singular"] | out["invalid"]
    ok = ~flagged
    golden = _golden_ik(robot, T, configs)
    twin_cfg = np.asarray(configs).copy()
    twin_cfg[:, 3] *= -1
    twin = _golden_ik(robot, T, twin_cfg)
    err_all = np.abs(kin.wrap_angle(angles - golden)).max(axis=1)
    err_twin = np.abs(kin.wrap_angle(angles - twin)).max(axis=1)
    swaps = ok & (err_twin < err_all)
    joint_ok = ok & ~swaps
    err = np.abs(kin.wrap_angle(angles - golden))[joint_ok]
    T_fk = kin.fkine(robot, angles[ok])
    pos_mm = 1000 * np.linalg.norm(T_fk[:, :3, 3] - T[ok][:, :3, 3], axis=1)
    domain = _outside_graph_domain(robot, T, configs)
    return {"poses": int(joint_ok.sum()), "flagged": int(flagged.sum()),
            "wrist_swaps": int(swaps.sum()), "outside_graph_domain": int(domain.sum()),
            "flagged_inside_domain": int((flagged & ~domain).sum()),
            "max_joint_rad": float(err.max()), "rms_joint_rad": float(np.sqrt((err ** 2).mean())),
            "max_joint_rad_per_joint": [float(v) for v in err.max(axis=0)],
            "max_fk_mm": float(pos_mm.max()), "rms_fk_mm": float(np.sqrt((pos_mm ** 2).mean()))}


def _outside_graph_domain(robot, T, configs):
    """Poses for which the float task graph puts a CCM input outside its PE's domain."""
    graph = puma_ik_graph(robot)
    domain = np.zeros(len(T), dtype=bool)
    for cfg in {tuple(c) for c in np.asarray(configs).tolist()}:
        sel = np.all(np.asarray(configs) == np.array(cfg), axis=1)
        _qg, fl = graph_ikine(graph, T[sel], config=cfg, full=True)
        domain[sel] = fl["domain"]
    return domain


def _golden_ik(robot, T, configs):
    out = np.empty((len(T), 6))
    configs = np.asarray(configs)
    for cfg in {tuple(c) for c in configs.tolist()}:
        sel = np.all(configs == np.array(cfg), axis=1)
        out[sel] = np.asarray(kin.ikine_puma(robot, T[sel], config=cfg))
    return out


def sample_poses(robot_name, n, rng, *, margin=None):
    """``n`` reachable, non-singular sample poses of a robot (preset name or TOML file) and their
    configurations: ``(T (n, 4, 4), configs (n, 4))``; ``margin`` (rad) from the singularities,
    default :data:`robocordic.gen.ik_workspace.NONSINGULAR_MARGIN`."""
    robot = load_robot(robot_name)
    _q, T, configs = sample_workspace(robot, n, rng,
                                      nonsingular=NONSINGULAR_MARGIN if margin is None else margin)
    return T, configs
