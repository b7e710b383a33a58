"""``robocordic host cordic|ik|dynamics --port PORT --in FILE --out FILE``: a design on a board (or
simulated, ``--port sim``) driven over the host link, with the files of ``robocordic eval``; and
``robocordic build cordic|ik|dynamics --board NAME [--freq MHZ] [--baud N] -o FILE.bit``: its bitstream
(:mod:`robocordic.gen.board`).

The design options are ``eval``'s (the PE options, the IK pipeline's, the SIMD array's); the board must
run the design they describe (:meth:`robocordic.gen.host.Host.simulator` checks the identity the device
reports).  ``--port sim`` builds that design behind the same UART and framing as a board and runs it
as Verilog under Verilator, bridged through a local socket (:class:`robocordic.gen.host.SimulatedHost`).
The answers go through the evaluation modules exactly as ``eval --backend model`` / ``rtl`` answers do.
"""

import sys
import time

import numpy as np

from robocordic.gen.arrayio import ArrayFileError, load_array, save_array
from robocordic.gen.commands.common import CliError
from robocordic.gen.board import (BOARDS, board_platform, build_bitstream, check_build, check_freq,
                                  pll_clock_at_most)
from robocordic.gen.commands.ik import add_pipeline_options, build_pipeline, plan_from_args
from robocordic.gen.commands.kinematics import parse_config, save_ik_answers
from robocordic.gen.commands.simd import add_array_options, build_array, solve_dynamics
from robocordic.gen.cordic_eval import is_runtime
from robocordic.gen.cordic_options import add_cordic_options, config_from_args
from robocordic.gen.host import SimulatedHost, connect, design_id
from robocordic.gen.paths import output_option
from robocordic.gen.robot import load_robot
from robocordic.gen.synth import check_seeds
from robocordic.hdl.cordic import CordicPE
from robocordic.sim.golden import kinematics as kin
from robocordic.sim.verilator import require_verilator

__all__ = ["register", "open_host"]

#: Largest --retries.
MAX_RETRIES = 100


def open_host(args):
    """The :class:`robocordic.gen.host.Host` of ``--port`` (``sim``: Verilator checked first)."""
    if not 0 < args.timeout <= 600:
        raise CliError(f"--timeout must be in (0, 600] seconds, not {args.timeout:g}")
    if not 0 <= args.retries <= MAX_RETRIES:
        raise CliError(f"--retries must be in 0..{MAX_RETRIES}, not {args.retries}")
    if args.port == "sim":
        if args.baud is not None:
            raise CliError("--baud sets a real serial port's rate; --port sim runs the line at "
                           "its own rate (drop --baud)")
        try:
            require_verilator()
        except RuntimeError as exc:
            raise CliError(f"--port sim: {exc}") from None
        return SimulatedHost(timeout=max(args.timeout, 3.0), retries=args.retries)
    baud = 115200 if args.baud is None else args.baud
    if not 300 <= baud <= 12_000_000:
        raise CliError(f"--baud must be in 300..12000000, not {baud}")
    return connect(args.port, baud=baud, timeout=args.timeout, retries=args.retries)


def _check_out(path):
    if str(path).lower().rsplit(".", 1)[-1] not in ("npy", "csv"):
        raise ArrayFileError(f"output file {path}: use a .npy or .csv name")


def cmd_host_cordic(args):
    config = config_from_args(args)
    if is_runtime(config):
        raise CliError("host cordic needs a fixed --function and --mode: input rows carry only (x, y, z)")
    inp = load_array(args.inp, name="input", shape_tail=(3,))
    _check_out(args.out)
    t0 = time.perf_counter()
    with open_host(args) as host:
        out = host.cordic(inp[:, 0], inp[:, 1], inp[:, 2], config)
        link = host.link
        resent = link.resent
    save_array(args.out, out, name="output", columns=["x", "y", "z", "invalid"])
    print(f"{args.port}: {len(out)} samples of {config.function} {config.mode} in {config.fmt} "
          f"({time.perf_counter() - t0:.2f} s, {resent} request(s) sent again); "
          f"{int(out[:, 3].sum())} flagged invalid; wrote {args.out}")


def cmd_host_ik(args):
    config = parse_config(args.config)
    plan = plan_from_args(args)
    poses = load_array(args.inp, name="poses", shape_tail=(4, 4))
    try:
        poses = kin.check_poses(poses)
    except ValueError as exc:
        raise CliError(f"{args.inp}: {exc}") from None
    _check_out(args.out)
    configs = kin.CONFIGS if config is None else (config,)
    t0 = time.perf_counter()
    with open_host(args) as host:
        q, status = host.ik(poses, np.array(configs), plan=plan, every_pose=True)
        resent = host.link.resent
    if config is not None:
        q, status = q[:, 0], status[:, 0]
    wrote = save_ik_answers(args.out, args.status, q, status, all_configs=config is None)
    print(f"{args.port}: {len(poses)} poses x {len(configs)} configuration(s) in "
          f"{time.perf_counter() - t0:.2f} s ({resent} request(s) sent again): "
          f"{kin.status_counts(status)}; wrote {wrote}", file=sys.stderr)


def cmd_host_dynamics(args):
    robot = load_robot(args.robot)
    states = load_array(args.input, name="input", shape_tail=(3, robot.n))
    _check_out(args.output)
    args.backend = "rtl"
    t0 = time.perf_counter()
    with open_host(args) as host:
        tau = np.asarray(solve_dynamics(args, robot, states, simulator=host.simulator), dtype=np.float64)
        resent = host.link.resent
    save_array(args.output, tau, name="output", columns=[f"tau{i + 1}" for i in range(robot.n)])
    print(f"{args.port}: {robot.name}: {states.shape[0]} states -> {args.output} "
          f"({time.perf_counter() - t0:.2f} s, {resent} request(s) sent again)")


# --- build ----------------------------------------------------------------------------------------

#: Default design clock, MHz, per design and (for the IK pipeline) ``--arch``: below each one's Fmax
#: on an ECP5-85 (docs/fpga.md, docs/host.md) with room for the host link and the board's pins; the
#: serial link, not the clock, limits the rate.
BUILD_FREQ = {"cordic": 100.0, "ik": {"serial": 75.0, "unrolled": 60.0, "digit": 60.0}, "dynamics": 15.0}


#: Default nextpnr router per design.
BUILD_ROUTER = {"cordic": "router1", "ik": "router2", "dynamics": "router1"}


def build_freq(name, args):
    """The ``--freq`` of ``build NAME``: the option, or the design's default (the fastest clock the
    board's PLL makes at or below it: 72 MHz for 75 from the ECP5-EVN's 12 MHz oscillator)."""
    if args.freq is not None:
        return args.freq
    default = BUILD_FREQ[name]
    default = default[args.arch] if isinstance(default, dict) else default
    return pll_clock_at_most(board_platform(args.board).default_clk_frequency / 1e6, default)


def _freq_help(name):
    default = BUILD_FREQ[name]
    if isinstance(default, dict):
        return ", ".join(f"{v:g} for --arch {k}" for k, v in default.items())
    return f"{default:g}"


def _build_design(name, args):
    if name == "cordic":
        return CordicPE(config_from_args(args))
    if name == "ik":
        return build_pipeline(args)
    return build_array(args)


def cmd_build(args, name):
    if not str(args.output).endswith(".bit"):
        raise CliError(f"-o {args.output}: the bitstream's name must end in .bit")
    if args.baud is not None and not 300 <= args.baud <= 12_000_000:
        raise CliError(f"--baud must be in 300..12000000, not {args.baud}")
    baud = 115200 if args.baud is None else args.baud
    freq = check_freq(build_freq(name, args))
    if args.seeds is not None and args.seed is not None:
        raise CliError(f"--seed {args.seed} and --seeds {args.seeds}: give one (--seeds N runs one "
                       f"seed too)")
    seeds = None if args.seeds is None else check_seeds(args.seeds)
    check_build(args.board, freq, baud, args.router)         # before the design is built
    design = _build_design(name, args)
    report = build_bitstream(design, name, design_id(design), args.board, freq, baud, args.output,
                             seed=1 if args.seed is None else args.seed, seeds=seeds,
                             router=args.router)
    for line in report.lines():
        print(line)
    print(f"wrote {args.output} and {args.output}.json")
    if not report.timing_met:
        print(f"robocordic: warning: Fmax {report.fmax_mhz} MHz is below the {report.pll['fout']:g} MHz "
              f"clock: the bitstream may not work; build with a lower --freq", file=sys.stderr)
        return 1


def _register_build(registry):
    adders = {"cordic": add_cordic_options, "ik": add_pipeline_options, "dynamics": add_array_options}
    for name, add in adders.items():
        p = registry.design("build", name, lambda args, n=name: cmd_build(args, n),
                            help=f"a bitstream: the {name} design behind the host link on an ECP5 board")
        add(p)
        p.add_argument("--board", required=True, choices=tuple(BOARDS),
                       help="; ".join(f"{b.name}: {b.description}" for b in BOARDS.values()))
        p.add_argument("--freq", type=float, default=None,
                       help=f"design clock in MHz, made by the PLL (default {_freq_help(name)})")
        p.add_argument("--baud", type=int, default=None, help="serial rate (default 115200)")
        p.add_argument("--seed", type=int, default=None, help="nextpnr placer seed (default 1)")
        p.add_argument("--seeds", default=None, metavar="A-B|A,B,C",
                       help="a seed sweep (e.g. 1-5 or 1,3,7): Yosys once, nextpnr once per seed "
                            "(FILE.bit.d/seed<N>/), the bitstream from the seed with the highest Fmax; "
                            "the report lists every seed and met on K of N")
        p.add_argument("--router", choices=("router1", "router2"), default=BUILD_ROUTER[name],
                       help=f"nextpnr router (default {BUILD_ROUTER[name]}"
                            + ("; router1 did not route the IK pipeline in 30 min, router2 does in about "
                               "20: docs/host.md)" if name == "ik" else ")"))
        p.add_argument("-o", "--output", type=output_option("-o"), required=True, metavar="FILE.bit",
                       help="the bitstream (the report goes to FILE.bit.json, the tools' files to FILE.bit.d/)")


def _link_options(p):
    p.add_argument("--port", required=True,
                   help="serial port (/dev/ttyUSB0, COM3), any pyserial URL (socket://HOST:PORT), or "
                        "'sim': the design behind the same UART and framing, as Verilog under Verilator")
    p.add_argument("--baud", type=int, default=None, help="serial rate of a real port (default 115200)")
    p.add_argument("--timeout", type=float, default=1.0,
                   help="seconds without a response before requests are sent again (default 1)")
    p.add_argument("--retries", type=int, default=8,
                   help="times a request is sent again before giving up (default 8)")


def register(registry):
    _register_build(registry)
    p = registry.design("host", "cordic", cmd_host_cordic,
                        help="the CORDIC PE on a board (or --port sim) on (x, y, z) rows, as eval cordic")
    add_cordic_options(p)
    _link_options(p)
    p.add_argument("--in", dest="inp", required=True, metavar="X.npy|X.csv",
                   help="input rows (x, y, z), real values")
    p.add_argument("--out", type=output_option("--out"), required=True, metavar="Y.npy|Y.csv",
                   help="output rows (x, y, z, invalid), real values")

    p = registry.design("host", "ik", cmd_host_ik,
                        help="the IK pipeline on a board (or --port sim) on hand poses, as eval ik")
    add_pipeline_options(p)
    _link_options(p)
    p.add_argument("--config", default="all",
                   help="ARM,ELBOW,WRIST,FLIP (each +1/-1 or right|left,above|below,down|up,flip|noflip) "
                        "or 'all' (default: all)")
    p.add_argument("--in", dest="inp", required=True, help="poses, N x 4 x 4 (.npy, or .csv of 16 columns)")
    p.add_argument("--out", type=output_option("--out"), required=True,
                   help="joint angles (.npy or .csv), radians")
    p.add_argument("--status", type=output_option("--status"), default=None, metavar="FILE",
                   help="write the IK status of every answer (codes as eval ik --status)")

    p = registry.design("host", "dynamics", cmd_host_dynamics,
                        help="the dynamics unit on a board (or --port sim) on (q, qd, qdd) states, "
                             "as eval dynamics")
    add_array_options(p)
    _link_options(p)
    p.add_argument("--in", dest="input", required=True, help="states, N x 3 x n (.npy or .csv)")
    p.add_argument("--out", dest="output", type=output_option("--out"), required=True,
                   help="joint torques, N x n (.npy or .csv)")
