"""Instruction set and program image of the SIMD array (one source of truth for RTL, model and generator).

The array has ``P`` lanes (PEs).  Every lane sees the same register *addresses*; an address space
per lane holds, in order,

- ``n_const`` read-only constants (a per-lane ROM: robot parameters, 0, 1, ...),
- ``n_inputs`` input registers, written when the array accepts a sample (``q``-derived values),
- ``n_temps`` working registers.

One instruction is one clock cycle with two slots that issue together in every lane: a
multiply-accumulate (the *MAC slot*) and an addition (the *ADD slot*, an adder beside the MAC)::

    # MAC slot
    a'   = reg[route(lane)][a]                 # operand a arrives through the shuffle network
    p    = (a' * reg[b] << pshl) >> pshr       # W x W -> 2W bits, aligned to the accumulator
    base = 0 | acc | (+-reg[c] << cshl)        # acc_src = ZERO | ACC | C (sign: cneg)
    acc  = base +- p                           # sign: neg;  accumulator of acc_width bits
    if wb:  reg[rd] = mask[lane] ? round(acc >> rsh) : reg[c]
    # ADD slot (its own network for operand x)
    x'   = reg[add_route(lane)][add_x]
    if add_wb:  reg[add_rd] = add_mask[lane] ? x' + (add_y_en ? reg[add_y] : 0) : reg[add_y]

With one format ``Q(I, F)`` for every register (the default) ``pshl = pshr = 0`` and
``cshl = rsh = F``: products have ``2F`` fraction bits and so has the accumulator.  With formats per
quantity (register ``r`` holding ``F_r`` fraction bits) the generator chooses a fraction position
``F_acc`` per MAC chain and sets ``pshl - pshr = F_acc - F_a - F_b``, ``cshl = F_acc - F_c``,
``rsh = F_acc - F_rd`` (``>> pshr`` floors: it drops bits far below the result's LSB).
``round`` is round-half-up (add ``2**(rsh-1)`` then shift right arithmetically); a result that does
not fit ``W`` bits in an enabled lane (either slot), or an accumulator value that does not fit
``acc_width`` bits, sets the sticky overflow flag (the register keeps the wrapped value, as hardware
does).  Disabled lanes write operand ``c`` / ``add_y`` instead (a
*merge*): that is how a boundary lane gets its boundary value (``z_0``, ``f_{n+1}``) and a doubling
lane without a partner keeps its value, with no extra cycle.  The ADD slot computes exactly what the
MAC computes for ``x * 1.0 + y`` (``1.0`` is the code ``2**F``: the product has no fraction bits to
round), so the generator may put such an operation in either slot with the same integer result.  A
route is an index into the route table (:func:`robocordic.hdl.shuffle.route` settings); route 0 is the identity.

Timing.  Both slots read their operands in the instruction's cycle; the ADD slot writes at the end of
cycle ``pc + add_stages - 1``, the MAC slot at the end of cycle ``pc + stages - 1`` (the PE pipelines
are in :data:`PE_PIPELINES`: ``add_stages = 1`` and ``stages = 1`` or ``2`` for the compact PEs,
``3`` and ``7`` for the fully registered one; a result is readable from cycle ``pc + stages`` /
``pc + add_stages`` on and the generator schedules for it, there is no forwarding).  Two writes that land in the same
cycle never target the same register (checked).  Inputs are read from the input registers, which the
array rewrites with the next sample once the running program has passed
:attr:`SimdProgram.last_input_read`; outputs are taken from the output registers after the last
instruction, so samples overlap and a sample costs :attr:`SimdProgram.period` = ``len(code)`` cycles
in steady state (one more if the last instruction reads an input).
"""

from dataclasses import dataclass, field, replace

import numpy as np

from .fixed import FixedFormat
from .shuffle import lanes_log2, network_model, route as shuffle_route

__all__ = ["ACC_ZERO", "ACC_ACC", "ACC_C", "Instruction", "SimdProgram", "ACC_GUARD_BITS", "PE_PIPELINES",
           "PIPELINED_STAGES", "add_stages_for", "Layout"]

ACC_ZERO, ACC_ACC, ACC_C = 0, 1, 2
#: Accumulator bits above the 2W-bit product: room for 16 full-scale terms in one chain.
ACC_GUARD_BITS = 4

#: The PE pipelines the RTL builds: MAC write latency ``stages`` -> ADD write latency ``add_stages``
#: (cycles from the operand read to the cycle after the write, i.e. when a dependent instruction may
#: read the result).  1 and 2 are the compact PEs (one instruction cycle reads, multiplies, accumulates
#: and writes; 2: a register after the multiplier).  :data:`PIPELINED_STAGES` is the fully registered
#: PE of :class:`robocordic.hdl.simd.SimdArray` for a high clock rate: an instruction register before the operand
#: read (``fetch_stages = 1``), then one register after each of these cycles: for the MAC slot
#: operand read | network (into the DSP input registers) | DSP product | partial-product sums |
#: product sum | accumulate | round and write (``stages = 7``), for the ADD slot operand read |
#: network | add and write (``add_stages = 3``).
PIPELINED_STAGES = 7
PE_PIPELINES = {1: 1, 2: 1, PIPELINED_STAGES: 3}


def add_stages_for(stages):
    """ADD-slot write latency of the PE pipeline with MAC latency ``stages`` (:data:`PE_PIPELINES`)."""
    if stages not in PE_PIPELINES:
        raise ValueError(f"stages must be one of {sorted(PE_PIPELINES)}, not {stages!r}")
    return PE_PIPELINES[stages]


@dataclass(frozen=True)
class Layout:
    """Where the ``n`` elements of a recurrence (the joints of a robot) live on ``lanes`` PEs.

    A recurrence of ``n`` elements on ``P`` lanes uses ``slots = ceil(n / P)`` slots per lane and
    ``used_lanes = ceil(n / slots)`` lanes; element ``e`` lives in lane ``e // slots``, slot
    ``e % slots``.  The program generator lays its registers out this way, and the dynamics front
    end (:mod:`robocordic.hdl.simd_dynamics`) places every joint's inputs by it.
    """
    n: int
    lanes: int

    def __post_init__(self):
        if not isinstance(self.n, int) or self.n < 1:
            raise ValueError(f"number of elements must be an integer >= 1, not {self.n!r}")

    @property
    def slots(self):
        return -(-self.n // self.lanes)

    @property
    def used_lanes(self):
        return -(-self.n // self.slots)

    def element(self, lane, slot):
        """The element in ``slot`` of ``lane``, or None."""
        e = lane * self.slots + slot
        return e if lane < self.lanes and e < self.n else None

    def place(self, e):
        """``(lane, slot)`` of element ``e``."""
        return e // self.slots, e % self.slots

    def mask(self, slot, pred=None):
        """Bit mask of lanes whose element in ``slot`` exists (and satisfies ``pred(e)``)."""
        bits = 0
        for j in range(self.lanes):
            e = self.element(j, slot)
            if e is not None and (pred is None or pred(e)):
                bits |= 1 << j
        return bits


@dataclass(frozen=True)
class Instruction:
    """One cycle of the array; fields as in the module docstring (register addresses per lane)."""
    a: int
    b: int
    c: int = 0
    rd: int = 0
    route: int = 0
    acc_src: int = ACC_ZERO
    neg: bool = False
    cneg: bool = False
    wb: bool = False
    mask: int = 0          # bit j = lane j enabled
    add_x: int = 0
    add_y: int = 0
    add_rd: int = 0
    add_route: int = 0
    add_y_en: bool = False
    add_wb: bool = False
    add_mask: int = 0
    pshl: int = 0
    pshr: int = 0
    cshl: object = None    # None: the program's fmt.frac (one format for every register)
    rsh: object = None     # None: the program's fmt.frac

    def reads(self):
        """Register addresses the instruction reads (both slots)."""
        return (self.a, self.b, self.c, self.add_x, self.add_y)


@dataclass(frozen=True)
class SimdProgram:
    """Everything the array needs: format, lanes, constants, routes, code, where inputs/outputs live.

    Parameters
    ----------
    lanes : int
        ``P``, power of two.
    fmt : FixedFormat
        Format of every register (``W`` bits, ``F`` fraction bits, ``F >= 1``).
    constants : tuple of tuple of int
        ``constants[lane][k]`` integer code of constant register ``k``.
    n_inputs : int
        Input registers per lane (addresses ``n_const .. n_const + n_inputs - 1``).
    n_temps : int
        Working registers per lane.
    outputs : tuple of int
        Register addresses presented on the output stream, per lane.
    routes : tuple
        Route table: ``routes[r]`` = :func:`robocordic.hdl.shuffle.route` settings (``routes[0]`` identity).
    code : tuple of Instruction
    name : str
    meta : dict
        Free-form description for reports (element layout, formats, counts).
    stages : int
        MAC write latency, one of :data:`PE_PIPELINES`: 1 (read, multiply, accumulate, write in one
        cycle), 2 (a register after the multiplier: the MAC slot writes one cycle later) or
        :data:`PIPELINED_STAGES` (the fully registered PE): the MAC slot of instruction ``pc`` writes
        at the end of cycle ``pc + stages - 1``, the ADD slot at the end of ``pc + add_stages - 1``
        (``add_stages`` = :func:`add_stages_for` ``(stages)``).
    acc_bits : int
        Accumulator width; 0 (default) = ``2W + ACC_GUARD_BITS``.
    const_fracs, input_fracs, output_fracs : tuple of int
        Fraction bits of every constant, input and output register when the formats differ per
        quantity; empty (default) = ``fmt.frac`` for all.
    """
    lanes: int
    fmt: FixedFormat
    constants: tuple
    n_inputs: int
    n_temps: int
    outputs: tuple
    routes: tuple
    code: tuple
    name: str = "program"
    meta: dict = field(default_factory=dict, compare=False, hash=False)
    stages: int = 1
    acc_bits: int = 0
    const_fracs: tuple = ()
    input_fracs: tuple = ()
    output_fracs: tuple = ()

    def __post_init__(self):
        lanes_log2(self.lanes)
        if self.fmt.frac < 1:
            raise ValueError(f"SimdProgram fmt must have frac >= 1, not {self.fmt}")
        F = self.fmt.frac
        object.__setattr__(self, "code", tuple(
            replace(ins, cshl=F if ins.cshl is None else ins.cshl, rsh=F if ins.rsh is None else ins.rsh)
            for ins in self.code))
        if self.acc_bits and not 2 * self.fmt.width <= self.acc_bits <= 4 * self.fmt.width:
            raise ValueError(f"acc_bits must be 0 or in {2 * self.fmt.width}..{4 * self.fmt.width}, not {self.acc_bits}")
        for name, count in (("const_fracs", len(self.constants[0]) if self.constants else 0),
                            ("input_fracs", self.n_inputs), ("output_fracs", len(self.outputs))):
            fr = getattr(self, name)
            if fr and (len(fr) != count or not all(0 <= f < self.fmt.width for f in fr)):
                raise ValueError(f"{name} must have {count} entries in 0..{self.fmt.width - 1}, not {fr!r}")
        if len(self.constants) != self.lanes:
            raise ValueError(f"constants must have one row per lane ({self.lanes}), not {len(self.constants)}")
        widths = {len(row) for row in self.constants}
        if len(widths) != 1:
            raise ValueError("every lane must have the same number of constants")
        for row in self.constants:
            for v in row:
                if not self.fmt.min_int <= v <= self.fmt.max_int:
                    raise ValueError(f"constant code {v} does not fit {self.fmt}")
        if not self.code:
            raise ValueError("program code is empty")
        n_regs = self.n_regs
        for pc, ins in enumerate(self.code):
            for name in ("a", "b", "c", "add_x", "add_y"):
                if not 0 <= getattr(ins, name) < n_regs:
                    raise ValueError(f"instruction {pc}: register {name}={getattr(ins, name)} outside 0..{n_regs - 1}")
            for wb, name in ((ins.wb, "rd"), (ins.add_wb, "add_rd")):
                if wb and not self.n_const + self.n_inputs <= getattr(ins, name) < n_regs:
                    raise ValueError(f"instruction {pc}: {name}={getattr(ins, name)} is not a writable register")
            for name in ("route", "add_route"):
                if not 0 <= getattr(ins, name) < len(self.routes):
                    raise ValueError(f"instruction {pc}: {name} {getattr(ins, name)} not in the route table")
            for name in ("pshl", "pshr", "cshl", "rsh"):
                if not 0 <= getattr(ins, name) <= self.acc_width:
                    raise ValueError(f"instruction {pc}: {name}={getattr(ins, name)} outside 0..{self.acc_width}")
            for name in ("mask", "add_mask"):
                if not 0 <= getattr(ins, name) < (1 << self.lanes):
                    raise ValueError(f"instruction {pc}: {name} {getattr(ins, name):#x} has bits beyond "
                                     f"{self.lanes} lanes")
        add_stages_for(self.stages)
        for r in self.outputs:
            if not 0 <= r < n_regs:
                raise ValueError(f"output register {r} outside 0..{n_regs - 1}")
        code = self.code
        L, La = self.stages, self.add_stages
        for pc, ins in enumerate(code):
            # The MAC write of instruction pc lands with the ADD write of instruction pc + L - La
            # (cyclically: the next sample's program follows without a gap).
            other = code[(pc + L - La) % len(code)]
            if ins.wb and other.add_wb and ins.rd == other.add_rd:
                raise ValueError(f"instruction {pc}: the MAC and ADD slots write register {ins.rd} in the same "
                                 f"cycle")
        # The outputs are read one cycle after the last MAC write lands, i.e. in cycle L - 1 of the next
        # sample's program: its ADD writes landing before that (instructions 0 .. L - 1 - La) must not
        # target an output register.
        for pc in range(min(len(code), max(0, L - La))):
            if code[pc].add_wb and code[pc].add_rd in self.outputs:
                raise ValueError(f"instruction {pc} writes output register {code[pc].add_rd} from the ADD slot: "
                                 f"not allowed with stages={L} (the previous sample's outputs are still being read)")
        inputs = range(self.n_const, self.n_const + self.n_inputs)
        if any(r in inputs for r in self.outputs):
            raise ValueError("an output register is an input register: the next sample would overwrite it "
                             "before it is read")

    @property
    def add_stages(self):
        """ADD-slot write latency (:func:`add_stages_for`)."""
        return add_stages_for(self.stages)

    @property
    def fetch_stages(self):
        """Cycles between the program counter and the operand read: 1 (an instruction register) for
        the pipelined PE, 0 for the compact ones."""
        return 1 if self.stages == PIPELINED_STAGES else 0

    @property
    def output_stages(self):
        """Cycles between the output registers' last write and the output port: 1 (the outputs are
        copied into an output register) for the pipelined PE, 0 for the compact ones (offered from
        the register file in the cycle after the last write)."""
        return 1 if self.pipelined else 0

    @property
    def pipelined(self):
        """The fully registered PE (:data:`PIPELINED_STAGES`)."""
        return self.stages == PIPELINED_STAGES

    @property
    def n_const(self):
        return len(self.constants[0])

    @property
    def n_regs(self):
        return self.n_const + self.n_inputs + self.n_temps

    @property
    def input_base(self):
        return self.n_const

    @property
    def acc_width(self):
        return self.acc_bits or 2 * self.fmt.width + ACC_GUARD_BITS

    @property
    def uniform(self):
        """One format (``fmt``) for every register: no alignment shifts."""
        return not (self.const_fracs or self.input_fracs or self.output_fracs)

    def const_frac(self, k):
        return self.const_fracs[k] if self.const_fracs else self.fmt.frac

    def input_frac(self, k):
        return self.input_fracs[k] if self.input_fracs else self.fmt.frac

    def output_frac(self, t):
        return self.output_fracs[t] if self.output_fracs else self.fmt.frac

    def input_codes(self, values, name="input"):
        """Real input values ``(..., n_inputs)`` -> codes in each input register's format (checked)."""
        values = np.asarray(values, dtype=np.float64)
        if self.uniform:
            return self.fmt.to_int(values, name=name)
        codes = np.zeros(values.shape, dtype=np.int64)
        for k in range(self.n_inputs):
            codes[..., k] = FixedFormat(self.fmt.width, self.input_frac(k)).to_int(values[..., k], name=name)
        return codes

    def output_values(self, codes):
        """Output codes ``(..., n_outputs)`` -> real values (each output register's format)."""
        codes = np.asarray(codes).astype(np.int64)
        scale = np.array([2.0 ** -self.output_frac(t) for t in range(len(self.outputs))])
        return codes * scale

    @property
    def period(self):
        """Clock cycles per sample in steady state (inputs offered in time, outputs taken): ``len(code)``.

        The next sample is accepted while this one runs and the outputs are taken while the next one
        runs, so input and output cost no cycles of their own.  Only a program whose last instruction
        reads an input register takes one cycle more (the next sample is written after it).  The
        pipelined PE issues a sample's last instruction only when the previous sample's outputs have
        left the pipeline (one output register), so a program shorter than
        ``fetch_stages + stages + output_stages`` takes that many cycles.
        """
        period = len(self.code) + (1 if self.last_input_read == len(self.code) - 1 else 0)
        return max(period, self.fetch_stages + self.stages + self.output_stages) if self.pipelined else period

    @property
    def cycles(self):
        """Cycles per sample in steady state (:attr:`period`); a lone sample takes :attr:`latency` + 1."""
        return self.period

    @property
    def latency(self):
        """Clock cycles from accepting a sample (array idle) to its output valid:
        ``len(code) + fetch_stages + stages + output_stages``.

        One cycle writes the input registers, ``len(code)`` cycles issue the instructions, the last
        one reads its operands ``fetch_stages`` cycles later, ``stages - 1`` cycles finish its MAC
        write; the outputs are valid in the cycle after it (``output_stages = 1``: one more, from the
        output register).
        """
        return len(self.code) + self.fetch_stages + self.stages + self.output_stages

    @property
    def last_input_read(self):
        """The last instruction that reads an input register (-1 if none): the next sample is accepted
        (its input registers written) only in cycles after this instruction has issued."""
        inputs = range(self.n_const, self.n_const + self.n_inputs)
        return max((pc for pc, ins in enumerate(self.code) if any(r in inputs for r in ins.reads())), default=-1)

    def route_sources(self, index):
        """Source lane of every destination lane for route ``index``."""
        return network_model(list(range(self.lanes)), self.routes[index]) if self.lanes > 1 else [0]

    @staticmethod
    def identity_route(lanes):
        return shuffle_route(list(range(lanes))) if lanes > 1 else ()
