"""The Newton-Euler torque program: Steps 1-11 of Lee & Chang's Newton-Euler in base coordinates as
operations of a :class:`robocordic.gen.program_builder.ProgramBuilder`, for whatever links the robot has.

The recurrences are those of :data:`robocordic.sim.golden.dynamics.RECURRENCES` (operator and direction), each
solved by :func:`robocordic.gen.program_scan.scan`; the per-element work (rotation matrices, cross products,
inertia products) is issued once per slot of the :class:`robocordic.hdl.simd_isa.Layout`.  An element's
neighbour (``e - 1``) is in the same lane (slot - 1) or arrives through the shuffle network (unit
shift); its boundary lane is masked and takes the boundary value by the merge rule of
:mod:`robocordic.hdl.simd_isa`.  sin and cos of the joint angles are inputs (:data:`DYN_INPUTS`), computed by
the caller or by the CORDIC front end of :mod:`robocordic.hdl.simd_dynamics`.
"""

import math

import numpy as np

from robocordic.gen.program_builder import ProgramBuilder
from robocordic.gen.program_scan import remote, scan, trace_dict
from robocordic.hdl.shuffle import shift_sources
from robocordic.hdl.simd_isa import Layout
from robocordic.sim.golden.dynamics import RECURRENCES

__all__ = ["DYN_INPUTS", "NewtonEulerBuilder", "dynamics_real_inputs"]

#: Input registers per slot, in this order.
DYN_INPUTS = ("cos_theta", "sin_theta", "d", "qd", "qdd")

_OPERATOR_NAMES = {"matrix_product": "matprod", "vector_sum": "vecsum"}


def _cross_terms(u, v, k, u_src=None):
    """Terms of ``(u x v)_k`` as ``(sign, a, b)`` with ``a`` from ``u`` (possibly remote)."""
    i1, i2 = (k + 1) % 3, (k + 2) % 3
    return [(1, remote(u[i1], u_src), v[i2]), (-1, remote(u[i2], u_src), v[i1])]


class NewtonEulerBuilder:
    """The operations of the torque computation for ``robot`` on ``lanes`` PEs, step by step.

    :meth:`build` returns ``(builder, layout, tau, schedules)``: the :class:`ProgramBuilder` holding
    the operations, the element layout, the torque values per slot and the scan schedule of every
    recurrence (``robocordic.trace/1`` dicts by recurrence name).  ``external`` adds 6 inputs for
    the force and moment the last link exerts on the environment (``f_{n+1}, n_{n+1}``, base
    coordinates).
    """

    def __init__(self, robot, lanes, external=False):
        if lanes < 1:
            raise ValueError("lanes must be >= 1")
        self.robot, self.n, self.links = robot, robot.n, robot.links
        self.schedules = {}
        self.layout = layout = Layout(self.n, lanes)
        self.s, self.P = layout.slots, lanes
        self.b = b = ProgramBuilder(lanes)
        self.has_pri = any(self.pri(e) for e in range(self.n))
        self.ZERO, self.ONE = b.zero, b.one
        self.src_prev = shift_sources(self.P, 1)
        self.inp = [{name: b.input(f"{name}{t}") for name in DYN_INPUTS} for t in range(self.s)]
        # f_{n+1}, n_{n+1} (the load on the environment, base coordinates): 6 inputs read by the PE
        # holding the last joint; folded into that joint's force and moment elements.
        self.ext = [b.input(f"ext{k}") for k in range(6)] if external else None
        self.last_lane, self.last_slot = layout.place(self.n - 1)

    # helpers -------------------------------------------------------------------------------------
    def rev(self, e):
        return self.links[e].joint == "revolute"

    def pri(self, e):
        return self.links[e].joint == "prismatic"

    def lconst(self, t, fn):
        """The per-lane constant ``fn(link)`` of the elements in slot ``t`` (0 where there is none)."""
        layout = self.layout
        return self.b.const([fn(self.links[e]) if (e := layout.element(j, t)) is not None else 0.0
                             for j in range(self.P)])

    def prev(self, vec, t):
        """``(values, sources)`` of element e-1 for slot t (components list)."""
        return (vec[t - 1], None) if t > 0 else (vec[self.s - 1], self.src_prev)

    def hasprev(self, t):
        return self.layout.mask(t, lambda e: e > 0)

    def fold_ext(self, elements, offset):
        """The external load folded into the last joint's elements (force ``offset`` 0, moment 3)."""
        if self.ext is None:
            return elements
        b, ext, ls = self.b, self.ext, self.last_slot
        out = [list(c) for c in elements]
        out[ls] = [b.chain([(1, ext[offset + k], self.ONE)], add=elements[ls][k], mask=1 << self.last_lane,
                           fallback=elements[ls][k]) for k in range(3)]
        return out

    def recurrence(self, spec_name, elements):
        """Scan one NE recurrence with the operator and direction of ``sim.golden.dynamics.RECURRENCES``.

        The golden model's ``p_ddot``, ``force`` and ``moment`` have one boundary element more
        (``pdd_0``, ``f_{n+1}``, ``n_{n+1}``); here it is folded into the first / last element, so every
        recurrence has n elements, one per joint.
        """
        spec = {r.name: r for r in RECURRENCES}[spec_name]
        trace = []
        # 0R_i are rotations: their products need only two columns multiplied out
        op = "rotprod" if spec_name == "rotation" else _OPERATOR_NAMES[spec.operator]
        out = scan(self.b, self.layout, elements, op, spec.direction, trace)
        self.schedules[spec_name] = trace_dict(self.layout, spec.direction, trace)
        return out

    # steps ---------------------------------------------------------------------------------------
    def build(self):
        self.rates()
        self.link_frames()
        self.rotations()
        self.positions()
        self.previous_axes()
        self.omega()
        self.omega_dot()
        self.linear_acceleration()
        self.forces()
        self.moments()
        self.force_recurrence()
        self.moment_recurrence()
        return self.b, self.layout, self.torques(), self.schedules

    def rates(self):
        """Joint-type split of the rates (skipped for all-revolute robots)."""
        b, layout, inp = self.b, self.layout, self.inp
        self.qd_rev, self.qdd_rev, self.qd_pri, self.qdd_pri = [], [], [], []
        for t in range(self.s):
            if self.has_pri:
                mr, mp = layout.mask(t, self.rev), layout.mask(t, self.pri)
                self.qd_rev.append(b.chain([(1, inp[t]["qd"], self.ONE)], mask=mr) if mr else self.ZERO)
                self.qdd_rev.append(b.chain([(1, inp[t]["qdd"], self.ONE)], mask=mr) if mr else self.ZERO)
                self.qd_pri.append(b.chain([(1, inp[t]["qd"], self.ONE)], mask=mp) if mp else self.ZERO)
                self.qdd_pri.append(b.chain([(1, inp[t]["qdd"], self.ONE)], mask=mp) if mp else self.ZERO)
            else:
                self.qd_rev.append(inp[t]["qd"])
                self.qdd_rev.append(inp[t]["qdd"])
                self.qd_pri.append(self.ZERO)
                self.qdd_pri.append(self.ZERO)

    def link_frames(self):
        """Step 0: link rotation (i-1)R_i = Rz(theta) Rx(alpha), and ip*_i = (a, d sa, d ca)."""
        b, lconst, ZERO = self.b, self.lconst, self.ZERO
        self.Rl, self.pl = [], []
        for t in range(self.s):
            c, sn = self.inp[t]["cos_theta"], self.inp[t]["sin_theta"]
            ca = lconst(t, lambda lk: math.cos(lk.alpha))
            sa = lconst(t, lambda lk: math.sin(lk.alpha))
            self.Rl.append([c, b.chain([(-1, sn, ca)]), b.chain([(1, sn, sa)]),
                            sn, b.chain([(1, c, ca)]), b.chain([(-1, c, sa)]),
                            ZERO, sa, ca])
            mp = self.layout.mask(t, self.pri)
            p1c = lconst(t, lambda lk: lk.d * math.sin(lk.alpha) if lk.joint == "revolute" else 0.0)
            p2c = lconst(t, lambda lk: lk.d * math.cos(lk.alpha) if lk.joint == "revolute" else 0.0)
            if mp:
                p1 = b.chain([(1, self.inp[t]["d"], sa)], mask=mp, fallback=p1c)
                p2 = b.chain([(1, self.inp[t]["d"], ca)], mask=mp, fallback=p2c)
            else:
                p1, p2 = p1c, p2c
            self.pl.append([lconst(t, lambda lk: lk.a), p1, p2])

    def rotations(self):
        """Step 1: 0R_i (matrix-product recurrence) and the joint axes z_i."""
        self.R = R = self.recurrence("rotation", self.Rl)
        self.z = [[R[t][2], R[t][5], R[t][8]] for t in range(self.s)]

    def positions(self):
        """Step 2: p*_i, s_i (base coordinates)."""
        b, R = self.b, self.R
        self.p, self.sb = [], []
        for t in range(self.s):
            com = [self.lconst(t, lambda lk, k=k: float(lk.com[k])) for k in range(3)]
            self.p.append([b.chain([(1, R[t][3 * r + k], self.pl[t][k]) for k in range(3)]) for r in range(3)])
            self.sb.append([b.chain([(1, R[t][3 * r + k], com[k]) for k in range(3)]) for r in range(3)])

    def previous_axes(self):
        """z_{i-1} as a local value where prismatic joints need it."""
        self.zp = []
        for t in range(self.s):
            if self.has_pri:
                zv, src = self.prev(self.z, t)
                self.zp.append([self.b.chain([(1, remote(zv[k], src), self.ONE)], mask=self.hasprev(t),
                                             fallback=(self.ZERO, self.ZERO, self.ONE)[k]) for k in range(3)])
            else:
                self.zp.append(None)

    def omega(self):
        """Step 3: omega."""
        b, ZERO = self.b, self.ZERO
        self.b3 = []
        for t in range(self.s):
            if self.has_pri:
                self.b3.append([b.chain([(1, self.zp[t][k], self.qd_rev[t])]) for k in range(3)])
            else:
                zv, src = self.prev(self.z, t)
                self.b3.append([b.chain([(1, remote(zv[k], src), self.qd_rev[t])], mask=self.hasprev(t),
                                        fallback=(ZERO, ZERO, self.qd_rev[t])[k]) for k in range(3)])
        self.w = self.recurrence("omega", self.b3)

    def omega_dot(self):
        """Step 4: omega dot."""
        b, ZERO = self.b, self.ZERO
        b4 = []
        for t in range(self.s):
            wv, wsrc = self.prev(self.w, t)
            comps = []
            for k in range(3):
                if self.has_pri:
                    first = (1, self.zp[t][k], self.qdd_rev[t])
                else:
                    zv, zsrc = self.prev(self.z, t)
                    first = (1, remote(zv[k], zsrc), self.qdd_rev[t])
                terms = [first] + _cross_terms(wv, self.b3[t], k, wsrc)
                comps.append(b.chain(terms, mask=self.hasprev(t), fallback=(ZERO, ZERO, self.qdd_rev[t])[k]))
            b4.append(comps)
        self.wd = self.recurrence("omega_dot", b4)

    def _w_matrices(self):
        """W = [wd]x + [w]x[w]x per slot."""
        b = self.b
        Wm = []
        for t in range(self.s):
            wt, wdt = self.w[t], self.wd[t]
            M = [None] * 9
            for k in range(3):
                o1, o2 = (k + 1) % 3, (k + 2) % 3
                M[4 * k] = b.chain([(-1, wt[o1], wt[o1]), (-1, wt[o2], wt[o2])])
            # off-diagonal: W_rc = w_r w_c -+ wd_k ; W_01 = w0 w1 - wd2, W_10 = w0 w1 + wd2, ...
            for (r, c_, k, sign) in ((0, 1, 2, -1), (1, 0, 2, 1), (0, 2, 1, 1), (2, 0, 1, -1),
                                     (1, 2, 0, -1), (2, 1, 0, 1)):
                M[3 * r + c_] = b.chain([(1, wt[r], wt[c_])], add=wdt[k], cneg=sign < 0)
            Wm.append(M)
        return Wm

    def linear_acceleration(self):
        """Step 5: W = [wd]x + [w]x[w]x, linear acceleration."""
        b, layout, P = self.b, self.layout, self.P
        self.Wm = Wm = self._w_matrices()
        b5 = []
        for t in range(self.s):
            g = [b.const([(-float(self.robot.gravity[k]) if layout.element(j, t) == 0 else 0.0) for j in range(P)])
                 for k in range(3)]
            comps = []
            if self.has_pri and layout.mask(t, self.pri):
                qd2 = b.chain([(1, self.qd_pri[t], self.ONE)], add=self.qd_pri[t])
                vpr = [b.chain([(1, self.zp[t][k], qd2)]) for k in range(3)]
            else:
                vpr = None
            for k in range(3):
                terms = [(1, Wm[t][3 * k + c_], self.p[t][c_]) for c_ in range(3)]
                if vpr is not None:
                    terms += [(1, self.zp[t][k], self.qdd_pri[t])] + _cross_terms(self.w[t], vpr, k)
                comps.append(b.chain(terms, add=g[k]))
            b5.append(comps)
        self.pdd = self.recurrence("p_ddot", b5)

    def forces(self):
        """Steps 6-7: centre-of-mass acceleration, force."""
        b = self.b
        self.F = []
        for t in range(self.s):
            m = self.lconst(t, lambda lk: lk.mass)
            rdd = [b.chain([(1, self.Wm[t][3 * k + c_], self.sb[t][c_]) for c_ in range(3)], add=self.pdd[t][k])
                   for k in range(3)]
            self.F.append([b.chain([(1, rdd[k], m)]) for k in range(3)])

    def moments(self):
        """Step 8: N = R (J iwd + iw x (J iw)), iw = R^T w."""
        b, R = self.b, self.R
        self.N = []
        for t in range(self.s):
            I6 = [self.lconst(t, lambda lk, k=k: float(lk.inertia6[k])) for k in range(6)]  # xx yy zz xy yz xz
            xx, yy, zz, xy, yz, xz = I6
            J = [xx, xy, xz, xy, yy, yz, xz, yz, zz]
            iw = [b.chain([(1, R[t][3 * r + k], self.w[t][r]) for r in range(3)]) for k in range(3)]
            iwd = [b.chain([(1, R[t][3 * r + k], self.wd[t][r]) for r in range(3)]) for k in range(3)]
            h = [b.chain([(1, J[3 * k + c_], iw[c_]) for c_ in range(3)]) for k in range(3)]
            iN = [b.chain([(1, J[3 * k + c_], iwd[c_]) for c_ in range(3)] + _cross_terms(iw, h, k)) for k in range(3)]
            self.N.append([b.chain([(1, R[t][3 * k + c_], iN[c_]) for c_ in range(3)]) for k in range(3)])

    def force_recurrence(self):
        """Step 9: force recurrence (backward)."""
        self.f = self.recurrence("force", self.fold_ext(self.F, 0))

    def moment_recurrence(self):
        """Step 10: moment elements and recurrence (backward).  The paper's
        b_i = N_i + (p*_i + s_i) x F_i + p*_i x f_{i+1} is evaluated as N_i + s_i x F_i + p*_i x f_i
        (f_i = F_i + f_{i+1} is already solved): the same value, all operands local, 3 fewer cycles."""
        b = self.b
        b10 = []
        for t in range(self.s):
            t10 = [b.chain(_cross_terms(self.sb[t], self.F[t], k), add=self.N[t][k]) for k in range(3)]
            b10.append([b.chain(_cross_terms(self.p[t], self.f[t], k), add=t10[k]) for k in range(3)])
        self.nm = self.recurrence("moment", self.fold_ext(b10, 3))

    def torques(self):
        """Step 11: torques / forces."""
        b, layout, zp, nm, f = self.b, self.layout, self.zp, self.nm, self.f
        tau = []
        for t in range(self.s):
            if self.has_pri:
                mr, mp = layout.mask(t, self.rev), layout.mask(t, self.pri)
                tr = b.chain([(1, zp[t][k], nm[t][k]) for k in range(3)], mask=mr) if mr else self.ZERO
                tau.append(b.chain([(1, zp[t][k], f[t][k]) for k in range(3)], mask=mp, fallback=tr) if mp else tr)
            else:
                zv, src = self.prev(self.z, t)
                tau.append(b.chain([(1, remote(zv[k], src), nm[t][k]) for k in range(3)], mask=self.hasprev(t),
                                   fallback=nm[t][2]))
        return tau


def dynamics_real_inputs(robot, layout, q, qd, qdd, f_ext=None, n_ext=None, external=False):
    """Joint states (N, n) -> the real input values (N, lanes, n_inputs) of the torque program
    (cos/sin of the DH angles, d, qd, qdd per slot; with ``external`` the load after them)."""
    q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=np.float64)) for a in (q, qd, qdd))
    N, n = q.shape
    base_count = len(DYN_INPUTS) * layout.slots
    vals = np.zeros((N, layout.lanes, base_count + (6 if external else 0)))
    if external:
        j, _ = layout.place(n - 1)
        for off, v in ((0, f_ext), (3, n_ext)):
            if v is not None:
                vals[:, j, base_count + off:base_count + off + 3] = np.broadcast_to(
                    np.asarray(v, dtype=np.float64), (N, 3))
    elif f_ext is not None or n_ext is not None:
        raise ValueError("this program was generated without external-load inputs (external=False)")
    for e, lk in enumerate(robot.links):
        j, t = layout.place(e)
        theta = lk.theta + (q[:, e] if lk.joint == "revolute" else 0.0)
        d = lk.d + (q[:, e] if lk.joint == "prismatic" else 0.0)
        base = t * len(DYN_INPUTS)
        vals[:, j, base + 0] = np.cos(theta)
        vals[:, j, base + 1] = np.sin(theta)
        vals[:, j, base + 2] = d
        vals[:, j, base + 3] = qd[:, e]
        vals[:, j, base + 4] = qdd[:, e]
    return vals
