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
