"""gen.timing: late register inputs from a nextpnr detailed timing report (a hand-made report:
the arrival pairs, ports and names are nextpnr's forms, the expected counts worked out by hand)."""

import pytest

from robocordic.gen.timing import late_endpoints, register_name


def _net(driver, *sinks):
    return {"driver": driver, "port": "F", "net": driver + "_net",
            "endpoints": [{"cell": c, "port": p, "delay": [a - 1.0, a], "event": "posedge clk"}
                          for c, p, a in sinks]}


REPORT = {"detailed_net_timings": [
    # x's bits 0, 1 and its ring stage: one register, 3 late pins (the latest 7.5 ns)
    _net("design.pe_a.sum_LUT4_Z", ("design.pe_a.x_t1_TRELLIS_FF_Q", "DI", 7.0),
         ("design.pe_a.x_t1_TRELLIS_FF_Q_1", "M", 7.5), ("design.pe_a.x_TRELLIS_FF_Q_2", "CE", 6.9),
         ("design.pe_a.x_TRELLIS_FF_Q_3", "DI", 6.0)),                       # on time
    # a register_copies instance flip-flop, an LSR pin (the reset: not counted), a RAM write pin
    _net("design.flag_c0_0_ff0", ("design.buf.stage_c1_0_ff0", "M", 8.0),
         ("design.buf.stage_TRELLIS_FF_Q", "LSR", 12.0),
         ("design.fifo.storage0.0.1$DPR16X4", "WAD1", 6.8)),
    # the I/O shell's own register (outside "design.") and a LUT's input (not an endpoint)
    _net("load_LUT4_Z", ("shift_out_TRELLIS_FF_Q_4", "DI", 15.0),
         ("design.pe_a.q_LUT4_Z", "A", 9.0)),
    # a register straight from an input pin: never counted
    _net("serial_in$tr_io", ("design.i__payload.a_TRELLIS_FF_Q", "M", 6.9)),
]}


def test_late_endpoints_count_group_and_exclude():
    r = late_endpoints(REPORT, 6.667)
    assert r["count"] == 6 and r["outside"] == 1
    by = {g["register"]: g for g in r["registers"]}
    # (a copy keeps its index: copies are registers of their own; the LSR pin is not counted)
    assert set(by) == {"design.pe_a.x", "design.buf.stage_c1_0", "design.fifo.storage0.0.1",
                       "shift_out"}
    assert by["design.pe_a.x"] == {"register": "design.pe_a.x", "count": 3, "worst_ns": 7.5,
                                   "driver": "design.pe_a.sum"}
    assert by["design.buf.stage_c1_0"]["count"] == 1
    assert by["design.buf.stage_c1_0"]["driver"] == "design.flag_c0_0"
    assert r["registers"][0]["register"] == "design.pe_a.x"          # most endpoints first
    inside = late_endpoints(REPORT, 6.667, inside="design.")
    assert inside["count"] == 5 and inside["outside"] == 2
    assert [g["register"] for g in late_endpoints(REPORT, 6.667, top=1)["registers"]] == \
        ["design.pe_a.x"]
    assert late_endpoints(REPORT, 7.9)["count"] == 2                 # 8.0 and the shell's 15.0
    assert late_endpoints(REPORT, 20.0)["count"] == 0


def test_later_than_the_achieved_period_is_an_input_path():
    """With the report's ``fmax``, a pin later than the slowest clock's achieved period (140 MHz:
    7.14 ns) cannot be on a register-to-register path (a reset pin through a LUT): outside."""
    report = {"fmax": {"clk": {"achieved": 140.0, "constraint": 150}}, "detailed_net_timings": [
        _net("design.pe.i__payload_TRELLIS_FF_Q_48_DI_LUT4_Z",
             ("design.pe.i__payload_TRELLIS_FF_Q_48", "DI", 12.25)),
        _net("design.pe.sum_LUT4_Z", ("design.pe.x_TRELLIS_FF_Q", "DI", 7.1))]}
    r = late_endpoints(report, 6.667, inside="design.")
    assert (r["count"], r["outside"]) == (1, 1)
    assert [g["register"] for g in r["registers"]] == ["design.pe.x"]


def test_register_names():
    assert register_name("design.pe_a.x_t1_TRELLIS_FF_Q_3") == "design.pe_a.x"
    assert register_name("design.pe_a.neg_t_ccu17$CCU2_COMB0") == "design.pe_a.neg_t_ccu17"
    assert register_name("design.$signal$15_TRELLIS_FF_Q_5") == "design.$signal$15"
    assert register_name("design.at_phase0_c6_0_ff0") == "design.at_phase0_c6_0"
    assert register_name("design.x_TRELLIS_FF_Q_DI_PFUMX_Z_BLUT_LUT4_Z") == "design.x"


def test_report_without_detailed_timings_is_refused():
    with pytest.raises(ValueError, match="--detailed-timing-report"):
        late_endpoints({"fmax": {}}, 6.667)
