"""The UART (:mod:`robocordic.hdl.uart`) against a Python reference of 8N1 framing: the transmitter's line
sampled bit by bit, the receiver fed a reference line (back-to-back bytes, idle gaps, a glitch, a frame
error, an overrun), and the two in loopback."""

import gc

import numpy as np
import pytest
from amaranth.hdl import Module
from amaranth.sim import Simulator

from robocordic.hdl.errors import RobocordicError
from robocordic.hdl.uart import UartRx, UartTx


def line_8n1(byte, divisor, stop=1):
    """Reference: the line levels of one byte, ``divisor`` cycles per bit (start, LSB first, stop)."""
    bits = [0] + [(byte >> k) & 1 for k in range(8)] + [stop]
    return [b for b in bits for _ in range(divisor)]


def decode_8n1(levels, divisor):
    """Reference: bytes on a line, each bit read in its middle after the start bit's falling edge."""
    out, t = [], 0
    while t < len(levels):
        if levels[t] == 0:
            bits = [levels[t + divisor * k + divisor // 2] for k in range(10)
                    if t + divisor * k + divisor // 2 < len(levels)]
            if len(bits) < 10:
                break
            assert bits[0] == 0 and bits[9] == 1, f"bad frame at {t}"
            out.append(sum(b << k for k, b in enumerate(bits[1:9])))
            t += divisor * 10 - divisor // 2        # into the stop bit: the next low is a start
        else:
            t += 1
    return out


@pytest.mark.parametrize("divisor", [4, 7])
def test_transmitter_line_is_8n1(divisor):
    tx = UartTx(divisor)
    data = [0x00, 0xFF, 0xA5, 0x5A, 0x01, 0x80]
    levels = []

    async def bench(ctx):
        for k, b in enumerate(data):
            ctx.set(tx.i.payload, b)
            ctx.set(tx.i.valid, 1)
            while True:
                ready = ctx.get(tx.i.ready)
                levels.append(ctx.get(tx.tx))
                await ctx.tick()
                if ready:
                    break
            ctx.set(tx.i.valid, 0)
            if k == 2:                                       # an idle gap
                for _ in range(3 * divisor):
                    levels.append(ctx.get(tx.tx))
                    await ctx.tick()
        for _ in range(12 * divisor):
            levels.append(ctx.get(tx.tx))
            await ctx.tick()
    sim = Simulator(tx)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    assert decode_8n1(levels, divisor) == data
    first = levels.index(0)
    # back-to-back bytes: exactly 10 bit times each, no gap
    assert levels[first:first + 20 * divisor] == line_8n1(0x00, divisor) + line_8n1(0xFF, divisor)


def _receive(divisor, levels, take=lambda k: True):
    rx = UartRx(divisor)
    got, errors = [], {"frame": 0, "overrun": 0}

    async def bench(ctx):
        for k, level in enumerate(levels):
            ctx.set(rx.rx, level)
            ready = int(take(k))
            ctx.set(rx.o.ready, ready)
            if ready and ctx.get(rx.o.valid):
                got.append(ctx.get(rx.o.payload))
            for name in errors:
                errors[name] += ctx.get(getattr(rx.error, name))
            await ctx.tick()
    sim = Simulator(rx)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    return got, errors


@pytest.mark.parametrize("divisor", [4, 7])
def test_receiver_reads_a_reference_line(divisor):
    rng = np.random.default_rng(divisor)
    data = rng.integers(0, 256, 12).tolist()
    levels = [1] * 5
    for k, b in enumerate(data):
        levels += line_8n1(b, divisor)
        if k % 4 == 3:
            levels += [1] * int(rng.integers(1, 3 * divisor))
    levels += [0] + [1] * (divisor + 3)               # a one-cycle glitch is not a start bit
    levels += line_8n1(0x3C, divisor, stop=0) + [0] * (2 * divisor) + [1] * (2 * divisor)  # frame error
    levels += line_8n1(0xC3, divisor) + [1] * (4 * divisor)
    got, errors = _receive(divisor, levels)
    assert got == data + [0xC3]
    assert errors == {"frame": 1, "overrun": 0}


def test_receiver_reports_an_overrun_and_keeps_the_first_byte():
    divisor = 5
    levels = [1] * 4 + line_8n1(0x11, divisor) + line_8n1(0x22, divisor) + [1] * 20
    stall = len(levels) - 15                          # nobody takes a byte until then
    got, errors = _receive(divisor, levels, take=lambda k: k > stall)
    assert got == [0x11] and errors["overrun"] == 1


def test_loopback():
    divisor = 4
    m = Module()
    m.submodules.tx, m.submodules.rx = tx, rx = UartTx(divisor), UartRx(divisor)
    m.d.comb += rx.rx.eq(tx.tx)
    data = list(range(0, 256, 17)) + [0xFF, 0x00]
    got = []

    async def bench(ctx):
        ctx.set(rx.o.ready, 1)
        pending = list(data)
        for _ in range(12 * divisor * len(data) + 50):
            if pending:
                ctx.set(tx.i.payload, pending[0])
                ctx.set(tx.i.valid, 1)
                if ctx.get(tx.i.ready):
                    pending.pop(0)
            else:
                ctx.set(tx.i.valid, 0)
            if ctx.get(rx.o.valid):
                got.append(ctx.get(rx.o.payload))
            await ctx.tick()
    sim = Simulator(m)
    sim.add_clock(1e-8)
    sim.add_testbench(bench)
    sim.run()
    assert got == data


@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")   # the refused instances
@pytest.mark.parametrize("divisor", [3, 0, 2.5, True, 1 << 24])
def test_divisor_is_checked(divisor):
    with pytest.raises(RobocordicError, match=r"UART divisor .* must be an integer in 4\.\.16777215"):
        UartTx(divisor)
    with pytest.raises(RobocordicError, match="UART divisor"):
        UartRx(divisor)
    gc.collect()                                      # the refused instances go now, warning filtered
