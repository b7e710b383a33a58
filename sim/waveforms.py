"""Waveforms of simulations: VCD files and GTKWave save files with the streams grouped.

* :func:`stream_traces` - a trace specification for :meth:`amaranth.sim.Simulator.write_vcd` that groups
  the signals of each stream port (``valid``, ``ready``, payload fields) under the port's name in the
  GTKWave save file;
* :func:`write_waveforms` wraps ``write_vcd`` and creates the output directories;
* :func:`gtkw_signed_decimal` shows signed payload fields as signed decimals in a save file.
"""

import contextlib
import re
from pathlib import Path

from amaranth.hdl import Const, Shape, Value
from amaranth.lib import data, wiring

__all__ = ["stream_traces", "write_waveforms", "gtkw_signed_decimal"]


def _is_stream(value):
    return all(hasattr(value, attr) for attr in ("valid", "ready", "payload"))


def stream_traces(component, names=None):
    """Trace specification grouping each port of ``component`` for GTKWave.

    Parameters
    ----------
    component : amaranth.lib.wiring.Component
    names : iterable of str, optional
        Signature members to include (default: all).

    Returns
    -------
    dict
        ``{member_name: [valid, ready, payload]}`` for every stream member (payload cast to its signal, so
        the VCD shows each field as ``payload.x`` etc.; constant ``valid``/``ready`` left out), and
        ``{member_name: [signals...]}`` for other members.  Dict keys become group names in the ``.gtkw``
        file written by :meth:`amaranth.sim.Simulator.write_vcd`.
    """
    signature = component.signature
    members = list(signature.members.keys()) if names is None else list(names)
    traces = {}
    for member_name in members:
        if member_name not in signature.members:
            raise ValueError(f"{component!r} has no port {member_name!r}; ports: "
                             f"{', '.join(signature.members.keys())}")
        value = getattr(component, member_name)
        if _is_stream(value):
            group = [value.valid, value.ready, value.payload]
        elif hasattr(value, "signature") and isinstance(value.signature, wiring.Signature):
            group = [v for _, _, v in value.signature.flatten(value)]
        else:
            group = [value]
        signals = []
        for item in group:
            if isinstance(item, Const):
                continue
            item = Value.cast(item)
            if not isinstance(item, Const):
                signals.append(item)
        if signals:
            traces[member_name] = signals
    return traces


@contextlib.contextmanager
def write_waveforms(sim, vcd, gtkw=None, traces=()):
    """Context manager: ``sim.write_vcd`` with output directories created.

    Parameters
    ----------
    sim : amaranth.sim.Simulator
    vcd : str or pathlib.Path or None
        VCD file; when ``None`` nothing is recorded (the context manager does nothing), so callers can
        write ``with write_waveforms(sim, args.vcd, ...): sim.run()`` unconditionally.
    gtkw : str or pathlib.Path, optional
        GTKWave save file showing ``traces`` (grouped by dict keys, see :func:`stream_traces`).
    traces : trace specification
        Anything :meth:`~amaranth.sim.Simulator.write_vcd` accepts.
    """
    if vcd is None:
        if gtkw is not None:
            raise ValueError("a .gtkw file needs a VCD file (vcd=...) to refer to")
        yield
        return
    vcd = Path(vcd)
    vcd.parent.mkdir(parents=True, exist_ok=True)
    kwargs = {}
    if gtkw is not None:
        gtkw = Path(gtkw)
        gtkw.parent.mkdir(parents=True, exist_ok=True)
        kwargs["gtkw_file"] = str(gtkw)
    with sim.write_vcd(str(vcd), traces=traces, **kwargs):
        yield


# GTKWave trace flags (gtkwave's TR_* bits): signed decimal, right-justified; and the default hex.
_GTKW_SIGNED_DECIMAL = "@424"
_GTKW_HEX = "@22"


def _signed_payload_fields(component):
    """``{"i__payload.x", ...}``: VCD names of the signed fields of each stream payload."""
    names = set()
    for member_name in component.signature.members:
        value = getattr(component, member_name)
        if not _is_stream(value) or not isinstance(value.payload, data.View):
            continue
        layout = value.payload.shape()
        if not isinstance(layout, data.StructLayout):
            continue
        for field_name, field in layout:
            shape = field.shape
            if not isinstance(shape, data.Layout) and Shape.cast(shape).signed:
                names.add(f"{member_name}__payload.{field_name}")
    return names


def gtkw_signed_decimal(gtkw, component):
    """Show the signed payload fields of ``component``'s streams as signed decimals in a ``.gtkw``.

    Amaranth writes every trace in hexadecimal; fixed-point x/y/z codes are much easier to read as
    signed integers.  Rewrites the file in place; returns the number of traces changed.
    """
    path = Path(gtkw)
    names = _signed_payload_fields(component)
    out, changed = [], 0
    for line in path.read_text().splitlines():
        bare = line.replace("\\", "")
        base = re.sub(r"\[\d+:\d+\]$", "", bare).rsplit(".", 2)
        key = ".".join(base[-2:]) if len(base) >= 2 else ""
        if key in names and not line.startswith(("@", "-", "[")):
            out += [_GTKW_SIGNED_DECIMAL, line, _GTKW_HEX]
            changed += 1
        else:
            out.append(line)
    path.write_text("\n".join(out) + "\n")
    return changed
