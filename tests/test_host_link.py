"""The host link's framing (:mod:`robocordic.hdl.host_link`) against the host's frame code
(:mod:`robocordic.gen.host`) and an independent CRC (``binascii.crc_hqx``), in the Amaranth simulator at the
byte level: intact requests, identify, a bad CRC, a bad length, a frame cut short, a full FIFO, and
back-pressure from the transmitter."""

import binascii
import gc

import numpy as np
import pytest
from amaranth.hdl import Const, Module, Signal, signed
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out
from amaranth.sim import Simulator

from robocordic.gen.host import FrameReader, PayloadCodec, crc16, request_frame, response_frame
from robocordic.hdl.errors import RobocordicError
from robocordic.hdl.host_link import (STATUS_BAD_CRC, STATUS_BAD_LENGTH, STATUS_OK, FrameParser, HostLink,
                                      crc16_update, identify_payload)

IN = data.StructLayout({"a": signed(12), "b": 5})
OUT = data.StructLayout({"s": signed(13), "flag": 1})


class Adder(wiring.Component):
    """s = a + b, flag = a < 0, two register stages with a stream handshake."""

    def __init__(self):
        super().__init__({"i": In(stream.Signature(IN)), "o": Out(stream.Signature(OUT))})

    def elaborate(self, platform):
        m = Module()
        mid = Signal(OUT)
        mid_valid = Signal()
        take = ~self.o.valid | self.o.ready
        m.d.comb += self.i.ready.eq(take & (~mid_valid | take))
        with m.If(take):
            m.d.sync += [self.o.valid.eq(mid_valid), self.o.payload.eq(mid), mid_valid.eq(self.i.valid)]
            m.d.sync += [mid.s.eq(self.i.payload.a + self.i.payload.b), mid.flag.eq(self.i.payload.a < 0)]
        return m


def _reference(row):
    return {"s": row["a"] + row["b"], "flag": int(row["a"] < 0)}


def test_crc_matches_binascii():
    data_bytes = np.random.default_rng(1).integers(0, 256, 40).tolist()
    crc = 0xFFFF
    for b in data_bytes:
        crc = _const_value(crc16_update(Const(crc, 16), Const(b, 8)))
    assert crc == binascii.crc_hqx(bytes(data_bytes), 0xFFFF) == crc16(data_bytes)
    assert crc16(b"123456789") == 0x29B1              # the CRC-16/CCITT-FALSE check value


def _const_value(value):
    m = Module()
    out = Signal(16)
    m.d.comb += out.eq(value)
    result = []
    sim = Simulator(m)

    async def bench(ctx):
        result.append(ctx.get(out))
    sim.add_testbench(bench)
    sim.run()
    return result[0]


def _run(link_bytes, n_tx, *, gaps=None, ready_prob=0.5, depth=4, timeout=40, seed=0, max_cycles=20000):
    """Feed ``link_bytes`` (one every 3 cycles, plus ``gaps[k]`` idle cycles before byte k) into a
    HostLink around the Adder; return the first ``n_tx`` bytes it sends (tx ready with ``ready_prob``)."""
    design = Adder()
    link = HostLink(IN, OUT, design_id=0x12345678, depth=depth, timeout=timeout)
    m = Module()
    m.submodules.link, m.submodules.design = link, design
    wiring.connect(m, link.req, design.i)
    wiring.connect(m, design.o, link.res)
    rng = np.random.default_rng(seed)
    sent = []
    gaps = gaps or {}

    async def feed(ctx):
        for k, b in enumerate(link_bytes):
            await ctx.tick().repeat(2 + gaps.get(k, 0))
            ctx.set(link.rx.payload, b)
            ctx.set(link.rx.valid, 1)
            await ctx.tick()
            ctx.set(link.rx.valid, 0)

    async def drain(ctx):
        for _ in range(max_cycles):
            if len(sent) >= n_tx:
                break
            ready = int(rng.random() < ready_prob)
            ctx.set(link.tx.ready, ready)
            if ready and ctx.get(link.tx.valid):
                sent.append(ctx.get(link.tx.payload))
            await ctx.tick()
    sim = Simulator(m)
    sim.add_clock(1e-8)
    sim.add_testbench(feed, background=True)
    sim.add_testbench(drain)
    sim.run()
    return bytes(sent)


ROWS = [{"a": -2048, "b": 31}, {"a": 2047, "b": 0}, {"a": -1, "b": 7}, {"a": 300, "b": 12}]


def _result_bytes(row):
    return PayloadCodec(OUT, OUT).encode([_reference(row)])[0]


def test_requests_get_their_responses_in_order_under_back_pressure():
    codec = PayloadCodec(IN, OUT)
    payloads = codec.encode(ROWS)
    stream_in = b"".join(request_frame(10 + k, p) for k, p in enumerate(payloads))
    stream_in += request_frame(99, b"")                              # identify
    expected = b"".join(response_frame(10 + k, STATUS_OK, _result_bytes(r)) for k, r in enumerate(ROWS))
    expected += response_frame(99, STATUS_OK, identify_payload(0x12345678, 3, 2, 4).to_bytes(7, "little"))
    got = _run(stream_in, len(expected), ready_prob=0.3)
    assert got == expected
    frames = FrameReader({2, 7}).feed(got)
    assert [codec.decode([f.payload])[0] for f in frames[:4]] == [_reference(r) for r in ROWS]


def test_bad_crc_bad_length_and_a_cut_frame_never_give_a_result():
    codec = PayloadCodec(IN, OUT)
    good = codec.encode(ROWS[:2])
    corrupt = bytearray(request_frame(1, good[0]))
    corrupt[4] ^= 0x10                                                  # a payload bit flipped
    bad_length = request_frame(2, good[0] + b"\x00")                    # LEN 4: not this design's
    cut = request_frame(3, good[0])[:-2]                                # CRC never arrives
    intact = request_frame(4, good[1])
    stream_in = bytes(corrupt) + bad_length + cut + intact
    expected = (response_frame(1, STATUS_BAD_CRC) + response_frame(2, STATUS_BAD_LENGTH)
                + response_frame(4, STATUS_OK, _result_bytes(ROWS[1])))
    gap_before_intact = len(corrupt) + len(bad_length) + len(cut)
    got = _run(stream_in, len(expected), gaps={gap_before_intact: 60}, ready_prob=1.0)
    assert got == expected


def test_a_full_fifo_drops_whole_frames_and_answers_the_rest():
    codec = PayloadCodec(IN, OUT)
    payloads = codec.encode(ROWS)
    stream_in = b"".join(request_frame(k, p) for k, p in enumerate(payloads * 2))
    got = _run(stream_in, 200, depth=1, ready_prob=0.05, max_cycles=3000)
    frames = FrameReader({2}).feed(got)
    assert 0 < len(frames) < 8
    for f in frames:                                  # every answer is the right one for its request
        assert f.status == STATUS_OK
        assert codec.decode([f.payload])[0] == _reference(ROWS[f.seq % 4])


@pytest.mark.filterwarnings("ignore::amaranth.hdl.UnusedElaboratable")   # the refused instances
def test_parameters_are_checked():
    with pytest.raises(RobocordicError, match="depth must be an integer in 1..256"):
        HostLink(IN, OUT, depth=0)
    with pytest.raises(RobocordicError, match="payload bits must be an integer in 1..2040"):
        FrameParser(4000)
    with pytest.raises(RobocordicError, match="design_id"):
        HostLink(IN, OUT, design_id=1 << 32)
    gc.collect()                                      # the refused instances go now, warning filtered
