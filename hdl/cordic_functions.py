"""The CORDIC coordinate systems and modes: their names, runtime codes, the parameter m and the
micro-rotation angles.

The bottom of the PE's configuration layers: :mod:`robocordic.hdl.cordic_bound`, :mod:`robocordic.hdl.cordic_schedule`
and :mod:`robocordic.hdl.cordic_config` (above them, in that order) import these definitions.
"""

import math

__all__ = ["FUNCTIONS", "MODES", "FUNCTION_CODE", "MODE_CODE", "M_OF", "micro_angle"]

#: CORDIC coordinate systems, in the order of their 2-bit runtime code (m = 1, 0, -1).
FUNCTIONS = ("circular", "linear", "hyperbolic")
#: Modes, in the order of their 1-bit runtime code.
MODES = ("rotation", "vectoring")
#: Runtime code of each function (payload field ``function``) and mode (payload field ``mode``).
FUNCTION_CODE = {f: i for i, f in enumerate(FUNCTIONS)}
MODE_CODE = {m: i for i, m in enumerate(MODES)}
#: The coordinate-system parameter m of the paper's eq. (5)-(8).
M_OF = {"circular": 1, "linear": 0, "hyperbolic": -1}


def micro_angle(function, s, negative=False):
    """Angle (radians, exact float) of the micro-rotation with shift ``s`` of ``function``:
    atan(2^-s), 2^-s or atanh(2^-s); ``negative``: Hu's negative-index hyperbolic iteration,
    atanh(1 - 2^-s)."""
    if negative:
        return math.atanh(1 - 2.0 ** -s)
    if function == "circular":
        return math.atan(2.0 ** -s)
    if function == "linear":
        return 2.0 ** -s
    return math.atanh(2.0 ** -s)
