"""The SIMD array: ``P`` fixed-point processing elements (a MAC and an adder each), one control unit,
and the shuffle network.

Structure (one clock domain, ``sync``)::

      i (stream: P x n_inputs words) --> input registers of every PE
                    control unit: pc -> program memory (lib.memory.Memory) -> instruction
                    |  MAC slot: a, b, c, rd, route, acc_src, neg, cneg, wb, mask
                    |  ADD slot: add_x, add_y, add_rd, add_route, add_y_en, add_wb, add_mask
      PE 0 ... PE P-1: register file (5 read ports, 2 write ports): per-PE constant ROM, input and
                    output flip-flops, working registers in LUT RAM (a bank per writing slot, a copy
                    per read port; where each operand is read from: hdl.simd_regfile)
                    read a --> ShuffleNetwork (log2 P inverse-shuffle passes, route table) --> a'
                    a' x b (<< pshl >> pshr) --> + (0 | acc | +-c << cshl) --> acc --> round at rsh --> rd (or c if masked)
                    read x --> second ShuffleNetwork --> x' + (y | 0) --> add_rd (or y if masked)
      o (stream: P x n_outputs words + overflow) <-- output registers (or the output buffer)

Every instruction takes one clock cycle and issues a multiply-accumulate and an addition in every
PE; the semantics are in :mod:`robocordic.hdl.simd_isa` and reproduced bit for bit by :mod:`robocordic.sim.bitexact.simd`.
Samples overlap: the next sample is written into the input registers as soon as the running program
has read them for the last time (:attr:`SimdProgram.last_input_read`), its program starts in the
cycle after the last instruction, and the outputs are offered from the registers in the cycle after
the last write (into a one-sample output buffer if not taken at once).  So a sample costs
``len(code)`` cycles in steady state (:attr:`SimdProgram.period`) and ``len(code) + stages`` from
input to output on an idle array (:attr:`SimdProgram.latency`).  The last instruction waits while
the output buffer is still occupied (back-pressure).  ``overflow`` is sticky (until reset); the
output payload carries the overflow of that sample.

:class:`SimdArray` elaborates through a builder per PE pipeline (``_CompactArray`` for stages 1 and
2, ``_PipelinedArray`` for the fully registered PE), whose stages are named for the datapath:
program memory, networks, operand read, multiply, accumulate, round and merge, ADD slot, overflow,
control, outputs.  :func:`robocordic.sim.simd_run.simulate` runs the RTL on integer codes.
"""

from amaranth.hdl import Array, Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .ecp5 import add_sub, split_multiply
from .shuffle import ShuffleNetwork
from .simd_isa import ACC_ACC, ACC_C, PIPELINED_STAGES, SimdProgram
from .simd_regfile import READ_PORTS, SRC_ADD, SRC_DIRECT, SRC_MAC, RegisterBanks

__all__ = ["SimdArray", "instruction_layout"]


def _bits(n):
    return max(1, (n - 1).bit_length())


_SHIFTS = ("pshl", "pshr", "cshl", "rsh")


def instruction_layout(program):
    """The program-memory word for ``program`` (field widths from its sizes)."""
    addr = _bits(program.n_regs)
    return data.StructLayout({
        "a": unsigned(addr), "b": unsigned(addr), "c": unsigned(addr), "rd": unsigned(addr),
        "route": unsigned(_bits(len(program.routes))), "acc_src": unsigned(2),
        "neg": unsigned(1), "cneg": unsigned(1), "wb": unsigned(1), "mask": unsigned(program.lanes),
        "add_x": unsigned(addr), "add_y": unsigned(addr), "add_rd": unsigned(addr),
        "add_route": unsigned(_bits(len(program.routes))), "add_y_en": unsigned(1), "add_wb": unsigned(1),
        "add_mask": unsigned(program.lanes),
        "pshl": unsigned(_bits(max(i.pshl for i in program.code) + 1)),
        "pshr": unsigned(_bits(max(i.pshr for i in program.code) + 1)),
        "cshl": unsigned(_bits(max(i.cshl for i in program.code) + 1)),
        "rsh": unsigned(_bits(max(i.rsh for i in program.code) + 1)),
    })


def _instruction_word(ins):
    """The program-memory initialiser of instruction ``ins`` (fields of :func:`instruction_layout`)."""
    return {"a": ins.a, "b": ins.b, "c": ins.c, "rd": ins.rd, "route": ins.route, "acc_src": ins.acc_src,
            "neg": int(ins.neg), "cneg": int(ins.cneg), "wb": int(ins.wb), "mask": ins.mask,
            "add_x": ins.add_x, "add_y": ins.add_y, "add_rd": ins.add_rd, "add_route": ins.add_route,
            "add_y_en": int(ins.add_y_en), "add_wb": int(ins.add_wb), "add_mask": ins.add_mask,
            "pshl": ins.pshl, "pshr": ins.pshr, "cshl": ins.cshl, "rsh": ins.rsh}


class SimdArray(wiring.Component):
    """The array running one :class:`~robocordic.hdl.simd_isa.SimdProgram` (an elaboration-time program image).

    Every register holds a ``W``-bit two's complement code (``W = program.fmt.width``); what a code
    means (its fraction bits and units) is the program's: with uniform formats every register is
    ``program.fmt``, with formats per quantity input ``k`` has ``program.input_frac(k)`` and output
    ``t`` ``program.output_frac(t)`` fraction bits.

    Parameters
    ----------
    program : hdl.simd_isa.SimdProgram
        The program (code, constants, routes, formats) and the PE pipeline (``program.stages``:
        1 or 2 for the compact PEs, :data:`robocordic.hdl.simd_isa.PIPELINED_STAGES` for the fully registered
        PE).

    Members
    -------
    i : In(stream.Signature(ArrayLayout(ArrayLayout(signed(W), n_inputs), P)))
        One sample: ``i.payload[lane][k]`` is input register ``k`` of PE ``lane`` (at least one word
        per lane).  Accepted once the running program has read the previous sample's inputs for the
        last time.
    o : Out(stream.Signature(StructLayout({"values": ArrayLayout(ArrayLayout(signed(W), n_outputs), P), "overflow": 1})))
        One result per sample, in input order: ``values[lane][t]`` is output register ``t`` of PE
        ``lane``; ``overflow`` is set when some enabled write-back of that sample did not fit its
        register (or the accumulator).
    overflow : Out(1)
        Sticky (until reset): some sample overflowed.
    busy : Out(1)
        A program is executing.
    pc : Out(unsigned(ceil(log2(len(code)))))
        Program counter (for waveforms).
    """

    def __init__(self, program):
        if not isinstance(program, SimdProgram):
            raise TypeError(f"program must be a SimdProgram, not {type(program).__name__}")
        self.program = program
        W = program.fmt.width
        word = signed(W)
        self.in_layout = data.ArrayLayout(data.ArrayLayout(word, max(1, program.n_inputs)), program.lanes)
        self.out_layout = data.StructLayout({
            "values": data.ArrayLayout(data.ArrayLayout(word, len(program.outputs)), program.lanes),
            "overflow": unsigned(1)})
        # Observation points (driven in elaborate; named for waveforms): the control unit's current
        # instruction, the network's inputs and outputs, and PE 0's datapath.
        self.instruction = Signal(instruction_layout(program), name="instruction")
        self.network_in = Signal(data.ArrayLayout(word, program.lanes), name="network_in")
        self.network_out = Signal(data.ArrayLayout(word, program.lanes), name="network_out")
        self.add_network_in = Signal(data.ArrayLayout(word, program.lanes), name="add_network_in")
        self.add_network_out = Signal(data.ArrayLayout(word, program.lanes), name="add_network_out")
        self.pe0 = {name: Signal(shape, name=f"pe0_{name}") for name, shape in
                    (("a", word), ("b", word), ("c", word), ("acc", signed(program.acc_width)),
                     ("result", word), ("enabled", unsigned(1)), ("x", word), ("y", word),
                     ("add_result", word), ("add_enabled", unsigned(1)))}
        super().__init__({
            "i": In(stream.Signature(self.in_layout)),
            "o": Out(stream.Signature(self.out_layout)),
            "overflow": Out(1),
            "busy": Out(1),
            "pc": Out(unsigned(_bits(len(program.code)))),
        })

    @property
    def cycles(self):
        return self.program.cycles

    @property
    def latency(self):
        """Clock cycles from the accepted input (array idle) to its output valid: ``len(code) + stages``."""
        return self.program.latency

    @property
    def period(self):
        """Clock cycles between samples in steady state: ``len(code)``."""
        return self.program.period

    def waveform_traces(self):
        """GTKWave groups: control state, both networks, PE 0 (both slots), streams (for ``write_vcd(traces=...)``)."""
        return {"control": [self.pc, self.busy, self.overflow, self.instruction],
                "network": [self.network_in, self.network_out, self.add_network_in, self.add_network_out],
                "pe0": list(self.pe0.values()),
                "i": [self.i.valid, self.i.ready], "o": [self.o.valid, self.o.ready, self.o.payload]}

    def elaborate(self, platform):
        builder = _PipelinedArray if self.program.pipelined else _CompactArray
        return builder(self, platform).elaborate()


class _PE:
    """The named values of one PE's datapath, filled in stage by stage while it is built."""

    def __init__(self, j):
        self.j = j


class _ArrayBuilder:
    """What both PE pipelines share: the program memory, the networks, the alignment shifts, the
    sequencer and the output registers.  A builder elaborates one :class:`SimdArray` into ``self.m``."""

    def __init__(self, array, platform):
        self.array, self.platform = array, platform
        self.m = Module()
        prog = self.prog = array.program
        self.P, self.W, self.AW = prog.lanes, prog.fmt.width, prog.acc_width
        self.layout = instruction_layout(prog)
        code = prog.code
        # A shifter only where the program varies the amount (formats per quantity).
        self.shifts_vary = {name: len({getattr(i, name) for i in code}) > 1 for name in _SHIFTS}
        self.const_shift = {name: getattr(code[0], name) for name in _SHIFTS}
        self.wide = max(self.AW, 2 * self.W + max(i.pshl for i in code), self.W + max(i.cshl for i in code)) + 2

    def shift_amount(self, name, ctl):
        """Shift ``name`` of instruction ``ctl``: its field, or the constant every instruction has."""
        return getattr(ctl, name) if self.shifts_vary[name] else self.const_shift[name]

    def program_memory(self):
        """The program ROM and its combinational read port (address to be driven)."""
        self.m.submodules.imem = imem = Memory(shape=self.layout, depth=len(self.prog.code),
                                               init=[_instruction_word(ins) for ins in self.prog.code])
        rport = imem.read_port(domain="comb")      # the name the port's wires get
        return rport

    def control_signals(self):
        """The sequencer's state and handshake signals (driven by :meth:`sequence` and ``control``)."""
        self.running = Signal(name="running")    # pc holds an instruction of the current sample's program
        self.in_full = Signal(name="in_full")    # the input registers hold a sample whose program has not started
        self.out_full = Signal(name="out_full")  # the output buffer holds a sample not yet taken
        self.issue = Signal(name="issue")        # the instruction at pc executes (enters the pipeline) this cycle

    def networks(self):
        """The shuffle networks (operand a of the MAC slot, operand x of the ADD slot) and the route
        table as select words."""
        m, P = self.m, self.P
        m.submodules.network = net = ShuffleNetwork(P, signed(self.W))
        m.submodules.add_network = add_net = ShuffleNetwork(P, signed(self.W))
        route_words = Array([Const(ShuffleNetwork.select_word(r) if P > 1 else 0, net.select.shape())
                             for r in self.prog.routes])
        self.net, self.add_net = net, add_net
        return route_words

    def observe(self, pe):
        """The waveform observation points of PE ``pe.j``."""
        a, j = self.array, pe.j
        self.m.d.comb += [a.network_in[j].eq(pe.a_local), a.network_out[j].eq(pe.a),
                          a.add_network_in[j].eq(pe.x_local), a.add_network_out[j].eq(pe.x)]
        if j == 0:
            self.m.d.comb += [a.pe0["a"].eq(pe.a), a.pe0["b"].eq(pe.b), a.pe0["c"].eq(pe.c),
                              a.pe0["acc"].eq(pe.acc), a.pe0["result"].eq(pe.result),
                              a.pe0["enabled"].eq(pe.enabled), a.pe0["x"].eq(pe.x), a.pe0["y"].eq(pe.y),
                              a.pe0["add_result"].eq(pe.add_result), a.pe0["add_enabled"].eq(pe.add_enabled)]

    def write_back(self, pe):
        """PE ``pe.j``'s register writes: both slots' results, the inputs of an accepted sample."""
        a = self.array
        self.rf.write(self.m, pe.j, {"mac": pe.result, "add": pe.add_result}, a.i.valid & a.i.ready,
                      a.i.payload[pe.j])

    def sequence(self, at_last):
        """Program counter and input handshake (both PE pipelines): the next sample is accepted
        once no instruction will read the input registers again (``pc > last_input_read``), and
        its program follows the current one without a gap when the last instruction issues."""
        m, a = self.m, self.array
        running, in_full, issue = self.running, self.in_full, self.issue
        kin = self.prog.last_input_read
        inputs_free = ~running | (a.pc > kin) if kin >= 0 else Const(1, 1)
        m.d.comb += a.i.ready.eq(~in_full & inputs_free)
        accept = Signal(name="accept")
        m.d.comb += accept.eq(a.i.valid & a.i.ready)
        take = in_full | accept
        with m.If(running):
            with m.If(issue):
                with m.If(at_last):
                    with m.If(take):
                        m.d.sync += [a.pc.eq(0), in_full.eq(0)]
                    with m.Else():
                        m.d.sync += running.eq(0)
                with m.Else():
                    m.d.sync += a.pc.eq(a.pc + 1)
                    with m.If(accept):
                        m.d.sync += in_full.eq(1)
            with m.Elif(accept):
                m.d.sync += in_full.eq(1)
        with m.Elif(take):
            m.d.sync += [running.eq(1), a.pc.eq(0), in_full.eq(0)]

    def live_outputs(self):
        """The output registers of every PE as an ``out_layout`` value (overflow left to the caller)."""
        live = Signal(self.array.out_layout, name="outputs_live")
        for j, file in enumerate(self.rf.files):
            for t, r in enumerate(self.prog.outputs):
                self.m.d.comb += live.values[j][t].eq(file[self.rf.banks.direct_index(r)])
        return live


class _CompactArray(_ArrayBuilder):
    """The compact PEs (``stages`` 1 or 2): an instruction reads, routes, multiplies, accumulates,
    rounds and writes in one cycle; with ``stages = 2`` a register after the multiplier moves the
    MAC slot's accumulate / round / write half one cycle later (the ADD slot stays single-cycle).
    The outputs are offered combinationally in the cycle after the last write."""

    def elaborate(self):
        m, a = self.m, self.array
        rport = self.program_memory()
        m.d.comb += [rport.addr.eq(a.pc), a.instruction.eq(rport.data)]
        self.control_signals()
        self.latch = Signal(name="latch")          # the outputs of the finished program are offered this cycle
        self.sample_ovf = Signal(name="sample_ovf")
        m.d.comb += a.busy.eq(self.running)
        self.rf = _RegisterFiles(m, self.prog, a.pc)
        self.route_networks()
        self.mac_write_stage()
        self.rf.decode_writes(m, "mac", self.ctl_valid & self.ctl.wb, self.ctl.rd, "comb")
        self.rf.decode_writes(m, "add", self.issue & a.instruction.add_wb, a.instruction.add_rd, "comb")
        self.mac_ovf, self.add_ovf = [], []
        for j in range(self.P):
            pe = _PE(j)
            self.operands(pe)
            self.multiply(pe)
            self.accumulate(pe)
            self.round_and_merge(pe)
            self.add_slot(pe)
            self.observe(pe)
            with m.If(self.ctl_valid):
                m.d.sync += pe.acc.eq(pe.acc_next)
            self.write_back(pe)
        self.overflow()
        self.control()
        self.outputs()
        return m

    def route_networks(self):
        """Both networks take their route from the current instruction."""
        ins = self.array.instruction
        route_words = self.networks()
        self.m.d.comb += [self.net.select.eq(route_words[ins.route]),
                          self.add_net.select.eq(route_words[ins.add_route])]

    def mac_write_stage(self):
        """The instruction (and its flags) that the MAC slot's accumulate / round / write half executes:
        the current one, or with ``stages = 2`` the previous one, registered."""
        m, a, ins = self.m, self.array, self.array.instruction
        self.two = two = self.prog.stages == 2
        self.at_last = at_last = Signal(name="at_last")
        m.d.comb += at_last.eq(a.pc == len(self.prog.code) - 1)
        if two:
            ctl = Signal(self.layout, name="stage2_instruction")
            ctl_valid = Signal(name="stage2_valid")
            ctl_first = Signal(name="stage2_first")
            ctl_last = Signal(name="stage2_last")
            m.d.sync += [ctl.eq(ins), ctl_valid.eq(self.issue), ctl_first.eq(a.pc == 0), ctl_last.eq(at_last)]
        else:
            ctl, ctl_valid, ctl_first, ctl_last = ins, self.issue, a.pc == 0, at_last
        self.ctl, self.ctl_valid, self.ctl_first, self.ctl_last = ctl, ctl_valid, ctl_first, ctl_last

    def operands(self, pe):
        """Operand read (a, b, c) and operand a through the network."""
        m, rf, j, W = self.m, self.rf, pe.j, self.W
        pe.a_local = Signal(signed(W), name=f"pe{j}_a_local")
        pe.b = Signal(signed(W), name=f"pe{j}_b")
        pe.c = Signal(signed(W), name=f"pe{j}_c")
        m.d.comb += [pe.a_local.eq(rf.read(m, j, "a")), pe.b.eq(rf.read(m, j, "b")), pe.c.eq(rf.read(m, j, "c")),
                     self.net.i[j].eq(pe.a_local)]
        pe.a = Signal(signed(W), name=f"pe{j}_a")
        m.d.comb += pe.a.eq(self.net.o[j])

    def multiply(self, pe):
        """The product ``a' * b`` (registered with ``c`` for ``stages = 2``)."""
        m, j, W = self.m, pe.j, self.W
        prod = Signal(signed(2 * W), name=f"pe{j}_prod")
        m.d.comb += prod.eq(pe.a * pe.b)
        if self.two:
            pe.prod_s = Signal(signed(2 * W), name=f"pe{j}_prod_r")
            pe.c_s = Signal(signed(W), name=f"pe{j}_c_r")
            m.d.sync += [pe.prod_s.eq(prod), pe.c_s.eq(pe.c)]
        else:
            pe.prod_s, pe.c_s = prod, pe.c

    def accumulate(self, pe):
        """Alignment of the product, the base (0, acc or +-c shifted) and the accumulate."""
        m, j, ctl, WIDE, AW = self.m, pe.j, self.ctl, self.wide, self.AW
        pe.acc = Signal(signed(AW), name=f"pe{j}_acc")
        aligned = Signal(signed(WIDE), name=f"pe{j}_aligned")
        m.d.comb += aligned.eq((pe.prod_s << self.shift_amount("pshl", ctl)) >> self.shift_amount("pshr", ctl))
        c_shift = Signal(signed(WIDE), name=f"pe{j}_c_shift")
        c_wide = Signal(signed(WIDE), name=f"pe{j}_c_wide")
        m.d.comb += [c_wide.eq(pe.c_s << self.shift_amount("cshl", ctl)), c_shift.eq(Mux(ctl.cneg, -c_wide, c_wide))]
        base = Signal(signed(WIDE), name=f"pe{j}_base")
        with m.Switch(ctl.acc_src):
            with m.Case(ACC_ACC):
                m.d.comb += base.eq(pe.acc)
            with m.Case(ACC_C):
                m.d.comb += base.eq(c_shift)
            with m.Default():
                m.d.comb += base.eq(0)
        pe.acc_full = Signal(signed(WIDE), name=f"pe{j}_acc_full")
        m.d.comb += pe.acc_full.eq(Mux(ctl.neg, base - aligned, base + aligned))
        pe.acc_next = Signal(signed(AW), name=f"pe{j}_acc_next")
        m.d.comb += pe.acc_next.eq(pe.acc_full[:AW].as_signed())

    def round_and_merge(self, pe):
        """Round half up at ``rsh``, merge ``c`` in disabled lanes, and the MAC slot's overflow."""
        m, j, ctl, AW, fmt = self.m, pe.j, self.ctl, self.AW, self.prog.fmt
        rsh = self.shift_amount("rsh", ctl)
        rounded = Signal(signed(AW), name=f"pe{j}_rounded")
        if self.shifts_vary["rsh"]:
            m.d.comb += rounded.eq((pe.acc_next + (Const(1, unsigned(AW)) << rsh >> 1)) >> rsh)
        else:
            m.d.comb += rounded.eq((pe.acc_next + ((1 << rsh) >> 1)) >> rsh)
        pe.enabled = Signal(name=f"pe{j}_enabled")
        m.d.comb += pe.enabled.eq(ctl.mask[j])
        pe.result = Signal(signed(self.W), name=f"pe{j}_result")
        m.d.comb += pe.result.eq(Mux(pe.enabled, rounded[:self.W].as_signed(), pe.c_s))
        ovf = Signal(name=f"pe{j}_ovf")
        m.d.comb += ovf.eq(self.ctl_valid & pe.enabled &
                           ((ctl.wb & ((rounded < fmt.min_int) | (rounded > fmt.max_int))) |
                            (pe.acc_full != pe.acc_next)))
        self.mac_ovf.append(ovf)

    def add_slot(self, pe):
        """ADD slot: ``x' + (y | 0)``, merge ``y`` in disabled lanes; single cycle."""
        m, rf, j, W, ins, fmt = self.m, self.rf, pe.j, self.W, self.array.instruction, self.prog.fmt
        pe.x_local = Signal(signed(W), name=f"pe{j}_x_local")
        pe.y = Signal(signed(W), name=f"pe{j}_y")
        m.d.comb += [pe.x_local.eq(rf.read(m, j, "add_x")), pe.y.eq(rf.read(m, j, "add_y")),
                     self.add_net.i[j].eq(pe.x_local)]
        pe.x = Signal(signed(W), name=f"pe{j}_x")
        m.d.comb += pe.x.eq(self.add_net.o[j])
        total = Signal(signed(W + 1), name=f"pe{j}_sum")
        m.d.comb += total.eq(pe.x + Mux(ins.add_y_en, pe.y, 0))
        pe.add_enabled = Signal(name=f"pe{j}_add_enabled")
        m.d.comb += pe.add_enabled.eq(ins.add_mask[j])
        pe.add_result = Signal(signed(W), name=f"pe{j}_add_result")
        m.d.comb += pe.add_result.eq(Mux(pe.add_enabled, total[:W].as_signed(), pe.y))
        aovf = Signal(name=f"pe{j}_add_ovf")
        m.d.comb += aovf.eq(self.issue & ins.add_wb & pe.add_enabled &
                            ((total < fmt.min_int) | (total > fmt.max_int)))
        self.add_ovf.append(aovf)

    def _any_of(self, bits, name):
        out = Signal(name=name)
        self.m.d.comb += out.eq(Cat(*bits).any() if bits else 0)
        return out

    def overflow(self):
        """Overflow is accounted in the MAC's last stage; the ADD slot's flag is delayed to match, so
        each event belongs to the program whose instruction is in that stage."""
        m = self.m
        add_any = self._any_of(self.add_ovf, "add_overflow")
        if self.two:
            add_any_s = Signal(name="add_overflow_r")
            m.d.sync += add_any_s.eq(add_any)
        else:
            add_any_s = add_any
        ovf_now = Signal(name="ovf_now")
        m.d.comb += ovf_now.eq(self._any_of(self.mac_ovf, "mac_overflow") | add_any_s)
        with m.If(self.ctl_valid):
            m.d.sync += self.sample_ovf.eq(Mux(self.ctl_first, ovf_now, self.sample_ovf | ovf_now))
        with m.If(ovf_now):
            m.d.sync += self.array.overflow.eq(1)

    def control(self):
        """The last instruction issues only if its outputs will find the output buffer free; the next
        sample is accepted once no instruction will read the input registers again, and its program
        follows the current one without a gap."""
        m, a = self.m, self.array
        m.d.sync += self.latch.eq(self.ctl_valid & self.ctl_last)
        busy_next = Signal(name="busy_next")   # the output buffer (or the offered outputs) still occupied next cycle
        m.d.comb += busy_next.eq((self.out_full | self.latch) & ~a.o.ready)
        pend = (self.ctl_valid & self.ctl_last) if self.two else Const(0, 1)
        m.d.comb += self.issue.eq(self.running & ~(self.at_last & (busy_next | pend)))
        self.sequence(self.at_last)

    def outputs(self):
        """The outputs offered straight from the registers in the cycle after the last write, into the
        one-sample buffer when not taken at once."""
        m, a, out_full, latch = self.m, self.array, self.out_full, self.latch
        live = self.live_outputs()
        m.d.comb += live.overflow.eq(self.sample_ovf)
        buffer = Signal(a.out_layout, name="output_buffer")
        m.d.comb += [a.o.valid.eq(out_full | latch), a.o.payload.eq(Mux(out_full, buffer, live))]
        with m.If(latch & ~a.o.ready):
            m.d.sync += [buffer.eq(live), out_full.eq(1)]
        with m.If(out_full & a.o.ready):
            m.d.sync += out_full.eq(0)


# Pipeline positions of the fully registered PE (cycles after the operand read, ``k = 0``); the MAC
# writes at the end of _W (``stages - 1``), the ADD slot at the end of _ADD_W (``add_stages - 1``).
_R, _N, _M, _S1, _S2, _A, _W, _F = range(8)
_ADD_W = _M
assert _W + 1 == PIPELINED_STAGES


class _PipelinedArray(_ArrayBuilder):
    """The fully registered PE (``stages = PIPELINED_STAGES``): the same instruction semantics with
    a register after every step, so that no path crosses more than one of: the operand read (a
    LUT-RAM read and a multiplexer over its sources), one shuffle network, a DSP, one carry chain.

    Cycle ``k`` after the operand read (the instruction itself is registered one cycle before,
    ``fetch_stages = 1``): ``_R`` read | ``_N`` network, into the DSP input registers (ADD slot:
    network) | ``_M`` DSP product (ADD slot: add, merge, write) | ``_S1`` partial-product sums |
    ``_S2`` product sum | ``_A`` alignment and accumulate | ``_W`` round, merge, write | ``_F``
    overflow accounted, outputs offered after a sample's last instruction.
    """

    def elaborate(self):
        m, a = self.m, self.array
        rport = self.program_memory()
        m.d.comb += rport.addr.eq(a.pc)
        self.control_signals()
        self.at_last = Signal(name="at_last")
        m.d.comb += [a.busy.eq(self.running), self.at_last.eq(a.pc == len(self.prog.code) - 1)]
        self.instruction_pipeline(rport)
        self.rf = _RegisterFiles(m, self.prog, a.pc)
        self.route_networks()
        # Write enables and addresses, decoded one cycle ahead of the write.
        ctl, valid = self.ctl, self.valid
        self.rf.decode_writes(m, "mac", valid[_W - 1] & ctl[_W - 1].wb, ctl[_W - 1].rd, "sync")
        self.rf.decode_writes(m, "add", valid[_ADD_W - 1] & ctl[_ADD_W - 1].add_wb, ctl[_ADD_W - 1].add_rd, "sync")
        self.add_ovf_any, self.acc_ovf_any, self.res_ovf_any = [], [], []
        for j in range(self.P):
            pe = _PE(j)
            self.operand_read(pe)
            self.network_and_multiply(pe)
            self.add_slot(pe)
            self.accumulate(pe)
            self.round_and_merge(pe)
            self.observe(pe)
            self.write_back(pe)
        ovf_sample = self.overflow()
        self.control()
        self.outputs(ovf_sample)
        return m

    def instruction_pipeline(self, rport):
        """The instruction and its flags travel down the pipeline: ``ctl[k]`` is the instruction in
        cycle ``k`` after its operand read; ``ctl[_R]`` is the fetch register."""
        m, a = self.m, self.array
        depth = self.depth = _F + 1
        ctl = self.ctl = [Signal(self.layout, name=f"ctl{k}", reset_less=True) for k in range(depth)]
        valid = self.valid = [Signal(name=f"valid{k}") for k in range(depth)]
        first = self.first = [Signal(name=f"first{k}") for k in range(depth)]
        last = self.last = [Signal(name=f"last{k}") for k in range(depth)]
        m.d.sync += [ctl[0].eq(rport.data), valid[0].eq(self.issue), first[0].eq(a.pc == 0),
                     last[0].eq(self.at_last)]
        for k in range(1, depth):
            m.d.sync += [ctl[k].eq(ctl[k - 1]), valid[k].eq(valid[k - 1]), first[k].eq(first[k - 1]),
                         last[k].eq(last[k - 1])]
        m.d.comb += a.instruction.eq(ctl[_R])

    def route_networks(self):
        """The route words are looked up in the read cycle and registered with the operands."""
        m, ins = self.m, self.ctl[_R]
        route_words = self.networks()
        sel = Signal(self.net.select.shape(), name="network_select", reset_less=True)
        add_sel = Signal(self.net.select.shape(), name="add_network_select", reset_less=True)
        m.d.sync += [sel.eq(route_words[ins.route]), add_sel.eq(route_words[ins.add_route])]
        m.d.comb += [self.net.select.eq(sel), self.add_net.select.eq(add_sel)]

    def shift(self, name, k):
        return self.shift_amount(name, self.ctl[k])

    def delay(self, value, k_from, k_to, name):
        """``value`` computed in cycle ``k_from``, registered into cycle ``k_to``."""
        cur = value
        for k in range(k_from + 1, k_to + 1):
            r = Signal.like(value, name=f"{name}_{k}", reset_less=True) if not isinstance(value, int) else None
            self.m.d.sync += r.eq(cur)
            cur = r
        return cur

    def operand_read(self, pe):
        """_R: every operand read into a register.  Each PE reads with its own copy of the operand
        sources (the fetch register would otherwise drive the read logic of all P PEs).  A copy is
        stored XOR a per-PE constant so that synthesis cannot merge the copies; the XOR back folds
        into the read logic.  Bits where two PEs' constants agree are still merged; keeping every bit
        apart (:func:`robocordic.hdl.ecp5.register_copies`, or plain copies with "keep") routed worse."""
        m, rf, j, W = self.m, self.rf, pe.j, self.W
        pe.a_local = Signal(signed(W), name=f"pe{j}_a_local", reset_less=True)
        pe.b = Signal(signed(W), name=f"pe{j}_b", reset_less=True)
        pe.c = Signal(signed(W), name=f"pe{j}_c", reset_less=True)
        pe.x_local = Signal(signed(W), name=f"pe{j}_x_local", reset_less=True)
        pe.y_r = Signal(signed(W), name=f"pe{j}_y", reset_less=True)
        src_bits = 2 + rf.banks.addr_bits
        mask = (j * 0x2B) % (1 << src_bits)
        for port, target in (("a", pe.a_local), ("b", pe.b), ("c", pe.c), ("add_x", pe.x_local), ("add_y", pe.y_r)):
            copy = Signal(src_bits, name=f"pe{j}_read_{port}", reset_less=True)
            m.d.sync += copy.eq(getattr(rf.sources.data, port).as_value() ^ mask)
            m.d.sync += target.eq(rf.read(m, j, port, copy ^ mask))

    def network_and_multiply(self, pe):
        """_N: both networks; a' and b into the DSP input registers (product in cycle _A), c shifted
        (_N) and signed (_M), then carried to the accumulate and the merge."""
        m, j, W, WIDE = self.m, pe.j, self.W, self.wide
        m.d.comb += [self.net.i[j].eq(pe.a_local), self.add_net.i[j].eq(pe.x_local)]
        pe.a = self.net.o[j]
        pe.prod = split_multiply(m, self.platform, pe.a, pe.b, W, f"pe{j}_mul")
        c_wide = Signal(signed(WIDE), name=f"pe{j}_c_wide", reset_less=True)
        m.d.sync += c_wide.eq(pe.c << self.shift("cshl", _N))
        c_shift = Signal(signed(WIDE), name=f"pe{j}_c_shift", reset_less=True)
        m.d.sync += c_shift.eq(Mux(self.ctl[_M].cneg, -c_wide, c_wide))
        pe.c_shift_a = self.delay(c_shift, _M + 1, _A, f"pe{j}_c_shift")
        pe.c_w = self.delay(pe.c, _N, _W, f"pe{j}_c")

    def add_slot(self, pe):
        """ADD slot: _N network, _M add / merge / write."""
        m, j, W, fmt = self.m, pe.j, self.W, self.prog.fmt
        ctl = self.ctl[_ADD_W]
        pe.x = Signal(signed(W), name=f"pe{j}_x", reset_less=True)
        pe.y = Signal(signed(W), name=f"pe{j}_y_n", reset_less=True)
        m.d.sync += [pe.x.eq(self.add_net.o[j]), pe.y.eq(pe.y_r)]
        total = Signal(signed(W + 1), name=f"pe{j}_sum")
        m.d.comb += total.eq(pe.x + Mux(ctl.add_y_en, pe.y, 0))
        pe.add_enabled = ctl.add_mask[j]
        pe.add_result = Signal(signed(W), name=f"pe{j}_add_result")
        m.d.comb += pe.add_result.eq(Mux(pe.add_enabled, total[:W].as_signed(), pe.y))
        self.add_ovf_any.append(self.valid[_ADD_W] & ctl.add_wb & pe.add_enabled &
                                ((total < fmt.min_int) | (total > fmt.max_int)))

    def accumulate(self, pe):
        """_A: alignment and accumulate (one carry chain, add or subtract inside it)."""
        m, j, ctl, AW, WIDE = self.m, pe.j, self.ctl[_A], self.AW, self.wide
        pe.acc = Signal(signed(AW), name=f"pe{j}_acc")
        aligned = Signal(signed(WIDE), name=f"pe{j}_aligned")
        m.d.comb += aligned.eq((pe.prod << self.shift("pshl", _A)) >> self.shift("pshr", _A))
        base = Signal(signed(WIDE), name=f"pe{j}_base")
        with m.Switch(ctl.acc_src):
            with m.Case(ACC_ACC):
                m.d.comb += base.eq(pe.acc)
            with m.Case(ACC_C):
                m.d.comb += base.eq(pe.c_shift_a)
            with m.Default():
                m.d.comb += base.eq(0)
        acc_full = add_sub(m, self.platform, base, aligned, sub=ctl.neg, width=WIDE, name=f"pe{j}_acc_full")
        acc_next = acc_full[:AW].as_signed()
        with m.If(self.valid[_A]):
            m.d.sync += pe.acc.eq(acc_next)
        acc_ovf = Signal(name=f"pe{j}_acc_ovf")
        m.d.sync += acc_ovf.eq(self.valid[_A] & ctl.mask[j] & (acc_full != acc_next))
        pe.acc_ovf = acc_ovf

    def round_and_merge(self, pe):
        """_W: round, merge, write.  Round half up: floor((acc + 2^(rsh-1)) / 2^rsh) =
        floor((floor(acc / 2^(rsh-1)) + 1) / 2), so the carry chain only spans the bits from rsh - 1
        up (rsh = 0: no rounding)."""
        m, j, AW, ctl, fmt = self.m, pe.j, self.AW, self.ctl[_W], self.prog.fmt
        acc = pe.acc
        rounded = Signal(signed(AW), name=f"pe{j}_rounded")
        if self.shifts_vary["rsh"]:
            rsh = ctl.rsh
            up = Signal(signed(AW), name=f"pe{j}_round_in")
            m.d.comb += up.eq(acc >> (rsh - 1)[:len(rsh)])
            m.d.comb += rounded.eq(Mux(rsh == 0, acc, (up + 1) >> 1))
        else:
            rsh = self.const_shift["rsh"]
            m.d.comb += rounded.eq(((acc >> (rsh - 1)) + 1) >> 1 if rsh else acc)
        pe.enabled = ctl.mask[j]
        pe.result = Signal(signed(self.W), name=f"pe{j}_result")
        m.d.comb += pe.result.eq(Mux(pe.enabled, rounded[:self.W].as_signed(), pe.c_w))
        self.acc_ovf_any.append(pe.acc_ovf)
        self.res_ovf_any.append(self.valid[_W] & pe.enabled & ctl.wb &
                                ((rounded < fmt.min_int) | (rounded > fmt.max_int)))

    def overflow(self):
        """Each instruction's overflow events (ADD in _M, accumulator in _A, result in _W) registered
        into _F, where the instruction's sample is known; returns this sample's flag."""
        m = self.m
        add_ovf = Signal(name="add_overflow")
        m.d.sync += add_ovf.eq(Cat(*self.add_ovf_any).any())
        add_ovf_w = self.delay(add_ovf, _M + 1, _W, "add_overflow")
        ovf_f = Signal(name="overflow_now")
        m.d.sync += ovf_f.eq(add_ovf_w | Cat(*self.acc_ovf_any).any() | Cat(*self.res_ovf_any).any())
        self.sample_ovf = sample_ovf = Signal(name="sample_ovf")
        ovf_sample = Signal(name="sample_overflow")          # this sample's flag including cycle _F
        m.d.comb += ovf_sample.eq(Mux(self.first[_F], ovf_f, sample_ovf | ovf_f))
        with m.If(self.valid[_F]):
            m.d.sync += sample_ovf.eq(ovf_sample)
        with m.If(ovf_f):
            m.d.sync += self.array.overflow.eq(1)
        return ovf_sample

    def control(self):
        """A sample's outputs are copied into the output register in cycle _F of its last instruction
        and offered from there (the output port is driven by flip-flops only).  The last instruction
        issues only when that register will be free by then: no earlier last instruction in the
        pipeline, and the register empty or being taken this cycle.  The next sample is accepted once
        no instruction will read the input registers again (pc > last_input_read: that instruction
        issued at the latest in the previous cycle and reads in this one, before the write)."""
        m, a = self.m, self.array
        self.latch = latch = Signal(name="latch")
        m.d.comb += latch.eq(self.valid[_F] & self.last[_F])
        in_flight = Signal(name="in_flight")
        m.d.comb += in_flight.eq(Cat(*(self.valid[k] & self.last[k] for k in range(self.depth))).any())
        m.d.comb += self.issue.eq(self.running & ~(self.at_last & (in_flight | (self.out_full & ~a.o.ready))))
        self.sequence(self.at_last)

    def outputs(self, ovf_sample):
        """The output register, loaded in cycle _F of a sample's last instruction."""
        m, a, out_full = self.m, self.array, self.out_full
        live = self.live_outputs()
        m.d.comb += live.overflow.eq(ovf_sample)
        buffer = Signal(a.out_layout, name="output_buffer", reset_less=True)
        m.d.comb += [a.o.valid.eq(out_full), a.o.payload.eq(buffer)]
        with m.If(out_full & a.o.ready):
            m.d.sync += out_full.eq(0)
        with m.If(self.latch):
            m.d.sync += [buffer.eq(live), out_full.eq(1)]


class _RegisterFiles:
    """The register files of all PEs, laid out as :class:`robocordic.hdl.simd_regfile.RegisterBanks` says.

    Constants are wires; the input and output registers flip-flops (the direct part); the working
    registers LUT RAM: one bank per writing slot, one copy of each bank per read port, each copy
    holding only the registers its port reads from that bank.  Every instruction's operand sources
    come from a ROM beside the program memory (``sources``, read at ``pc``).
    """

    def __init__(self, m, prog, pc):
        self.prog = prog
        self.banks = banks = RegisterBanks(prog)
        P, W = prog.lanes, prog.fmt.width
        n_const = prog.n_const
        held = banks.direct[n_const:]                     # inputs, then the output registers
        self.regs = [[Signal(signed(W), name=f"pe{j}_r{r - n_const}") for r in held] for j in range(P)]
        self.files = [Array([Const(v, signed(W)) for v in prog.constants[j]] + self.regs[j]) for j in range(P)]
        self.outputs = held[prog.n_inputs:]
        ab = banks.addr_bits
        self.source_layout = data.StructLayout({"src": 2, "addr": ab})
        m.submodules.read_sources = smem = Memory(
            shape=data.StructLayout({port: self.source_layout for port in READ_PORTS}), depth=len(prog.code),
            init=[{port: dict(zip(("src", "addr"), banks.reads[pc][port])) for port in READ_PORTS}
                  for pc in range(len(prog.code))])
        self.sources = smem.read_port(domain="comb")
        m.d.comb += self.sources.addr.eq(pc)
        self.read_ports, self.write_ports = [], []
        for j in range(P):
            reads, writes = {}, {}
            for (port, slot), members in banks.copies.items():
                mem = Memory(shape=signed(W), depth=len(members), init=[])
                m.submodules[f"pe{j}_{slot}_bank_{port}"] = mem
                reads[port, slot] = mem.read_port(domain="comb")
                writes[port, slot] = mem.write_port()
            self.read_ports.append(reads)
            self.write_ports.append(writes)
        self.output_we, self.copy_we, self.copy_waddr = {}, {}, {}

    def decode_writes(self, m, slot, writing, dest, domain):
        """The write enables (output registers and ``slot``'s bank copies) and copy addresses of a
        write by ``slot`` to register ``dest`` when ``writing``: for this cycle (``domain = "comb"``)
        or, registered, for the next (``"sync"``, the decode a cycle ahead of the write)."""
        banks, n = self.banks, self.prog.n_regs
        reset_less = domain == "sync"
        out_we = Signal(len(self.outputs), name=f"{slot}_output_write_enable")
        m.d[domain] += out_we.eq(Cat(writing & (dest == r) for r in self.outputs))
        self.output_we[slot] = out_we
        for port, members in banks.copies_of(slot):
            holds = Const(sum(1 << r for r in members), n)
            where = Array(Const(banks.copy_address(port, slot, r) or 0, banks.addr_bits) for r in range(n))
            we = Signal(name=f"{slot}_{port}_write_enable")
            waddr = Signal(banks.addr_bits, name=f"{slot}_{port}_write_addr", reset_less=reset_less)
            m.d[domain] += [we.eq(writing & holds.bit_select(dest, 1)), waddr.eq(where[dest])]
            self.copy_we[port, slot], self.copy_waddr[port, slot] = we, waddr

    def read(self, m, j, port, source=None):
        """PE ``j``'s operand of read port ``port`` (a combinational value) for ``source`` (a
        ``source_layout`` value; default the current instruction's, from the ROM)."""
        where = data.View(self.source_layout, getattr(self.sources.data, port) if source is None else source)
        value = Signal(signed(self.prog.fmt.width), name=f"pe{j}_{port}_read")
        banked = [(src, self.read_ports[j][port, slot]) for slot, src in (("mac", SRC_MAC), ("add", SRC_ADD))
                  if (port, slot) in self.read_ports[j]]
        for _, rp in banked:
            m.d.comb += rp.addr.eq(where.addr)
        with m.Switch(where.src):
            with m.Case(SRC_DIRECT):
                m.d.comb += value.eq(self.files[j][where.addr])
            for src, rp in banked:
                with m.Case(src):
                    m.d.comb += value.eq(rp.data)
            with m.Default():
                m.d.comb += value.eq(0)
        return value

    def write(self, m, j, results, accept, payload):
        """PE ``j``'s writes: ``results[slot]`` into the bank copies and output registers as decoded,
        the input registers from ``payload`` when a sample is accepted."""
        for (port, slot), wport in self.write_ports[j].items():
            m.d.comb += [wport.en.eq(self.copy_we[port, slot]), wport.addr.eq(self.copy_waddr[port, slot]),
                         wport.data.eq(results[slot])]
        n_in = self.prog.n_inputs
        # The two slots never write one register in the same cycle (SimdProgram checks).
        for i in range(len(self.outputs)):
            with m.If(self.output_we["add"][i]):
                m.d.sync += self.regs[j][n_in + i].eq(results["add"])
            with m.Elif(self.output_we["mac"][i]):
                m.d.sync += self.regs[j][n_in + i].eq(results["mac"])
        with m.If(accept):
            for k in range(n_in):
                m.d.sync += self.regs[j][k].eq(payload[k])
