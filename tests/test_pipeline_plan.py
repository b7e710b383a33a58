"""The IK pipeline's plan and its shared rules (hdl.pipeline_plan): delay-line lengths, the edge
conversion and the switch operations.  Plans built from graphs are tested with the hardware in
tests/test_pipeline.py."""

import numpy as np
import pytest

from robocordic.hdl.fixed import FixedFormat
from robocordic.hdl.pipeline_plan import (SWITCH_OPS, SWITCH_PORTS, apply_switch, convert_code,
                                          tap_length)


def test_tap_length():
    assert [tap_length(b, 1) for b in range(5)] == [0, 1, 2, 3, 4]
    assert [tap_length(b, 4) for b in range(10)] == [0, 1, 1, 1, 1, 2, 2, 2, 2, 3]
    with pytest.raises(ValueError):
        tap_length(-1, 1)


def test_convert_code():
    a, b = FixedFormat(12, 8), FixedFormat(12, 6)
    code, ovf = convert_code(np.array([5, 6, 7, -5, -6, 2047]), a, b)
    # right shift by 2, round to nearest (ties up)
    assert code.tolist() == [1, 2, 2, -1, -1, 512] and not ovf.any()
    code, ovf = convert_code(np.array([3, 600, -512, -513]), b, a)
    assert code.tolist()[:3] == [12, a.wrap(2400), -2048] and ovf.tolist() == [False, True, False, True]




def test_apply_switch_table():
    x = np.array([3, -2, 5, 0])
    bit = np.array([0, 1, 1, 0])
    sign = np.array([-1, 4, 0, -7])
    assert set(SWITCH_PORTS) == set(SWITCH_OPS)
    assert apply_switch(("pass",), {"in": x}).tolist() == [3, -2, 5, 0]
    assert apply_switch(("neg",), {"in": x}).tolist() == [-3, 2, -5, 0]
    assert apply_switch(("neg_if", 1), {"in": x, "bit": bit}).tolist() == [3, 2, -5, 0]
    assert apply_switch(("neg_if", 0), {"in": x, "bit": bit}).tolist() == [-3, -2, 5, 0]
    assert apply_switch(("neg_if_negative",), {"in": x, "sign": sign}).tolist() == [-3, -2, 5, 0]
    assert apply_switch(("select",), {"in0": x, "in1": -10 * x, "bit": bit}).tolist() == [3, 20, -50, 0]
    with pytest.raises(ValueError, match="unknown operation"):
        apply_switch(("swap",), {"in": x}, "s")
