"""The inverse perfect shuffle and the shuffle network (hdl.shuffle)."""

import itertools
import random

import pytest
from amaranth.hdl import signed
from amaranth.sim import Simulator

from robocordic.hdl.shuffle import (InverseShuffle, RouteError, ShuffleNetwork, doubling_sources, inverse_shuffle,
                         inverse_shuffle_permutation, network_model, perfect_shuffle, permute, route,
                         shift_sources, shuffle_permutation)


def test_shuffle_tables_p8():
    # Stone's perfect shuffle on 8 lanes interleaves 0..3 with 4..7: lane i goes to 2i mod 7 (i < 7).
    assert shuffle_permutation(8) == [0, 2, 4, 6, 1, 3, 5, 7]
    # The inverse sends even lanes to the lower half, odd lanes to the upper half.
    assert inverse_shuffle_permutation(8) == [0, 4, 1, 5, 2, 6, 3, 7]
    assert permute(list("abcdefgh"), inverse_shuffle_permutation(8)) == list("acegbdfh")


@pytest.mark.parametrize("lanes", [2, 4, 8, 16, 32, 64])
def test_inverse_is_inverse_and_order(lanes):
    m = lanes.bit_length() - 1
    for i in range(lanes):
        assert inverse_shuffle(perfect_shuffle(i, lanes), lanes) == i
        j = i
        for _ in range(m):
            j = inverse_shuffle(j, lanes)
        assert j == i                       # m passes are the identity
        # Stone's definition: lane i -> 2 i mod (P - 1), the last lane fixed (checked inside the
        # assert, for every lane including the last)
        assert perfect_shuffle(i, lanes) == ((2 * i) % (lanes - 1) if i != lanes - 1 else lanes - 1)


def test_bad_lanes():
    with pytest.raises(ValueError, match="lanes must be a power of two"):
        inverse_shuffle(0, 6)
    with pytest.raises(ValueError, match="sources"):
        route([0, 1, 2], 4)


@pytest.mark.parametrize("lanes", [2, 4, 8, 16, 32, 64])
def test_shifts_and_doubling_route(lanes):
    values = [100 + i for i in range(lanes)]
    for dist in range(lanes):
        src = shift_sources(lanes, dist)
        assert network_model(values, route(src)) == [values[s] for s in src]
    for k in range(lanes.bit_length() - 1):
        fw = doubling_sources(lanes, k, "forward")
        bw = doubling_sources(lanes, k, "backward")
        for j in range(lanes):
            if j >= 2 ** k:
                assert fw[j] == j - 2 ** k
            if j + 2 ** k < lanes:
                assert bw[j] == j + 2 ** k


def test_broadcast_and_blocking():
    assert network_model(list("abcd"), route([2, 2, 2, 2])) == list("cccc")
    blocked = 0
    for perm in itertools.permutations(range(4)):
        try:
            sel = route(list(perm))
        except RouteError:
            blocked += 1
            continue
        assert network_model(list(range(4)), sel) == list(perm)
    assert 0 < blocked < 24                 # an Omega network is blocking, but not for everything


def _run(dut, cases):
    outs = []

    async def bench(ctx):
        for values, select in cases:
            for j, v in enumerate(values):
                ctx.set(dut.i[j], v)
            if select is not None:
                ctx.set(dut.select, select)
            await ctx.delay(1e-9)
            outs.append([ctx.get(dut.o[j]) for j in range(len(values))])

    sim = Simulator(dut)
    sim.add_testbench(bench)
    sim.run()
    return outs


def test_rtl_inverse_shuffle():
    dut = InverseShuffle(8, signed(8))
    vals = [-3, 7, 1, 0, -128, 127, 5, 9]
    (out,) = _run(dut, [(vals, None)])
    assert out == permute(vals, inverse_shuffle_permutation(8))


def test_rtl_network_matches_model():
    rng = random.Random(1)
    lanes = 8
    dut = ShuffleNetwork(lanes, signed(12))
    cases, expected = [], []
    patterns = [shift_sources(lanes, d) for d in range(lanes)] + [[rng.randrange(lanes)] * lanes]
    for src in patterns:
        vals = [rng.randrange(-2048, 2048) for _ in range(lanes)]
        sel = route(src)
        cases.append((vals, ShuffleNetwork.select_word(sel)))
        expected.append([vals[s] for s in src])
    assert _run(dut, cases) == expected
