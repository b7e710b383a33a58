"""A design behind the host link: serial receiver, framing, the design, serial transmitter.

:class:`HostTop` is board independent: its ports are the two serial lines.  A board's top level adds
the clock, the reset and the pins; ``robocordic host --port sim``
(:mod:`robocordic.sim.host_sim`) runs its Verilog under Verilator with the lines bridged to a socket.
"""

from amaranth.hdl import Module
from amaranth.lib import wiring
from amaranth.lib.wiring import In, Out

from robocordic.hdl.host_link import HostLink
from robocordic.hdl.uart import UartRx, UartTx, check_divisor

__all__ = ["HostTop", "DEFAULT_TIMEOUT_BITS"]

#: A request frame with no byte for this many bit times is dropped (20 byte times).
DEFAULT_TIMEOUT_BITS = 200


class HostTop(wiring.Component):
    """A stream design driven over a serial line: :class:`~robocordic.hdl.uart.UartRx` ->
    :class:`~robocordic.hdl.host_link.HostLink` -> the design -> :class:`~robocordic.hdl.uart.UartTx`.

    Parameters
    ----------
    design : wiring.Component
        Has an input stream ``i`` and an output stream ``o`` (a :class:`~robocordic.hdl.cordic.CordicPE`,
        an :class:`~robocordic.hdl.pipeline.IKPipeline`, a :class:`~robocordic.hdl.simd_dynamics.SimdDynamics`).
    divisor : int
        Clock cycles per bit of the serial line (clock frequency // baud rate), >= 4.
    design_id : int
        32 bits naming the design's configuration, reported by the identify request.
    depth : int
        Requests the link holds (a host keeps at most this many unanswered), 1..256.
    timeout_bits : int
        Bit times without a byte after which an unfinished request frame is dropped.

    Members
    -------
    rx : In(1)
        Serial line from the host (idle high).
    tx : Out(1)
        Serial line to the host (idle high).
    """

    def __init__(self, design, divisor, design_id=0, depth=4, timeout_bits=DEFAULT_TIMEOUT_BITS):
        self.design = design
        self.divisor = check_divisor(divisor)
        self.link = HostLink(design.i.payload.shape(), design.o.payload.shape(), design_id=design_id,
                             depth=depth, timeout=timeout_bits * self.divisor)
        super().__init__({"rx": In(1, init=1), "tx": Out(1, init=1)})

    def elaborate(self, platform):
        m = Module()
        m.submodules.uart_rx = rx = UartRx(self.divisor)
        m.submodules.uart_tx = tx = UartTx(self.divisor)
        m.submodules.link = link = self.link
        m.submodules.design = design = self.design
        m.d.comb += [rx.rx.eq(self.rx), self.tx.eq(tx.tx)]
        wiring.connect(m, rx.o, link.rx)
        wiring.connect(m, link.tx, tx.i)
        wiring.connect(m, link.req, design.i)
        wiring.connect(m, design.o, link.res)
        return m
