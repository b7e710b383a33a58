"""Configuration of the CORDIC processing element: the one definition that drives the RTL
(:mod:`robocordic.hdl.cordic`), the bit-exact model and the error bound (:mod:`robocordic.sim.bitexact.cordic`).

All derived numbers (internal widths, guard bits, the per-iteration schedule, latency, period) are
computed from a :class:`CordicConfig` by :mod:`robocordic.hdl.cordic_schedule`, once; the config's derived
properties (:attr:`CordicConfig.schedule`, ``latency``, ...) read that schedule, so this module sits
above :mod:`robocordic.hdl.cordic_schedule` and :mod:`robocordic.hdl.cordic_bound`, which see a config only through its
fields.  The function and mode names and codes live in :mod:`robocordic.hdl.cordic_functions` (re-exported
here).
"""

from dataclasses import dataclass, replace as _dc_replace

from robocordic.hdl.cordic_functions import FUNCTIONS, MODES, FUNCTION_CODE, MODE_CODE, M_OF
from robocordic.hdl.cordic_schedule import auto_iterations, build_schedule
from robocordic.hdl.errors import RobocordicError
from robocordic.hdl.fixed import FixedFormat

__all__ = ["CordicConfig", "FUNCTIONS", "MODES", "FUNCTION_CODE", "MODE_CODE", "M_OF",
           "ARCHITECTURES", "COMPENSATIONS", "ROUNDINGS", "FLOW_CONTROLS", "MAX_WIDTH"]

#: Widest PE word, bits.
MAX_WIDTH = 40
ARCHITECTURES = ("unrolled", "serial", "digit")
COMPENSATIONS = ("none", "multiply", "interleaved")
ROUNDINGS = ("nearest", "truncate")
#: Unrolled PE flow control, see :class:`CordicConfig` ``flow_control``.
FLOW_CONTROLS = ("credit", "stall", "none")


def _check_int(name, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise RobocordicError(f"CordicConfig {name} must be an integer in {lo}..{hi}, not {value!r}")


def _check_choice(name, value, choices):
    if value not in choices:
        raise RobocordicError(f"CordicConfig {name} must be one of {', '.join(map(repr, choices))}, "
                         f"not {value!r}")


@dataclass(frozen=True)
class CordicConfig:
    """Parameters of one CORDIC PE (frozen, validated on construction: a field outside its range
    raises :class:`~robocordic.hdl.errors.RobocordicError`, a ``ValueError``).

    Parameters
    ----------
    width : int
        Bits of the x, y, z ports, two's complement, 8..40 (default 24).
    frac : int
        Fraction bits of x, y and z, 1..``width - 3`` (at least 3 integer bits so that +-pi fits z;
        default 20: the ports are Q4.20).  Angles are in radians, ``z = round(angle * 2**frac)``.
    iterations : int or None
        Number of distinct shift amounts of the micro-rotations, 4..``frac + guard + 8`` (with
        ``guard=None`` the limit takes guard = 16).
        Circular and linear use shifts 0..iterations-1, hyperbolic 1..iterations plus the repeated
        iterations 4, 13, 40, ... (so hyperbolic has a few more micro-rotations).  ``None``
        (default) picks the smallest count whose residual-angle contribution to the error bound
        is at most 1/8 LSB for every function and mode of the PE (:attr:`n_iterations`): about
        ``frac + 4`` in vectoring, ``frac + 7`` in rotation without ``correction`` and only about
        ``frac / 2 + 4`` in rotation with it (the residual is rotated away to first order, so
        what remains is its square) -- 24, 27 and 14 for the default 24-bit Q4.20 format.
    guard : int or None
        Extra fraction bits of the internal x/y datapath, 1..16; ``None`` (default) picks the smallest value
        whose rounding contribution to the error bound is at most 1/4 LSB.
    function : str
        ``"circular"`` (m = 1), ``"linear"`` (m = 0), ``"hyperbolic"`` (m = -1) fixed at elaboration,
        or ``"runtime"``: a 2-bit ``function`` input field (codes in :data:`FUNCTION_CODE`).
    mode : str
        ``"rotation"`` (drive z to 0), ``"vectoring"`` (drive y to 0), or ``"runtime"``: a 1-bit
        ``mode`` input field (0 rotation, 1 vectoring).
    architecture : str
        ``"unrolled"`` (one pipeline stage per ``stages_per_register`` micro-rotations, one sample
        per cycle), ``"serial"`` (word-serial: one shift-add datapath) or ``"digit"`` (k =
        ``rotations_per_clock`` micro-rotation units in a chain: one sample every
        ``ceil(n / k)`` cycles).
    stages_per_register : int
        Unrolled only: micro-rotations (or compensation steps) per register stage, 1..8
        (default 1).
    compensation : str
        ``"none"`` (x, y leave scaled by the gain :meth:`gain`), ``"multiply"`` (constant multiply by
        1/K after the iterations) or ``"interleaved"`` (the paper's normalisation factors
        (1 + gamma_i 2^-i), eq. 10/11, gamma_i in {-1, 0, 1} chosen offline).  ``"multiply"`` has
        two forms (:func:`robocordic.hdl.cordic_schedule.build_schedule` picks one):

        * product form: 1/K as a product of a few trailing factors (1 + g 2^-k), ``x += g (x >> k)``
          (``ScaleOp``, eq. 10), no copy of the source -- the unrolled PE (one carry chain per
          coordinate and factor; 6 factors and a factor 1/2 taken at the input,
          ``CordicSchedule.prescale``, for circular rotation at 24 bits) and the serial PE with a
          fixed ``function`` (one slot pair per factor; 7 factors for circular rotation at 24 bits);
        * CSD form: a canonic-signed-digit sum of shifted terms of the source (``CsdOp``, one slot
          each) -- the serial PE with ``function="runtime"``, whose CSD terms (11 at 24 bits) are
          fewer than the union of the functions' factors.

        A linear-only PE (K = 1) has nothing to compensate.
    rounding : str
        ``"nearest"`` (round half up) or ``"truncate"`` (floor) of every shifted term and the outputs.
    hyperbolic_extension : int
        Negative-index hyperbolic iterations (Hu, 1991), 0 or 1, executed before the standard
        ones: ``x += sigma (y - y 2^-2)``, ``y += sigma (x - x 2^-2)``, angle atanh(3/4).  It widens
        the hyperbolic domain from |z| <= 1.118 to 2.091 rad (rotation) and from |y/x| <= 25/32 to
        247/256 = 0.965 (vectoring), at the cost of one stage, two adders and 2 more headroom bits
        (the gain drops to 0.548).  More negative-index iterations (|z| <= 3.4, 5.2, ...) would
        need 1/K > 2, i.e. left shifts in the compensation, which the serial datapath lacks.
    flow_control : str
        Unrolled PE back-pressure.  ``"credit"``: the pipeline registers have no clock enable (it
        never stalls); results enter an output FIFO for ``latency + 1`` results and ``i.ready``
        is low while every FIFO entry is spoken for (a credit counter, no combinational path from
        ``o.ready``); up to 32 entries the FIFO is read combinationally (no extra cycle), deeper
        ones through a register (one more cycle of latency).  ``"stall"``: one global clock enable
        ``o.ready | ~o.valid`` on every pipeline register, ``i.ready`` is that signal (smallest,
        but the enable fans out to every flip-flop and ``o.ready`` reaches ``i.ready``
        combinationally).  ``"none"``: no back-pressure (``always_ready`` streams, like the
        "NonBlocking" mode of Xilinx' CORDIC IP): a sample enters every cycle it is valid and the
        consumer must take every result the cycle it is valid.  The serial PE handshakes by its
        FSM: ``"credit"`` and ``"stall"`` are the same circuit there, ``"none"`` is refused.
    correction : bool
        Rotation mode: after the micro-rotations, rotate by the residual angle z_n to first order
        (``x -= m z_n y``, ``y += z_n x``, two small multipliers of ~8 x 12 bits), removing the
        ``A * 2^-(iterations-1)`` residual term from the error (about 1 LSB at 24 bits).
    threads : int
        Serial and digit PEs: samples in flight, 1 or 2.  With 2 the serial PE is C-slowed (:mod:`robocordic.hdl.cslow`):
        two samples interleaved cycle by cycle, every register of the PE twice (a ring), the
        adders' results registered (the loop adder -> shift operand / next base, one cycle with
        one thread, gets a register in the middle).  Each sample takes ``2 L`` cycles
        (:attr:`latency`, ``L`` the one-thread latency) and the PE takes a sample every ``L``
        cycles on average (:attr:`period`): the same samples per cycle at a higher clock, for
        every flip-flop twice and a select per conditionally written bit (the 24-bit PE: 1.7x the
        cells, 203-214 against 177 MHz alone on ECP5-85).  Results leave in the order the samples
        came.  Digit PE: each unit's shifter and adder in separate cycles, two samples per unit
        a cycle apart (:mod:`robocordic.hdl.cordic_digit`); the same period, two samples of one
        parity ``2 period`` cycles apart, latency ``n + 1`` cycles longer.
    rotations_per_clock : int
        ``architecture="digit"`` only: micro-rotations the PE retires per clock, k = 1 .. n (n the
        PE's micro-rotations, :attr:`n_loop`; default 1).  The PE is a chain of k micro-rotation
        units, each with its own barrel shifter, between the unrolled PE's fold / normalisation
        and its compensation / correction / output stages; a sample spends up to
        ``ceil(n / k)`` cycles in each unit, so a new sample is accepted every :attr:`period` =
        ``ceil(n / k)`` cycles (any spacing of at least that), and ``latency`` is the unrolled
        PE's (vectoring: one more, the normalisation in two stages).  The integers are the unrolled PE's (the same ops); only in a fixed-rotation PE do
        z's register widths differ (one width per unit, :func:`robocordic.hdl.cordic_schedule.digit_groups`),
        which changes nothing but outputs flagged ``invalid``.  k = n is the unrolled pipeline.
    """

    width: int = 24
    frac: int = 20
    iterations: int | None = None
    guard: int | None = None
    function: str = "circular"
    mode: str = "rotation"
    architecture: str = "unrolled"
    stages_per_register: int = 1
    compensation: str = "multiply"
    rounding: str = "nearest"
    correction: bool = True
    hyperbolic_extension: int = 0
    flow_control: str = "credit"
    threads: int = 1
    rotations_per_clock: int = 1

    def __post_init__(self):
        _check_int("width", self.width, 8, MAX_WIDTH)
        _check_int("frac", self.frac, 1, self.width - 3)
        if self.guard is not None:
            _check_int("guard", self.guard, 1, 16)
        g = 16 if self.guard is None else self.guard
        if self.iterations is not None:
            _check_int("iterations", self.iterations, 4, self.frac + g + 8)
        _check_choice("function", self.function, FUNCTIONS + ("runtime",))
        _check_choice("mode", self.mode, MODES + ("runtime",))
        _check_choice("architecture", self.architecture, ARCHITECTURES)
        _check_int("stages_per_register", self.stages_per_register, 1, 8)
        _check_choice("compensation", self.compensation, COMPENSATIONS)
        _check_choice("rounding", self.rounding, ROUNDINGS)
        _check_int("hyperbolic_extension", self.hyperbolic_extension, 0, 1)
        _check_choice("flow_control", self.flow_control, FLOW_CONTROLS)
        if self.flow_control == "none" and self.architecture not in ("unrolled", "digit"):
            raise RobocordicError("CordicConfig flow_control='none' needs architecture='unrolled' or 'digit' "
                             "(a serial PE cannot take a sample every cycle); use 'credit' or 'stall'")
        _check_int("threads", self.threads, 1, 2)
        if self.threads != 1 and self.architecture not in ("serial", "digit"):
            raise RobocordicError(f"CordicConfig threads={self.threads} needs architecture='serial' or "
                             "'digit' (an unrolled PE takes a sample every cycle already); use threads=1")
        if not isinstance(self.correction, bool):
            raise RobocordicError(f"CordicConfig correction must be True or False, not {self.correction!r}")
        self._check_digit()

    def _check_digit(self):
        """``rotations_per_clock`` and the fields the digit PE cannot honour."""
        k, arch = self.rotations_per_clock, self.architecture
        if isinstance(k, bool) or not isinstance(k, int) or k < 1:
            raise RobocordicError(f"CordicConfig rotations_per_clock must be an integer >= 1, not {k!r}")
        if arch != "digit":
            if k != 1:
                raise RobocordicError(f"CordicConfig rotations_per_clock={k} needs architecture='digit' "
                                      f"(architecture {arch!r} has no such dial); use 1")
            return
        if self.compensation == "interleaved":
            raise RobocordicError("CordicConfig compensation='interleaved' needs architecture 'unrolled' or "
                                  "'serial' (the digit PE loops over consecutive micro-rotations only); "
                                  "use 'multiply' or 'none'")
        if self.stages_per_register != 1:
            raise RobocordicError(f"CordicConfig stages_per_register={self.stages_per_register} applies to "
                                  "architecture='unrolled'; the digit PE sets its rate by rotations_per_clock")
        n = self.n_loop
        if k > n:
            raise RobocordicError(f"CordicConfig rotations_per_clock must be an integer in 1..{n} (the "
                                  f"micro-rotations of this PE), not {k}")

    # ---------------------------------------------------------------------------------------------

    def replace(self, **changes):
        """A copy with some fields changed (validated again)."""
        return _dc_replace(self, **changes)

    @property
    def fmt(self):
        """:class:`robocordic.hdl.fixed.FixedFormat` of the x, y, z ports."""
        return FixedFormat(self.width, self.frac)

    @property
    def functions(self):
        """Functions this PE implements (all three when runtime-selected)."""
        return FUNCTIONS if self.function == "runtime" else (self.function,)

    @property
    def modes(self):
        """Modes this PE implements (both when runtime-selected)."""
        return MODES if self.mode == "runtime" else (self.mode,)

    @property
    def schedule(self):
        """The derived :class:`robocordic.hdl.cordic_schedule.CordicSchedule` (cached)."""
        return build_schedule(self)

    @property
    def n_iterations(self):
        """Resolved number of micro-rotation shift amounts (``iterations`` or the automatic
        choice, see the class docstring)."""
        if self.iterations is not None:
            return self.iterations
        return auto_iterations(self)

    @property
    def n_loop(self):
        """Micro-rotations a digit PE's units run (all but Hu's negative-index one, which runs in
        a stage of its own before them): the largest ``rotations_per_clock``.  Defined for every
        architecture (the count of the unrolled PE with the same fields)."""
        twin = self if self.architecture == "unrolled" else self.replace(
            architecture="unrolled", rotations_per_clock=1, threads=1,
            compensation="none" if self.compensation == "interleaved" else self.compensation)
        return sum(op.kind == "rot" and not op.negative for op in twin.schedule.ops)

    @property
    def guard_bits(self):
        """Resolved guard bits of the internal x/y datapath."""
        return self.schedule.guard

    @property
    def latency(self):
        """Clock cycles from the input handshake to output valid (output ready)."""
        return self.schedule.latency

    @property
    def period(self):
        """Clock cycles between accepted samples at full rate (1 unrolled, ops + 2 serial; with
        ``threads = 2`` the average: the two threads take one sample each per ``latency``;
        ``ceil(n_loop / rotations_per_clock)`` digit)."""
        return self.schedule.period

    def gain(self, function=None):
        """Gain K_m of the micro-rotations of ``function`` (eq. 6: prod sqrt(1 + m 2^-2s)).

        This is the scale of x, y outputs when ``compensation == "none"``; with compensation the
        outputs are scaled by :meth:`output_scale` (1 up to the quantisation of 1/K).
        """
        function = self._one("function", function)
        return self.schedule.gain[function]

    def output_scale(self, function=None):
        """Nominal scale of the x, y outputs relative to the contract: K for ``none``, else 1."""
        function = self._one("function", function)
        return self.gain(function) if self.compensation == "none" else 1.0

    def resolve(self, function=None, mode=None):
        """The ``(function, mode)`` a call is about: the config's own when fixed, else the given
        one (required for a runtime-selected function / mode), checked against what the PE has."""
        return self._one("function", function), self._one("mode", mode)

    def _one(self, name, value):
        if value is None:
            if getattr(self, name) == "runtime":
                raise RobocordicError(f"{name} must be given for a runtime-{name} CordicConfig")
            value = getattr(self, name)
        allowed = getattr(self, name + "s")
        if value not in allowed:
            raise RobocordicError(f"{name} must be one of {allowed}, not {value!r}")
        return value
