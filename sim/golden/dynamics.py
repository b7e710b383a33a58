"""Inverse dynamics: Newton-Euler in base coordinates as homogeneous linear recurrences (Lee & Chang §3).

Steps 1-11 of the paper (eqs. 15-31) for any serial chain of revolute and prismatic joints.  Every
recursion is a :class:`robocordic.sim.golden.recurrence.Recurrence` solved by the chosen solver (``serial``,
``doubling`` or ``pfp``); everything else is per-joint work a processor does independently.

The six recurrences (in this order; :data:`RECURRENCES` is the one definition the scheduler uses):

========== ============== ========= ================================= ======================================
name       operator       direction elements (L)                      solution
========== ============== ========= ================================= ======================================
rotation   matrix_product forward   0R1, 1R2, ..., n-1Rn        (n)   0R_i, i = 1..n            (eq. 15)
omega      vector_sum     forward   b_1 .. b_n (eq. 17)         (n)   omega_i                    (eq. 18)
omega_dot  vector_sum     forward   b_1 .. b_n (eq. 19)         (n)   d omega_i / dt            (eq. 20)
p_ddot     vector_sum     forward   pdd_0 = -g, b_1 .. b_n (21) (n+1) pdd_0 .. pdd_n            (eq. 22)
force      vector_sum     backward  F_1 .. F_n, f_{n+1}         (n+1) f_1 .. f_n, f_{n+1}       (eq. 28)
moment     vector_sum     backward  b_1 .. b_n (29), n_{n+1}    (n+1) n_1 .. n_n, n_{n+1}       (eq. 30)
========== ============== ========= ================================= ======================================

``0R_0 = I`` and ``omega_0 = omega_dot_0 = 0`` are identities of their operators and are left out
(the paper's shift, eq. 14), so those recurrences have n elements; ``pdd_0`` (gravity) and the external
force/moment ``f_{n+1}, n_{n+1}`` are not, so those have n + 1.

Conventions (units SI: rad, m, s, kg, N, N m):

- standard DH, ``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``; joint variable added to ``theta``
  (revolute) or ``d`` (prismatic);
- ``robot.gravity`` is the gravitational acceleration in base coordinates (e.g. ``[0, 0, -9.80621]``);
  the base is given the fictitious acceleration ``pdd_0 = -gravity`` (Luh, Walker & Paul's trick);
- ``f_ext`` / ``n_ext``: force and moment the last link exerts *on the environment*, in base coordinates,
  the moment taken about the origin of frame n (the ``f_{n+1}, n_{n+1}`` of the paper); their
  contribution to the torques is ``J^T [f_ext; n_ext]`` with the geometric Jacobian at that origin;
- ``tau_i = n_i . z_{i-1}`` (N m) for a revolute joint and ``f_i . z_{i-1}`` (N) for a prismatic one.
"""

from dataclasses import dataclass, field

import numpy as np

from . import vec3 as v
from .recurrence import Recurrence, execute, make_trace, ALGORITHMS

__all__ = ["RECURRENCES", "PHASES", "RecurrenceSpec", "NEResult", "ne_base", "ne_base_scalars", "joint_frames",
           "check_states", "recurrence_lengths", "program_traces"]


@dataclass(frozen=True)
class RecurrenceSpec:
    name: str
    operator: str
    direction: str
    extra: int       # L = n + extra
    meaning: str


#: The recurrences of NE in base coordinates, in execution order.
RECURRENCES = (
    RecurrenceSpec("rotation", "matrix_product", "forward", 0, "0R_i = 0R_{i-1} i-1R_i (eq. 15)"),
    RecurrenceSpec("omega", "vector_sum", "forward", 0, "omega_i = omega_{i-1} + z_{i-1} qd_i (eqs. 17-18)"),
    RecurrenceSpec("omega_dot", "vector_sum", "forward", 0, "omega_dot_i = omega_dot_{i-1} + b_i (eqs. 19-20)"),
    RecurrenceSpec("p_ddot", "vector_sum", "forward", 1, "pdd_i = pdd_{i-1} + b_i, pdd_0 = -g (eqs. 21-22)"),
    RecurrenceSpec("force", "vector_sum", "backward", 1, "f_i = f_{i+1} + F_i, f_{n+1} = f_ext (eq. 28)"),
    RecurrenceSpec("moment", "vector_sum", "backward", 1, "n_i = n_{i+1} + b_i, n_{n+1} = n_ext (eqs. 29-30)"),
)


#: Execution order of the phases (recurrence names and per-joint steps), separated by barriers.  Per-joint
#: phase ``S<k>`` is the paper's step k for joint i on processor (i - 1) mod p; ``S6-8`` is steps 6-8.
PHASES = ("rotation", "S2", "S3", "omega", "S4", "omega_dot", "S5", "p_ddot", "S6-8", "force", "S10",
          "moment", "S11")


def recurrence_lengths(n):
    """``{name: L}`` for an n-joint robot."""
    return {spec.name: n + spec.extra for spec in RECURRENCES}


def program_traces(n, algorithm="serial", processors=None, blocks="paper"):
    """``{name: Trace}`` of every recurrence of an n-joint robot (data independent: a pure schedule)."""
    return {spec.name: make_trace(n + spec.extra, algorithm, processors, spec.direction, blocks)
            for spec in RECURRENCES}


@dataclass
class NEResult:
    """Everything NE in base coordinates computed.

    Attributes
    ----------
    tau : numpy.ndarray, shape (N, n)
        Joint torques (N m) / forces (N).
    recurrences : dict
        ``name -> Recurrence`` with elements, solution and trace (vec3 form).
    """
    tau: np.ndarray
    recurrences: dict = field(default_factory=dict)
    algorithm: str = "serial"
    processors: int = 1

    @property
    def traces(self):
        return {name: rec.trace for name, rec in self.recurrences.items()}


def joint_frames(link, q):
    """Setup (not part of the counted algorithm; the paper takes these as given, item (a)-(b)).

    Returns ``(R, p_local)``: the DH rotation ``i-1R_i`` as a vec3 matrix and ``ip*_i`` — the origin of
    frame i seen from frame i-1, expressed in frame i: ``(a, d sin(alpha), d cos(alpha))``.
    """
    ca, sa = v.exact_cos_sin(link.alpha)
    if link.joint == "revolute":
        theta, d = q + link.theta if link.theta != 0.0 else q, link.d
    else:
        theta, d = link.theta, q + link.d if link.d != 0.0 else q
    c, s = v.cos_sin(theta)
    rot = ((c, -s * ca, s * sa),
           (s, c * ca, -c * sa),
           (0.0, sa, ca))
    p_local = (link.a, d * sa, d * ca)
    return v.data(rot), v.data(p_local)


def _solve(spec, elements, algorithm, processors, recurrences, blocks="paper"):
    rec = Recurrence(spec.name, spec.operator, spec.direction, elements, meaning=spec.meaning)
    rec.trace = make_trace(rec.length, algorithm, processors, spec.direction, blocks)
    rec.solution = execute(rec, rec.trace)
    recurrences[spec.name] = rec
    return rec.solution


def ne_base_scalars(robot, q, qd, qdd, f_ext=None, n_ext=None, algorithm="serial", processors=None,
                    blocks="paper"):
    """NE in base coordinates on scalars (floats, ``(N,)`` arrays or counting ``Sym``); Steps 1-11.

    ``q, qd, qdd`` are sequences of n scalars; ``f_ext, n_ext`` vec3 vectors or None (zero).
    Returns ``(tau list, recurrences dict)``.  Per-joint work of joint i runs on processor
    ``(i - 1) mod p`` (what the operation counter attributes it to).
    """
    n = robot.n
    spec = {s.name: s for s in RECURRENCES}
    p = 1 if algorithm == "serial" else (processors if processors is not None else n)
    recs = {}
    links = robot.links
    rev = [lk.joint == "revolute" for lk in links]

    def pe(i):  # i = 1..n
        return (i - 1) % p

    with v.at("setup"):
        frames = [joint_frames(links[i], q[i]) for i in range(n)]
        gravity = v.data(tuple(-float(g) for g in robot.gravity))
        com = [v.data(tuple(float(c) for c in lk.com)) for lk in links]
        inertia = [v.data(tuple(tuple(float(x) for x in row) for row in lk.inertia)) for lk in links]
        mass = [v.data(float(lk.mass)) for lk in links]
    zero = v.zeros()
    z0 = (0.0, 0.0, 1.0)

    # STEP 1 (eq. 15): 0R_i = 0R_{i-1} i-1R_i.
    R = [v.identity()] + _solve(spec["rotation"], [f[0] for f in frames], algorithm, processors, recs, blocks)

    # STEP 2 (eq. 16): z_i = third column of 0R_i (a selection, no arithmetic), p*_i, s_i in base.
    z = [z0] + [tuple(R[i][k][2] for k in range(3)) for i in range(1, n + 1)]
    pstar, sbar = [None], [None]
    for i in range(1, n + 1):
        with v.at("S2", pe(i)):
            pstar.append(v.matvec(R[i], frames[i - 1][1]))
            sbar.append(v.matvec(R[i], com[i - 1]))

    # STEP 3 (eqs. 17-18): omega.
    # z_{i-1} qd_i is formed once and reused by steps 4 and 5 (it is b_i of eq. 17 for a revolute joint).
    zqd = [None]
    for i in range(1, n + 1):
        with v.at("S3", pe(i)):
            zqd.append(v.scale(qd[i - 1], z[i - 1]))
    b = [zqd[i] if rev[i - 1] else zero for i in range(1, n + 1)]
    w = [zero] + _solve(spec["omega"], b, algorithm, processors, recs, blocks)

    # STEP 4 (eqs. 19-20): angular acceleration.
    b = []
    for i in range(1, n + 1):
        with v.at("S4", pe(i)):
            if rev[i - 1]:
                b.append(v.add(v.scale(qdd[i - 1], z[i - 1]), v.cross(w[i - 1], zqd[i])))
            else:
                b.append(zero)
    wd = [zero] + _solve(spec["omega_dot"], b, algorithm, processors, recs, blocks)

    # STEP 5 (eqs. 21-22): linear acceleration of the frame origins.
    b = [gravity]
    for i in range(1, n + 1):
        with v.at("S5", pe(i)):
            bi = v.add(v.cross(wd[i], pstar[i]), v.cross(w[i], v.cross(w[i], pstar[i])))
            if not rev[i - 1]:
                bi = v.add(bi, v.add(v.scale(qdd[i - 1], z[i - 1]), v.scale(2.0, v.cross(w[i], zqd[i]))))
            b.append(bi)
    pdd = _solve(spec["p_ddot"], b, algorithm, processors, recs, blocks)

    # STEPS 6-8 (eqs. 23-27): COM acceleration, force and moment on each link.
    F, N = [None], [None]
    for i in range(1, n + 1):
        with v.at("S6-8", pe(i)):
            rdd = v.add(v.add(v.cross(wd[i], sbar[i]), v.cross(w[i], v.cross(w[i], sbar[i]))), pdd[i])
            F.append(v.scale(mass[i - 1], rdd))
            # eq. 26-27: the inertia stays in link coordinates; rotate omega in, the moment out.
            wl = v.matTvec(R[i], w[i])
            wdl = v.matTvec(R[i], wd[i])
            J = inertia[i - 1]
            Nl = v.add(v.matvec(J, wdl), v.cross(wl, v.matvec(J, wl)))
            N.append(v.matvec(R[i], Nl))

    # STEP 9 (eq. 28): f_i = f_{i+1} + F_i, backward.
    fe = zero if f_ext is None else f_ext
    f = [None] + _solve(spec["force"], F[1:] + [fe], algorithm, processors, recs, blocks)   # f[1..n+1]

    # STEP 10 (eqs. 29-30): moments about o_{i-1}.
    b = []
    for i in range(1, n + 1):
        with v.at("S10", pe(i)):
            b.append(v.add(v.add(N[i], v.cross(v.add(pstar[i], sbar[i]), F[i])), v.cross(pstar[i], f[i + 1])))
    ne = zero if n_ext is None else n_ext
    nm = [None] + _solve(spec["moment"], b + [ne], algorithm, processors, recs, blocks)

    # STEP 11 (eq. 31).
    tau = []
    for i in range(1, n + 1):
        with v.at("S11", pe(i)):
            tau.append(v.dot(nm[i] if rev[i - 1] else f[i], z[i - 1]))
    return tau, recs


def check_states(robot, q, qd, qdd):
    """Validate and broadcast ``q, qd, qdd`` to ``(N, n)`` float64; ValueError names the argument."""
    n = robot.n
    out = []
    for name, x in (("q", q), ("qd", qd), ("qdd", qdd)):
        a = np.asarray(x, dtype=np.float64)
        if a.ndim == 1:
            a = a[None, :]
        if a.ndim != 2 or a.shape[1] != n:
            raise ValueError(f"{name} must have shape (n,) or (N, n) with n = {n} joints of {robot.name}, "
                             f"got {np.shape(x)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name} contains NaN or infinite values")
        out.append(a)
    shapes = {a.shape[0] for a in out} - {1}
    if len(shapes) > 1:
        raise ValueError(f"q, qd, qdd disagree on the number of states: {[a.shape[0] for a in out]}")
    N = shapes.pop() if shapes else 1
    return [np.broadcast_to(a, (N, n)) for a in out]


def _ext(x, N, name):
    if x is None:
        return None
    a = np.asarray(x, dtype=np.float64)
    if a.shape == (3,):
        a = np.broadcast_to(a, (N, 3))
    if a.shape != (N, 3):
        raise ValueError(f"{name} must have shape (3,) or (N, 3) = ({N}, 3), got {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return (np.ascontiguousarray(a[:, 0]), np.ascontiguousarray(a[:, 1]), np.ascontiguousarray(a[:, 2]))


def ne_base(robot, q, qd, qdd, f_ext=None, n_ext=None, algorithm="serial", processors=None, details=False,
            blocks="paper"):
    """Joint torques by Newton-Euler in base coordinates (Lee & Chang Steps 1-11), vectorised over states.

    Parameters
    ----------
    robot : gen.robot.Robot
    q, qd, qdd : array_like, shape (n,) or (N, n)
        Joint positions (rad or m), velocities (/s) and accelerations (/s^2).
    f_ext, n_ext : array_like, shape (3,) or (N, 3), optional
        Force (N) and moment (N m, about the origin of frame n) the last link exerts on the environment,
        base coordinates.
    algorithm : {"serial", "doubling", "pfp"}
        Solver for the six recurrences.
    processors : int, optional
        ``doubling``: default n; ``pfp``: required, 1 <= p <= n.
    blocks : {"paper", "balanced"}
        PFP block sizes (see :func:`robocordic.sim.golden.recurrence.pfp_trace`).
    details : bool
        Return an :class:`NEResult` (torques, recurrences, traces) instead of the torque array.

    Returns
    -------
    numpy.ndarray, shape (N, n)  (or NEResult)
    """
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {ALGORITHMS}, not {algorithm!r}")
    n = robot.n
    if algorithm == "pfp":
        if processors is None or not isinstance(processors, (int, np.integer)) or not 1 <= processors <= n:
            raise ValueError(f"processors must be an integer in 1..{n} (the number of joints) for pfp, "
                             f"not {processors!r}")
    elif algorithm == "doubling" and processors is not None:
        if not isinstance(processors, (int, np.integer)) or processors < 1:
            raise ValueError(f"processors must be an integer >= 1 for doubling, not {processors!r}")
    q, qd, qdd = check_states(robot, q, qd, qdd)
    N = q.shape[0]
    cols = lambda a: [np.ascontiguousarray(a[:, i]) for i in range(n)]
    tau, recs = ne_base_scalars(robot, cols(q), cols(qd), cols(qdd), _ext(f_ext, N, "f_ext"),
                                _ext(n_ext, N, "n_ext"), algorithm, None if processors is None else int(processors),
                                blocks)
    tau = np.stack([np.broadcast_to(np.asarray(t, dtype=np.float64), (N,)) for t in tau], axis=-1)
    if not details:
        return tau
    p = 1 if algorithm == "serial" else (n if processors is None else int(processors))
    return NEResult(tau=tau, recurrences=recs, algorithm=algorithm, processors=p)
