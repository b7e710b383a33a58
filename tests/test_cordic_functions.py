"""hdl.cordic_functions: names, runtime codes, m and the micro-rotation angles."""

import math

from robocordic.hdl import cordic_config
from robocordic.hdl.cordic_functions import FUNCTIONS, FUNCTION_CODE, M_OF, MODES, MODE_CODE, micro_angle
from robocordic.hdl.cordic_config import CordicConfig


def test_codes_follow_the_order_of_the_names():
    assert FUNCTIONS == ("circular", "linear", "hyperbolic") and MODES == ("rotation", "vectoring")
    assert [FUNCTION_CODE[f] for f in FUNCTIONS] == [0, 1, 2]
    assert [MODE_CODE[m] for m in MODES] == [0, 1]
    assert M_OF == {"circular": 1, "linear": 0, "hyperbolic": -1}


def test_config_re_exports_the_same_objects():
    for name in ("FUNCTIONS", "MODES", "FUNCTION_CODE", "MODE_CODE", "M_OF"):
        assert getattr(cordic_config, name) is globals()[name]


def test_micro_angles():
    for s in range(0, 30):
        assert micro_angle("circular", s) == math.atan(2.0 ** -s)
        assert micro_angle("linear", s) == 2.0 ** -s
    for s in range(1, 30):
        assert micro_angle("hyperbolic", s) == math.atanh(2.0 ** -s)
    assert micro_angle("hyperbolic", 2, negative=True) == math.atanh(0.75)


def test_schedule_angle_constants_are_the_quantised_micro_angles():
    cfg = CordicConfig(function="runtime", mode="runtime", hyperbolic_extension=1)
    s = cfg.schedule
    for op in s.ops:
        if op.kind != "rot":
            continue
        for f, code in op.angle.items():
            assert code == round(micro_angle(f, op.shift, op.negative) * (1 << s.Fz))
