"""The PUMA inverse kinematics as a CCM task graph, generated from the robot's parameters.

:func:`puma_ik_graph` reads ``d2, a2, a3, d4, d6`` of a PUMA-geometry robot
(:func:`robocordic.sim.golden.kinematics.puma_geometry` refuses other robots) and builds 28 CCMs of depth 11
(``sqrt="normalised"``, the default; ``"centred"`` 27 / 12 and ``"direct"`` 24 / 11 are the older square
roots, kept for comparison).  The decomposition, node by node, is what ``robocordic schedule ik --nodes``
prints (quoted in ``docs/kinematics.md``); in short (``p`` is the wrist centre, ``L = sqrt(a3^2+d4^2)``,
``gamma = atan2(a3, d4)``, ``L' = 2 |a2| L``):

- wrist centre ``p = p6 - d6 a`` (3 linear rotations);
- ``phi`` of ``(px, py)``; ``rho^2 = px^2 + py^2 - d2^2`` (2 linear rotations) and its normalised root
  ``rho``; ``theta1 = phi + atan2(-d2, -ARM rho)``; ``u = C1 px + S1 py = -ARM rho`` needs no CCM;
- ``-gamma - atan2(pz, u)`` from one vectoring of ``(u, -pz)``; ``K' = rho^2 + pz^2 - a2^2 - L^2 = 2 a2 K``
  (2 linear rotations); ``W' = sqrt(L'^2 - K'^2)`` (a linear rotation and a normalised root);
  ``theta3 = atan2(K', AE W') - gamma`` and, because ``P + iQ = e^{-i gamma} (a2 e^{i psi} + i L)``,
  ``theta23 = atan2(K' + 2 L^2, AE W') - gamma - atan2(pz, u)`` (AE = ARM ELBOW); ``theta2 = theta23 - theta3``;
- ``a``, ``s``, ``n`` rotated by ``-theta1`` and then ``theta23`` (the frame-3 components);
  ``theta4 = atan2(M4 f13a, M4 g)`` (magnitude output ``rho_w = |sin theta5|``), ``theta5 = atan2(M4
  rho_w, h)``, with ``M4 = -FLIP WRIST sign(Omega)``, ``Omega = s.(z3 x a) = -z3.n``, applied by switches;
- ``theta6 = atan2(S6, C6)`` with ``(S6, C6)`` the second row of ``Rz(-theta4) R_36`` (two rotations by
  ``-theta4``): computed for the ``theta4`` returned, so at the wrist singularity (``theta4`` rounding
  noise) the pair still reaches the pose.

Square roots and the CORDIC domain: hyperbolic vectoring is valid for ``|y| <= rho_h x`` with
``rho_h = gen.graph.DOMAIN["hyperbolic_vectoring_ratio"]`` (the standard PE's
``hdl.cordic_schedule.HYP_RATIO`` = 4/5).  A normalised root (:func:`_normalised_sqrt`,
:mod:`robocordic.hdl.normalise`) shifts its argument ``w`` by ``4**k`` into ``[1/16, 1/4)`` and takes
``hyp(w' + 1/16, w' - 1/16) = sqrt(w') / 2`` (ratio <= 3/5) before shifting back, so it holds for every
``w >= 0`` the format represents: the whole workspace, the shoulder-offset cylinder and the stretched
arm included.  ``sqrt="direct"`` computes ``W'`` as ``hyp(L', K')`` (valid for ``|theta3 + gamma| <=
asin(4/5)``) and ``sqrt="centred"`` as ``hyp(w + c, w - c)`` for a fixed ``c`` (``w`` within a factor 81),
both with ``rho = hyp(r, d2)`` (valid for ``r >= d2 / 0.8``); poses outside are reported through the
``domain`` flag.

Angles leave the graph as computed (sums of CORDIC angles, within ``(-3 pi, 3 pi)``); :func:`graph_ikine`
wraps them to ``(-pi, pi]`` to compare with :func:`robocordic.sim.golden.kinematics.ikine_puma`.
"""

import math

import numpy as np

from robocordic.gen.graph import DOMAIN, TaskGraph, domain_use, evaluate
from robocordic.gen.ik_workspace import boundary_poses, uniform_joints
from robocordic.gen.robot import load_robot
from robocordic.hdl.pipeline_plan import CONFIG_BITS
from robocordic.sim.golden import kinematics as kin

__all__ = ["puma_ik_graph", "POSE_PORTS", "OUTPUT_PORTS", "pose_inputs", "graph_ikine",
           "workspace_ranges", "SQRT_METHODS"]

POSE_PORTS = ("nx", "ny", "nz", "sx", "sy", "sz", "ax", "ay", "az", "px", "py", "pz")
OUTPUT_PORTS = tuple(f"theta{i}" for i in range(1, 7))
SQRT_METHODS = ("normalised", "centred", "direct")


def puma_ik_graph(robot="puma560", sqrt="normalised"):
    """Build the PUMA IK task graph for ``robot`` (a Robot or a name/path for :func:`load_robot`).

    Parameters
    ----------
    robot : gen.robot.Robot or str
        Of PUMA geometry.
    sqrt : str
        ``"normalised"`` (28 CCMs: square roots valid over the whole workspace), ``"centred"`` (27)
        or ``"direct"`` (24), the older fixed-offset roots.

    Returns
    -------
    gen.graph.TaskGraph
        ``graph.meta`` holds the geometry and the constants used.
    """
    robot = load_robot(robot)
    geom = kin.puma_geometry(robot)
    if sqrt not in SQRT_METHODS:
        raise ValueError(f"sqrt must be one of {SQRT_METHODS}, not {sqrt!r}")
    g = _Builder(TaskGraph(f"puma_ik[{robot.name}]"))
    g.graph.meta.update(robot=robot.name, d2=geom.d2, a2=geom.a2, a3=geom.a3, d4=geom.d4,
                        d6=geom.d6, L=geom.L, gamma=geom.gamma, sqrt=sqrt,
                        wrist_reach=math.hypot(geom.d2, abs(geom.a2) + geom.L))
    I = g.graph.add_input("in", POSE_PORTS + CONFIG_BITS)
    wx, wy, wz = _wrist_centre(g, I, geom.d6)
    th1, u, rho2 = _theta1(g, I, wx, wy, geom.d2, sqrt)
    th2, th3, th23 = _arm_plane(g, I, wz, u, rho2, geom, sqrt)
    th4, th5, th6 = _wrist(g, I, th1, th23)
    g.graph.add_output("out", theta1=th1.z, theta2=th2.y, theta3=th3.z, theta4=th4.z,
                       theta5=th5.z, theta6=th6.z)
    return g.graph.validate()


class _Builder:
    """Shorthands for the CCMs and switches of one graph: linear rotations, vectorings, circular
    rotations and switches."""

    def __init__(self, graph):
        self.graph = graph

    def lin(self, name, x, y, z, doc, eq, outputs=("y",), bound=None):
        return self.graph.add_ccm(name, "linear", "rotation", x, y, z, outputs, doc=doc, eq=eq, bound=bound)

    def vec(self, name, x, y, z, outputs, doc, eq, flags=None, function="circular"):
        return self.graph.add_ccm(name, function, "vectoring", x, y, z, outputs, doc=doc, eq=eq,
                                  flags=flags)

    def rot(self, name, x, y, z, outputs, doc, eq):
        return self.graph.add_ccm(name, "circular", "rotation", x, y, z, outputs, doc=doc, eq=eq)

    def sw(self, name, op, doc="", **ops):
        return self.graph.add_switch(name, op, doc=doc, **ops)


def _wrist_centre(g, I, d6):
    """``p = p6 - d6 a``: three linear rotations."""
    wx = g.lin("wc_x", I.ax, I.px, -d6, "px - d6 ax (wrist centre)", "p = p6 - d6 a")
    wy = g.lin("wc_y", I.ay, I.py, -d6, "py - d6 ay", "p = p6 - d6 a")
    wz = g.lin("wc_z", I.az, I.pz, -d6, "pz - d6 az", "p = p6 - d6 a")
    return wx, wy, wz


def _theta1(g, I, wx, wy, d2, sqrt):
    """``theta1``, ``u = C1 px + S1 py = -ARM rho`` and (normalised roots; else None) the edge
    ``rho^2`` from the wrist centre's ``(px, py)``."""
    # theta1 = phi + atan2(-d2, -ARM rho), computed as (phi - delta pi/2) + atan2(-delta ARM rho, |d2|)
    # (delta = sign d2): both vectorings see x >= 0 inputs rotated by a quarter turn, so the sum stays
    # within (-3 pi/2, 3 pi/2) -- inside the PE's circular-rotation range when -theta1 is used as an angle.
    delta = 1.0 if d2 >= 0 else -1.0
    rphi_out = ("z",) if sqrt == "normalised" else ("x", "z")
    if delta > 0:
        mpx = g.sw("neg_px", ("neg",), "-px", **{"in": wx.y})
        rphi = g.vec("r_phi", wy.y, mpx.out, 0.0, rphi_out, "r = |(px, py)|, phi - pi/2 = atan2(-px, py)",
                     "(A-1), (A-2)")
    else:
        mpy = g.sw("neg_py", ("neg",), "-py", **{"in": wy.y})
        rphi = g.vec("r_phi", mpy.out, wx.y, 0.0, rphi_out, "r = |(px, py)|, phi + pi/2 = atan2(px, -py)",
                     "(A-1), (A-2)")
    if sqrt == "normalised":
        # from the wrist centre, not from r: the vectoring's magnitude error would be amplified
        # by r / rho near the shoulder-offset cylinder
        # the squares of the wrist centre are bounded by its reach (below 1 length unit): a
        # format with one integer bit halves the rounding of rho^2 that rho's error divides by rho
        reach = g.graph.meta["wrist_reach"]
        t = g.lin("py2", wy.y, -d2 * d2, wy.y, "py^2 - d2^2", "(A-2)", bound=reach)
        w = g.lin("rho2", wx.y, t.y, wx.y, "rho^2 = px^2 + py^2 - d2^2", "(A-2)", bound=reach)
        rho = _normalised_sqrt(g, "rho", w.y, "rho = sqrt(r^2 - d2^2)", "(A-2)",
                               {"unreachable_shoulder": "r < d2"})
        rho2 = w.y
    else:
        rho = g.vec("rho", rphi.x, abs(d2), 0.0, ("x",), "rho = sqrt(r^2 - d2^2)", "(A-2)",
                    flags={"unreachable_shoulder": "r < d2"}, function="hyperbolic").x
        rho2 = None
    u = g.sw("u", ("neg_if", 1), "u = C1 px + S1 py = -ARM rho", **{"in": rho, "bit": I.arm})
    y1 = u.out if delta > 0 else g.sw("arm_rho", ("neg_if", 0), "ARM rho", **{"in": rho, "bit": I.arm}).out
    th1 = g.vec("theta1", abs(d2), y1, rphi.z, ("z",),
                "theta1 = (phi - pi/2) + atan2(-ARM rho, d2) = phi - atan2(d2, -ARM rho)", "(A-2)")
    return th1, u, rho2


def _arm_plane(g, I, wz, u, rho2, geom, sqrt):
    """``theta2``, ``theta3`` and ``theta23`` in the arm plane ``(u, pz)``, through the elbow
    square root ``W'`` (``sqrt``: see the module docstring; ``rho2`` the edge ``rho^2`` of the
    normalised graph, else None)."""
    a2, L, gamma = geom.a2, geom.L, geom.gamma
    sigma = 1.0 if a2 > 0 else -1.0           # K = K' / (2 a2): the sign of a2 enters the atan2's
    Lp = 2 * abs(a2) * L                      # max |K'|
    lal = g.vec("l_alpha", wz.y, u.out, -gamma, ("x", "z") if rho2 is None else ("z",),
                "l = sqrt(u^2 + pz^2); pi/2 - gamma - atan2(pz, u) = atan2(u, pz) - gamma",
                "(A-7): theta23 = atan2(Q,P) - atan2(pz,u)")
    if rho2 is None:
        kp = g.lin("K", lal.x, -(a2 * a2 + L * L), lal.x, "K' = l^2 - a2^2 - a3^2 - d4^2 = 2 a2 K", "(A-5)")
    else:
        # l^2 = rho^2 + pz^2 from the wrist centre, not from the vectoring's magnitude: near the
        # stretched arm the elbow root amplifies the error of K' by 1 / sin(elbow angle)
        pz2 = g.lin("pz2", wz.y, -(a2 * a2 + L * L), wz.y, "pz^2 - a2^2 - a3^2 - d4^2", "(A-5)",
                    bound=max(g.graph.meta["wrist_reach"], a2 * a2 + L * L))
        kp = g.lin("K", rho2, pz2.y, 1.0, "K' = rho^2 + pz^2 - a2^2 - a3^2 - d4^2 = 2 a2 K", "(A-5)")
    W, sk, s = _elbow_sqrt(g, kp, Lp, sigma, sqrt)
    # K'' = s (K' + 2 L^2)
    kk = g.lin("K2", kp.y, s * 2 * L * L, s, "s (K' + 2 L^2)", "(A-7) via P + iQ = e^{-i gamma}(a2 e^{i psi} + i L)")
    w1 = g.sw("W_arm", ("neg_if", 0), "ARM W", **{"in": W, "bit": I.arm})
    w2 = g.sw("W_ae", ("neg_if", 0), "ARM ELBOW W", **{"in": w1.out, "bit": I.elbow})
    if sqrt == "direct" and sigma < 0:
        sk = g.sw("neg_K", ("neg",), "sigma K'", **{"in": sk}).out
    th3 = g.vec("theta3", w2.out, sk, -gamma, ("z",), "theta3 = atan2(K, ARM ELBOW W) - gamma", "(A-6)")
    # theta23 = (pi/2 - gamma - atan2(pz, u)) + atan2(-sigma AE W', K' + 2L^2): the second angle is the
    # one turned by -pi/2, so it lies in (-pi/2, pi/2) and theta23 in (-3 pi/2, 3 pi/2).
    w_t23 = g.sw("W_t23", ("neg_if", 1), "-ARM ELBOW W", **{"in": w1.out, "bit": I.elbow}).out \
        if sigma > 0 else w2.out
    th23 = g.vec("theta23", kk.y, w_t23, lal.z, ("z",),
                 "theta23 = atan2(K' + 2L^2, sigma AE W') - gamma - atan2(pz, u)", "(A-7)")
    th2 = g.lin("theta2", th3.z, th23.z, -1.0, "theta2 = theta23 - theta3", "(A-8)")
    return th2, th3, th23


def _elbow_sqrt(g, kp, Lp, sigma, sqrt):
    """The elbow square root ``W' = sqrt(L'^2 - K'^2)`` scaled by ``s``: returns ``(W (an edge),
    s K' (a reference), s)``; records the domain in ``graph.meta``."""
    ratio = DOMAIN["hyperbolic_vectoring_ratio"]
    meta = g.graph.meta
    if sqrt == "normalised":
        s = 1.0
        mk = g.sw("neg_K", ("neg",), "-K'", **{"in": kp.y})
        w = g.lin("W2", kp.y, Lp * Lp, mk.out, "W'^2 = L'^2 - K'^2", "(A-6)")
        W = _normalised_sqrt(g, "W", w.y, "W' = sqrt(L'^2 - K'^2), L' = 2|a2| L", "(A-6)",
                              {"unreachable_elbow": "|K| > sqrt(a3^2 + d4^2)"})
        sk = kp.y if sigma > 0 else g.sw("sigma_K", ("neg",), "sigma K'", **{"in": kp.y}).out
        meta.update(elbow_domain_deg=90.0)
    elif sqrt == "direct":
        s = 1.0
        W = g.vec("W", Lp, kp.y, 0.0, ("x",), "W' = sqrt(L'^2 - K'^2), L' = 2|a2| L", "(A-6)",
                  flags={"unreachable_elbow": "|K| > sqrt(a3^2 + d4^2)"}, function="hyperbolic").x
        sk = kp.y
        meta.update(elbow_domain_deg=math.degrees(math.asin(ratio)))
    else:
        q = (1 + ratio) / (1 - ratio)                 # w in [c/q, c q] is inside the domain
        c = 1.05 * Lp * Lp / q                        # w_max = L'^2 with 5 % headroom
        s = 2 * math.sqrt(c)
        mk = g.sw("neg_K", ("neg",), "-K'", **{"in": kp.y})
        wpc = g.lin("w_plus_c", kp.y, Lp * Lp + c, mk.out, "L'^2 - K'^2 + c", "(A-6), centred sqrt")
        wmc = g.lin("w_minus_c", kp.y, Lp * Lp - c, mk.out, "L'^2 - K'^2 - c", "(A-6), centred sqrt")
        W = g.vec("W", wpc.y, wmc.y, 0.0, ("x",), "s W' = sqrt((w+c)^2 - (w-c)^2), s = 2 sqrt(c)", "(A-6)",
                  flags={"unreachable_elbow": "|K| > sqrt(a3^2 + d4^2)"}, function="hyperbolic").x
        skn = g.lin("sK", kp.y, 0.0, sigma * s, "sigma s K'", "(A-6), scaled")
        sk = skn.y
        meta.update(c=c, elbow_domain_deg=math.degrees(math.acos(math.sqrt(1.05) / q)))
    meta.update(s=s)
    return W, sk, s


def _normalised_sqrt(g, name, w, doc, eq, flags):
    """``sqrt(w)`` for every ``w >= 0`` the format holds (:mod:`robocordic.hdl.normalise`): ``w 4**k``
    in ``[1/16, 1/4)`` centred on ``1/16``, one hyperbolic vectoring (ratio <= 3/5, inside the PE's
    domain), the root shifted back.  Returns the root (an edge)."""
    hi = g.sw(f"{name}_nx", ("normalise", 1 / 16), "w 4^k + 1/16", **{"in": w, "ref": w})
    lo = g.sw(f"{name}_ny", ("normalise", -1 / 16), "w 4^k - 1/16", **{"in": w, "ref": w})
    root = g.vec(f"{name}_n", hi.out, lo.out, 0.0, ("x",), "sqrt(w 4^k) / 2", eq, function="hyperbolic")
    return g.sw(name, ("denormalise", 1), doc, flags=flags, **{"in": root.x, "ref": w}).out


def _wrist(g, I, th1, th23):
    """``theta4``, ``theta5``, ``theta6`` from ``a``, ``s``, ``n`` rotated by ``-theta1`` and
    ``theta23``, with ``M4 = -FLIP WRIST sign(Omega)`` applied by switches."""
    mth1 = g.sw("neg_theta1", ("neg",), "-theta1", **{"in": th1.z})
    fa = g.rot("f1a", I.ax, I.ay, mth1.out, ("x", "y"), "f11a = C1 ax + S1 ay, f13a = -S1 ax + C1 ay", "(A-4)")
    gh = g.rot("gh", fa.x, I.az, th23.z, ("x", "y"), "g = C23 f11a - S23 az, h = S23 f11a + C23 az = C5",
               "(A-9), (A-10)")
    fs = g.rot("f1s", I.sx, I.sy, mth1.out, ("x", "y"), "f11s = C1 sx + S1 sy, f13s = -S1 sx + C1 sy", "(A-3)")
    hs = g.rot("x3s", fs.x, I.sz, th23.z, ("x",), "C23 f11s - S23 sz = -C4 C5 S6 - S4 C6", "(A-11)")
    fn = g.rot("f1n", I.nx, I.ny, mth1.out, ("x", "y"), "f11n = C1 nx + S1 ny, f13n = -S1 nx + C1 ny", "(A-3)")
    hn = g.rot("z3n", fn.x, I.nz, th23.z, ("x", "y"),
               "C23 f11n - S23 nz = C4 C5 C6 - S4 S6; z3.n = S23 f11n + C23 nz = -S5 C6 = -Omega", "(A-11)")
    om = g.sw("omega", ("neg",), "Omega = s.(z3 x a) = -z3.n", **{"in": hn.y})
    v1 = g.sw("omega_w", ("neg_if", 0), "WRIST Omega", **{"in": om.out, "bit": I.wrist})
    v2 = g.sw("m4", ("neg_if", 1), "-FLIP WRIST Omega: its sign is M4", **{"in": v1.out, "bit": I.flip})

    def m4(name, value, doc):
        return g.sw(name, ("neg_if_negative",), doc, **{"in": value, "sign": v2.out}).out

    th4 = g.vec("theta4", m4("g_m", gh.x, "M4 g"), m4("f13a_m", fa.y, "M4 f13a"), 0.0, ("x", "z"),
                "theta4 = atan2(M4 f13a, M4 g); x = |sin theta5|", "(A-9)",
                flags={"singular_wrist": "theta5 = 0"})
    th5 = g.vec("theta5", gh.y, m4("s5_m", th4.x, "M4 |S5| = S5"), 0.0, ("z",),
                "theta5 = atan2(M4 rho_w, h)", "(A-10)")
    # theta6 from the first two rows of R_36 turned by -theta4 (the second row of
    # Rz(-theta4) R_36 is (S6, C6, 0)): valid for whatever theta4 the CCM returned, so at the
    # wrist singularity, where theta4 is rounding noise, (theta4, theta6) still reach the pose.
    mth4 = g.sw("neg_theta4", ("neg",), "-theta4", **{"in": th4.z})
    s6 = g.rot("s6", hn.x, fn.y, mth4.out, ("y",), "S6 = -S4 (C23 f11n - S23 nz) + C4 f13n",
               "(A-11), theta6 given theta4")
    c6 = g.rot("c6", hs.x, fs.y, mth4.out, ("y",), "C6 = -S4 (C23 f11s - S23 sz) + C4 f13s",
               "(A-11), theta6 given theta4")
    th6 = g.vec("theta6", c6.y, s6.y, 0.0, ("z",), "theta6 = atan2(S6, C6)", "(A-11)")
    return th4, th5, th6


def pose_inputs(T, config):
    """Input dict for the graph: poses ``(N, 4, 4)`` and configurations ``(N, 4)`` of +-1 (or one 4-tuple)."""
    T = kin.check_poses(T)
    N = T.shape[0]
    cfg = np.broadcast_to(np.asarray(config, dtype=np.float64), (N, 4))
    if not np.isin(cfg, (-1, 1)).all():
        raise ValueError("configuration indicators must be +1 or -1")
    out = {}
    for j, v in enumerate("nsap"):
        for i, c in enumerate("xyz"):
            out[f"{v}{c}"] = T[:, i, j]
    for k, name in enumerate(CONFIG_BITS):
        out[name] = (cfg[:, k] > 0).astype(np.float64)
    return out


def graph_ikine(graph, T, config=None, full=False):
    """Joint angles by evaluating ``graph`` (float64 CORDIC contract), shaped like :func:`kin.ikine_puma`.

    Returns ``q`` ((N, 6) or (N, 8, 6), wrapped to (-pi, pi], NaN where a square root is negative), or
    with ``full=True`` ``(q, flags)`` where flags maps ``unreachable``, ``singular``, ``domain`` to bool
    arrays of the leading shape.
    """
    T = kin.check_poses(T)
    N = T.shape[0]
    configs = kin.CONFIGS if config is None else (tuple(config),)
    Tr = np.repeat(T, len(configs), axis=0)
    cfg = np.tile(np.array(configs, dtype=np.float64), (N, 1))
    ev = evaluate(graph, pose_inputs(Tr, cfg))
    q = kin.wrap_angle(np.stack([ev.outputs[p] for p in OUTPUT_PORTS], axis=-1))
    unreachable = np.zeros(len(Tr), bool)
    singular = np.zeros(len(Tr), bool)
    for name, v in ev.flags.items():
        if name.startswith("unreachable"):
            unreachable |= v
        elif name.startswith("singular"):
            singular |= v
    q[unreachable] = np.nan
    shape = (N, len(configs)) if config is None else (N,)
    q = q.reshape(shape + (6,))
    if not full:
        return q
    flags = {"unreachable": unreachable.reshape(shape), "singular": singular.reshape(shape),
             "domain": ev.flags["domain"].reshape(shape)}
    return q, flags


def workspace_ranges(robot, graph=None, n=2000, seed=0, boundaries=True):
    """Value range of every edge and the domain use of every CCM over the workspace.

    Joint vectors are drawn uniformly within the joint limits (``[-pi, pi]`` where none), their poses
    by forward kinematics, and with ``boundaries`` as many again on and next to the IK's
    boundaries (:func:`robocordic.gen.ik_workspace.boundary_poses`); the graph is evaluated for all 8
    configurations of each pose (reachable poses, any configuration).

    Returns
    -------
    dict
        ``ranges``: ``{(node, port): (min, max)}`` of every producer port; ``operands``:
        ``{(node, "in:port"): (min, max)}``; ``domain_violations``: ``{ccm: fraction of samples}``;
        ``domain_use``: ``{ccm: (quantity, max used, limit)}`` (:func:`robocordic.gen.graph.domain_use`:
        for circular vectoring, which has no limit, the shortest input vector); ``samples``:
        number of evaluations.
    """
    robot = load_robot(robot)
    graph = graph or puma_ik_graph(robot)
    rng = np.random.default_rng(seed)
    T = kin.fkine(robot, uniform_joints(robot, n, rng))
    if boundaries:
        T = np.concatenate([T, boundary_poses(robot, n, rng)])
    configs = np.tile(np.array(kin.CONFIGS, dtype=float), (len(T), 1))
    ev = evaluate(graph, pose_inputs(np.repeat(T, 8, axis=0), configs))
    ranges, operands = {}, {}
    for key, v in ev.values.items():
        finite = v[np.isfinite(v)]
        rng_ = (float(finite.min()), float(finite.max())) if finite.size else (math.nan, math.nan)
        (operands if key[1].startswith("in:") else ranges)[key] = rng_
    use = {}
    for node in graph.ccms:
        x, y, z = (ev.values[(node.name, "in:" + p)] for p in ("x", "y", "z"))
        quantity, value, limit = domain_use(*node.op, x, y, z)
        value = value[np.isfinite(value)]
        use[node.name] = (quantity, float(value.min() if limit is None else value.max()), limit)
    return {"ranges": ranges, "operands": operands, "samples": int(len(configs)),
            "domain_violations": {k: float(np.mean(v)) for k, v in ev.domain.items()},
            "domain_use": use}
