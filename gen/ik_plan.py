"""The IK pipeline's plan, built from a robot: :func:`build_ik_plan`.

One call takes a PUMA-geometry robot to the :class:`robocordic.hdl.pipeline_plan.PipelinePlan` that the
hardware (:class:`robocordic.hdl.pipeline.IKPipeline`) and the bit-exact model
(:func:`robocordic.sim.bitexact.pipeline.pipeline_model`) share, in stages: the task graph
(:func:`robocordic.gen.puma_ik.puma_ik_graph`) as plan nodes (:func:`graph_plan_nodes`), the fixed-point
formats from value ranges over the workspace (:mod:`robocordic.gen.ik_formats`), each CCM's PE
configuration (the hyperbolic domain extension, the iteration budget :func:`_ik_pe_budget`), the
ILP schedule in clock cycles (:func:`robocordic.gen.schedule.assign_buffers`), the PE pairs of a shared
pipeline (:func:`share_pes`), and :func:`robocordic.hdl.pipeline_plan.make_plan`.
"""

from dataclasses import replace

import numpy as np

from robocordic.gen.ik_formats import (MIN_XY_INT_BITS, choose_formats, input_format, length_log2,
                                       node_int_bits, port_ranges, pose_inputs_float, reach_bound)
from robocordic.gen.ik_workspace import sample_workspace
from robocordic.gen.puma_ik import POSE_PORTS, puma_ik_graph
from robocordic.gen.robot import load_robot
from robocordic.gen.schedule import assign_buffers
from robocordic.hdl.cordic_config import MAX_WIDTH, CordicConfig
from robocordic.hdl.cordic_schedule import auto_guard, auto_iterations
from robocordic.hdl.ecp5 import MULT18_BITS
from robocordic.hdl.errors import RobocordicError
from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.pipeline_plan import (CONFIG_BITS, Operand, PlanNode, check_share, make_plan,
                                          node_latency, pe_config)
from robocordic.sim.golden.kinematics import puma_geometry

__all__ = ["build_ik_plan", "check_period", "digit_rotations", "digit_pe_period", "share_pes", "scaled_robot", "graph_plan_nodes", "DEFAULT_MEMORY_THRESHOLD",
           "IK_ANGLE_LSB", "DEFAULT_INTERNAL_BITS", "MAX_INTERNAL_BITS", "internal_bits_limit"]

#: Delay lines of at least this many stages are built from block RAM (LUT RAM on ECP5 for the
#: short ones): a 24-bit register stage costs 24 flip-flops, a RAM word almost nothing.
DEFAULT_MEMORY_THRESHOLD = 8

#: Extra low bits of every word inside the pipeline beyond the port width: near the shoulder
#: cylinder, the elbow's full stretch and the wrist singularity a joint angle depends on a small
#: difference (``r^2 - d2^2``, ``rho^2 + pz^2 - L^2``, the wrist's two small coordinates), so the
#: rounding of its terms, a few LSB of a port-width word, dominates the joint error there.  Three
#: more bits bring it near the rounding of the input pose itself, for about 2 % more PE
#: datapath (the PEs' own guard bits and micro-rotations follow the port width) and an eighth
#: more delay-line bits.
DEFAULT_INTERNAL_BITS = 3
#: At most this many (PE words up to :class:`~robocordic.hdl.cordic_config.CordicConfig`'s 40 bits).
MAX_INTERNAL_BITS = 8

#: Residual-angle budget (output LSB of each CCM) of the IK's automatic iteration counts.
IK_ANGLE_LSB = 1.0


def build_ik_plan(robot="puma560", *, arch="unrolled", base_config=None,
                  memory_threshold=DEFAULT_MEMORY_THRESHOLD, samples=4000, seed=1, margin=1.25,
                  singular_log2=10, hyperbolic_extension=None, angle_lsb=IK_ANGLE_LSB, share=1,
                  internal_bits=DEFAULT_INTERNAL_BITS, period=None):
    """The one call that builds the IK pipeline's plan from a robot (cached).

    The robot is scaled to its length unit (:func:`robocordic.gen.ik_formats.length_log2`: the reach
    in [0.5, 1) units; the PUMA 560 stays in metres), then: its task graph
    (:func:`robocordic.gen.puma_ik.puma_ik_graph`), fixed-point formats from value
    ranges over its workspace (:mod:`robocordic.gen.ik_formats`, :func:`robocordic.gen.ik_workspace.sample_workspace`),
    each CCM's PE configuration, the ILP schedule (:func:`robocordic.gen.schedule.assign_buffers`) and, with
    ``share=2``, the PE pairs (:func:`share_pes`), resolved by :func:`robocordic.hdl.pipeline_plan.make_plan`.
    The same arguments return the same plan object.

    Parameters
    ----------
    robot : str or gen.robot.Robot
        Preset name or TOML path of a PUMA-geometry robot.
    arch : str
        ``serial``, ``unrolled`` or ``digit`` (digit PEs, :mod:`robocordic.hdl.cordic_digit`, at
        the rate ``period`` asks for).
    base_config : hdl.cordic_config.CordicConfig, optional
        PE options of every CCM (iterations, guard, compensation, rounding, ...); function,
        mode, frac and architecture are set per node.  Its ``width`` is the port width ``W`` of the
        pose fields and joint angles.  Default: 24-bit, automatic iterations.
    memory_threshold : int or None
        Delay lines of at least this many stages use block RAM.
    samples, seed, margin
        Workspace samples for the value ranges, their seed, the range margin.
    singular_log2 : int
        Singularity threshold ``2**-singular_log2`` of a vectoring CCM's input.
    hyperbolic_extension : int, optional
        ``CordicConfig.hyperbolic_extension`` of the hyperbolic CCMs (the square roots).  The
        graph's roots are normalised (:mod:`robocordic.hdl.normalise`: ratio at most 3/5), inside
        the standard PE's domain, so ``None`` (default) keeps ``base_config``'s value (0); 1 adds a
        stage and two adders per root for no gain.
    angle_lsb : float
        Where ``base_config`` leaves ``guard`` / ``iterations`` automatic (``None``): each CCM
        gets the fewest guard bits whose rounding contribution, then the fewest micro-rotations
        whose residual-angle term, is at most this many LSB of its own output format at the port
        width, i.e. ``angle_lsb * 2**internal_bits`` LSB of its word
        (:func:`robocordic.hdl.cordic_schedule.auto_iterations`).  The pipeline's joint error is set by the
        wrist singularity and the format changes between CCMs, not by the last LSB of a CCM, so
        the IK uses a looser budget (:data:`IK_ANGLE_LSB`) than a stand-alone PE (1/4 LSB
        rounding, 1/8 LSB angle).
    share : int
        CCMs per PE: 1 (one PE per CCM, the paper's structure) or 2 (serial or digit pipelines of
        two-thread PEs only: two CCMs of the same configuration on the two threads of one PE, the period
        doubled -- :func:`share_pes` pairs them, the schedule gives each pair starts of opposite
        parity).
    internal_bits : int
        ``g``, 0..:data:`MAX_INTERNAL_BITS`: every CCM operand and result, switch value and PE is
        ``W + g`` bits wide, ``g`` more fraction bits than a port-width word of the same range
        (:data:`DEFAULT_INTERNAL_BITS`); the input pose enters in ``W``-bit fields and the joint
        angles leave rounded to ``W`` bits.
    period : int
        ``arch="digit"`` only (and required there): the cycles per pose asked for, 1..n.  Each CCM
        gets the fewest micro-rotations per clock ``k = ceil(n_loop / period)`` whose PE period
        ``ceil(n_loop / k)`` is at most ``period`` (:func:`digit_rotations`); the plan's period is
        the longest of them (``period`` or a little less), its latency the unrolled PEs'.

    Returns
    -------
    hdl.pipeline_plan.PipelinePlan
        What :class:`robocordic.hdl.pipeline.IKPipeline` builds and
        :func:`robocordic.sim.bitexact.pipeline.pipeline_model` evaluates: nodes with their PE configurations
        and formats, start times, buffers, period and latency in clock cycles.
    """
    check_share(share, arch, base_config)
    check_period(arch, period)
    width = (base_config or CordicConfig()).width
    if not isinstance(internal_bits, int) or not 0 <= internal_bits <= internal_bits_limit(width):
        raise ValueError(f"internal_bits must be an integer in 0..{internal_bits_limit(width)} "
                         f"(width {width} + internal_bits at most {MAX_WIDTH}), not {internal_bits!r}")
    # a Robot (eq=False) hashes by identity; the key keeps it alive, so its id is never reused
    key = (robot, arch, base_config, memory_threshold, samples, seed, margin, singular_log2,
           hyperbolic_extension, angle_lsb, share, internal_bits, period)
    if key not in _PLAN_CACHE:
        _PLAN_CACHE[key] = _build_ik_plan(robot, arch, base_config, memory_threshold, samples,
                                          seed, margin, singular_log2, hyperbolic_extension,
                                          angle_lsb, share, internal_bits, period)
    return _PLAN_CACHE[key]


_PLAN_CACHE = {}


def check_period(arch, period):
    """``period`` of :func:`build_ik_plan`: an integer >= 1 with ``arch="digit"``, which needs it,
    else None; :class:`RobocordicError` naming ``--period`` otherwise."""
    if arch != "digit":
        if period is not None:
            raise RobocordicError(f"--period {period} sets the digit PEs' rate: it needs --arch "
                                  f"digit, not --arch {arch}")
        return
    if period is None:
        raise RobocordicError("--arch digit needs --period CYCLES (the cycles per pose, 1: the "
                              "unrolled rate) or --rate POSES_PER_S")
    if isinstance(period, bool) or not isinstance(period, int) or period < 1:
        raise RobocordicError(f"--period must be an integer >= 1 (cycles per pose), not {period!r}")


def digit_rotations(config, period, share=1):
    """Micro-rotations per clock of a digit PE of ``config`` (its other fields final) for at most
    ``period`` cycles per pose: ``ceil(n_loop / p)``, at least 1, with ``p`` the PE period that
    ``period`` allows (:func:`digit_pe_period`)."""
    n = config.n_loop
    return max(1, -(-n // digit_pe_period(period, config.threads, share)))


def digit_pe_period(period, threads=1, share=1):
    """The longest digit PE period (``CordicConfig.period``) that a pipeline period of at most
    ``period`` cycles allows (:func:`robocordic.hdl.pipeline_plan.make_plan`'s rule): ``period``
    with one-thread PEs, the odd period at most ``period`` with unshared two-thread PEs (poses
    alternate threads), ``period // 2`` with two CCMs per PE (a pose takes a thread's turn)."""
    if share > 1:
        return max(1, period // share)
    if threads > 1 and period % 2 == 0:
        return max(1, period - 1)
    return period


def internal_bits_limit(width):
    """The most internal bits a pipeline of ``width``-bit ports takes: :data:`MAX_INTERNAL_BITS`, and
    PE words of at most :data:`robocordic.hdl.cordic_config.MAX_WIDTH` bits."""
    return min(MAX_INTERNAL_BITS, MAX_WIDTH - width)


def share_pes(configs, start):
    """PE groups of CCMs that share a two-thread PE: ``{ccm: PE name}``.

    ``configs`` maps every CCM to its resolved :class:`~robocordic.hdl.cordic_config.CordicConfig`, ``start``
    to its start in an unshared schedule.  CCMs of one configuration are paired in the order of
    their starts (neighbours in time: the fewest buffer cycles to give a pair opposite
    parities); an odd one out keeps a PE of its own (one thread idle).  The PE of a pair is
    named ``first__second``.
    """
    by_config = {}
    for name, cfg in configs.items():
        by_config.setdefault(cfg, []).append(name)
    groups = {}
    for names in by_config.values():
        names = sorted(names, key=lambda n: (start[n], n))
        for k in range(0, len(names), 2):
            members = names[k:k + 2]
            for n in members:
                groups[n] = "__".join(members)
    return groups


def _build_ik_plan(robot, arch, base_config, memory_threshold, samples, seed, margin,
                   singular_log2, hyperbolic_extension, angle_lsb, share, internal_bits, period):
    if isinstance(robot, str):
        robot = load_robot(robot)
    if base_config is None:
        base_config = CordicConfig()
    port_width = base_config.width
    # every word inside: internal_bits more fraction bits (formats are chosen at this width)
    base_config = replace(base_config, width=port_width + internal_bits,
                          frac=base_config.frac + internal_bits)
    unit_log2 = length_log2(reach_bound(puma_geometry(robot)))
    robot = scaled_robot(robot, 2.0 ** -unit_log2)
    graph = puma_ik_graph(robot)
    nodes, edge_of, output_names = graph_plan_nodes(graph)
    formats = _workspace_formats(robot, nodes, base_config.width, samples, seed, margin)
    formats.update(_bounded_formats(graph, formats, base_config.width))
    # the budget is in LSB of a port-width word: the internal bits lower the words' rounding,
    # not the PEs' (their guard bits and micro-rotations stay those of the port width)
    overrides = _pe_overrides(nodes, formats, base_config, arch, hyperbolic_extension,
                              angle_lsb * 2 ** internal_bits)
    if arch == "digit":                # the rate: k per CCM, from its final micro-rotations
        for name, node in nodes.items():
            if node.kind == "ccm":
                own = overrides.setdefault(name, {})
                own["rotations_per_clock"] = digit_rotations(
                    pe_config(base_config, node.op, formats[name][1].frac, arch, own), period,
                    share)
    # the PEs make_plan resolves (the same call), for the schedule's latencies and the sharing
    configs = {name: pe_config(base_config, node.op, formats[name][1].frac, arch,
                               overrides.get(name))
               for name, node in nodes.items() if node.kind == "ccm"}
    start, buffer, groups = _schedule(graph, nodes, edge_of, configs, arch, base_config.width,
                                      share)
    fmt_in = input_format(port_width)
    used_fields = [p for p in nodes[graph.input_node.name].outputs if p in POSE_PORTS]
    return make_plan(nodes, arch=arch, base_config=base_config, start=start, buffer=buffer,
                     formats=formats, input_formats={f: fmt_in for f in used_fields},
                     output_names=output_names, memory_threshold=memory_threshold,
                     singular_log2=singular_log2, depth=graph.depth(), pe_overrides=overrides,
                     pe_groups=groups, length_log2=unit_log2, port_width=port_width)


def scaled_robot(robot, factor):
    """``robot`` with every length (``a``, ``d``) times ``factor`` (the same robot for 1): the same
    joint angles reach the poses scaled by ``factor``."""
    if factor == 1:
        return robot
    links = tuple(replace(link, a=link.a * factor, d=link.d * factor) for link in robot.links)
    return replace(robot, links=links, name=f"{robot.name} x {factor:g}")


def _workspace_formats(robot, nodes, width, samples, seed, margin):
    """Formats of every CCM and switch from value ranges over ``samples`` workspace poses
    (near-singular poses included: they bound the ranges too)."""
    rng = np.random.default_rng(seed)
    _q, T, configs = sample_workspace(robot, samples, rng)
    ranges = port_ranges(nodes, pose_inputs_float(T, configs))
    return choose_formats(ranges, width, margin)


def _bounded_formats(graph, formats, width):
    """The x/y formats of the CCMs with a proven ``bound`` (:meth:`robocordic.gen.graph.TaskGraph.add_ccm`):
    integer bits for the bound itself, no sampling margin (a value beyond it is a pose out of
    reach, which the conversion's overflow flags)."""
    out = {}
    for node in graph.ccms:
        if node.bound is not None:
            bits = node_int_bits(node.bound, width, margin=1.0, min_bits=MIN_XY_INT_BITS)
            out[node.name] = (FixedFormat(width, width - bits), formats[node.name][1])
    return out


def _pe_overrides(nodes, formats, base_config, arch, hyperbolic_extension, angle_lsb):
    """Per-CCM :class:`~robocordic.hdl.cordic_config.CordicConfig` fields beyond ``base_config``: the
    hyperbolic CCMs' domain extension and, where ``base_config`` leaves them automatic, each CCM's
    guard bits and micro-rotations (:func:`_ik_pe_budget`)."""
    overrides = {}
    if hyperbolic_extension is not None:
        overrides = {name: {"hyperbolic_extension": hyperbolic_extension}
                     for name, node in nodes.items()
                     if node.kind == "ccm" and node.op[0] == "hyperbolic"}
    if base_config.iterations is None or base_config.guard is None:
        for name, node in nodes.items():
            if node.kind == "ccm":
                own = overrides.setdefault(name, {})
                own.update(_ik_pe_budget(pe_config(base_config, node.op, formats[name][1].frac,
                                                   arch, own), angle_lsb))
    return overrides


def _schedule(graph, nodes, edge_of, configs, arch, width, share):
    """Start times and buffers (clock cycles) of minimum buffer register bits and, with
    ``share > 1``, the PE groups (:func:`share_pes`) whose pairs start in cycles of opposite
    parity.  Returns ``(start, buffer, groups)``; ``groups`` is None without sharing."""
    latency = {name: node_latency(node.kind, configs.get(name), arch=arch, op=node.op)
               for name, node in nodes.items()}
    # every real-valued operand is one PE word, a config bit 1 bit
    input_name = graph.input_node.name
    weight = {p: (1 if p[1] in CONFIG_BITS and p[0] == input_name else width)
              for p in graph.consumers()}
    schedule = assign_buffers(graph, latency, weight=weight)
    groups = None
    if share > 1:
        groups = share_pes(configs, schedule.start)
        pairs = {}
        for name, group in groups.items():
            pairs.setdefault(group, []).append(name)
        schedule = assign_buffers(graph, latency, weight=weight,
                                  odd_pairs=[tuple(m) for m in pairs.values() if len(m) == 2])
    start = dict(schedule.start)
    buffer = {key: int(schedule.buffer[key]) for key in edge_of}
    out_name = graph.output_node.name
    for b in CONFIG_BITS:                  # the configuration echo (input start 0, latency 0)
        buffer[(out_name, b)] = start[out_name] - start[input_name]
    return start, buffer, groups


def _ik_pe_budget(cfg, lsb):
    """``iterations`` / ``guard`` for an IK CCM whose config leaves them automatic: the fewest
    guard bits whose rounding contribution is at most ``lsb`` output LSB, then the fewest
    micro-rotations whose residual-angle term is at most ``lsb`` (a stand-alone PE uses 1/4 and
    1/8 LSB)."""
    out = {}
    auto_g, auto_n = cfg.guard is None, cfg.iterations is None
    if auto_g:
        out["guard"] = auto_guard(cfg.replace(iterations=cfg.n_iterations), lsb)
        cfg = cfg.replace(guard=out["guard"])
    if auto_n:
        out["iterations"] = _dsp18_iterations(cfg, auto_iterations(cfg, lsb))
        # the rounding contribution depends on the op list (the iteration count, the
        # compensation factors chosen for its gain): settle the guard on the final count
        for _ in range(3):
            if not auto_g:
                break
            g = auto_guard(cfg.replace(guard=None, iterations=out["iterations"]), lsb)
            if g == out["guard"]:
                break
            out["guard"] = g
            cfg = cfg.replace(guard=g)
            out["iterations"] = _dsp18_iterations(cfg, auto_iterations(cfg, lsb))
    return out


def _dsp18_iterations(cfg, n, extra=8):
    """The fewest micro-rotations ``>= n`` (at most ``n + extra``) whose residual-angle correction
    multiplies operands of at most :data:`robocordic.hdl.ecp5.MULT18_BITS` bits (``n`` when none does, the CCM
    has no correction, or its PE is serial: its multiplier is a radix-4 Booth loop): one more
    micro-rotation halves the residual angle, which takes a bit off both operands.  A wider
    product is no single DSP multiplier: Yosys splits it over DSPs and fabric adders,
    unregistered, which for the IK's circular CCMs (Q3.21, guard 5: 19 x 19-bit products at 13
    micro-rotations) costs more cells and under half the clock of 14 micro-rotations
    (``robocordic synth cordic --frac 21 --guard 5 --iterations 13|14 --flow-control none --io
    shell``)."""
    if cfg.architecture not in ("unrolled", "digit"):     # (digit: the unrolled PE's correction)
        return n
    for k in range(n, n + extra + 1):
        try:
            sched = cfg.replace(iterations=k).schedule
        except ValueError:           # beyond the configuration's iteration range
            break
        bits = sched.correction_operand_bits
        if bits is None:
            return n
        if max(bits) <= MULT18_BITS:
            return k
    return n


def graph_plan_nodes(graph):
    """Translate a :class:`robocordic.gen.graph.TaskGraph` into :class:`robocordic.hdl.pipeline_plan.PlanNode` objects.

    Returns ``(nodes, edges, output_names)``: nodes in the graph's (topological) order,
    ``{(consumer, port): Edge}``, and the output node's operand names (``theta1`` ...).
    """
    nodes = {}
    for name, node in graph.nodes.items():
        operands = {}
        for port, op in node.operands.items():
            if op.is_const:
                new = Operand(port=port)
                object.__setattr__(new, "const_value", float(op.const_value))
            else:
                new = Operand(port=port, source=tuple(op.source))
            operands[port] = new
        nodes[name] = PlanNode(name=name, kind=node.kind, op=node.op, operands=operands,
                               outputs={p: None for p in node.outputs}, doc=node.doc,
                               angle_used=node.angle_used, flags=dict(node.flags))
    edges = {e.consumer: e for e in graph.edges}
    output_names = tuple(graph.output_node.operands)
    # the configuration is echoed with the angles: wires from the input to the output node
    # (not in the task graph; their delay is the output's start)
    out, inp = graph.output_node.name, graph.input_node.name
    for b in CONFIG_BITS:
        nodes[out].operands[b] = Operand(port=b, source=(inp, b))
    return nodes, edges, output_names
