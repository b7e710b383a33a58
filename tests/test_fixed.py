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
