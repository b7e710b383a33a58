"""The unrolled CORDIC PE: one pipeline register stage per ``stages_per_register`` ops of the
schedule, one sample per cycle.

:class:`UnrolledBuilder` walks :attr:`robocordic.hdl.cordic_schedule.CordicSchedule.stages` (fold, normalise,
the op groups, output) and registers the state dict of :class:`robocordic.hdl.cordic_datapath.DatapathEmitter`
after every stage; the flow control (credit FIFO, global stall enable or none) wraps the pipeline.
:class:`robocordic.hdl.cordic.CordicPE` is the component; its ``elaborate`` calls :func:`build_unrolled`.
"""

from amaranth.hdl import Module, Signal, Const, Cat

from robocordic.hdl.cordic_datapath import DatapathEmitter, nonzero_outputs
from robocordic.hdl.credit import CreditFifo, comb_read_fits
from robocordic.hdl.ecp5 import MULT18_BITS, mult18

__all__ = ["build_unrolled", "UnrolledBuilder", "stored_fields", "dsp_products"]


def stored_fields(config):
    """Output fields that are not constant for this PE (what the output FIFO must hold): y is
    0 in vectoring and z is 0 in rotation, so a fixed-mode PE stores one of them."""
    return nonzero_outputs(config) + ["invalid"]


def dsp_products(schedule, stage):
    """True when the unrolled stage ``stage`` starts with the correction's multiply and its
    operands fit 18 x 18 bits: the products then come from :func:`robocordic.hdl.ecp5.mult18`."""
    s = schedule
    if not isinstance(stage, list) or not stage:
        return False
    op = s.ops[stage[0]]
    return (op.kind == "corr" and op.part == "mul"
            and max(s.correction_operand_bits) <= MULT18_BITS)


def build_unrolled(pe, platform=None):
    """The :class:`amaranth.hdl.Module` of the unrolled PE ``pe`` (a :class:`robocordic.hdl.cordic.CordicPE`)."""
    return UnrolledBuilder(pe, platform).build()


class UnrolledBuilder:
    """Builds the unrolled PE of ``pe`` stage by stage (see the module docstring)."""

    def __init__(self, pe, platform=None):
        self.pe = pe
        self.platform = platform
        self.cfg = pe.config
        self.s = pe.config.schedule
        self.m = Module()
        self.em = DatapathEmitter(self.m, self.cfg, platform, unrolled=True)
        self.fifo = None
        self.fields = None
        self.products = {}           # the correction products, registered by the stage after theirs
        self.product_stage = None    # that stage's index

    def build(self):
        cfg, s, pe = self.cfg, self.s, self.pe
        self.en = self._flow_control()
        f = pe.i.payload.function if cfg.function == "runtime" else None
        mc = pe.i.payload.mode if cfg.mode == "runtime" else None
        st = None
        valid_prev = pe.i.valid & pe.i.ready if cfg.flow_control == "credit" else pe.i.valid
        for k, stage in enumerate(s.stages):
            pre = f"st{k}"
            if stage == "output3":
                self._output(st, valid_prev, pre)
                break
            st, done = self._stage(k, stage, st, f, mc, pre)
            st, valid_prev = self._register(st, done, valid_prev, pre)
        return self.m

    def _flow_control(self):
        """The pipeline's clock enable (a constant 1 unless ``flow_control="stall"``) and, for
        ``"credit"``, the output FIFO and its credit handshake."""
        m, pe = self.m, self.pe
        fc = self.cfg.flow_control
        if fc == "stall":
            en = Signal()
            m.d.comb += [en.eq(pe.o.ready | ~pe.o.valid), pe.i.ready.eq(en)]
        else:
            en = Const(1, 1)             # free-running pipeline: no clock enable on its registers
        if fc == "credit":
            # Credits: samples in flight + results in the FIFO never exceed its depth, so the FIFO
            # cannot overflow; i.ready comes from a register-fed compare, not from o.ready.
            fields = self.fields = stored_fields(self.cfg)
            # read combinationally when small (LUT RAM): no output register, no cycle
            # (hdl.credit.comb_read_fits; the schedule's latency follows the same rule)
            fifo = self.fifo = m.submodules.out_fifo = CreditFifo(
                sum(len(pe.o.payload[k]) for k in fields), pe.credits,
                registered_read=not comb_read_fits(pe.credits))
            m.d.comb += [pe.i.ready.eq(fifo.has_credit),
                         fifo.take_in.eq(pe.i.valid & pe.i.ready),
                         pe.o.valid.eq(fifo.o.valid), fifo.o.ready.eq(pe.o.ready)]
            pos = 0
            for k in fields:
                wd = len(pe.o.payload[k])
                m.d.comb += pe.o.payload[k].eq(fifo.o.payload[pos:pos + wd])
                pos += wd
        return en

    def _stage(self, k, stage, st, f, mc, pre):
        """The logic of stage ``k`` on the registered state ``st``: ``(state, done)``, ``done``
        the values that are registers already (the DSP products)."""
        em, s = self.em, self.s
        done = {}
        if stage == "fold":
            p = self.pe.i.payload
            st = em.fold(p.x, p.y, p.z, f, mc, pre, split=s.stages[1] in ("fold1b", "fold12"))
        elif stage == "fold12":
            st = em.fold12(st, pre)
        elif stage in ("fold1b", "fold2", "normalise", "normalise2", "output", "output2"):
            st = getattr(em, stage)(st, pre)
        else:
            todo = list(stage)
            if dsp_products(s, stage):
                self._start_products(k, s.ops[todo.pop(0)], st, pre)
            for idx in todo:
                st = em.op(s.ops[idx], st, f"{pre}_op{idx}", s.zero_lsbs[idx])
            if k == self.product_stage:
                done, self.products = self.products, {}
        return st, done

    def _start_products(self, k, op, st, pre):
        """The correction products on two registered multipliers: operand registers at the end of
        stage ``k``, product registers at the end of the next (a MULT18X18D's input and output
        registers on ECP5); x, y go on through the product window's factors meanwhile (see
        :func:`robocordic.hdl.cordic_schedule.build_schedule`)."""
        self.products = {}
        for key, src in (("x", "y"), ("y", "x")):
            zc = st["z"][:op.zbits].as_signed()
            self.products["p" + key] = mult18(self.m, self.platform, zc, st[src][op.t:].as_signed(),
                                              en=self.en, name=f"{pre}_m{key}")
        self.product_stage = k + 1

    def _register(self, st, done, valid_prev, pre):
        """The stage's registers (the values in ``done`` are registers already) and its valid."""
        m = self.m
        regs = dict(done)
        v = Signal(name=f"{pre}_valid")
        with m.If(self.en):
            m.d.sync += v.eq(valid_prev)
            for key, val in st.items():
                if key in regs:
                    continue
                # data registers without reset (only the valid bits need one; reset-less
                # registers also feed the DSP operand registers directly)
                r = Signal(val.shape(), name=f"{pre}_r_{key}", reset_less=True)
                m.d.sync += r.eq(val)
                regs[key] = r
        return regs, v

    def _output(self, st, valid_prev, pre):
        """The overflow test and the output: into the credit FIFO, else the output register."""
        m, s, o = self.m, self.s, self.pe.o
        if s.output_bias:
            # the rounding's half LSB is in (BiasOp): truncate, no rounding chain
            st = {**st, "x": st["x"][s.guard:].as_signed(), "y": st["y"][s.guard:].as_signed()}
        out = self.em.output3(st, pre)
        if self.cfg.flow_control == "credit":
            m.d.comb += [self.fifo.w_data.eq(Cat(*(out[k] for k in self.fields))),
                         self.fifo.w_en.eq(valid_prev)]
            return
        with m.If(self.en):
            m.d.sync += [o.payload.x.eq(out["x"]), o.payload.y.eq(out["y"]),
                         o.payload.z.eq(out["z"]), o.payload.invalid.eq(out["invalid"]),
                         o.valid.eq(valid_prev)]
