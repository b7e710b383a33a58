"""Run a stream component on rows of samples: the one RTL runner of the evaluation commands.

A *row* is one input payload: a dict of field values (nested dicts for nested layouts) or nested
lists for array layouts, all Python ints.  :func:`payload_rows` turns columns (one array per field,
as the bit-exact models take them) into rows; :func:`run_rows` runs the component on them through
:func:`robocordic.sim.testbench.simulate_stream` (Amaranth or Verilator, the same stimulus either way) and
returns its :class:`robocordic.sim.stream_run.StreamRun`, whose :meth:`~robocordic.sim.stream_run.StreamRun.column` gives
the outputs back as columns.
"""

import numpy as np

from robocordic.sim.testbench import simulate_stream

__all__ = ["payload_rows", "run_rows"]


def payload_rows(columns):
    """Rows of payloads from columns.

    Parameters
    ----------
    columns : dict or array
        ``{field: array (N,) or nested dict of such}`` gives N dicts with the same keys (``None``
        values are left out: fields the design fixes); an integer array ``(N, ...)`` gives N
        nested lists (array layouts, e.g. lanes x values).

    Returns
    -------
    list
        N payloads of Python ints.
    """
    if not isinstance(columns, dict):
        return np.asarray(columns).astype(np.int64).tolist()
    columns = {k: v for k, v in columns.items() if v is not None}
    nested = {k: payload_rows(v) for k, v in columns.items() if isinstance(v, dict)}
    flat = {k: np.asarray(v).astype(np.int64).tolist() for k, v in columns.items() if k not in nested}
    n = len(next(iter({**flat, **nested}.values())))
    return [{k: (nested[k][i] if k in nested else flat[k][i]) for k in columns} for i in range(n)]


def run_rows(dut, rows, *, simulator="amaranth", vcd=None, gtkw=None, traces=None, **stream_kwargs):
    """Simulate ``dut`` on payload ``rows``; returns the :class:`robocordic.sim.stream_run.StreamRun`.

    Parameters
    ----------
    dut : amaranth.lib.wiring.Component
        Input stream ``i``, output stream ``o`` (other names: ``in_stream``, ``out_stream``).
    rows : list
        Input payloads (:func:`payload_rows`).
    simulator : {"amaranth", "verilator"}
        ``"verilator"`` writes no waveform.
    vcd, gtkw : str or Path, optional
        Waveform and GTKWave save file (Amaranth only).
    traces : callable or trace specification, optional
        What the waveform shows; a callable is called with ``dut`` (only when a VCD is written),
        e.g. :func:`robocordic.sim.waveforms.stream_traces`.  Default: both streams.
    **stream_kwargs
        Stimulus parameters of :func:`robocordic.sim.testbench.simulate_stream` (``seed``, ``in_valid_prob``,
        ``out_ready_prob``, ``max_cycles``, ...).
    """
    if callable(traces):
        traces = traces(dut) if vcd is not None else None
    return simulate_stream(dut, rows, simulator=simulator, vcd=vcd, gtkw=gtkw, traces=traces,
                           **stream_kwargs)
