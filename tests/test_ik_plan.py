"""The IK plan builder (gen.ik_plan): PE budgets, DSP-sized corrections, PE sharing."""

from robocordic.gen.ik_plan import DEFAULT_INTERNAL_BITS, IK_ANGLE_LSB, build_ik_plan, share_pes
from robocordic.hdl.cordic_bound import bound_components, rounding_contribution
from robocordic.hdl.cordic_config import CordicConfig


def test_ik_pe_budget_automatic_and_explicit():
    """Automatic guard / iterations of the IK's CCMs follow the 1-LSB budget at the port width
    (``2**internal_bits`` LSB of the wider words; the smallest values meeting it, checked against
    the bound one step below); explicit values are kept."""
    plan = build_ik_plan("puma560", arch="serial", base_config=CordicConfig(width=24))
    assert plan.width == 24 and plan.word_width == 24 + DEFAULT_INTERNAL_BITS
    budget = IK_ANGLE_LSB * 2 ** DEFAULT_INTERNAL_BITS
    for node in plan.ccms:
        cfg = node.config
        fm = [(f, m) for f in cfg.functions for m in cfg.modes]
        assert cfg.width == plan.word_width
        assert rounding_contribution(cfg.schedule) <= budget
        if cfg.guard > 2:
            assert rounding_contribution(cfg.replace(guard=cfg.guard - 1).schedule) > budget
        angle = lambda n: max(bound_components(cfg.replace(iterations=n, compensation="none").schedule,
                                               f, m)["angle"] for f, m in fm)
        assert angle(cfg.iterations) <= budget < angle(cfg.iterations - 1)
    fixed = build_ik_plan("puma560", arch="serial",
                          base_config=CordicConfig(width=24, iterations=24, guard=6))
    assert {(n.config.iterations, n.config.guard) for n in fixed.ccms
            if n.config.function != "hyperbolic"} == {(24, 6)}


def test_unrolled_ccm_corrections_fit_one_dsp_multiplier():
    """Every residual-angle correction of the unrolled pipeline multiplies operands of at most 18
    bits (one MULT18X18D each, with its own registers); the IK's 1-LSB budget alone would give the
    circular and linear rotation CCMs 19-bit operands at 13 micro-rotations."""
    plan = build_ik_plan(arch="unrolled")
    corrected = 0
    for node in plan.ccms:
        sched = node.config.schedule
        for op in sched.ops:
            if op.kind == "corr" and op.part == "mul":
                corrected += 1
                assert op.zbits <= 18 and sched.xw - op.t <= 18, node.name
                # one micro-rotation fewer would not fit (the rule takes the fewest)
                fewer = node.config.replace(iterations=node.config.n_iterations - 1).schedule
                mul = next(o for o in fewer.ops if o.kind == "corr" and o.part == "mul")
                assert mul.zbits > 18 or fewer.xw - mul.t > 18 or \
                    node.config.n_iterations - 1 < 13, node.name
    assert corrected >= 10


def test_share_pes_pairs_neighbours_of_one_config():
    lin, circ = "linear-config", "circular-config"
    groups = share_pes({"a": lin, "b": lin, "c": lin, "d": circ, "e": circ},
                       {"a": 9, "b": 0, "c": 4, "d": 1, "e": 1})
    # by start: b (0), c (4), then a (9) alone; d, e (ties by name)
    assert groups == {"b": "b__c", "c": "b__c", "a": "a", "d": "d__e", "e": "d__e"}


def test_digit_plan_meets_the_period():
    """``arch="digit", period=P``: every CCM the unrolled pipeline's configuration (the same
    micro-rotations, guard bits, DSP-sized corrections) with the fewest micro-rotations per clock
    k whose PE period ceil(n / k) is at most P; the plan's period the longest; the option's errors
    name it."""
    import pytest

    from robocordic.hdl.errors import RobocordicError
    unrolled = build_ik_plan("puma560", arch="unrolled")
    for period in (1, 3, 8):
        plan = build_ik_plan("puma560", arch="digit", period=period)
        for node, twin in zip(plan.ccms, unrolled.ccms):
            cfg, n = node.config, node.config.n_loop
            assert cfg.architecture == "digit" and cfg.flow_control == "none"
            assert cfg.replace(architecture="unrolled", rotations_per_clock=1) == twin.config
            k = cfg.rotations_per_clock
            assert -(-n // k) <= period and (k == 1 or -(-n // (k - 1)) > period)
            assert cfg.period == -(-n // k)
        assert plan.period == max(n.config.period for n in plan.ccms) <= period
        assert plan.latency >= unrolled.latency         # (a digit PE: the unrolled PE's stages at least)
    with pytest.raises(RobocordicError, match="--arch digit needs --period CYCLES"):
        build_ik_plan("puma560", arch="digit")
    with pytest.raises(RobocordicError, match="--period 4 sets the digit PEs' rate: it needs --arch digit"):
        build_ik_plan("puma560", arch="serial", period=4)
    with pytest.raises(RobocordicError, match=r"--period must be an integer >= 1 \(cycles per pose\), not 0"):
        build_ik_plan("puma560", arch="digit", period=0)


def test_rate_sets_the_longest_period_that_meets_it(cli):
    """``--rate R`` (``--arch digit``): the period is ``floor(f_clk / R)`` at ``--freq`` or the
    default clock, the plan's period at most that (so the rate is met), the report names the
    period, k per CCM and the rate; a rate <= 0 or beyond one pose per cycle, or without
    ``--arch digit``, is an error naming ``--rate`` and its range; ``--rate`` and ``--period``
    exclude each other."""
    from argparse import Namespace

    import pytest

    from robocordic.gen.commands.ik import DEFAULT_RATE_CLOCK_MHZ, plan_options, rate_period
    from robocordic.gen.commands.common import CliError

    def period(rate, freq=None, arch="digit"):
        return rate_period(Namespace(arch=arch, rate=rate, period=None, freq=freq))

    f = DEFAULT_RATE_CLOCK_MHZ * 1e6
    assert period(3e6) == int(f // 3e6)
    assert period(3e6, freq=100) == 33 and period(1e8 / 7, freq=100) == 7    # f / P exactly: P
    assert period(1e8 / 7 * 1.001, freq=100) == 6 and period(1e8, freq=100) == 1
    assert rate_period(Namespace(arch="digit", rate=None, period=9)) == 9
    for bad in (0, -1e6, 1e8 * 1.01, float("nan")):
        with pytest.raises(CliError, match=r"--rate must be in \(0, 1e\+08\] poses/s at 100 MHz"):
            period(bad, freq=100)
    with pytest.raises(CliError, match="--rate 1e\\+06 sets the digit PEs' rate: it needs --arch digit"):
        period(1e6, arch="serial")
    assert "--rate 1e+06 and --period 8 both set the cycles per pose" in cli.error(
        ["verilog", "ik", "--arch", "digit", "--rate", "1e6", "--period", "8"])
    # the serial end: two-thread PEs shared by two CCMs, each CCM the fewest micro-rotations per
    # clock whose PE period fits half the period (a pose takes a thread's whole turn)
    from robocordic.gen.cli import build_parser
    for rate, ks in ((f / 50, {1}), (f / 26, {2})):       # (the CCMs: 17-23 micro-rotations)
        args = build_parser().parse_args(["verilog", "ik", "--arch", "digit", "--rate", repr(rate)])
        opts = plan_options(args)
        assert opts["share"] == 2 and opts["base_config"].threads == 2
        assert opts["period"] == period(rate)
        plan = build_ik_plan(**opts)
        half = opts["period"] // 2
        for node in plan.ccms:
            n, k = node.config.n_loop, node.config.rotations_per_clock
            assert k <= 2 and -(-n // k) <= half and (k == 1 or -(-n // (k - 1)) > half)
        assert {n.config.rotations_per_clock for n in plan.ccms} == ks
        assert plan.shared and plan.period == 2 * max(n.config.period for n in plan.ccms)
        assert plan.period <= opts["period"] and f / plan.period >= rate
    # a faster rate: one-thread PEs of their own, the fewest k per CCM that meet the period
    args = build_parser().parse_args(["verilog", "ik", "--arch", "digit", "--rate", "12e6"])
    opts = plan_options(args)
    assert opts["share"] == 1 and opts["base_config"].threads == 1
    assert opts["period"] == int(f // 12e6)
    fast = build_ik_plan(**opts)
    for node in fast.ccms:
        n, k = node.config.n_loop, node.config.rotations_per_clock
        assert -(-n // k) <= opts["period"] and (k == 1 or -(-n // (k - 1)) > opts["period"])
    from robocordic.gen.commands.ik import rate_summary
    lines = rate_summary(fast, args)
    assert lines[0].startswith(f"--rate 1.2e+07 at {DEFAULT_RATE_CLOCK_MHZ:g} MHz: --period "
                               f"{opts['period']}; 28 one-thread PEs")
    assert lines[1] == (f"one pose per {fast.period} cycles = {f / fast.period:,.0f} poses/s at "
                        f"{DEFAULT_RATE_CLOCK_MHZ:g} MHz")
