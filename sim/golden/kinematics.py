"""Float64 golden kinematics: forward kinematics of any DH robot, closed-form PUMA-geometry IK.

Conventions
-----------
- Standard DH, ``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` (:class:`robocordic.gen.robot.Link`); the hand pose
  ``T = [n s a p; 0 0 0 1]`` is the frame of the last link (d6 included) in base coordinates, metres.
- Angles returned by the IK are wrapped to ``(-pi, pi]``.

PUMA geometry (what :func:`ikine_puma` accepts): six revolute joints, ``alpha = (-90, 0, 90, -90, 90, 0)``
degrees, ``theta`` offsets 0, ``a1 = a4 = a5 = a6 = 0``, ``d1 = d3 = d5 = 0``, ``a2 != 0``; the free
parameters ``d2`` (shoulder offset), ``a2``, ``a3``, ``d4``, ``d6`` are read from the description.
Any other robot is refused with a message naming the first parameter that differs.

Closed form (Lee's inverse transform technique, ``shared/notes/puma560.md``), with the wrist centre
``p = p6 - d6 a``, ``r = sqrt(px^2 + py^2)``, ``L = sqrt(a3^2 + d4^2)``:

- ``theta1 = atan2(py, px) - atan2(d2, -ARM sqrt(r^2 - d2^2))``
- ``K = (|p|^2 - a2^2 - a3^2 - d2^2 - d4^2) / (2 a2)``,
  ``theta3 = atan2(K, ARM ELBOW sqrt(L^2 - K^2)) - atan2(a3, d4)``
- ``theta23 = atan2(Q u - P pz, P u + Q pz)`` with ``u = C1 px + S1 py``, ``P = a2 C3 + a3``, ``Q = a2 S3 + d4``;
  ``theta2 = theta23 - theta3``
- ``theta4 = atan2(M f13a, M g)``, ``theta5 = atan2(C4 g + S4 f13a, h)``,
  ``theta6 = atan2(E(n), E(s))`` where ``f11v = C1 vx + S1 vy``, ``f13v = -S1 vx + C1 vy``,
  ``g = C23 f11a - S23 az``, ``h = S23 f11a + C23 az``, ``E(v) = C4 f13v - S4 (C23 f11v - S23 vz)``.
- ``M = WRIST sign(Omega)``, ``Omega = s . (z3 x a)`` (``sign(0) = +1``); FLIP = +1 turns the solution into
  ``(theta4 + pi, -theta5, theta6 + pi)``.

Configurations and their order
------------------------------
Indicators are ``+1`` / ``-1``: ARM right / left, ELBOW above / below, WRIST down / up, FLIP flip / no flip.
The wrist has two solutions and WRIST and FLIP each switch between them, so ``(W, F)`` and ``(-W, -F)``
give the same joint vector modulo ``2 pi``: there are 8 distinct solutions, and :data:`CONFIGS`
lists them as ARM x ELBOW x WRIST with FLIP = -1, ARM slowest, ``+1`` before ``-1``::

    0 (+1,+1,+1,-1)  1 (+1,+1,-1,-1)  2 (+1,-1,+1,-1)  3 (+1,-1,-1,-1)
    4 (-1,+1,+1,-1)  5 (-1,+1,-1,-1)  6 (-1,-1,+1,-1)  7 (-1,-1,-1,-1)

:func:`config_indicators` of a joint vector returns its (ARM, ELBOW, WRIST) and FLIP = -1 (the
representative in :data:`CONFIGS`); a solution computed with FLIP = +1 reports ``(ARM, ELBOW, -WRIST, -1)``.

Unreachable and singular poses
------------------------------
``r < d2`` (no ``theta1``) and ``|K| > L`` (out of reach) are unreachable: NaN angles.  Singular (angles
returned, but not unique): the wrist singularity ``|sin theta5| < tol`` (only ``theta4 + theta6`` is
determined), the shoulder boundary ``sqrt(r^2 - d2^2) < tol`` and the elbow boundary
``sqrt(L^2 - K^2) < tol`` (two configurations coincide).

IK status codes
---------------
Every IK backend reports one integer status per pose and configuration (:data:`IK_STATUS` names
them, ``docs/kinematics.md`` tabulates what each backend tests): :data:`IK_OK` (0),
:data:`IK_WRIST_SINGULAR` (1), :data:`IK_SHOULDER_SINGULAR` (2), :data:`IK_ELBOW_BOUNDARY` (3),
:data:`IK_UNREACHABLE` (4), :data:`IK_OUT_OF_RANGE` (5: a pose field outside the pipeline's input
format), :data:`IK_PE_DOMAIN` (6: a CCM input outside its PE's domain).  Where several apply, the most
severe is reported (:func:`worst_status`, order :data:`IK_SEVERITY`).  :func:`status_of_reason` maps
the reason bits of :func:`ikine_puma` to a status.
"""

from dataclasses import dataclass
import math

import numpy as np

__all__ = ["fkine", "fkine_all", "ikine_puma", "IKSolution", "PumaGeometry", "puma_geometry",
           "config_indicators", "CONFIGS", "config_index", "check_poses", "wrap_angle",
           "UNREACHABLE_SHOULDER", "UNREACHABLE_ELBOW", "SINGULAR_WRIST", "SINGULAR_SHOULDER",
           "SINGULAR_ELBOW", "reason_text", "IK_OK", "IK_WRIST_SINGULAR", "IK_SHOULDER_SINGULAR",
           "IK_ELBOW_BOUNDARY", "IK_UNREACHABLE", "IK_OUT_OF_RANGE", "IK_PE_DOMAIN", "IK_STATUS",
           "IK_SEVERITY", "IK_NO_ANSWER", "worst_status", "status_of_reason", "status_counts"]

CONFIGS = tuple((arm, elbow, wrist, -1) for arm in (1, -1) for elbow in (1, -1) for wrist in (1, -1))

# Reason bits (per pose and configuration).
UNREACHABLE_SHOULDER = 1   # r < d2
UNREACHABLE_ELBOW = 2      # |K| > sqrt(a3^2 + d4^2)
SINGULAR_WRIST = 4         # |sin theta5| < tol
SINGULAR_SHOULDER = 8      # sqrt(r^2 - d2^2) < tol
SINGULAR_ELBOW = 16        # sqrt(L^2 - K^2) < tol
_REASONS = {UNREACHABLE_SHOULDER: "unreachable: wrist centre inside the shoulder-offset cylinder (r < d2)",
            UNREACHABLE_ELBOW: "unreachable: out of reach (|K| > sqrt(a3^2 + d4^2))",
            SINGULAR_WRIST: "singular: wrist (theta5 = 0, only theta4 + theta6 determined)",
            SINGULAR_SHOULDER: "singular: shoulder boundary (r = d2, ARM solutions coincide)",
            SINGULAR_ELBOW: "singular: elbow fully stretched or folded (ELBOW solutions coincide)"}


# IK status codes (per pose and configuration): one integer, the same for every backend.
IK_OK = 0                  # angles reach the pose
IK_WRIST_SINGULAR = 1      # theta5 = 0: only theta4 + theta6 determined
IK_SHOULDER_SINGULAR = 2   # r = d2: the ARM solutions coincide
IK_ELBOW_BOUNDARY = 3      # |K| = sqrt(a3^2 + d4^2): the ELBOW solutions coincide
IK_UNREACHABLE = 4         # r < d2 or |K| > sqrt(a3^2 + d4^2): no solution, NaN angles
IK_OUT_OF_RANGE = 5        # a pose field outside the pipeline's input format: not computed, NaN angles
IK_PE_DOMAIN = 6           # a CCM input outside its PE's domain (the pipeline's invalid flag): NaN angles
IK_STATUS = {IK_OK: "ok", IK_WRIST_SINGULAR: "wrist-singular", IK_SHOULDER_SINGULAR: "shoulder-singular",
             IK_ELBOW_BOUNDARY: "elbow-boundary", IK_UNREACHABLE: "unreachable",
             IK_OUT_OF_RANGE: "out-of-range", IK_PE_DOMAIN: "pe-domain"}
#: Status codes from least to most severe: where several apply, the last one is reported.
IK_SEVERITY = (IK_OK, IK_WRIST_SINGULAR, IK_SHOULDER_SINGULAR, IK_ELBOW_BOUNDARY, IK_PE_DOMAIN,
               IK_UNREACHABLE, IK_OUT_OF_RANGE)
#: Status codes whose angles are NaN (no answer).
IK_NO_ANSWER = (IK_UNREACHABLE, IK_OUT_OF_RANGE, IK_PE_DOMAIN)


def worst_status(*statuses):
    """The most severe (:data:`IK_SEVERITY`) of same-shaped status arrays, element by element (int64)."""
    rank = np.zeros(max(IK_STATUS) + 1, dtype=np.int64)
    rank[list(IK_SEVERITY)] = np.arange(len(IK_SEVERITY))
    ranks = np.max(np.stack([rank[np.asarray(s, dtype=np.int64)] for s in statuses]), axis=0)
    return np.asarray(IK_SEVERITY, dtype=np.int64)[ranks]


def status_of_reason(reason):
    """IK status codes of :func:`ikine_puma`'s reason bits (same shape, int64)."""
    reason = np.asarray(reason, dtype=np.int64)
    status = np.full(reason.shape, IK_OK, dtype=np.int64)
    for bit, code in ((SINGULAR_WRIST, IK_WRIST_SINGULAR), (SINGULAR_SHOULDER, IK_SHOULDER_SINGULAR),
                      (SINGULAR_ELBOW, IK_ELBOW_BOUNDARY), (UNREACHABLE_SHOULDER, IK_UNREACHABLE),
                      (UNREACHABLE_ELBOW, IK_UNREACHABLE)):
        status = worst_status(status, np.where(reason & bit, code, IK_OK))
    return status


def status_counts(status):
    """``"12 ok, 2 wrist-singular"``: how many of each status (in code order, nonzero counts only)."""
    status = np.asarray(status, dtype=np.int64).ravel()
    parts = [f"{int((status == code).sum())} {name}" for code, name in IK_STATUS.items()
             if (status == code).any()]
    return ", ".join(parts) or "none"


def reason_text(code):
    """Human-readable list of the reason bits in ``code``."""
    return "; ".join(text for bit, text in _REASONS.items() if int(code) & bit) or "ok"


def wrap_angle(theta):
    """Wrap radians to ``(-pi, pi]``."""
    theta = np.asarray(theta, dtype=np.float64)
    w = np.mod(theta + np.pi, 2 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


# ------------------------------------------------------------------------------------------------
# Forward kinematics


def _joint_array(robot, q):
    q = np.asarray(q, dtype=np.float64)
    if q.ndim == 0 or q.shape[-1] != robot.n:
        raise ValueError(f"joint vector(s) q must have shape (..., {robot.n}) for robot {robot.name!r}, "
                         f"not {q.shape}")
    return q


def fkine_all(robot, q):
    """Frames ``T_0i`` of every link: shape ``q.shape[:-1] + (n, 4, 4)`` (``T_0n`` is the hand)."""
    q = _joint_array(robot, q)
    out = np.empty(q.shape[:-1] + (robot.n, 4, 4))
    T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4))
    for i, link in enumerate(robot.links):
        T = T @ link.transform(q[..., i])
        out[..., i, :, :] = T
    return out


def fkine(robot, q):
    """Hand pose ``T_0n(q)``: ``q`` of shape ``(..., n)`` (rad / m) gives ``(..., 4, 4)`` (m)."""
    q = _joint_array(robot, q)
    T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4))
    for i, link in enumerate(robot.links):
        T = T @ link.transform(q[..., i])
    return np.array(T)


# ------------------------------------------------------------------------------------------------
# PUMA geometry


@dataclass(frozen=True)
class PumaGeometry:
    """The five parameters of a PUMA-geometry arm (metres)."""

    d2: float
    a2: float
    a3: float
    d4: float
    d6: float

    @property
    def L(self):
        """Forearm length ``sqrt(a3^2 + d4^2)`` (shoulder-of-joint-3 to wrist centre)."""
        return math.hypot(self.a3, self.d4)

    @property
    def gamma(self):
        """``atan2(a3, d4)``, the forearm's angular offset (rad)."""
        return math.atan2(self.a3, self.d4)


_PUMA_ALPHA = (-math.pi / 2, 0.0, math.pi / 2, -math.pi / 2, math.pi / 2, 0.0)


def puma_geometry(robot, tol=1e-12):
    """Check that ``robot`` has PUMA geometry and return its :class:`PumaGeometry`.

    Raises
    ------
    ValueError
        Naming the first link/field that is not of PUMA geometry.
    """
    where = f"robot {robot.name!r} ({robot.source})"
    if robot.n != 6:
        raise ValueError(f"{where}: closed-form PUMA IK needs 6 links, this robot has {robot.n}")
    for i, (link, alpha) in enumerate(zip(robot.links, _PUMA_ALPHA), start=1):
        if link.joint != "revolute":
            raise ValueError(f"{where}: link {i} is {link.joint}; PUMA geometry has six revolute joints")
        if abs(link.alpha - alpha) > tol:
            raise ValueError(f"{where}: link {i} alpha = {link.alpha!r} rad; PUMA geometry needs "
                             f"alpha{i} = {alpha!r} (Lee's frames: -90, 0, 90, -90, 90, 0 deg)")
        if abs(link.theta) > tol:
            raise ValueError(f"{where}: link {i} theta offset = {link.theta!r}; PUMA geometry needs 0")
    zero = [("a", 1), ("a", 4), ("a", 5), ("a", 6), ("d", 1), ("d", 3), ("d", 5)]
    for fieldname, i in zero:
        value = getattr(robot.links[i - 1], fieldname)
        if abs(value) > tol:
            raise ValueError(f"{where}: link {i} {fieldname} = {value!r} m; PUMA geometry needs "
                             f"{fieldname}{i} = 0 (only d2, a2, a3, d4, d6 are free)")
    geom = PumaGeometry(d2=robot.links[1].d, a2=robot.links[1].a, a3=robot.links[2].a,
                        d4=robot.links[3].d, d6=robot.links[5].d)
    if abs(geom.a2) <= tol:
        raise ValueError(f"{where}: link 2 a = 0; the closed form divides by a2")
    if geom.L <= tol:
        raise ValueError(f"{where}: a3 = d4 = 0; the closed form needs a forearm (a3, d4) != 0")
    return geom


# ------------------------------------------------------------------------------------------------
# Poses


def check_poses(T, rtol=1e-6):
    """Validate hand poses: shape ``(4, 4)`` or ``(N, 4, 4)``, finite, bottom row ``0 0 0 1``, a rotation.

    Returns the poses as an ``(N, 4, 4)`` float64 array; raises ``ValueError`` naming the first bad pose.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape == (4, 4):
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"poses must have shape (N, 4, 4) (or (4, 4)), not {T.shape}")
    bad = ~np.isfinite(T).all(axis=(1, 2))
    if bad.any():
        raise ValueError(f"pose {int(np.argmax(bad))}: contains NaN or infinity")
    bottom = np.abs(T[:, 3, :] - [0.0, 0.0, 0.0, 1.0]).max(axis=1) > rtol
    if bottom.any():
        raise ValueError(f"pose {int(np.argmax(bottom))}: bottom row must be [0, 0, 0, 1], "
                         f"not {T[int(np.argmax(bottom)), 3].tolist()}")
    R = T[:, :3, :3]
    orth = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
    det = np.linalg.det(R)
    badr = (orth > rtol) | (det < 0)
    if badr.any():
        k = int(np.argmax(badr))
        raise ValueError(f"pose {k}: rotation part [n s a] is not a proper rotation "
                         f"(|R^T R - I| = {orth[k]:.3g}, det = {det[k]:.6g}; tolerance {rtol})")
    return T


# ------------------------------------------------------------------------------------------------
# Inverse kinematics


@dataclass
class IKSolution:
    """Result of :func:`ikine_puma`.

    Attributes
    ----------
    q : numpy.ndarray
        ``(N, 6)`` for one configuration or ``(N, 8, 6)`` in :data:`CONFIGS` order, radians in
        ``(-pi, pi]``; NaN rows where unreachable.
    reason : numpy.ndarray of int
        Reason bits, same leading shape as ``q`` without the last axis (0: regular).
    configs : tuple
        The configuration(s) solved.
    """

    q: np.ndarray
    reason: np.ndarray
    configs: tuple

    @property
    def unreachable(self):
        return (self.reason & (UNREACHABLE_SHOULDER | UNREACHABLE_ELBOW)) != 0

    @property
    def singular(self):
        return (self.reason & (SINGULAR_WRIST | SINGULAR_SHOULDER | SINGULAR_ELBOW)) != 0

    @property
    def status(self):
        """IK status codes (:data:`IK_STATUS`), the shape of :attr:`reason`."""
        return status_of_reason(self.reason)


def _config_arrays(config, n):
    if config is None:
        cfg = np.array(CONFIGS, dtype=np.float64)            # (8, 4)
        return np.broadcast_to(cfg[None], (n, 8, 4)), CONFIGS, True
    cfg = tuple(int(c) for c in config)
    if len(cfg) != 4 or any(c not in (1, -1) for c in cfg):
        raise ValueError(f"config must be (ARM, ELBOW, WRIST, FLIP) with each +1 or -1, not {config!r}")
    return np.broadcast_to(np.array(cfg, dtype=np.float64), (n, 1, 4)), (cfg,), False


def ikine_puma(robot, T, config=None, tol=1e-9, full=False, pose_tol=1e-6):
    """Closed-form inverse kinematics of a PUMA-geometry robot.

    Parameters
    ----------
    robot : gen.robot.Robot
        Of PUMA geometry (:func:`puma_geometry` explains a refusal).
    T : array_like
        Hand pose(s) ``(4, 4)`` or ``(N, 4, 4)``, metres.
    config : (ARM, ELBOW, WRIST, FLIP) or None
        One configuration (each +1/-1) or None for all 8 in :data:`CONFIGS` order.
    tol : float
        Singularity threshold: ``|sin theta5|``, and the square roots (metres) at the shoulder and
        elbow boundaries.
    full : bool
        Return an :class:`IKSolution` (angles and reason bits) instead of the angles only.
    pose_tol : float
        How far ``R^T R`` may be from the identity (:func:`check_poses`): looser for poses whose
        fields were rounded to a fixed-point format.

    Returns
    -------
    numpy.ndarray or IKSolution
        ``(N, 6)`` (or ``(6,)`` for a single ``(4, 4)`` pose) for one configuration,
        ``(N, 8, 6)`` for all; radians in ``(-pi, pi]``; NaN where unreachable.
    """
    geom = puma_geometry(robot)
    single = np.asarray(T).shape == (4, 4)
    T = check_poses(T, rtol=pose_tol)
    N = T.shape[0]
    cfg, configs, many = _config_arrays(config, N)
    arm, elbow, wrist, flip = (cfg[..., k] for k in range(4))      # (N, C)
    d2, a2, a3, d4, d6 = geom.d2, geom.a2, geom.a3, geom.d4, geom.d6
    L = geom.L

    def col(j):
        return T[:, :3, j][:, None, :]          # (N, 1, 3)

    n, s, a = col(0), col(1), col(2)
    p = col(3) - d6 * a
    px, py, pz = p[..., 0], p[..., 1], p[..., 2]
    az = a[..., 2]
    reason = np.zeros(arm.shape, dtype=np.int64)

    r2 = px * px + py * py
    rho2 = r2 - d2 * d2
    reason |= np.where(rho2 < 0, UNREACHABLE_SHOULDER, 0)
    rho = np.sqrt(np.maximum(rho2, 0.0))
    reason |= np.where((rho2 >= 0) & (rho < tol), SINGULAR_SHOULDER, 0)
    th1 = np.arctan2(py, px) - np.arctan2(d2, -arm * rho)
    C1, S1 = np.cos(th1), np.sin(th1)

    K = (px * px + py * py + pz * pz - a2 * a2 - a3 * a3 - d2 * d2 - d4 * d4) / (2 * a2)
    w2 = L * L - K * K
    reason |= np.where(w2 < 0, UNREACHABLE_ELBOW, 0)
    wroot = np.sqrt(np.maximum(w2, 0.0))
    reason |= np.where((w2 >= 0) & (wroot < tol), SINGULAR_ELBOW, 0)
    th3 = np.arctan2(K, arm * elbow * wroot) - math.atan2(a3, d4)
    C3, S3 = np.cos(th3), np.sin(th3)

    u = C1 * px + S1 * py
    P = a2 * C3 + a3
    Q = a2 * S3 + d4
    th23 = np.arctan2(Q * u - P * pz, P * u + Q * pz)
    th2 = th23 - th3
    C23, S23 = np.cos(th23), np.sin(th23)

    def f11(v):
        return C1 * v[..., 0] + S1 * v[..., 1]

    def f13(v):
        return -S1 * v[..., 0] + C1 * v[..., 1]

    f11a, f13a = f11(a), f13(a)
    g = C23 * f11a - S23 * az
    h = S23 * f11a + C23 * az
    z3 = np.stack([C1 * S23, S1 * S23, C23], axis=-1)
    omega = np.einsum("...i,...i->...", s, np.cross(z3, a))
    M = wrist * np.where(omega < 0, -1.0, 1.0)
    th4 = np.arctan2(M * f13a, M * g)
    C4, S4 = np.cos(th4), np.sin(th4)
    th5 = np.arctan2(C4 * g + S4 * f13a, h)
    reason |= np.where(np.abs(np.sin(th5)) < tol, SINGULAR_WRIST, 0)

    def E(v):
        return C4 * f13(v) - S4 * (C23 * f11(v) - S23 * v[..., 2])

    th6 = np.arctan2(E(n), E(s))
    flipped = flip > 0
    th4 = np.where(flipped, th4 + np.pi, th4)
    th5 = np.where(flipped, -th5, th5)
    th6 = np.where(flipped, th6 + np.pi, th6)
    q = wrap_angle(np.stack([th1, th2, th3, th4, th5, th6], axis=-1))
    q = np.where(((reason & (UNREACHABLE_SHOULDER | UNREACHABLE_ELBOW)) != 0)[..., None], np.nan, q)
    if not many:
        q, reason = q[:, 0], reason[:, 0]
    if single:
        q, reason = q[0], reason[0]
    if full:
        return IKSolution(q=q, reason=reason, configs=configs)
    return q


def config_indicators(robot, q):
    """Configuration indicators ``(ARM, ELBOW, WRIST, FLIP)`` (each +-1) of joint vector(s) ``q``.

    ARM ``= sign(-a2 C2 - a3 C23 - d4 S23)``, ELBOW ``= ARM sign(d4 C3 - a3 S3)``, WRIST
    ``= sign(S5) sign(Omega)`` with ``Omega = s . (z3 x a)`` of the pose, FLIP = -1 (the representative
    of the two equivalent wrist encodings; see the module docstring).  ``sign(0) = +1``.
    Shape ``q.shape[:-1] + (4,)``.
    """
    geom = puma_geometry(robot)
    q = _joint_array(robot, q)
    th2, th3, th5 = q[..., 1], q[..., 2], q[..., 4]
    th23 = th2 + th3

    def sgn(v):
        return np.where(v < 0, -1, 1)

    arm = sgn(-geom.a2 * np.cos(th2) - geom.a3 * np.cos(th23) - geom.d4 * np.sin(th23))
    elbow = arm * sgn(geom.d4 * np.cos(th3) - geom.a3 * np.sin(th3))
    frames = fkine_all(robot, q)
    z3 = frames[..., 2, :3, 2]
    T = frames[..., 5, :, :]
    s, a = T[..., :3, 1], T[..., :3, 2]
    omega = np.einsum("...i,...i->...", s, np.cross(z3, a))
    wrist = sgn(np.sin(th5)) * sgn(omega)
    return np.stack([arm, elbow, wrist, -np.ones_like(arm)], axis=-1)


def config_index(config):
    """Index in :data:`CONFIGS` of ``config`` (FLIP = +1 maps to the equivalent FLIP = -1 entry)."""
    arm, elbow, wrist, flip = (int(c) for c in config)
    if flip > 0:
        wrist = -wrist
    return CONFIGS.index((arm, elbow, wrist, -1))
