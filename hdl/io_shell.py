"""A place-and-route harness for designs with more port bits than the package has pins."""

from amaranth.hdl import Cat, Const, Module, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from .ports import port_members

__all__ = ["SerialIoShell"]


class SerialIoShell(wiring.Component):
    """Every port of a design registered in a shift register, on three package pins.

    Every input port of the wrapped ``design`` is driven from one shift register fed by pin
    ``serial_in``; every output port is captured into a shift register (``load`` high) that shifts
    out on ``serial_out`` (``load`` low).  All logic of the design stays observable (nothing is
    optimised away) and all its ports are registered, so the measured Fmax is that of the design's
    internal register-to-register paths plus one register at each port, as when it sits in a larger
    system.  Each port bit has a register of its own between the design and the shift register
    (the inputs a copy of the shift register, the outputs registered before the capture): the
    shift registers run along the die's edge by their pins, and without it a port's logic in the
    design (an output FIFO's read, an input's conversion) was pulled towards them and timed over
    that route.  It costs two flip-flops per input bit and two flip-flops + a LUT per output bit;
    the inputs reach the design a cycle after they are shifted in, the outputs are captured a
    cycle after the design drives them.  ``port_registers=False`` leaves them out (the ports
    straight on the shift registers: one flip-flop per input bit, one flip-flop + LUT per output
    bit).

    Parameters
    ----------
    design : amaranth.lib.wiring.Component
        The wrapped design (submodule ``design``); its ports are :func:`robocordic.hdl.ports.port_members`,
        concatenated in signature order (the first input port's bit 0 is the last bit shifted in;
        the first output port's bit 0 is the first bit shifted out).
    port_registers : bool
        A register per port bit between the design and the shift registers (default True).

    Members
    -------
    serial_in : In(1)
        Shifted into the input register each cycle (towards the high end).
    load : In(1)
        High: capture every output port into the output register; low: shift it towards bit 0.
    serial_out : Out(1)
        Bit 0 of the output register.

    Attributes
    ----------
    input_bits, output_bits : int
        Bits of the design's input and output ports (the two registers' widths).
    flip_flops : int
        Flip-flops the shell adds (one LUT per output bit besides).
    """

    def __init__(self, design, *, port_registers=True):
        if not isinstance(port_registers, bool):
            raise TypeError(f"port_registers must be True or False, not {port_registers!r}")
        self.design = design
        self.port_registers = port_registers
        self._ports = port_members(design)
        super().__init__({"serial_in": In(1), "load": In(1), "serial_out": Out(1)})

    @property
    def input_bits(self):
        return sum(len(v) for _, v, is_in in self._ports if is_in)

    @property
    def output_bits(self):
        return sum(len(v) for _, v, is_in in self._ports if not is_in)

    @property
    def flip_flops(self):
        """Flip-flops the shell adds: its shift registers, and the port registers when present."""
        return (2 if self.port_registers else 1) * (self.input_bits + self.output_bits)

    def elaborate(self, platform):
        m = Module()
        m.submodules.design = self.design
        if self.input_bits:
            self._elaborate_inputs(m)
        if self.output_bits:
            self._elaborate_outputs(m)
        return m

    def _elaborate_inputs(self, m):
        """Input shift register: ``serial_in`` enters at bit 0; each port reads its slice of the
        shift register's copy ``held`` (a cycle later; the shift register itself without port
        registers)."""
        shift_in = Signal(self.input_bits)
        m.d.sync += shift_in.eq(Cat(self.serial_in, shift_in[:-1]))
        held = shift_in
        if self.port_registers:
            held = Signal(self.input_bits)
            m.d.sync += held.eq(shift_in)
        offset = 0
        for _, value, is_in in self._ports:
            if is_in:
                m.d.comb += value.eq(held[offset:offset + len(value)])
                offset += len(value)

    def _elaborate_outputs(self, m):
        """Output shift register: loads every output port as registered a cycle earlier
        (``outputs``; as it is now without port registers), shifts out at bit 0."""
        ports = Cat(*[value for _, value, is_in in self._ports if not is_in])
        outputs = ports
        if self.port_registers:
            outputs = Signal(self.output_bits, name="outputs")     # the output ports, registered
            m.d.sync += outputs.eq(ports)
        shift_out = Signal(self.output_bits)
        with m.If(self.load):
            m.d.sync += shift_out.eq(outputs)
        with m.Else():
            m.d.sync += shift_out.eq(Cat(shift_out[1:], Const(0, 1)))
        m.d.comb += self.serial_out.eq(shift_out[0])
