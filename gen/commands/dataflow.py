"""Command line of the dataflow inverse-dynamics pipeline (see :mod:`robocordic.gen.cli`).

* ``robocordic verilog dynamics-dataflow --robot R [--multipliers M] [--width W] [-o build/dynamics_dataflow.v]``
* ``robocordic synth dynamics-dataflow ...`` (the design entry of :mod:`robocordic.gen.commands.fpga`)
* :func:`solve_dataflow` -- ``eval dynamics --arch dataflow`` (the dynamics area)

What it builds is :mod:`robocordic.gen.ne_dataflow` (the plan) and :class:`robocordic.hdl.dataflow.DataflowCore`.
"""

from pathlib import Path

import numpy as np

from robocordic.gen.commands.common import RTL_BACKENDS, CliError, cluster_arg, nan_rejected, rtl_simulator
from robocordic.gen.emit import emit_rtlil, emit_verilog
from robocordic.gen.ne_dataflow import DEFAULT_CLUSTER, DEFAULT_MULTIPLIERS, DEFAULT_WIDTH, dataflow_plan, dataflow_torques, encodable
from robocordic.gen.paths import build_dir, output_option
from robocordic.gen.robot import load_robot
from robocordic.hdl.dataflow import DataflowCore
from robocordic.hdl.dataflow_dynamics import DataflowDynamics

__all__ = ["register", "add_dataflow_options", "build_dataflow", "describe", "solve_dataflow"]


def add_dataflow_options(parser):
    """``--robot``, ``--multipliers``, ``--width`` of the dataflow pipeline."""
    parser.add_argument("--robot", default="puma560", help="preset name or TOML file (default puma560)")
    parser.add_argument("--multipliers", type=int, default=DEFAULT_MULTIPLIERS,
                        help=f"multiplier units, each width x width (four 18x18 DSPs above 18 bits); a torque "
                             f"set enters every ceil(multiplications / M) cycles (default {DEFAULT_MULTIPLIERS})")
    parser.add_argument("--width", type=int, default=DEFAULT_WIDTH,
                        help=f"word width in bits, 8..32 (default {DEFAULT_WIDTH}); formats per quantity "
                             "from the robot's value ranges")
    parser.add_argument("--cluster", type=cluster_arg, default=None,
                        help=f"unit pairs (multiplier + adder) per cluster: operands from another cluster "
                             f"arrive through a register, a cycle later (0: one cluster; 'links': a cluster "
                             f"per link, sized to it, at most --multipliers in all; default "
                             f"{DEFAULT_CLUSTER} when there are more multipliers, else 0)")
    parser.add_argument("--fuse", action="store_true",
                        help="multiply-adds: each addition of a product used nowhere else in the multiplier "
                             "that makes the product (a fourth stage), and with --cluster links only the "
                             "adders the other additions need")
    parser.add_argument("--max-cluster", type=int, default=None, metavar="N",
                        help="with --cluster links --fuse: split a link's cluster of more than N multipliers "
                             "into the fewest of at most N (default: no split)")
    parser.add_argument("--trig", choices=("cordic", "host"), default="cordic",
                        help="cordic (default): joint states in, cos/sin of the angles by a CORDIC PE in "
                             "front of the core; host: the core alone, cos/sin as inputs")


def _plan(args, robot, context=""):
    """The plan of ``--multipliers`` and ``--width`` (None: the defaults), checked first."""
    width = DEFAULT_WIDTH if args.width is None else args.width
    multipliers = DEFAULT_MULTIPLIERS if args.multipliers is None else args.multipliers
    if not 1 <= multipliers <= 512:
        raise CliError(f"--multipliers must be in 1..512, not {multipliers}")
    if not 8 <= width <= 32:
        raise CliError(f"--width must be in 8..32 bits{context}, not {width}")
    cluster = getattr(args, "cluster", None)
    if isinstance(cluster, int) and not 0 <= cluster <= multipliers:
        raise CliError(f"--cluster must be in 0..{multipliers} (--multipliers), not {cluster}")
    most = getattr(args, "max_cluster", None)
    if most is not None and (cluster != "links" or not getattr(args, "fuse", False) or most < 1):
        raise CliError(f"--max-cluster {most}: an integer >= 1, with --cluster links --fuse")
    return dataflow_plan(robot, multipliers=multipliers, width=width, cluster=cluster,
                         fuse=getattr(args, "fuse", False), max_cluster=most)


def build_dataflow(args, dsp_sites_of=None):
    """The :class:`DataflowDynamics` (``--trig cordic``) or :class:`DataflowCore` (``--trig host``)
    described by parsed :func:`add_dataflow_options`; ``dsp_sites_of(plan)``: its multipliers' DSP
    sites (a floorplan), or None."""
    robot = load_robot(args.robot)
    plan = _plan(args, robot)
    sites = None if dsp_sites_of is None else dsp_sites_of(plan)
    return DataflowDynamics(plan, robot, sites) if args.trig == "cordic" else DataflowCore(plan, sites)


def describe(unit):
    """One line: the plan's units, interval and latency."""
    p = unit.plan
    front = "CORDIC cos/sin in front" if isinstance(unit, DataflowDynamics) else "cos/sin from the host"
    fused = f" ({p.n_fused} of them multiply-adds)" if p.n_fused else ""
    if isinstance(p.cluster, dict):
        clusters = (f"link clusters of {' + '.join(map(str, p.cluster['mul']))} multipliers and "
                    f"{' + '.join(map(str, p.cluster['add']))} adders")
    elif isinstance(p.cluster, tuple):
        clusters = f"a cluster per link, of {' + '.join(map(str, p.cluster))} unit pairs"
    else:
        clusters = f"clusters of {p.cluster} unit pairs" if p.cluster else "one cluster"
    return (f"dataflow link NE {p.meta['robot']}: {p.width}-bit words (fraction bits {p.meta['frac_min']}.."
            f"{p.meta['frac_max']}), {p.multipliers} multipliers + {p.adders} adders ({clusters}) for {p.n_mul} "
            f"multiplications{fused} + {p.n_add} additions, {front}; a torque set every {unit.initiation_interval} "
            f"cycles, latency {unit.latency} cycles")


def solve_dataflow(args, robot, states):
    """Torques ``(N, n)`` of ``states`` ``(N, 3, n)`` on the dataflow pipeline (``args.backend`` model,
    rtl or verilator; ``args.multipliers``, ``args.width``, ``args.trig``).  States the ports cannot
    hold and overflowed ones are reported on stderr and returned as NaN rows."""
    if getattr(args, "f_ext", None) is not None or getattr(args, "n_ext", None) is not None:
        raise CliError("--arch dataflow computes without an external wrench (--f-ext, --n-ext, --wrench); "
                       "use --arch array")
    plan = _plan(args, robot, " with --arch dataflow")
    width = plan.width
    trig = args.trig or "cordic"
    states = np.asarray(states, dtype=np.float64)
    fits = encodable(plan, robot, states[:, 0], states[:, 1], states[:, 2], trig=trig)
    held = np.where(fits[:, None, None], states, 0.0)
    rtl = args.backend in RTL_BACKENDS
    tau, ovf = dataflow_torques(plan, robot, held[:, 0], held[:, 1], held[:, 2], rtl=rtl, trig=trig,
                                simulator=rtl_simulator(args.backend) if rtl else "amaranth")
    return nan_rejected(tau, fits, ovf, hardware="the dataflow pipeline", words=f"the pipeline's {width}-bit words",
                        source=getattr(args, "input", "the input"))


def cmd_verilog_dataflow(args):
    core = build_dataflow(args)
    path = Path(args.output) if args.output else build_dir() / "dynamics_dataflow.v"
    (emit_rtlil if path.suffix == ".il" else emit_verilog)(core, name="dynamics_dataflow", path=path)
    print(f"wrote {path}: {describe(core)}")


def register(registry):
    v = registry.design("verilog", "dynamics-dataflow", cmd_verilog_dataflow,
                        help="Verilog of the modulo-scheduled dataflow inverse-dynamics pipeline (link NE)")
    add_dataflow_options(v)
    v.add_argument("-o", "--output", type=output_option("-o"), default=None,
                   help="output .v (or .il) file (default build/dynamics_dataflow.v)")
