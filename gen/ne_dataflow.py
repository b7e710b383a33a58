"""Inverse dynamics as a modulo-scheduled dataflow pipeline: the link-coordinate Newton-Euler.

:func:`dataflow_plan` traces Luh, Walker & Paul's recursive Newton-Euler in link coordinates
(:func:`robocordic.sim.golden.rne_link.rne_link_scalars`, the formulation with the fewest
multiplications: 298 for the PUMA 560, see ``robocordic opcount``) for a robot into a scalar
graph (:mod:`robocordic.gen.dataflow_graph`), chooses fixed-point formats from the ranges on
sampled states, and schedules it onto ``multipliers`` multipliers and enough adders
(:mod:`robocordic.gen.modulo_schedule`): one torque set enters every
``ceil(multiplications / multipliers)`` cycles, and its torques leave a fixed number of cycles later.

Inputs per joint: ``cos theta``, ``sin theta`` of the DH angle ``theta0 + q`` (revolute; computed by
the CORDIC front end or the host), ``q`` (prismatic: the graph adds ``d0``), ``qd``, ``qdd``.
"""

import math

import numpy as np

from robocordic.gen.dataflow_binding import bind_operands
from robocordic.gen.dataflow_graph import Angle, Graph, choose_formats, const_code, link_stages, reassociate
from robocordic.gen.modulo_schedule import best_schedule, resource_ii
from robocordic.gen.testrobots import random_states
from robocordic.hdl.dataflow_dynamics import front_end_config, state_fracs
from robocordic.hdl.dataflow_plan import ADDEND_READ, FUSED, LATENCY, UNIT_CLASS, DataflowOp, DataflowPlan
from robocordic.hdl.errors import RobocordicError
from robocordic.hdl.fixed import FixedFormat
from robocordic.sim.bitexact import dataflow as model
from robocordic.sim.golden.rne_link import rne_link_scalars

__all__ = ["DEFAULT_CLUSTER", "DEFAULT_MULTIPLIERS", "DEFAULT_WIDTH", "trace_link_ne", "torque_graph", "dataflow_plan", "dataflow_inputs",
           "dataflow_outputs", "dataflow_states", "dataflow_torques", "encodable", "fuse_products", "input_joints", "input_values",
           "link_partition", "synth_tag"]

DEFAULT_MULTIPLIERS = 16
DEFAULT_WIDTH = 32
#: Unit pairs per cluster when there are more multipliers than that (fewer: one cluster).
DEFAULT_CLUSTER = 6
#: The most cycles a product may be delayed by making it a multiply-add (:func:`fuse_products`).
FUSE_SLACK = None


def synth_tag(plan, trig):
    """The synth command's design name of ``plan`` with the ``trig`` front end (``"cordic"`` or
    ``"host"``): the robot is in it, since the same options on another robot are another design."""
    dots = lambda t: ".".join(map(str, t))
    c = plan.cluster
    if isinstance(c, dict):
        c = f"{dots(c['mul'])}-a{dots(c['add'])}"
    elif isinstance(c, tuple):
        c = dots(c)
    fused = "-fma" if plan.n_fused else ""
    return f"dynamics-dataflow-{plan.meta['robot']}-m{plan.multipliers}-w{plan.width}-c{c}{fused}-{trig}"


def input_joints(robot):
    """``{input word: its joint (1..n)}``, the words of a torque set per joint in order."""
    joints = {}
    for i, lk in enumerate(robot.links):
        j = i + 1
        for name in ([f"cos{j}", f"sin{j}"] if lk.joint == "revolute" else [f"q{j}"]) + [f"qd{j}", f"qdd{j}"]:
            joints[name] = j
    return joints


def input_names(robot):
    """The input words of a torque set, per joint in order."""
    return list(input_joints(robot))


def trace_link_ne(robot):
    """``(graph, torque refs)``: the link NE of ``robot`` on traced scalars (no external load)."""
    g = Graph()
    q, qd, qdd = [], [], []
    for i, lk in enumerate(robot.links):
        j = i + 1
        if lk.joint == "revolute":
            q.append(Angle(g.input(f"cos{j}"), g.input(f"sin{j}")))
        else:
            q.append(g.input(f"q{j}"))
        qd.append(g.input(f"qd{j}"))
        qdd.append(g.input(f"qdd{j}"))
    return g, rne_link_scalars(robot, q, qd, qdd)


def torque_graph(robot):
    """``(graph, torque node indices)`` of :func:`trace_link_ne`, as traced (before re-association);
    a torque traced as ``-node`` is one subtraction ``0 - node`` (elsewhere the sign is absorbed)."""
    g, tau = trace_link_ne(robot)
    for i, t in enumerate(tau):
        if t.is_const:
            raise RobocordicError(f"the torque of joint {i + 1} is the constant {t.value:g}: nothing to compute")
    return g, [t.node if t.sign > 0 else g.node("sub", g.node("const", 0.0), t.node) for t in tau]


def input_values(robot, q, qd, qdd):
    """Real input words ``{name: (N,) array}`` of joint states ``(N, n)`` each."""
    q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=np.float64)) for a in (q, qd, qdd))
    vals = {}
    for i, lk in enumerate(robot.links):
        j = i + 1
        if lk.joint == "revolute":
            vals[f"cos{j}"], vals[f"sin{j}"] = np.cos(q[:, i] + lk.theta), np.sin(q[:, i] + lk.theta)
        else:
            vals[f"q{j}"] = q[:, i]
        vals[f"qd{j}"], vals[f"qdd{j}"] = qd[:, i], qdd[:, i]
    return vals


def _operand(graph, fmts, node, width, frac_for_const, names):
    kind, a, _ = graph.nodes[node]
    if kind == "input":
        return ("input", names.index(a)), fmts.frac[node]
    if kind == "const":
        if frac_for_const is None:
            code, f = const_code(a, width)
            return ("const", code), f
        code = int(round(a * 2.0 ** frac_for_const))
        if not -(1 << (width - 1)) <= code < (1 << (width - 1)):
            raise RobocordicError(f"constant {a:g} does not fit {width}-bit words with {frac_for_const} "
                                  f"fraction bits; use a wider word")
        return ("const", code), frac_for_const
    return ("op", node), fmts.frac[node]


def _split(units, group, most):
    """``(units, group)`` with each cluster of more than ``most`` multipliers split into the
    fewest of at most ``most`` (its multipliers and adders shared out evenly): ``group[L]`` is
    then the tuple of the clusters link ``L``'s operations may take."""
    mul, add, parts = [], [], {}
    for c, (m, a) in enumerate(zip(units["mul"], units["add"])):
        k = math.ceil(m / most)
        parts[c] = tuple(range(len(mul), len(mul) + k))
        mul += [m // k + (i < m % k) for i in range(k)]
        add += [a // k + (i < a % k) for i in range(k)]
    return {"mul": tuple(mul), "add": tuple(add)}, {L: parts[c] for L, c in group.items()}


def link_partition(counts, multipliers, ii, paired=True, most=None):
    """``(ii, units, group)`` for link clusters: ``counts[L]`` = ``(multiplier operations,
    additions)`` of link ``L``; consecutive links are merged while one cannot keep a multiplier busy
    (fewer multiplier operations than ``ii``), each cluster gets the units its operations need at
    ``ii``, and ``ii`` is the smallest (from the given one up) at which its multipliers add up to at
    most ``multipliers``.  ``units``: with ``paired`` the unit pairs of each cluster (a tuple, as
    many adders as multipliers), else ``{"mul": tuple, "add": tuple}`` (at least one multiplier,
    and the adders its additions need, per cluster); ``group[L]``: link ``L``'s cluster.
    ``most`` (unpaired only): clusters of more multipliers are split (:func:`_split`), and
    ``group[L]`` is a tuple of clusters."""
    if most is not None and (paired or not isinstance(most, int) or most < 1):
        raise ValueError(f"link_partition most must be None or, unpaired, an integer >= 1, not {most!r}")
    links = sorted(counts)
    while True:
        groups = [[L] for L in links]
        total = lambda grp, i: sum(counts[L][i] for L in grp)
        while len(groups) > 1 and min(total(grp, 0) for grp in groups) < ii:
            c = min(range(len(groups)), key=lambda c: total(groups[c], 0))
            nb = [d for d in (c - 1, c + 1) if 0 <= d < len(groups)]
            d = min(nb, key=lambda d: total(groups[d], 0))
            lo, hi = min(c, d), max(c, d)
            groups[lo:hi + 1] = [groups[lo] + groups[hi]]
        mul = tuple(max(1, math.ceil(total(grp, 0) / ii)) for grp in groups)
        add = tuple(math.ceil(total(grp, 1) / ii) for grp in groups)
        if paired:
            mul = tuple(map(max, mul, add))
        if sum(mul) <= multipliers:
            group = {L: c for c, grp in enumerate(groups) for L in grp}
            if paired:
                return ii, mul, group
            units = {"mul": mul, "add": add}
            return (ii, *_split(units, group, most)) if most else (ii, units, group)
        ii += 1


def fuse_products(ops, outputs, width, slack=None):
    """``ops`` (``(node, kind, a, b, shift, c)``, operands node-indexed) with each addition that
    adds a product used nowhere else made one multiply-add (:data:`~robocordic.hdl.dataflow_plan.
    FUSED`): ``x + a * b`` -> ``muladd(a, b, x)``, ``a * b - x`` -> ``mulsub(a, b, x)``, and
    ``x - a * k`` with a constant ``k`` -> ``muladd(a, -k, x)`` (the product's rounding is then
    of ``-a k``: at most half an LSB away).  The product's format is the sum's (additions have
    one format), so its shift stays.

    A multiply-add issues no earlier than :data:`~robocordic.hdl.dataflow_plan.ADDEND_READ` cycles
    before its addend is ready, so its product may start later than it could alone, in the
    multipliers' busiest part of the schedule: of two products the one delayed least is taken,
    and none delayed more than ``slack`` cycles (on the unconstrained schedule; ``None``: any)."""
    by_node = {o[0]: o for o in ops}
    uses = {}
    for o in ops:
        for s in (o[2], o[3], o[5]):
            if s is not None and s[0] == "op":
                uses[s[1]] = uses.get(s[1], 0) + 1
    for s in outputs:
        uses[s] = uses.get(s, 0) + 1
    ready = {}
    at = lambda s: ready.get(s[1], 0) if s[0] == "op" else 0
    for node, kind, a, b, _, c in ops:
        ready[node] = LATENCY[kind] + max([at(s) for s in (a, b, c) if s is not None] + [0])
    single = lambda s: s[0] == "op" and by_node[s[1]][1] == "mul" and uses[s[1]] == 1
    delay = lambda prod, addend: max(0, at(addend) - ADDEND_READ - max(at(s) for s in by_node[prod[1]][2:4]))
    gone, out = set(), {}
    for node, kind, a, b, shift, c in ops:
        cand = []
        if kind == "add":
            cand = [(a, b, "muladd", False), (b, a, "muladd", False)]
        elif kind == "sub":
            cand = [(a, b, "mulsub", False), (b, a, "muladd", True)]
        cand = [x for x in cand if single(x[0]) and (not x[3] or any(
            s[0] == "const" and s[1] != -(1 << (width - 1)) for s in by_node[x[0][1]][2:4]))]
        cand = sorted((delay(x[0], x[1]), i, x) for i, x in enumerate(cand))
        if not cand or slack is not None and cand[0][0] > slack:
            out[node] = (node, kind, a, b, shift, c)
            continue
        prod, addend, fkind, negate = cand[0][2]
        _, _, ma, mb, mshift, _ = by_node[prod[1]]
        if negate:                      # the constant operand negated
            ma, mb = (ma, ("const", -mb[1])) if mb[0] == "const" else (mb, ("const", -ma[1]))
        gone.add(prod[1])
        out[node] = (node, fkind, ma, mb, mshift, addend)
    return [out[o[0]] for o in ops if o[0] not in gone]


def _plan_ops(graph, used, fmts, width, names):
    """The graph's used operations as ``(node, kind, a, b, shift, c = None)`` with node-indexed op
    operands."""
    ops = []
    for k in used:
        kind, a, b = graph.nodes[k]
        if kind in ("input", "const"):
            continue
        if kind == "mul":
            (sa, fa), (sb, fb) = (_operand(graph, fmts, x, width, None, names) for x in (a, b))
            shift = fa + fb - fmts.frac[k]
            if shift < 0:
                raise RobocordicError(f"a product would need a left shift ({shift}); use a wider word")
        else:
            (sa, fa), (sb, fb) = (_operand(graph, fmts, x, width, fmts.frac[k], names) for x in (a, b))
            shift = 0
        ops.append((k, kind, sa, sb, shift, None))
    return ops


def dataflow_plan(robot, multipliers=DEFAULT_MULTIPLIERS, adders=None, width=DEFAULT_WIDTH, ii=None,
                  headroom=4.0, samples=512, seed=12345, rate_scale=1.0, cluster=None, bind=True, fuse=False,
                  max_cluster=None):
    """The link NE of ``robot`` as a :class:`robocordic.hdl.dataflow_plan.DataflowPlan`.

    Parameters
    ----------
    multipliers : int
        Multiplier units (each ``width x width``: four 18 x 18 DSPs above 18 bits).  The initiation
        interval is ``ceil(multiplications / multipliers)`` unless ``ii`` is larger.
    adders : int or None
        Adder units; default as many as multipliers (at least the fewest that keep the interval):
        an adder is cheap beside its operand multiplexers, whose total size the number of operand
        reads fixes, and spare adder slots let the scheduler keep the latency near the critical path.
    width : int
        Word width (8..32 bits); formats per quantity from the ranges of ``samples`` random states
        (angles over the full circle, rates and accelerations of standard deviation
        ``rate_scale``) with ``headroom``.
    cluster : int, "links" or None
        Unit pairs (a multiplier and an adder) per cluster, 0 for one cluster (default
        :data:`DEFAULT_CLUSTER` above that many multipliers, else one): with clusters, a
        unit's operand multiplexers read only its cluster's registers, and an operand from
        another cluster or an input word arrives through an import register, one cycle later
        (:data:`robocordic.hdl.dataflow_plan.REMOTE_DELAY`); the scheduler keeps an operation
        beside its operands where it can.  ``"links"``: a cluster per link of the chain
        (:func:`robocordic.gen.dataflow_graph.link_stages`; :func:`link_partition` merges links
        too small to keep a multiplier busy), sized to its operations; values cross only
        between neighbouring links (the recursions' carried vectors), and ``multipliers`` is
        the most the clusters may have in all (the interval grows until they fit).
    fuse : bool
        Make each addition of a product used nowhere else one multiply-add in the multiplier
        (:func:`fuse_products`): the product never enters an operand multiplexer, and with
        ``cluster="links"`` each cluster gets only the adders its remaining additions need.
    max_cluster : int or None
        With ``cluster="links"`` and ``fuse``: a link cluster of more multipliers is split into the
        fewest of at most ``max_cluster``, its operations free to take either (the largest
        cluster's crossbar is the most crowded region on the FPGA); None: no split.
    bind : bool
        Rebind the scheduled operations to units and ports for fewer operand multiplexer inputs
        (:func:`robocordic.gen.dataflow_binding.bind_operands`; default), or keep the
        scheduler's binding.
    """
    if not isinstance(multipliers, int) or multipliers < 1:
        raise RobocordicError(f"multipliers must be an integer >= 1, not {multipliers!r}")
    if not isinstance(width, int) or not 8 <= width <= 32:
        raise RobocordicError(f"width must be an integer in 8..32, not {width!r}")
    if cluster is None:
        cluster = DEFAULT_CLUSTER if multipliers > DEFAULT_CLUSTER else 0
    if cluster != "links" and (not isinstance(cluster, int) or not 0 <= cluster <= multipliers):
        raise RobocordicError(f"cluster must be an integer in 0..{multipliers} (unit pairs per cluster; "
                              f"0: one cluster) or 'links', not {cluster!r}")
    if max_cluster is not None and (cluster != "links" or not fuse or not isinstance(max_cluster, int)
                                    or max_cluster < 1):
        raise RobocordicError(f"max_cluster={max_cluster!r}: an integer >= 1, with cluster='links' and fuse=True")
    if cluster == "links" and adders is not None:
        raise RobocordicError(f"adders={adders!r} with cluster='links': each link's cluster gets the unit "
                              f"pairs its operations need; leave adders at None")
    g, tau = reassociate(*torque_graph(robot), LATENCY)
    for nm in input_names(robot):
        g.node("input", nm)           # every input a node (one a torque does not depend on too)
    # every input gets a format, also one a torque does not depend on (it is still a port)
    used = sorted(set(g.used(tau)) | {k for k, nd in enumerate(g.nodes) if nd[0] == "input"})
    q, qd, qdd = random_states(robot, samples, seed=seed, scale=rate_scale)
    fmts = choose_formats(g, used, g.evaluate(input_values(robot, q, qd, qdd)), width, headroom)
    names = input_names(robot)
    ops = _plan_ops(g, used, fmts, width, names)
    if fuse:
        ops = fuse_products(ops, tau, width, FUSE_SLACK if fuse is True else fuse)
    n_mul = sum(1 for o in ops if UNIT_CLASS[o[1]] == "mul")
    ii_floor = math.ceil(n_mul / multipliers) if ii is None else ii
    if adders is None:
        adders = max(multipliers, math.ceil((len(ops) - n_mul) / ii_floor))
    index = {k: i for i, (k, *_) in enumerate(ops)}
    ren = lambda s: ("op", index[s[1]]) if s[0] == "op" else s
    kinds = [o[1] for o in ops]
    reads = [[(s, 0) for s in (o[2], o[3])] + ([(o[5], ADDEND_READ)] if o[1] in FUSED else []) for o in ops]
    operands = [[index[s[1]] for s, _ in r if s[0] == "op"] for r in reads]
    offsets = [[off for s, off in r if s[0] == "op"] for r in reads]
    affinity = None
    if cluster == "links":
        stage = link_stages(g, used, tau, input_joints(robot).__getitem__)
        counts = {L: [0, 0] for L in range(1, robot.n + 1)}
        for o in ops:
            counts[stage[o[0]]][UNIT_CLASS[o[1]] != "mul"] += 1
        ii_floor, cluster, group = link_partition(counts, multipliers, ii_floor, paired=not fuse, most=max_cluster)
        if fuse:
            multipliers, adders = sum(cluster["mul"]), sum(cluster["add"])
        else:
            multipliers = adders = sum(cluster)
        affinity = [c if isinstance(c := group[stage[o[0]]], tuple) else (c,) for o in ops]
    units = {"mul": multipliers, "add": adders}
    reads_input = [any(s[0] == "input" for s in (o[2], o[3])) for o in ops]
    times, bound, ii = best_schedule(kinds, operands, units, ii=max(ii_floor, resource_ii(kinds, units)),
                                     cluster=cluster, reads_input=reads_input, affinity=affinity, offsets=offsets)
    plan_ops = tuple(DataflowOp(kind, ren(a), ren(b), shift, bound[i], times[i], None if c is None else ren(c))
                     for i, (_, kind, a, b, shift, c) in enumerate(ops))
    in_nodes = {g.nodes[k][1]: k for k in used if g.nodes[k][0] == "input"}
    in_fracs = tuple(fmts.frac[in_nodes[nm]] for nm in names)
    plan = DataflowPlan(
        name=f"link_ne_{robot.name}", width=width, ii=ii, ops=plan_ops, units=units,
        input_names=tuple(names), input_fracs=in_fracs,
        outputs=tuple(("op", index[t]) for t in tau),
        output_names=tuple(f"tau{i + 1}" for i in range(robot.n)),
        output_fracs=tuple(fmts.frac[t] for t in tau), cluster=cluster,
        meta={"robot": robot.name, "formulation": "link NE (Luh-Walker-Paul)", "headroom": headroom,
              "frac_min": min(fmts.frac.values()), "frac_max": max(fmts.frac.values())})
    return bind_operands(plan) if bind else plan


def dataflow_inputs(plan, robot, q, qd, qdd):
    """Joint states -> input codes ``(N, n_inputs)`` (cos/sin computed here in float64)."""
    vals = input_values(robot, q, qd, qdd)
    return np.stack([FixedFormat(plan.width, f).to_int(vals[nm], name="joint state")
                     for nm, f in zip(plan.input_names, plan.input_fracs)], axis=-1).astype(np.int64)


def dataflow_outputs(plan, codes):
    """Output codes ``(N, n)`` -> torques (N m or N)."""
    codes = np.atleast_2d(np.asarray(codes, dtype=np.int64))
    return np.stack([codes[:, i] * 2.0 ** -f for i, f in enumerate(plan.output_fracs)], axis=-1)


def _state_words(plan, robot, q, qd, qdd):
    """``(name, kind, joint, real values (N,), format)`` of every state word of
    :class:`robocordic.hdl.dataflow_dynamics.DataflowDynamics` (formats :func:`state_fracs`)."""
    arrs = dict(zip(("q", "qd", "qdd"), (np.atleast_2d(np.asarray(a, dtype=np.float64)) for a in (q, qd, qdd))))
    fracs = state_fracs(plan, robot)
    for j in range(robot.n):
        for kind in ("q", "qd", "qdd"):
            name = f"{kind}{j + 1}"
            yield name, kind, j, arrs[kind][:, j], FixedFormat(plan.width, fracs[name])


def dataflow_states(plan, robot, q, qd, qdd):
    """Joint states ``(N, n)`` each -> state codes ``{name: (N,) int}`` of
    :class:`robocordic.hdl.dataflow_dynamics.DataflowDynamics` (formats :func:`state_fracs`)."""
    return {name: fmt.to_int(vals, name="joint state")
            for name, _, _, vals, fmt in _state_words(plan, robot, q, qd, qdd)}


def encodable(plan, robot, q, qd, qdd, trig="cordic"):
    """``(N,)`` bool: the states whose words the ports hold (:func:`dataflow_states` or, with
    ``trig="host"``, :func:`dataflow_inputs` would encode them without an error)."""
    ok = None
    for _, kind, j, vals, fmt in _state_words(plan, robot, q, qd, qdd):
        if trig == "host" and kind == "q" and robot.links[j].joint == "revolute":
            fit = np.isfinite(vals)                     # only its cos/sin enter
        else:
            fit = fmt.holds(vals)
        ok = fit if ok is None else ok & fit
    return ok


def dataflow_torques(plan, robot, q, qd, qdd, rtl=False, trig="cordic", simulator="amaranth"):
    """``(tau (N, n), overflow (N,))`` of joint states.

    ``trig``: ``"cordic"`` (default) the CORDIC front end's integers
    (:func:`robocordic.sim.bitexact.dataflow.front_end`; with ``rtl`` the whole
    :class:`robocordic.hdl.dataflow_dynamics.DataflowDynamics` in simulation), ``"host"`` cos/sin
    in float64 here (with ``rtl`` the :class:`robocordic.hdl.dataflow.DataflowCore` alone).
    ``simulator``: the RTL simulator (``"amaranth"`` or ``"verilator"``, see
    :func:`robocordic.sim.testbench.simulate_stream`).
    """
    if trig not in ("cordic", "host"):
        raise RobocordicError(f"trig must be 'cordic' or 'host', not {trig!r}")
    if trig == "host":
        codes = dataflow_inputs(plan, robot, q, qd, qdd)
        if rtl:
            from robocordic.sim.dataflow_run import run_core
            out, ovf = run_core(plan, codes, simulator=simulator)[:2]
        else:
            out, ovf = model.run(plan, codes)
        return dataflow_outputs(plan, out), ovf
    states = dataflow_states(plan, robot, q, qd, qdd)
    if rtl:
        from robocordic.sim.dataflow_run import run_dynamics
        out, ovf = run_dynamics(plan, robot, states, simulator=simulator)[:2]
    else:
        codes, invalid = model.front_end(plan, robot, front_end_config(plan), states)
        out, ovf = model.run(plan, codes)
        ovf = ovf | invalid
    return dataflow_outputs(plan, out), ovf
