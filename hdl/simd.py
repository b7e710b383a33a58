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
PE; the semantics are in :mod:`hdl.simd_isa` and reproduced bit for bit by :mod:`sim.bitexact.simd`.
Samples overlap: the next sample is written into the input registers as soon as the running program
has read them for the last time (:attr:`SimdProgram.last_input_read`), its program starts in the
cycle after the last instruction, and the outputs are offered from the registers in the cycle after
the last write (into a one-sample output buffer if not taken at once).  So a sample costs
``len(code)`` cycles in steady state (:attr:`SimdProgram.period`) and ``len(code) + stages`` from
input to output on an idle array (:attr:`SimdProgram.latency`).  The last instruction waits while
the output buffer is still occupied (back-pressure).  ``overflow`` is sticky (until reset); the
output payload carries the overflow of that sample.
"""

from amaranth.hdl import Array, Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from .ecp5 import MULT18_BITS, add_sub, mult18
from .shuffle import ShuffleNetwork
from .simd_isa import ACC_ACC, ACC_C, PIPELINED_STAGES, SimdProgram
from .simd_regfile import READ_PORTS, SRC_ADD, SRC_DIRECT, SRC_MAC, RegisterBanks

__all__ = ["SimdArray", "instruction_layout"]


def _bits(n):
    return max(1, (n - 1).bit_length())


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


class SimdArray(wiring.Component):
    """The array running one :class:`~hdl.simd_isa.SimdProgram` (elaboration-time program image).

    Ports
    -----
    i : In(stream.Signature(ArrayLayout(ArrayLayout(signed(W), n_inputs), P)))
        One sample: ``i.payload[lane][k]`` is input register ``k`` of PE ``lane``.
    o : Out(stream.Signature(StructLayout({"values": ArrayLayout(ArrayLayout(signed(W), n_out), P),
        "overflow": 1})))
    overflow : Out(1)
        Sticky: some enabled write-back overflowed the register format since reset.
    busy : Out(1)
        Executing a program.
    pc : Out(unsigned)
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
        if self.program.pipelined:
            return self._elaborate_pipelined(platform)
        m = Module()
        prog = self.program
        P, W = prog.lanes, prog.fmt.width
        AW = prog.acc_width
        layout = instruction_layout(prog)

        m.submodules.imem = imem = Memory(shape=layout, depth=len(prog.code), init=[
            {"a": ins.a, "b": ins.b, "c": ins.c, "rd": ins.rd, "route": ins.route, "acc_src": ins.acc_src,
             "neg": int(ins.neg), "cneg": int(ins.cneg), "wb": int(ins.wb), "mask": ins.mask,
             "add_x": ins.add_x, "add_y": ins.add_y, "add_rd": ins.add_rd, "add_route": ins.add_route,
             "add_y_en": int(ins.add_y_en), "add_wb": int(ins.add_wb), "add_mask": ins.add_mask,
             "pshl": ins.pshl, "pshr": ins.pshr, "cshl": ins.cshl, "rsh": ins.rsh}
            for ins in prog.code])
        rport = imem.read_port(domain="comb")
        ins = self.instruction
        m.d.comb += [rport.addr.eq(self.pc), ins.eq(rport.data)]

        running = Signal()        # pc holds an instruction of the current sample's program
        in_full = Signal()        # the input registers hold a sample whose program has not started
        out_full = Signal()       # the output buffer holds a sample not yet taken
        issue = Signal()          # the instruction at pc executes (its first stage) this cycle
        latch = Signal()          # the outputs of the finished program are offered this cycle
        sample_ovf = Signal()
        m.d.comb += self.busy.eq(running)

        rf = _RegisterFiles(m, prog, self.pc)

        # Networks: one for the MAC slot's operand a, one for the ADD slot's operand x.
        m.submodules.network = net = ShuffleNetwork(P, signed(W))
        m.submodules.add_network = add_net = ShuffleNetwork(P, signed(W))
        route_words = Array([Const(ShuffleNetwork.select_word(r) if P > 1 else 0, net.select.shape())
                             for r in prog.routes])
        m.d.comb += [net.select.eq(route_words[ins.route]), add_net.select.eq(route_words[ins.add_route])]

        # Stage 2 (stages=2): the MAC slot's accumulate / round / write half, one cycle later.
        two = prog.stages == 2
        last_pc = len(prog.code) - 1
        at_last = Signal()
        m.d.comb += at_last.eq(self.pc == last_pc)
        if two:
            ctl = Signal(layout, name="stage2_instruction")
            ctl_valid = Signal(name="stage2_valid")
            ctl_first = Signal(name="stage2_first")
            ctl_last = Signal(name="stage2_last")
            m.d.sync += [ctl.eq(ins), ctl_valid.eq(issue), ctl_first.eq(self.pc == 0), ctl_last.eq(at_last)]
        else:
            ctl, ctl_valid, ctl_first, ctl_last = ins, issue, self.pc == 0, at_last

        # Alignment shifts (formats per quantity): a shifter only where the program varies the amount.
        code = prog.code
        max_pshl = max(i.pshl for i in code)
        shifts_vary = {name: len({getattr(i, name) for i in code}) > 1 for name in ("pshl", "pshr", "cshl", "rsh")}
        const_shift = {name: getattr(code[0], name) for name in ("pshl", "pshr", "cshl", "rsh")}

        def shift_amount(name):
            return getattr(ctl, name) if shifts_vary[name] else const_shift[name]

        WIDE = max(AW, 2 * W + max_pshl, W + max(i.cshl for i in code)) + 2
        rf.decode_writes(m, "mac", ctl_valid & ctl.wb, ctl.rd, "comb")
        rf.decode_writes(m, "add", issue & ins.add_wb, ins.add_rd, "comb")
        mac_ovf, add_ovf = [], []
        for j in range(P):
            a_loc = Signal(signed(W), name=f"pe{j}_a_local")
            b = Signal(signed(W), name=f"pe{j}_b")
            c = Signal(signed(W), name=f"pe{j}_c")
            m.d.comb += [a_loc.eq(rf.read(m, j, "a")), b.eq(rf.read(m, j, "b")), c.eq(rf.read(m, j, "c")),
                         net.i[j].eq(a_loc)]
            a = Signal(signed(W), name=f"pe{j}_a")
            m.d.comb += a.eq(net.o[j])
            prod = Signal(signed(2 * W), name=f"pe{j}_prod")
            m.d.comb += prod.eq(a * b)
            if two:
                prod_s = Signal(signed(2 * W), name=f"pe{j}_prod_r")
                c_s = Signal(signed(W), name=f"pe{j}_c_r")
                m.d.sync += [prod_s.eq(prod), c_s.eq(c)]
            else:
                prod_s, c_s = prod, c
            acc = Signal(signed(AW), name=f"pe{j}_acc")
            aligned = Signal(signed(WIDE), name=f"pe{j}_aligned")
            m.d.comb += aligned.eq((prod_s << shift_amount("pshl")) >> shift_amount("pshr"))
            c_shift = Signal(signed(WIDE), name=f"pe{j}_c_shift")
            c_wide = Signal(signed(WIDE), name=f"pe{j}_c_wide")
            m.d.comb += [c_wide.eq(c_s << shift_amount("cshl")), c_shift.eq(Mux(ctl.cneg, -c_wide, c_wide))]
            base = Signal(signed(WIDE), name=f"pe{j}_base")
            with m.Switch(ctl.acc_src):
                with m.Case(ACC_ACC):
                    m.d.comb += base.eq(acc)
                with m.Case(ACC_C):
                    m.d.comb += base.eq(c_shift)
                with m.Default():
                    m.d.comb += base.eq(0)
            acc_full = Signal(signed(WIDE), name=f"pe{j}_acc_full")
            m.d.comb += acc_full.eq(Mux(ctl.neg, base - aligned, base + aligned))
            acc_next = Signal(signed(AW), name=f"pe{j}_acc_next")
            m.d.comb += acc_next.eq(acc_full[:AW].as_signed())
            rsh = shift_amount("rsh")
            rounded = Signal(signed(AW), name=f"pe{j}_rounded")
            if shifts_vary["rsh"]:
                m.d.comb += rounded.eq((acc_next + (Const(1, unsigned(AW)) << rsh >> 1)) >> rsh)
            else:
                m.d.comb += rounded.eq((acc_next + ((1 << rsh) >> 1)) >> rsh)
            enabled = Signal(name=f"pe{j}_enabled")
            m.d.comb += enabled.eq(ctl.mask[j])
            result = Signal(signed(W), name=f"pe{j}_result")
            m.d.comb += result.eq(Mux(enabled, rounded[:W].as_signed(), c_s))
            ovf = Signal(name=f"pe{j}_ovf")
            m.d.comb += ovf.eq(ctl_valid & enabled &
                               ((ctl.wb & ((rounded < prog.fmt.min_int) | (rounded > prog.fmt.max_int))) |
                                (acc_full != acc_next)))
            mac_ovf.append(ovf)

            # ADD slot: x' + (y | 0), merge y in disabled lanes; single cycle.
            x_loc = Signal(signed(W), name=f"pe{j}_x_local")
            y = Signal(signed(W), name=f"pe{j}_y")
            m.d.comb += [x_loc.eq(rf.read(m, j, "add_x")), y.eq(rf.read(m, j, "add_y")), add_net.i[j].eq(x_loc)]
            x = Signal(signed(W), name=f"pe{j}_x")
            m.d.comb += x.eq(add_net.o[j])
            total = Signal(signed(W + 1), name=f"pe{j}_sum")
            m.d.comb += total.eq(x + Mux(ins.add_y_en, y, 0))
            add_en = Signal(name=f"pe{j}_add_enabled")
            m.d.comb += add_en.eq(ins.add_mask[j])
            add_result = Signal(signed(W), name=f"pe{j}_add_result")
            m.d.comb += add_result.eq(Mux(add_en, total[:W].as_signed(), y))
            aovf = Signal(name=f"pe{j}_add_ovf")
            m.d.comb += aovf.eq(issue & ins.add_wb & add_en &
                                ((total < prog.fmt.min_int) | (total > prog.fmt.max_int)))
            add_ovf.append(aovf)

            m.d.comb += [self.network_in[j].eq(a_loc), self.network_out[j].eq(a),
                         self.add_network_in[j].eq(x_loc), self.add_network_out[j].eq(x)]
            if j == 0:
                m.d.comb += [self.pe0["a"].eq(a), self.pe0["b"].eq(b), self.pe0["c"].eq(c),
                             self.pe0["acc"].eq(acc), self.pe0["result"].eq(result),
                             self.pe0["enabled"].eq(enabled), self.pe0["x"].eq(x), self.pe0["y"].eq(y),
                             self.pe0["add_result"].eq(add_result), self.pe0["add_enabled"].eq(add_en)]
            with m.If(ctl_valid):
                m.d.sync += acc.eq(acc_next)
            rf.write(m, j, {"mac": result, "add": add_result}, self.i.valid & self.i.ready, self.i.payload[j])

        def any_of(bits, name):
            out = Signal(name=name)
            m.d.comb += out.eq(Cat(*bits).any() if bits else 0)
            return out

        # Overflow is accounted in the MAC's last stage; the ADD slot's flag is delayed to match, so
        # each event belongs to the program whose instruction is in that stage.
        add_any = any_of(add_ovf, "add_overflow")
        if two:
            add_any_s = Signal(name="add_overflow_r")
            m.d.sync += add_any_s.eq(add_any)
        else:
            add_any_s = add_any
        ovf_now = Signal()
        m.d.comb += ovf_now.eq(any_of(mac_ovf, "mac_overflow") | add_any_s)
        with m.If(ctl_valid):
            m.d.sync += sample_ovf.eq(Mux(ctl_first, ovf_now, sample_ovf | ovf_now))
        with m.If(ovf_now):
            m.d.sync += self.overflow.eq(1)

        # Control unit.  The last instruction issues only if its outputs will find the output
        # buffer free; the next sample is accepted once no instruction will read the input
        # registers again, and its program follows the current one without a gap.
        m.d.sync += latch.eq(ctl_valid & ctl_last)
        busy_next = Signal()      # the output buffer (or the offered outputs) still occupied next cycle
        m.d.comb += busy_next.eq((out_full | latch) & ~self.o.ready)
        pend = (ctl_valid & ctl_last) if two else Const(0, 1)
        m.d.comb += issue.eq(running & ~(at_last & (busy_next | pend)))
        self._sequence(m, prog, running, in_full, issue, at_last)
        live = self._live_outputs(m, prog, rf)
        m.d.comb += live.overflow.eq(sample_ovf)
        buffer = Signal(self.out_layout, name="output_buffer")
        m.d.comb += [self.o.valid.eq(out_full | latch), self.o.payload.eq(Mux(out_full, buffer, live))]
        with m.If(latch & ~self.o.ready):
            m.d.sync += [buffer.eq(live), out_full.eq(1)]
        with m.If(out_full & self.o.ready):
            m.d.sync += out_full.eq(0)
        return m


    def _sequence(self, m, prog, running, in_full, issue, at_last):
        """Program counter and input handshake (both PE pipelines): the next sample is accepted
        once no instruction will read the input registers again (``pc > last_input_read``), and
        its program follows the current one without a gap when the last instruction issues."""
        kin = prog.last_input_read
        inputs_free = ~running | (self.pc > kin) if kin >= 0 else Const(1, 1)
        m.d.comb += self.i.ready.eq(~in_full & inputs_free)
        accept = Signal()
        m.d.comb += accept.eq(self.i.valid & self.i.ready)
        take = in_full | accept
        with m.If(running):
            with m.If(issue):
                with m.If(at_last):
                    with m.If(take):
                        m.d.sync += [self.pc.eq(0), in_full.eq(0)]
                    with m.Else():
                        m.d.sync += running.eq(0)
                with m.Else():
                    m.d.sync += self.pc.eq(self.pc + 1)
                    with m.If(accept):
                        m.d.sync += in_full.eq(1)
            with m.Elif(accept):
                m.d.sync += in_full.eq(1)
        with m.Elif(take):
            m.d.sync += [running.eq(1), self.pc.eq(0), in_full.eq(0)]

    def _live_outputs(self, m, prog, rf):
        """The output registers of every PE as an ``out_layout`` value (overflow left to the caller)."""
        live = Signal(self.out_layout, name="outputs_live")
        for j, file in enumerate(rf.files):
            for t, r in enumerate(prog.outputs):
                m.d.comb += live.values[j][t].eq(file[rf.banks.direct_index(r)])
        return live

    def _elaborate_pipelined(self, platform):
        """The fully registered PE (``stages = PIPELINED_STAGES``): the same instruction semantics with
        a register after every step, so that no path crosses more than one of: the operand read (a
        LUT-RAM read and a multiplexer over its sources), one shuffle network, a DSP, one carry chain.

        Cycle ``k`` after the operand read (the instruction itself is registered one cycle before,
        ``fetch_stages = 1``): ``_R`` read | ``_N`` network, into the DSP input registers (ADD slot:
        network) | ``_M`` DSP product (ADD slot: add, merge, write) | ``_S1`` partial-product sums |
        ``_S2`` product sum | ``_A`` alignment and accumulate | ``_W`` round, merge, write | ``_F``
        overflow accounted, outputs offered after a sample's last instruction.
        """
        m = Module()
        prog = self.program
        P, W = prog.lanes, prog.fmt.width
        AW = prog.acc_width
        layout = instruction_layout(prog)
        code = prog.code
        last_pc = len(code) - 1

        m.submodules.imem = imem = Memory(shape=layout, depth=len(code), init=[
            {"a": ins.a, "b": ins.b, "c": ins.c, "rd": ins.rd, "route": ins.route, "acc_src": ins.acc_src,
             "neg": int(ins.neg), "cneg": int(ins.cneg), "wb": int(ins.wb), "mask": ins.mask,
             "add_x": ins.add_x, "add_y": ins.add_y, "add_rd": ins.add_rd, "add_route": ins.add_route,
             "add_y_en": int(ins.add_y_en), "add_wb": int(ins.add_wb), "add_mask": ins.add_mask,
             "pshl": ins.pshl, "pshr": ins.pshr, "cshl": ins.cshl, "rsh": ins.rsh}
            for ins in code])
        rport = imem.read_port(domain="comb")
        m.d.comb += rport.addr.eq(self.pc)

        running = Signal()        # pc holds an instruction of the current sample's program
        in_full = Signal()        # the input registers hold a sample whose program has not started
        out_full = Signal()       # the output buffer holds a sample not yet taken
        issue = Signal()          # the instruction at pc enters the pipeline this cycle
        at_last = Signal()
        m.d.comb += [self.busy.eq(running), at_last.eq(self.pc == last_pc)]

        # The instruction and its flags travel down the pipeline: ctl[k] is the instruction in
        # cycle k after its operand read; ctl[_R] is the fetch register.
        depth = _F + 1
        ctl = [Signal(layout, name=f"ctl{k}", reset_less=True) for k in range(depth)]
        valid = [Signal(name=f"valid{k}") for k in range(depth)]
        first = [Signal(name=f"first{k}") for k in range(depth)]
        last = [Signal(name=f"last{k}") for k in range(depth)]
        m.d.sync += [ctl[0].eq(rport.data), valid[0].eq(issue), first[0].eq(self.pc == 0),
                     last[0].eq(at_last)]
        for k in range(1, depth):
            m.d.sync += [ctl[k].eq(ctl[k - 1]), valid[k].eq(valid[k - 1]), first[k].eq(first[k - 1]),
                         last[k].eq(last[k - 1])]
        ins = ctl[_R]
        m.d.comb += self.instruction.eq(ins)

        rf = _RegisterFiles(m, prog, self.pc)

        # Networks: the route words are looked up in the read cycle and registered with the operands.
        m.submodules.network = net = ShuffleNetwork(P, signed(W))
        m.submodules.add_network = add_net = ShuffleNetwork(P, signed(W))
        route_words = Array([Const(ShuffleNetwork.select_word(r) if P > 1 else 0, net.select.shape())
                             for r in prog.routes])
        sel = Signal(net.select.shape(), name="network_select", reset_less=True)
        add_sel = Signal(net.select.shape(), name="add_network_select", reset_less=True)
        m.d.sync += [sel.eq(route_words[ins.route]), add_sel.eq(route_words[ins.add_route])]
        m.d.comb += [net.select.eq(sel), add_net.select.eq(add_sel)]

        # Write enables and addresses, decoded one cycle ahead of the write.
        rf.decode_writes(m, "mac", valid[_W - 1] & ctl[_W - 1].wb, ctl[_W - 1].rd, "sync")
        rf.decode_writes(m, "add", valid[_ADD_W - 1] & ctl[_ADD_W - 1].add_wb, ctl[_ADD_W - 1].add_rd, "sync")

        shifts_vary = {name: len({getattr(i, name) for i in code}) > 1 for name in ("pshl", "pshr", "cshl", "rsh")}
        const_shift = {name: getattr(code[0], name) for name in ("pshl", "pshr", "cshl", "rsh")}

        def shift_amount(name, k):
            return getattr(ctl[k], name) if shifts_vary[name] else const_shift[name]

        max_pshl = max(i.pshl for i in code)
        WIDE = max(AW, 2 * W + max_pshl, W + max(i.cshl for i in code)) + 2

        def delay(value, k_from, k_to, name):
            """``value`` computed in cycle ``k_from``, registered into cycle ``k_to``."""
            cur = value
            for k in range(k_from + 1, k_to + 1):
                r = Signal.like(value, name=f"{name}_{k}", reset_less=True) if not isinstance(value, int) else None
                m.d.sync += r.eq(cur)
                cur = r
            return cur

        add_ovf_any, acc_ovf_any, res_ovf_any = [], [], []
        for j in range(P):
            # _R: operand read
            a_r = Signal(signed(W), name=f"pe{j}_a_local", reset_less=True)
            b_r = Signal(signed(W), name=f"pe{j}_b", reset_less=True)
            c_r = Signal(signed(W), name=f"pe{j}_c", reset_less=True)
            x_r = Signal(signed(W), name=f"pe{j}_x_local", reset_less=True)
            y_r = Signal(signed(W), name=f"pe{j}_y", reset_less=True)
            # Each PE reads with its own copy of the operand sources (the fetch register would
            # otherwise drive the read logic of all P PEs).  A copy is stored XOR a per-PE constant
            # so that synthesis cannot merge the copies; the XOR back folds into the read logic.
            # (Bits where two PEs' constants agree are still merged; hdl.ecp5.register_copies keeps
            # every bit apart, and plain copies with "keep" too, but both routed worse:
            # docs/fpga.md, sessions 11 and 13.)
            src_bits = 2 + rf.banks.addr_bits
            mask = (j * 0x2B) % (1 << src_bits)
            for port, target in (("a", a_r), ("b", b_r), ("c", c_r), ("add_x", x_r), ("add_y", y_r)):
                copy = Signal(src_bits, name=f"pe{j}_read_{port}", reset_less=True)
                m.d.sync += copy.eq(getattr(rf.sources.data, port).as_value() ^ mask)
                m.d.sync += target.eq(rf.read(m, j, port, copy ^ mask))
            # _N: networks; a' and b into the DSP input registers, c shifted
            m.d.comb += [net.i[j].eq(a_r), add_net.i[j].eq(x_r)]
            a = net.o[j]
            prod = _split_multiply(m, platform, a, b_r, W, f"pe{j}_mul")          # in cycle _A
            c_wide = Signal(signed(WIDE), name=f"pe{j}_c_wide", reset_less=True)
            m.d.sync += c_wide.eq(c_r << shift_amount("cshl", _N))
            c_shift = Signal(signed(WIDE), name=f"pe{j}_c_shift", reset_less=True)  # _M: sign
            m.d.sync += c_shift.eq(Mux(ctl[_M].cneg, -c_wide, c_wide))
            c_shift_a = delay(c_shift, _M + 1, _A, f"pe{j}_c_shift")
            c_w = delay(c_r, _N, _W, f"pe{j}_c")                                     # merge operand

            # ADD slot: _N network, _M add / merge / write
            x_n = Signal(signed(W), name=f"pe{j}_x", reset_less=True)
            y_n = Signal(signed(W), name=f"pe{j}_y_n", reset_less=True)
            m.d.sync += [x_n.eq(add_net.o[j]), y_n.eq(y_r)]
            total = Signal(signed(W + 1), name=f"pe{j}_sum")
            m.d.comb += total.eq(x_n + Mux(ctl[_ADD_W].add_y_en, y_n, 0))
            add_en = ctl[_ADD_W].add_mask[j]
            add_result = Signal(signed(W), name=f"pe{j}_add_result")
            m.d.comb += add_result.eq(Mux(add_en, total[:W].as_signed(), y_n))
            add_ovf_any.append(valid[_ADD_W] & ctl[_ADD_W].add_wb & add_en &
                               ((total < prog.fmt.min_int) | (total > prog.fmt.max_int)))

            # _A: alignment and accumulate (one carry chain, add or subtract inside it)
            acc = Signal(signed(AW), name=f"pe{j}_acc")
            aligned = Signal(signed(WIDE), name=f"pe{j}_aligned")
            m.d.comb += aligned.eq((prod << shift_amount("pshl", _A)) >> shift_amount("pshr", _A))
            base = Signal(signed(WIDE), name=f"pe{j}_base")
            with m.Switch(ctl[_A].acc_src):
                with m.Case(ACC_ACC):
                    m.d.comb += base.eq(acc)
                with m.Case(ACC_C):
                    m.d.comb += base.eq(c_shift_a)
                with m.Default():
                    m.d.comb += base.eq(0)
            acc_full = add_sub(m, platform, base, aligned, sub=ctl[_A].neg, width=WIDE, name=f"pe{j}_acc_full")
            acc_next = acc_full[:AW].as_signed()
            with m.If(valid[_A]):
                m.d.sync += acc.eq(acc_next)
            acc_ovf = Signal(name=f"pe{j}_acc_ovf")
            m.d.sync += acc_ovf.eq(valid[_A] & ctl[_A].mask[j] & (acc_full != acc_next))

            # _W: round, merge, write
            # round half up: floor((acc + 2^(rsh-1)) / 2^rsh) = floor((floor(acc / 2^(rsh-1)) + 1) / 2), so
            # the carry chain only spans the bits from rsh - 1 up (rsh = 0: no rounding)
            rounded = Signal(signed(AW), name=f"pe{j}_rounded")
            if shifts_vary["rsh"]:
                rsh = ctl[_W].rsh
                up = Signal(signed(AW), name=f"pe{j}_round_in")
                m.d.comb += up.eq(acc >> (rsh - 1)[:len(rsh)])
                m.d.comb += rounded.eq(Mux(rsh == 0, acc, (up + 1) >> 1))
            else:
                rsh = const_shift["rsh"]
                m.d.comb += rounded.eq(((acc >> (rsh - 1)) + 1) >> 1 if rsh else acc)
            enabled = ctl[_W].mask[j]
            result = Signal(signed(W), name=f"pe{j}_result")
            m.d.comb += result.eq(Mux(enabled, rounded[:W].as_signed(), c_w))
            acc_ovf_any.append(acc_ovf)
            res_ovf_any.append(valid[_W] & enabled & ctl[_W].wb &
                               ((rounded < prog.fmt.min_int) | (rounded > prog.fmt.max_int)))

            m.d.comb += [self.network_in[j].eq(a_r), self.network_out[j].eq(a),
                         self.add_network_in[j].eq(x_r), self.add_network_out[j].eq(x_n)]
            if j == 0:
                m.d.comb += [self.pe0["a"].eq(a), self.pe0["b"].eq(b_r), self.pe0["c"].eq(c_r),
                             self.pe0["acc"].eq(acc), self.pe0["result"].eq(result),
                             self.pe0["enabled"].eq(enabled), self.pe0["x"].eq(x_n), self.pe0["y"].eq(y_n),
                             self.pe0["add_result"].eq(add_result), self.pe0["add_enabled"].eq(add_en)]
            rf.write(m, j, {"mac": result, "add": add_result}, self.i.valid & self.i.ready, self.i.payload[j])

        # Overflow: each instruction's events (ADD in _M, accumulator in _A, result in _W) registered
        # into _F, where the instruction's sample is known.
        add_ovf = Signal(name="add_overflow")
        m.d.sync += add_ovf.eq(Cat(*add_ovf_any).any())
        add_ovf_w = delay(add_ovf, _M + 1, _W, "add_overflow")
        ovf_f = Signal(name="overflow_now")
        m.d.sync += ovf_f.eq(add_ovf_w | Cat(*acc_ovf_any).any() | Cat(*res_ovf_any).any())
        sample_ovf = Signal()
        ovf_sample = Signal(name="sample_overflow")          # this sample's flag including cycle _F
        m.d.comb += ovf_sample.eq(Mux(first[_F], ovf_f, sample_ovf | ovf_f))
        with m.If(valid[_F]):
            m.d.sync += sample_ovf.eq(ovf_sample)
        with m.If(ovf_f):
            m.d.sync += self.overflow.eq(1)

        # Control unit.  A sample's outputs are copied into the output register in cycle _F of its last
        # instruction and offered from there (the output port is driven by flip-flops only).  The last
        # instruction issues only when that register will be free by then: no earlier last
        # instruction in the pipeline, and the register empty or being taken this cycle.  The next
        # sample is accepted once no instruction will read the input registers again
        # (pc > last_input_read: that instruction issued at the latest in the previous cycle and reads
        # in this one, before the write).
        latch = Signal()
        m.d.comb += latch.eq(valid[_F] & last[_F])
        in_flight = Signal()
        m.d.comb += in_flight.eq(Cat(*(valid[k] & last[k] for k in range(depth))).any())
        m.d.comb += issue.eq(running & ~(at_last & (in_flight | (out_full & ~self.o.ready))))
        self._sequence(m, prog, running, in_full, issue, at_last)
        live = self._live_outputs(m, prog, rf)
        m.d.comb += live.overflow.eq(ovf_sample)
        buffer = Signal(self.out_layout, name="output_buffer", reset_less=True)
        m.d.comb += [self.o.valid.eq(out_full), self.o.payload.eq(buffer)]
        with m.If(out_full & self.o.ready):
            m.d.sync += out_full.eq(0)
        with m.If(latch):
            m.d.sync += [buffer.eq(live), out_full.eq(1)]
        return m


class _RegisterFiles:
    """The register files of all PEs, laid out as :class:`hdl.simd_regfile.RegisterBanks` says.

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


# Pipeline positions of the fully registered PE (cycles after the operand read, ``k = 0``); the MAC
# writes at the end of _W (``stages - 1``), the ADD slot at the end of _ADD_W (``add_stages - 1``).
_R, _N, _M, _S1, _S2, _A, _W, _F = range(8)
_ADD_W = _M
assert _W + 1 == PIPELINED_STAGES


def _split_multiply(m, platform, a, b, width, name):
    """``a * b`` (``width``-bit signed operands) on registered 18x18 DSPs plus two registered sum stages.

    ``a`` and ``b`` are presented in cycle ``_N`` (they enter the DSP input registers at its end); the
    ``2 * width``-bit product is in the returned register from cycle ``_S2 + 1`` on, i.e. four
    cycles later.  ``width <= 18``: one DSP; ``width <= 35``: four (17-bit unsigned low and signed
    high halves: ``p = hh << 2l + (hl + lh) << l + ll``, the two partial sums in parallel, then one
    final sum).
    """
    if width <= MULT18_BITS:
        p = mult18(m, platform, a, b, en=1, name=f"{name}_dsp")
        s1 = Signal(signed(2 * width), name=f"{name}_s1", reset_less=True)
        s2 = Signal(signed(2 * width), name=f"{name}_prod", reset_less=True)
        m.d.sync += [s1.eq(p), s2.eq(s1)]
        return s2
    if width > 2 * (MULT18_BITS - 1) + 1:
        raise ValueError(f"the pipelined SIMD PE multiplies at most {2 * (MULT18_BITS - 1) + 1}-bit registers on "
                         f"18x18 DSPs; width {width} is not supported (use stages 1 or 2)")
    lo = width // 2                       # low halves unsigned (lo <= 17 bits), high halves signed
    al, bl = Cat(a[:lo], Const(0, 1)).as_signed(), Cat(b[:lo], Const(0, 1)).as_signed()
    ah, bh = a[lo:].as_signed(), b[lo:].as_signed()
    ll = mult18(m, platform, al, bl, en=1, name=f"{name}_ll")
    lh = mult18(m, platform, al, bh, en=1, name=f"{name}_lh")
    hl = mult18(m, platform, ah, bl, en=1, name=f"{name}_hl")
    hh = mult18(m, platform, ah, bh, en=1, name=f"{name}_hh")
    mid = Signal(signed(2 * width - lo + 1), name=f"{name}_mid", reset_less=True)
    upper = Signal(signed(2 * width - lo + 1), name=f"{name}_upper", reset_less=True)
    low = Signal(lo, name=f"{name}_low", reset_less=True)
    m.d.sync += [mid.eq(lh + hl), upper.eq((hh << lo) + (ll >> lo)), low.eq(ll[:lo])]
    prod = Signal(signed(2 * width), name=f"{name}_prod", reset_less=True)
    m.d.sync += prod.eq(Cat(low, (upper + mid)[:2 * width - lo]).as_signed())
    return prod

