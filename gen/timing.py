"""Late endpoints of a placed design, from nextpnr's detailed timing report.

nextpnr prints one critical path per clock.  Whether a design misses a target by one bad route or
by a thousand paths is what decides the next step, so ``robocordic synth --late NS`` asks nextpnr
for ``--detailed-timing-report`` and :func:`late_endpoints` counts every register input whose data
arrives later than ``NS`` ns after the clock edge, grouped by register.

The report's ``detailed_net_timings`` list, for every net that reaches a register input, each such
sink with its ``delay``: a ``[min, max]`` pair of *arrival times* from the launching clock edge
(the whole path to that pin; combinational pins are not listed, so a path's start is not in the
report -- the net's driver, the path's last cell, is).  Endpoints are flip-flop data and enable
pins and LUT-RAM write pins; the asynchronous-reset ``LSR`` pins are left out (the reset input is
not a clocked path).  Pins driven straight from an input pin, and -- for a design placed inside
:class:`robocordic.gen.synth.SerialIoShell`, the submodule ``design`` -- the shell's own registers, fed by
its unconstrained input pins, are counted apart; so are pins whose data arrives later than the
slowest clock's achieved period (the report's ``fmax``: every register-to-register path is at most
that long, so only a path from an input pin through logic -- a synchronous reset's LUT -- can
arrive later).  Register names are the netlist's with Yosys' cell
suffixes and the C-slowed rings' stage suffix (``_t1``) removed, so that a register's bits and ring
stages group together.
"""

import re
from collections import defaultdict

__all__ = ["late_endpoints", "register_name"]

_ENDPOINT_PORTS = re.compile(r"^(DI|M|CE|WAD\d|WD\d?|WRE|DI\d)$")


def register_name(cell):
    """The register (or net) a cell name belongs to: Yosys' cell suffixes and a ring's ``_t<k>``
    stage suffix removed (``design.pe_a.x_t1_TRELLIS_FF_Q_3`` -> ``design.pe_a.x``)."""
    name = re.sub(r"_TRELLIS_FF.*$|\$(CCU2_COMB\d|DPR16X4|DP16KD)\w*$|_ff\d+$"
                  r"|_(LUT4|PFUMX|L6MUX21|CCU2C|DPR16X4|DP16KD).*$", "", cell)
    return re.sub(r"_t\d+$", "", name)


def late_endpoints(report, limit_ns, *, inside=None, top=None):
    """Register inputs later than ``limit_ns`` in a nextpnr ``--report`` dict written with
    ``--detailed-timing-report``.

    Parameters
    ----------
    report : dict
    limit_ns : float
        Arrival time (ns after the clock edge) above which an endpoint is late.
    inside : str, optional
        Count only endpoints whose cell name starts with this prefix (``"design."``: the design
        inside the serial I/O shell); the others, pins driven straight from an input pin and pins
        later than the slowest clock's achieved period, are counted in ``outside``.
    top : int, optional
        Return only the ``top`` largest groups.

    Returns
    -------
    dict
        ``{"limit_ns", "count", "outside", "registers"}``: ``count`` late endpoints (inside),
        ``registers`` -- ``{"register", "count", "worst_ns", "driver"}`` per register (its late
        pins, the latest arrival and the cell driving that pin: the path's last cell), most
        endpoints first.

    Raises ``ValueError`` when the report has no detailed net timings.
    """
    nets = report.get("detailed_net_timings")
    if nets is None:
        raise ValueError("the nextpnr report has no detailed_net_timings: run nextpnr with "
                         "--detailed-timing-report (robocordic synth --late)")
    groups = defaultdict(lambda: [0, 0.0, ""])
    outside = 0
    periods = [1000.0 / clk["achieved"] for clk in (report.get("fmax") or {}).values() if clk.get("achieved")]
    # (later than any clocked path: from an input pin through logic; 0.05 ns for rounding)
    unclocked = max(periods) + 0.05 if periods else None
    for net in nets:
        driver = register_name(net.get("driver", ""))
        from_pin = "$tr_io" in net.get("driver", "")        # straight from an input pin
        for ep in net.get("endpoints", []):
            delay = ep["delay"]
            arrival = max(delay) if isinstance(delay, (list, tuple)) else delay
            if arrival <= limit_ns or not _ENDPOINT_PORTS.match(ep["port"]):
                continue
            if from_pin or (unclocked is not None and arrival > unclocked) or \
                    (inside is not None and not ep["cell"].startswith(inside)):
                outside += 1
                continue
            g = groups[register_name(ep["cell"])]
            g[0] += 1
            if arrival > g[1]:
                g[1], g[2] = arrival, driver
    regs = [{"register": r, "count": c, "worst_ns": round(w, 3), "driver": d}
            for r, (c, w, d) in groups.items()]
    regs.sort(key=lambda g: (-g["count"], -g["worst_ns"], g["register"]))
    return {"limit_ns": limit_ns, "count": sum(g["count"] for g in regs), "outside": outside,
            "registers": regs if top is None else regs[:top]}
