"""sim.rows: payload rows from columns, and one component run on them."""

import numpy as np

from robocordic.sim.rows import payload_rows, run_rows
from robocordic.sim.testbench import run_stream
from robocordic.sim.waveforms import stream_traces


def test_payload_rows_from_columns():
    rows = payload_rows({"x": np.array([1, -2]), "y": [3, 4], "mode": None,
                         "config": {"arm": np.array([1, 0]), "flip": [0, 1]}})
    assert rows == [{"x": 1, "y": 3, "config": {"arm": 1, "flip": 0}},
                    {"x": -2, "y": 4, "config": {"arm": 0, "flip": 1}}]
    assert all(type(r["x"]) is int for r in rows)
    lanes = payload_rows(np.arange(12).reshape(2, 3, 2))
    assert lanes == [[[0, 1], [2, 3], [4, 5]], [[6, 7], [8, 9], [10, 11]]]
    assert payload_rows({"x": np.zeros(0, dtype=np.int64)}) == []


def test_run_rows_is_run_stream(add_one):
    rows = payload_rows({"a": np.arange(-5, 15), "b": np.arange(20)})
    a = run_rows(add_one(), rows, in_valid_prob=0.7, out_ready_prob=0.6, seed=2)
    b = run_stream(add_one(), rows, in_valid_prob=0.7, out_ready_prob=0.6, seed=2)
    assert a.outputs == b.outputs and a.in_cycles == b.in_cycles and a.out_cycles == b.out_cycles
    assert list(a.column("a")) == list(range(-4, 16)) and list(a.column("b")) == list(range(20))


def test_run_rows_traces_callable_only_with_a_vcd(tmp_path, add_one):
    calls = []

    def traces(dut):
        calls.append(dut)
        return stream_traces(dut)

    rows = payload_rows({"a": [1, 2], "b": [3, 4]})
    run_rows(add_one(), rows, traces=traces)
    assert calls == []
    vcd, gtkw = tmp_path / "w.vcd", tmp_path / "w.gtkw"
    run_rows(add_one(), rows, traces=traces, vcd=vcd, gtkw=gtkw)
    assert len(calls) == 1 and "-flag" in gtkw.read_text()      # every port's group, not just i/o
