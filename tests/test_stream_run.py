"""sim.stream_run: the stimulus coins, the cycle budget, payload bit conversions."""

import numpy as np
import pytest
from amaranth.hdl import signed, unsigned
from amaranth.lib import data

from robocordic.sim.stream_run import (design_timing, flatten_payload, payload_to_python, stream_coins)


def test_default_budget_accounts_for_latency_and_period():
    # the budget formula of the docstring: 10,000 + 8 s (n_in period + n_out + latency + 64)
    assert stream_coins(10, 10)[2] == 10_000 + 8 * (10 + 10 + 64)
    assert stream_coins(10, 10, latency=100_000, period=30)[2] == 10_000 + 8 * (10 * 30 + 10 + 100_000 + 64)
    assert stream_coins(10, 10, out_ready_prob=0.5, latency=1000)[2] == 10_000 + 16 * (10 + 10 + 1000 + 64)

    class Slow:
        latency, period = 5000, 40
    assert design_timing(Slow()) == (5000, 40)
    assert design_timing(Slow(), latency=7, period=2) == (7, 2)
    assert design_timing(object()) == (0, 1)
    with pytest.raises(ValueError, match="period"):
        stream_coins(1, 1, period=0)


def test_coins_prefix_independent_of_budget():
    # the valid coins are the first draws of the seeded generator: a larger budget (longer
    # latency) keeps the same input pattern, so Amaranth and Verilator stay in step
    short = stream_coins(5, 5, in_valid_prob=0.5, seed=3)[0]
    long = stream_coins(5, 5, in_valid_prob=0.5, seed=3, latency=50_000)[0]
    assert np.array_equal(short, long[:len(short)])


def test_flatten_and_back_round_trip():
    layout = data.StructLayout({"a": signed(8), "b": unsigned(4), "c": data.ArrayLayout(signed(3), 2)})
    value = {"a": -5, "b": 9, "c": [1, -2]}
    raw = flatten_payload(layout, value)
    assert raw == (-5 & 0xFF) | (9 << 8) | (1 << 12) | ((-2 & 0x7) << 15)
    assert payload_to_python(layout.from_bits(raw)) == value
    assert flatten_payload(signed(6), -1) == 0x3F
    assert flatten_payload(layout, raw | (1 << 40)) == raw      # raw ints are masked to the layout
