"""hdl.fixed: the conversion errors name the value as a plain number and the format's range."""

import numpy as np
import pytest

from robocordic.hdl.fixed import FixedFormat


def test_to_int_names_the_first_value_outside_as_a_plain_number():
    fmt = FixedFormat(8, 4)                      # Q4.4: [-8, 7.9375]
    assert fmt.to_int(np.array([-8.0, 7.9375])).tolist() == [-128, 127]
    with pytest.raises(ValueError) as exc:
        fmt.to_int(np.array([1.0, 100.0, -50.0]), name="pose field px")
    assert str(exc.value) == "pose field px = 100.0 is outside the range of Q4.4 [-8.0, 7.9375]"
    with pytest.raises(ValueError, match="x contains NaN"):
        fmt.to_int(np.array([np.nan]), name="x")


def test_holds_is_exactly_what_to_int_converts():
    fmt = FixedFormat(8, 4)                      # Q4.4: codes -128..127, LSB 1/16
    half = 1 / 32
    values = np.array([-8.0, -8.0 - half + 1e-9, -8.0 - half, 7.9375, 7.9375 + half - 1e-9,
                       7.9375 + half, 0.0, np.inf, -np.inf, np.nan])
    expected = [True, True, False, True, True, False, True, False, False, False]
    assert fmt.holds(values).tolist() == expected
    for v, ok in zip(values, expected):
        if ok:
            fmt.to_int(v)
        else:
            with pytest.raises(ValueError):
                fmt.to_int(v)
