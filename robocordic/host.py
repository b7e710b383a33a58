"""The host driver: a design on a board, driven from Python over its serial host link.

``robocordic.host.connect(port)`` takes a serial port path, any pyserial URL, or ``"sim"`` (the design
as Verilog under Verilator behind the same UART and framing, no board) and returns a :class:`Host`
whose ``cordic(x, y, z)``, ``ik(poses, config)`` and ``dynamics(q, qd, qdd)`` take and return numpy
arrays in the units and shapes of ``robocordic eval``.  The implementation is
:mod:`robocordic.gen.host`; the frame format is in ``docs/host.md``.
"""

from robocordic.gen.host import Host, LinkError, SimulatedHost, connect

__all__ = ["connect", "Host", "SimulatedHost", "LinkError"]
