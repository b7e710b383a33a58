"""The top-level ports of a component, flattened from its signature.

Emission (:mod:`robocordic.gen.emit`), the Verilator harness (:mod:`robocordic.sim.verilator`) and the place-and-route
I/O shell (:mod:`robocordic.hdl.io_shell`) all list a design's ports here, so their names and order agree.
Members that are constants (``ready`` of an ``always_ready`` stream, ``valid`` of an
``always_valid`` one) are left out: passing them to the back end fails with
``TypeError: ... not (const 1'd1)``.
"""

from amaranth.hdl import Const, Value
from amaranth.lib import wiring

__all__ = ["port_members", "ports_of"]


def port_members(component):
    """Top-level ports of a component with their names and directions, in signature order.

    Parameters
    ----------
    component : amaranth.lib.wiring.Component
        Any elaboratable with a ``signature`` attribute of type :class:`wiring.Signature`.

    Returns
    -------
    list of (str, amaranth.hdl.Value, bool)
        ``(name, value, is_input)`` per port member; ``name`` joins the signature path with ``__``
        (as Verilog emission names the port), ``lib.data`` views are cast to their underlying
        signal, and members that are :class:`~amaranth.hdl.Const` (e.g. the ``ready`` of an
        ``always_ready`` stream) are skipped.
    """
    signature = getattr(component, "signature", None)
    if not isinstance(signature, wiring.Signature):
        raise TypeError(f"{component!r} has no wiring.Signature; cannot list its ports")
    ports = []
    for path, member, value in signature.flatten(component):
        if isinstance(value, Const):
            continue
        value = Value.cast(value)
        if isinstance(value, Const):
            continue
        ports.append(("__".join(str(p) for p in path), value, member.flow == wiring.In))
    return ports


def ports_of(component):
    """Top-level port values of a component, in signature order (see :func:`port_members`)."""
    return [value for _name, value, _is_input in port_members(component)]
