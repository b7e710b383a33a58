"""A small asynchronous serial port (8N1): :class:`UartTx` and :class:`UartRx`.

The host link of a board (:mod:`robocordic.hdl.host_top`) runs over the USB serial chip most FPGA boards
carry.  Both ends send and take bytes as ``lib.stream`` payloads; the line is idle high, a byte is a start
bit (0), eight data bits least significant first, and a stop bit (1), each ``divisor`` clock cycles long
(``divisor = clock frequency // baud rate``).  The style follows amaranth-stdio's ``serial.py``: the divisor
is a parameter validated up front, the receiver samples each bit in its middle after a two-flip-flop
synchroniser and reports frame errors and overruns.
"""

from amaranth.hdl import Cat, Const, Module, Signal
from amaranth.lib import data, stream, wiring
from amaranth.lib.cdc import FFSynchronizer
from amaranth.lib.wiring import In, Out

from robocordic.hdl.errors import RobocordicError

__all__ = ["MIN_DIVISOR", "MAX_DIVISOR", "check_divisor", "UartTx", "UartRx"]

#: Smallest clock cycles per bit: the receiver needs two cycles either side of a bit's middle.
MIN_DIVISOR = 4
#: Largest clock cycles per bit (a 24-bit counter: 9600 baud up to 160 GHz clocks).
MAX_DIVISOR = (1 << 24) - 1


def check_divisor(divisor):
    """``divisor`` (clock cycles per bit) as an int, or :class:`RobocordicError` naming the range."""
    if isinstance(divisor, bool) or not isinstance(divisor, int) or \
            not MIN_DIVISOR <= divisor <= MAX_DIVISOR:
        raise RobocordicError(f"UART divisor (clock cycles per bit) must be an integer in "
                              f"{MIN_DIVISOR}..{MAX_DIVISOR}, not {divisor!r}")
    return divisor


class UartTx(wiring.Component):
    """Serial transmitter, 8 data bits, no parity, one stop bit.

    Parameters
    ----------
    divisor : int
        Clock cycles per bit, in :data:`MIN_DIVISOR`..:data:`MAX_DIVISOR` (clock frequency // baud rate).

    Members
    -------
    i : In(stream.Signature(8))
        Bytes to send; ``i.ready`` is high while the line is idle and in the last cycle of a stop
        bit, so back-to-back bytes leave no gap.
    tx : Out(1)
        The serial line, idle high, from a register.
    """

    def __init__(self, divisor):
        self.divisor = check_divisor(divisor)
        super().__init__({"i": In(stream.Signature(8)), "tx": Out(1, init=1)})

    def elaborate(self, platform):
        m = Module()
        shreg = Signal(10, init=0x3FF)                # start, 8 data bits, stop; bit 0 on the line
        timer = Signal(range(self.divisor))
        bits = Signal(range(11))                      # bits still to send (0: idle)
        m.d.comb += [self.tx.eq(shreg[0]),
                     # idle, or the stop bit's last cycle: the next byte follows with no gap
                     self.i.ready.eq((bits == 0) | ((bits == 1) & (timer == 0)))]
        with m.If(self.i.ready & self.i.valid):
            m.d.sync += [shreg.eq(Cat(Const(0, 1), self.i.payload, Const(1, 1))),
                         bits.eq(10), timer.eq(self.divisor - 1)]
        with m.Elif((bits != 0) & (timer == 0)):
            m.d.sync += [shreg.eq(Cat(shreg[1:], Const(1, 1))), bits.eq(bits - 1),
                         timer.eq(self.divisor - 1)]
        with m.Elif(bits != 0):
            m.d.sync += timer.eq(timer - 1)
        return m


class UartRx(wiring.Component):
    """Serial receiver, 8 data bits, no parity, one stop bit.

    The line passes a two-flip-flop synchroniser; a falling edge starts a byte, the start bit is
    checked in its middle (a shorter low pulse is ignored) and each following bit is sampled
    ``divisor`` cycles after the previous one.  A byte whose stop bit is low is not delivered (a
    frame error; the receiver then waits for the line to go high).  A serial line cannot be held
    back: a byte that completes while the previous one still waits on ``o`` is dropped (an overrun).

    Parameters
    ----------
    divisor : int
        Clock cycles per bit, in :data:`MIN_DIVISOR`..:data:`MAX_DIVISOR` (clock frequency // baud rate).

    Members
    -------
    rx : In(1)
        The serial line (asynchronous; idle high).
    o : Out(stream.Signature(8))
        Received bytes; each is held until taken.
    error : Out(data.StructLayout({"frame": 1, "overrun": 1}))
        One-cycle pulses: a stop bit was low (the byte is dropped), a byte was dropped because the
        previous one was not taken.
    """

    def __init__(self, divisor):
        self.divisor = check_divisor(divisor)
        super().__init__({"rx": In(1, init=1), "o": Out(stream.Signature(8)),
                          "error": Out(data.StructLayout({"frame": 1, "overrun": 1}))})

    def elaborate(self, platform):
        m = Module()
        line = Signal(init=1)
        m.submodules.sync = FFSynchronizer(self.rx, line, init=1)
        timer = Signal(range(self.divisor))
        bitno = Signal(range(8))
        shreg = Signal(8)
        with m.If(self.o.valid & self.o.ready):
            m.d.sync += self.o.valid.eq(0)
        with m.FSM():
            with m.State("IDLE"):
                with m.If(~line):
                    m.d.sync += timer.eq(self.divisor // 2 - 1)
                    m.next = "START"
            with m.State("START"):
                with m.If(timer != 0):
                    m.d.sync += timer.eq(timer - 1)
                with m.Elif(line):
                    m.next = "IDLE"                   # a glitch, not a start bit
                with m.Else():
                    m.d.sync += [timer.eq(self.divisor - 1), bitno.eq(0)]
                    m.next = "DATA"
            with m.State("DATA"):
                with m.If(timer != 0):
                    m.d.sync += timer.eq(timer - 1)
                with m.Else():
                    m.d.sync += [shreg.eq(Cat(shreg[1:], line)), bitno.eq(bitno + 1),
                                 timer.eq(self.divisor - 1)]
                    with m.If(bitno == 7):
                        m.next = "STOP"
            with m.State("STOP"):
                with m.If(timer != 0):
                    m.d.sync += timer.eq(timer - 1)
                with m.Elif(~line):
                    m.d.comb += self.error.frame.eq(1)
                    m.next = "BREAK"
                with m.Else():
                    with m.If(self.o.valid & ~self.o.ready):
                        m.d.comb += self.error.overrun.eq(1)
                    with m.Else():
                        m.d.sync += [self.o.payload.eq(shreg), self.o.valid.eq(1)]
                    m.next = "IDLE"
            with m.State("BREAK"):
                with m.If(line):
                    m.next = "IDLE"
        return m
