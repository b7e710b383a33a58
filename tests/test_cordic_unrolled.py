"""hdl.cordic_unrolled: the stage plan's pieces the builder decides by itself (the PE's values
against the bit-exact model are in test_cordic_rtl and test_cordic_flow)."""

from amaranth.back import rtlil
from amaranth.hdl import Const, Value

from robocordic.hdl.cordic import CordicPE
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.cordic_unrolled import dsp_products, stored_fields


def test_stored_fields_leave_out_the_outputs_that_are_zero_by_contract():
    assert stored_fields(CordicConfig()) == ["x", "y", "invalid"]
    assert stored_fields(CordicConfig(mode="vectoring")) == ["x", "z", "invalid"]
    assert stored_fields(CordicConfig(mode="runtime")) == ["x", "y", "z", "invalid"]


def test_correction_products_on_multipliers_when_they_fit():
    s = CordicConfig().schedule
    starts = [stage for stage in s.stages if dsp_products(s, stage)]
    assert len(starts) == 1
    assert s.ops[starts[0][0]].kind == "corr" and s.ops[starts[0][0]].part == "mul"
    plain = CordicConfig(correction=False).schedule
    assert not any(dsp_products(plain, stage) for stage in plain.stages)


def test_one_register_stage_per_schedule_stage():
    """Every stage before the output's ends in a register stage with a valid bit; with a stall
    enable (no FIFO) the latency is the number of stages."""
    for kw in (dict(mode="vectoring"), dict(stages_per_register=3, flow_control="stall")):
        cfg = CordicConfig(width=12, frac=8, iterations=12, **kw)
        pe = CordicPE(cfg)
        text = rtlil.convert(pe, ports=_ports(pe), emit_src=False)
        n = len(cfg.schedule.stages)
        assert all(f"st{k}_valid" in text for k in range(n - 1))
        assert f"st{n - 1}_valid" not in text
        if cfg.flow_control == "stall":
            assert cfg.latency == n


def _ports(pe):
    return [Value.cast(v) for _, _, v in pe.signature.flatten(pe) if not isinstance(v, Const)]
