"""Recursive Newton-Euler in link coordinates (Luh, Walker & Paul 1980): the independent reference.

Written separately from :mod:`robocordic.sim.golden.dynamics` (base coordinates, recurrences): every quantity of
link i is expressed in its own frame i, propagated by ``iR_{i-1} = (i-1R_i)^T`` outwards and by
``iR_{i+1}`` inwards.  It shares only the scalar primitives of :mod:`robocordic.sim.golden.vec3` (so it can be
run on counting scalars too) and the DH setup.

Forward (i = 1..n), ``z = (0, 0, 1)`` the joint axis in frame i-1, ``Rt = iR_{i-1}``:

- revolute:  ``w_i = Rt (w_{i-1} + z qd)``;  ``wd_i = Rt (wd_{i-1} + z qdd + w_{i-1} x z qd)``;
  ``vd_i = wd_i x p*_i + w_i x (w_i x p*_i) + Rt vd_{i-1}``
- prismatic: ``w_i = Rt w_{i-1}``;  ``wd_i = Rt wd_{i-1}``;
  ``vd_i = Rt (z qdd + vd_{i-1}) + wd_i x p*_i + 2 w_i x (Rt z qd) + w_i x (w_i x p*_i)``
- ``a_i = wd_i x s_i + w_i x (w_i x s_i) + vd_i``;  ``F_i = m_i a_i``;  ``N_i = J_i wd_i + w_i x (J_i w_i)``

Backward (i = n..1), ``R = iR_{i+1}`` (identity for i = n):

- ``f_i = R f_{i+1} + F_i``;  ``n_i = R n_{i+1} + p*_i x (R f_{i+1}) + (p*_i + s_i) x F_i + N_i``
- ``tau_i = n_i . (Rt z)`` (revolute) or ``f_i . (Rt z)`` (prismatic).

Same conventions as :func:`robocordic.sim.golden.dynamics.ne_base` (``vd_0 = -gravity``; ``f_ext, n_ext`` exerted by
the last link on the environment, moment about the origin of frame n).
"""

import numpy as np

from . import vec3 as v
from .dynamics import joint_frames, check_states

__all__ = ["rne_link", "rne_link_scalars"]


def rne_link_scalars(robot, q, qd, qdd, f_ext_n=None, n_ext_n=None, moment_form="reuse"):
    """Link-coordinate RNE on scalars; ``f_ext_n, n_ext_n`` in frame n.  Returns the torque list.

    Everything runs on processor 0 (a uniprocessor algorithm); counted phases are ``"forward"`` and
    ``"backward"``.  ``moment_form``: ``"reuse"`` (default) ``n_i = R n_{i+1} + p*_i x (R f_{i+1}) + ...``
    reuses ``R f_{i+1}`` from the force step; ``"luh"`` is Luh, Walker & Paul's original
    ``n_i = R [n_{i+1} + (R^T p*_i) x f_{i+1}] + ...`` (one more 3 x 3 rotation a link; same torques).
    """
    if moment_form not in ("reuse", "luh"):
        raise ValueError(f"moment_form must be 'reuse' or 'luh', not {moment_form!r}")
    n = robot.n
    links = robot.links
    with v.at("setup"):
        frames = [joint_frames(lk, q[i]) for i, lk in enumerate(links)]
        grav = v.data(tuple(-float(g) for g in robot.gravity))
        coms = [v.data(tuple(float(c) for c in lk.com)) for lk in links]
        inertias = [v.data(tuple(tuple(float(x) for x in row) for row in lk.inertia)) for lk in links]
        masses = [v.data(float(lk.mass)) for lk in links]
        zero = v.zeros()
    z = (0.0, 0.0, 1.0)
    w, wd, vd = zero, zero, grav
    F, N = [], []
    with v.at("forward"):
        for i, lk in enumerate(links):
            Rm, ps = frames[i]
            s, J = coms[i], inertias[i]
            if lk.joint == "revolute":
                zqd = v.scale(qd[i], z)
                w_new = v.matTvec(Rm, v.add(w, zqd))
                wd_new = v.matTvec(Rm, v.add(v.add(wd, v.scale(qdd[i], z)), v.cross(w, zqd)))
                w, wd = w_new, wd_new
                vd = v.add(v.add(v.cross(wd, ps), v.cross(w, v.cross(w, ps))), v.matTvec(Rm, vd))
            else:
                w = v.matTvec(Rm, w)
                wd = v.matTvec(Rm, wd)
                vd = v.add(v.add(v.matTvec(Rm, v.add(v.scale(qdd[i], z), vd)), v.cross(wd, ps)),
                           v.add(v.scale(2.0, v.cross(w, v.matTvec(Rm, v.scale(qd[i], z)))),
                                 v.cross(w, v.cross(w, ps))))
            acc = v.add(v.add(v.cross(wd, s), v.cross(w, v.cross(w, s))), vd)
            F.append(v.scale(masses[i], acc))
            N.append(v.add(v.matvec(J, wd), v.cross(w, v.matvec(J, w))))
    f = zero if f_ext_n is None else f_ext_n
    nm = zero if n_ext_n is None else n_ext_n
    tau = [None] * n
    with v.at("backward"):
        for i in range(n - 1, -1, -1):
            Rm, ps = frames[i]
            s = coms[i]
            Rnext = v.identity() if i == n - 1 else frames[i + 1][0]
            fR = f if i == n - 1 else v.matvec(Rnext, f)
            if moment_form == "reuse":
                nR = nm if i == n - 1 else v.matvec(Rnext, nm)
                moment = v.add(nR, v.cross(ps, fR))
            else:
                inner = v.add(nm, v.cross(v.matTvec(Rnext, ps), f))
                moment = inner if i == n - 1 else v.matvec(Rnext, inner)
            f = v.add(fR, F[i])
            nm = v.add(moment, v.add(v.cross(v.add(ps, s), F[i]), N[i]))
            axis = Rm[2]   # iR_{i-1} z = third row of i-1R_i
            tau[i] = v.dot(nm if links[i].joint == "revolute" else f, axis)
    return tau


def rne_link(robot, q, qd, qdd, f_ext=None, n_ext=None):
    """Joint torques (N, n) by Luh-Walker-Paul recursive NE in link coordinates.

    Parameters as :func:`robocordic.sim.golden.dynamics.ne_base`; ``f_ext, n_ext`` (base coordinates) are rotated
    into frame n with the forward kinematics.
    """
    q, qd, qdd = check_states(robot, q, qd, qdd)
    N, n = q.shape
    cols = lambda a: [np.ascontiguousarray(a[:, i]) for i in range(n)]
    fn = nn = None
    if f_ext is not None or n_ext is not None:
        T = np.broadcast_to(np.eye(4), (N, 4, 4)).copy()
        for i, lk in enumerate(robot.links):
            T = T @ lk.transform(q[:, i])
        R0n = T[:, :3, :3]
        def local(x, name):
            if x is None:
                return None
            a = np.broadcast_to(np.asarray(x, dtype=np.float64), (N, 3))
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} contains NaN or infinite values")
            a = np.einsum("nji,nj->ni", R0n, a)
            return (a[:, 0], a[:, 1], a[:, 2])
        fn, nn = local(f_ext, "f_ext"), local(n_ext, "n_ext")
    tau = rne_link_scalars(robot, cols(q), cols(qd), cols(qdd), fn, nn)
    return np.stack([np.broadcast_to(np.asarray(t, dtype=np.float64), (N,)) for t in tau], axis=-1)
