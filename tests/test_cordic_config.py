"""CordicConfig validation and the derived schedule, checked against independent formulas."""

import argparse
import dataclasses
import math

import pytest

from robocordic.gen.cordic_options import add_cordic_options, config_from_args
from robocordic.hdl.cordic_bound import bound_components
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.cordic_schedule import hyperbolic_repeats


@pytest.mark.parametrize("field,value,allowed", [
    ("width", 7, "8..40"), ("width", 41, "8..40"), ("width", 24.0, "8..40"),
    ("frac", 0, "1..21"), ("frac", 22, "1..21"),
    ("iterations", 3, "4.."), ("iterations", 200, "4.."),
    ("guard", 0, "1..16"), ("guard", 17, "1..16"),
    ("function", "spherical", "'circular'"), ("mode", "translate", "'rotation'"),
    ("architecture", "pipelined", "'unrolled'"), ("stages_per_register", 0, "1..8"),
    ("stages_per_register", 9, "1..8"), ("compensation", "lut", "'none'"),
    ("rounding", "even", "'nearest'"), ("width", True, "8..40"), ("correction", 1, "True"),
    ("hyperbolic_extension", 2, "0..1"), ("hyperbolic_extension", -1, "0..1"),
    ("flow_control", "axi", "'credit'"), ("threads", 3, "1..2"), ("threads", 0, "1..2"),
])
def test_invalid_parameter_raises_naming_field(field, value, allowed):
    with pytest.raises(ValueError) as err:
        CordicConfig(**{field: value})
    assert field in str(err.value) and allowed in str(err.value)


def test_auto_iterations():
    """iterations=None: the smallest count whose residual-angle term is <= 1/8 LSB.  Analytic
    check for rotation with correction (what is left is A a_n^2, A = 2^(width-1), a_n ~ 2^-(n-1)):
    n = 14 for 24 bits; vectoring leaves 2^frac a_n, n = frac + 4 = 24."""
    c = CordicConfig()
    assert c.iterations is None and c.n_iterations == 14
    assert c.replace(mode="vectoring").n_iterations == 24
    assert c.replace(function="runtime", mode="runtime").n_iterations == 24
    for cfg in (c, c.replace(mode="vectoring"), c.replace(correction=False),
                c.replace(function="hyperbolic"), c.replace(width=16, frac=12)):
        n = cfg.n_iterations
        fm = [(f, m) for f in cfg.functions for m in cfg.modes]
        at = lambda k: max(bound_components(cfg.replace(iterations=k, compensation="none").schedule,
                                            f, m)["angle"] for f, m in fm)
        assert at(n) <= 1 / 8 < at(n - 1)
    assert CordicConfig(iterations=20).n_iterations == 20


def test_flow_control_none_needs_unrolled():
    with pytest.raises(ValueError, match="flow_control='none' needs architecture='unrolled'"):
        CordicConfig(architecture="serial", flow_control="none")


def test_two_threads_need_serial():
    with pytest.raises(ValueError, match="threads=2 needs architecture='serial'"):
        CordicConfig(threads=2)


def test_replace_validates():
    with pytest.raises(ValueError, match="frac"):
        CordicConfig().replace(frac=30)
    assert CordicConfig().replace(width=16, frac=12).fmt.width == 16


def test_format_and_gain():
    c = CordicConfig(iterations=24)
    assert (c.fmt.width, c.fmt.frac) == (24, 20)
    # Independent: K = prod sqrt(1 + 2^-2i), i = 0..23 (circular), hyperbolic with repeats.
    k_circ = math.prod(math.sqrt(1 + 4.0 ** -i) for i in range(24))
    assert c.gain() == pytest.approx(k_circ, rel=1e-15)
    assert c.gain() == pytest.approx(1.6467602581, rel=1e-9)
    h = CordicConfig(function="hyperbolic", iterations=24)
    shifts = list(range(1, 25)) + [4, 13]
    assert h.gain() == pytest.approx(math.prod(math.sqrt(1 - 4.0 ** -s) for s in shifts), rel=1e-15)
    assert h.gain() == pytest.approx(0.8281593609602, rel=1e-9)
    assert CordicConfig(function="linear").gain() == 1.0
    assert CordicConfig(compensation="none", iterations=24).output_scale() == c.gain()
    assert c.output_scale() == 1.0
    with pytest.raises(ValueError, match="function"):
        CordicConfig(function="runtime").gain()


def test_hyperbolic_repeats_and_angle_constants():
    assert hyperbolic_repeats(130) == [4, 13, 40, 121]
    c = CordicConfig(function="runtime", iterations=24)
    s = c.schedule
    rots = [op for op in s.ops if op.kind == "rot"]
    hyp = [op.shift for op in rots if "hyperbolic" in op.angle]
    assert hyp == sorted(list(range(1, 25)) + [4, 13])
    circ = [op.shift for op in rots if "circular" in op.angle]
    assert circ == list(range(24))
    for op in rots:
        for f, a in op.angle.items():
            ref = {"circular": math.atan, "linear": lambda v: v, "hyperbolic": math.atanh}[f]
            assert a == round(ref(2.0 ** -op.shift) * 2 ** s.Fz)


def test_latency_and_period_formulas():
    base = CordicConfig(iterations=24, compensation="none", flow_control="stall")
    # unrolled rotation: 2 fold stages (compares; negation and z pre-add) + one per
    # micro-rotation + 3 correction stages (multiplier operand and product registers, the add) +
    # 1 output stage (overflow test and invalid merge: the rounding's half LSB is added in the
    # idle product register stage, so the output only truncates)
    assert base.latency == 2 + 24 + 3 + 1 and base.period == 1
    assert base.schedule.output_bias and "output2" not in base.schedule.stages
    # the credit flow control's output FIFO is read combinationally up to 32 entries (latency
    # 30 -> 31 credits -> 32 entries), through a register beyond (one cycle more: 26 iterations,
    # latency 32 -> 33 credits); "none" adds nothing
    assert base.replace(flow_control="credit").latency == base.latency
    assert base.replace(iterations=26).latency == 32
    assert base.replace(iterations=26, flow_control="credit").latency == 33
    assert base.replace(flow_control="none").latency == base.latency
    # without the correction no idle stage: the rounding is a stage of its own
    assert base.replace(correction=False).latency == 2 + 24 + 2
    # two micro-rotations per stage; the correction's three stages are never merged
    assert base.replace(stages_per_register=2).latency == 2 + 12 + 3 + 1
    # vectoring: + 2 normalisation stages + 1 output stage (un-normalise), no correction
    # (3 fold stages: compares; flip and z pre-add; negation)
    assert base.replace(mode="vectoring").latency == 3 + 2 + 24 + 3
    # interleaved: one step per nonzero normalisation factor
    il = base.replace(compensation="interleaved")
    n_scale = sum(op.kind == "scale" for op in il.schedule.ops)
    assert 5 <= n_scale <= 12 and il.latency == base.latency + n_scale
    # serial: one slot (cycle) per shifted term -- 2 per micro-rotation, the correction's
    # multiply 1 + ceil(zbits / 2) radix-4 digits + 2, its add 2, the output rounding of x and y
    # 2 -- plus accept 1, fold 2, first operand 1, adder drain 1, output register 1
    ser = base.replace(architecture="serial")
    zbits = next(op.zbits for op in ser.schedule.ops if op.kind == "corr")
    slots = 2 * 24 + (1 + (zbits + 1) // 2 + 2) + 2 + 2
    assert ser.period == ser.latency == 1 + 2 + 1 + slots + 1 + 1
    # vectoring: no correction, normalisation 3 cycles, only x is rounded in the loop
    serv = base.replace(mode="vectoring", architecture="serial")
    assert serv.period == serv.latency == 1 + 2 + 3 + 1 + (2 * 24 + 1) + 1 + 1
    # two threads (C-slowed): each sample steps every other cycle, two in flight
    for one in (ser, serv):
        two = one.replace(threads=2)
        assert two.latency == 2 * one.latency and two.period == one.period


def test_guard_resolution_and_widths():
    c = CordicConfig()
    assert 2 <= c.guard_bits <= 16
    assert CordicConfig(guard=3).guard_bits == 3
    s = c.schedule
    assert s.xw == c.width + s.headroom + s.guard
    # circular gain * sqrt(2) < 4 -> two integer bits of headroom suffice; the circular-rotation
    # unrolled PE takes the compensation's factor 1/2 at its input (prescale), which halves every
    # value before the remaining factors: gain * sqrt(2) / 2 < 2, one bit
    assert s.prescale == 1 and s.headroom == 1
    vec = c.replace(mode="vectoring").schedule
    assert vec.prescale == 0 and vec.headroom == 2
    assert c.replace(architecture="serial").schedule.prescale == 0
    # trimmed z widths shrink monotonically in a fixed-rotation unrolled PE
    zw = [op.z_width for op in s.ops if op.kind == "rot"]
    assert zw == sorted(zw, reverse=True) and zw[-1] < zw[0] < s.zw


def test_hyperbolic_extension_schedule():
    """Hu's negative-index iteration: angle atanh(3/4) first, gain sqrt(1 - (3/4)^2) extra."""
    base = CordicConfig(function="hyperbolic")
    ext = base.replace(hyperbolic_extension=1)
    first = ext.schedule.ops[0]
    assert first.kind == "rot" and first.negative and first.shift == 2
    assert first.angle["hyperbolic"] == round(math.atanh(0.75) * 2 ** ext.schedule.Fz)
    assert ext.gain() == pytest.approx(base.gain() * math.sqrt(1 - 0.75 ** 2), rel=1e-15)
    zl = ext.schedule.zlim["hyperbolic"] / 2 ** ext.schedule.Fz
    assert zl == pytest.approx(1.1181730 + math.atanh(0.75), abs=1e-5)
    a, b = ext.schedule.hyp_ratio
    assert 0.75 < a / b < math.tanh(zl)
    nocomp = dict(compensation="none")
    assert ext.replace(**nocomp).latency == base.replace(**nocomp).latency + 1


def test_cli_options_cover_correction_and_hyperbolic_extension():
    """--correction/--no-correction and --hyperbolic-extension reach the config; the default is
    the dataclass's, and a bad extension is a ValueError naming the option and its range."""
    parser = argparse.ArgumentParser()
    add_cordic_options(parser)
    default = {f.name: f.default for f in dataclasses.fields(CordicConfig)}
    assert config_from_args(parser.parse_args([])).correction is default["correction"]
    assert config_from_args(parser.parse_args(["--no-correction"])).correction is False
    assert config_from_args(parser.parse_args(["--correction"])).correction is True
    cfg = config_from_args(parser.parse_args(["--function", "hyperbolic", "--hyperbolic-extension", "1"]))
    assert cfg.hyperbolic_extension == 1
    with pytest.raises(ValueError, match="--hyperbolic-extension must be in 0..1, not 2"):
        config_from_args(parser.parse_args(["--hyperbolic-extension", "2"]))
