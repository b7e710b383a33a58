"""The CORDIC processing element (Amaranth component), unrolled or word-serial.

Both architectures execute the op sequence of :class:`robocordic.hdl.cordic_schedule.CordicSchedule`, which
the bit-exact model :func:`robocordic.sim.bitexact.cordic.cordic_model` executes too; see that schedule's
docstring for the dataflow (fold, normalise, micro-rotations, compensation, output).

:class:`CordicPE` is the component (its signature and derived properties); its ``elaborate``
delegates to :func:`robocordic.hdl.cordic_unrolled.build_unrolled` or :func:`robocordic.hdl.cordic_serial.build_serial`,
which share the datapath of :mod:`robocordic.hdl.cordic_datapath`.
"""

from amaranth.hdl import signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from robocordic.hdl.cordic_digit import build_digit, loop_lut_estimate
from robocordic.hdl.cordic_serial import build_serial
from robocordic.hdl.cordic_unrolled import build_unrolled
from robocordic.hdl.cordic_schedule import digit_credits


__all__ = ["CordicPE", "input_layout", "output_layout"]


def input_layout(config):
    """``lib.data.StructLayout`` of the input payload: ``x``, ``y``, ``z`` (``signed(width)``),
    plus ``function`` (``unsigned(2)``) and ``mode`` (``unsigned(1)``) when runtime-selected."""
    fields = {"x": signed(config.width), "y": signed(config.width), "z": signed(config.width)}
    if config.function == "runtime":
        fields["function"] = unsigned(2)
    if config.mode == "runtime":
        fields["mode"] = unsigned(1)
    return data.StructLayout(fields)


def output_layout(config):
    """``lib.data.StructLayout`` of the output payload: ``x``, ``y``, ``z`` (``signed(width)``)
    and ``invalid`` (``unsigned(1)``)."""
    return data.StructLayout({"x": signed(config.width), "y": signed(config.width),
                              "z": signed(config.width), "invalid": unsigned(1)})


class CordicPE(wiring.Component):
    """CORDIC processing element: ``(x, y, z)`` in, the rotated (rotation mode) or vectored
    (vectoring mode) ``(x, y, z)`` out, in the coordinate system of ``config.function``.

    Every coordinate is fixed point ``Q(w-f).f`` two's complement, ``w = config.width`` bits of
    which ``f = config.frac`` are fraction bits (the integer ``v`` means ``v / 2**f``; the default
    24-bit format is Q4.20, range [-8, 8)).  The angle z is in radians (circular: the angle;
    hyperbolic: the hyperbolic angle, i.e. the argument of cosh / sinh; linear: the
    multiplier / quotient ``z`` of ``y + x z`` / ``y / x``), encoded like x and y: ``round(angle
    * 2**f)``.  Rotation accepts ``|z| <= zlim`` (the schedule's convergence limit: about 1.74
    rad circular, 2 linear, 1.12 hyperbolic), circular ``|z| <= pi + zlim`` (the fold rotates by
    pi first); beyond it the result is flagged ``invalid``.

    The contract (:mod:`robocordic.sim.golden.cordic`; the bit-exact model is :mod:`robocordic.sim.bitexact.cordic`):

    =========== ========== ============================================================
    function    mode       (x, y, z) out
    =========== ========== ============================================================
    circular    rotation   (x cos z - y sin z,  x sin z + y cos z,  0)
    circular    vectoring  (sqrt(x^2 + y^2),    0,                  z + atan2(y, x))
    linear      rotation   (x,                  y + x z,            0)
    linear      vectoring  (x,                  0,                  z + y / x)
    hyperbolic  rotation   (x cosh z + y sinh z, x sinh z + y cosh z, 0)
    hyperbolic  vectoring  (sqrt(x^2 - y^2),    0,                  z + atanh(y / x))
    =========== ========== ============================================================

    x and y are scaled by :meth:`robocordic.hdl.cordic_config.CordicConfig.output_scale` (1 with gain
    compensation, the gain K with ``compensation="none"``); the outputs that are 0 by contract
    (y in vectoring, z in rotation) are driven 0.  The error bound is
    :func:`robocordic.hdl.cordic_bound.error_bound` output LSB.

    Parameters
    ----------
    config : :class:`robocordic.hdl.cordic_config.CordicConfig`
        Formats, function, mode, architecture, compensation, rounding, flow control and threads.
    sub_in_adder : bool
        Serial PE only: apply the direction in the adder (the ECP5 structure: CCU2C carry cells
        with the XOR inside) also when elaborated without an ECP5 platform, so that a simulation
        runs that structure.  Default ``False`` (chosen by the platform: ECP5 uses it).
    cell_instances : bool
        Serial PE on ECP5 only (``threads=1``): the select copies as ``TRELLIS_FF`` instances
        (:func:`robocordic.hdl.ecp5.register_copies`) and the shifter levels as LUT4 + PFUMX instances
        (:func:`robocordic.hdl.ecp5.mux4`).  Default ``False``: the PE alone runs faster with them, but
        inside the IK pipeline the instances keep logic that Yosys would fold away, and the
        pipeline is larger and slower.

    Members
    -------
    i : ``In(stream.Signature(data.StructLayout({...})))``
        Input stream (:func:`input_layout`), ``always_ready`` with ``flow_control="none"``.
        Payload fields:

        * ``x``, ``y``, ``z`` : ``signed(width)``, Q(width-frac).frac two's complement (z in
          radians, see above);
        * ``function`` : ``unsigned(2)``, only with ``config.function == "runtime"``: 0
          circular, 1 linear, 2 hyperbolic, 3 (reserved: the result is flagged ``invalid``);
        * ``mode`` : ``unsigned(1)``, only with ``config.mode == "runtime"``: 0 rotation,
          1 vectoring.
    o : ``Out(stream.Signature(data.StructLayout({...})))``
        Output stream (:func:`output_layout`), ``always_ready`` with ``flow_control="none"``.
        Payload fields:

        * ``x``, ``y``, ``z`` : ``signed(width)``, the same format as the input;
        * ``invalid`` : ``unsigned(1)``, 1 when the input is outside the domain (rotation
          ``|z|`` beyond the convergence limit, vectoring ratio out of range, the zero vector),
          or an output overflowed: x, y, z are then meaningless.

    Digit (``architecture="digit"``, :mod:`robocordic.hdl.cordic_digit`): the unrolled PE's stages
    around a chain of ``rotations_per_clock`` micro-rotation units; ``i.ready`` also waits until
    ``period`` cycles have passed since the last accepted sample (``threads=2``: ``2 period``
    since the last of the same cycle parity; with ``flow_control="none"`` the producer must keep
    that spacing itself); flow control otherwise as unrolled.

    Flow control: unrolled -- ``config.flow_control``: ``"credit"`` (default; the pipeline never
    stalls, results wait in an output FIFO, ``i.ready`` from a credit register), ``"stall"`` (one
    global enable ``o.ready | ~o.valid``, which is ``i.ready``) or ``"none"``; one sample per
    cycle.  Serial -- a new sample is accepted when the datapath is idle or its result is being
    taken; with ``config.threads == 2`` two samples are in flight (:mod:`robocordic.hdl.cslow`), results in
    the order the samples came.

    Attributes
    ----------
    config : :class:`robocordic.hdl.cordic_config.CordicConfig`
    sub_in_adder, cell_instances : bool
        The constructor's keywords.
    latency : int
        Clock cycles from the input handshake to ``o.valid`` (``config.latency``).
    period : int
        Clock cycles between accepted samples at full rate (``config.period``: 1 unrolled,
        ``ceil(n / rotations_per_clock)`` digit).
    loop_lut_estimate : int or None
        Digit PE: estimated LUT positions of its micro-rotation units.
    credits : int
        Samples the unrolled or digit credit PE may hold (0 otherwise).
    """

    def __init__(self, config, *, sub_in_adder=False, cell_instances=False):
        self.config = config
        self.sub_in_adder = bool(sub_in_adder)
        self.cell_instances = bool(cell_instances)
        free = config.flow_control == "none"
        super().__init__({
            "i": In(stream.Signature(input_layout(config), always_ready=free)),
            "o": Out(stream.Signature(output_layout(config), always_ready=free)),
        })

    @property
    def credits(self):
        """Samples the PE may hold, in flight or in its output FIFO (``flow_control="credit"``,
        unrolled or digit; else 0): :func:`robocordic.hdl.cordic_schedule.digit_credits`."""
        cfg = self.config
        if cfg.architecture == "serial" or cfg.flow_control != "credit":
            return 0
        return digit_credits(cfg.latency, cfg.period, cfg.threads)

    @property
    def latency(self):
        """Clock cycles from the input handshake to ``o.valid``."""
        return self.config.latency

    @property
    def period(self):
        """Clock cycles between accepted samples at full rate."""
        return self.config.period

    @property
    def loop_lut_estimate(self):
        """Digit PE: estimated ECP5 LUT positions of its micro-rotation units, the part that
        ``rotations_per_clock`` changes (:func:`robocordic.hdl.cordic_digit.loop_lut_estimate`);
        None for the other architectures."""
        if self.config.architecture != "digit":
            return None
        return loop_lut_estimate(self.config)

    def elaborate(self, platform):
        if self.config.architecture == "unrolled":
            return build_unrolled(self, platform)
        if self.config.architecture == "digit":
            return build_digit(self, platform)
        return build_serial(self, platform)
