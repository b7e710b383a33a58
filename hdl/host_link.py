"""Framing of the host link: requests in, one response per request out (``docs/host.md``).

A request frame is ``A5 SEQ LEN PAYLOAD[LEN] CRC_HI CRC_LO``, a response frame
``5A SEQ STATUS LEN PAYLOAD[LEN] CRC_HI CRC_LO``; the CRC is CRC-16/CCITT-FALSE (polynomial 0x1021, initial
value 0xFFFF, MSB first, no final XOR) over the bytes from SEQ to the end of the payload.  A request's LEN
is the design's input payload in bytes (compute) or 0 (identify: the response carries the design's
identity and sizes).  Payloads are the design's stream payload bits, least significant byte first.

:class:`FrameParser` turns received bytes into requests (a bad CRC, a LEN the design does not take: an
error request that gets an error response; a frame cut short: dropped after ``timeout`` idle cycles; in
every case the parser hunts for the next start byte).  :class:`HostLink` feeds the compute requests to
the design in order, keeps the sequence number and kind of every request in a tag FIFO, and builds each
response when its result (or its error) is next in line; the design's result is taken only when the
response is being sent, so a busy serial line holds the design back and no result is lost.
"""

from amaranth.hdl import Cat, Const, Module, Mux, Shape, Signal, Value
from amaranth.lib import data, stream, wiring
from amaranth.lib.fifo import SyncFIFOBuffered
from amaranth.lib.wiring import In, Out

from robocordic.hdl.errors import RobocordicError

__all__ = ["REQUEST_START", "RESPONSE_START", "STATUS", "STATUS_OK", "STATUS_BAD_CRC",
           "STATUS_BAD_LENGTH", "KIND_COMPUTE", "KIND_IDENTIFY", "KIND_BAD_CRC", "KIND_BAD_LENGTH",
           "IDENTIFY_BYTES", "MAX_PAYLOAD_BYTES", "CRC_INIT", "CRC_POLY", "payload_bytes",
           "identify_payload", "crc16_update", "request_layout", "FrameParser", "HostLink"]

REQUEST_START = 0xA5
RESPONSE_START = 0x5A
STATUS_OK = 0
STATUS_BAD_CRC = 1
STATUS_BAD_LENGTH = 2
#: Response status byte -> meaning.
STATUS = {STATUS_OK: "ok", STATUS_BAD_CRC: "bad CRC", STATUS_BAD_LENGTH: "bad length"}

KIND_COMPUTE = 0
KIND_IDENTIFY = 1
KIND_BAD_CRC = 2
KIND_BAD_LENGTH = 3

#: Identify response payload: design id (4 bytes, LSB first), input payload bytes, output payload
#: bytes, request FIFO depth (the most requests a host may have unanswered).
IDENTIFY_BYTES = 7
#: LEN is one byte.
MAX_PAYLOAD_BYTES = 255

CRC_INIT = 0xFFFF
CRC_POLY = 0x1021


def payload_bytes(bits):
    """Bytes that carry ``bits`` payload bits."""
    return (bits + 7) // 8


def identify_payload(design_id, in_bytes, out_bytes, depth):
    """The identify response's payload as an int (byte 0 in bits 0..7)."""
    return (design_id & 0xFFFFFFFF) | in_bytes << 32 | out_bytes << 40 | depth << 48


def crc16_update(crc, byte):
    """CRC-16/CCITT-FALSE register after one byte, MSB first (Amaranth values, 16 and 8 bits)."""
    c = Value.cast(crc)
    for bit in range(7, -1, -1):
        feedback = c[15] ^ byte[bit]
        c = Cat(Const(0, 1), c[:15]) ^ Mux(feedback, CRC_POLY, 0)
    return c[:16]


def request_layout(bits):
    """A parsed request: its kind (``KIND_*``), sequence number and ``bits`` payload bits."""
    return data.StructLayout({"kind": 2, "seq": 8, "payload": bits})


def _check(name, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise RobocordicError(f"host link {name} must be an integer in {lo}..{hi}, not {value!r}")
    return value


class FrameParser(wiring.Component):
    """Request frames from bytes, checked, into a FIFO of requests.

    The parser takes a byte every cycle (a serial line cannot wait).  A frame whose LEN is neither 0
    nor the payload's byte count ends at LEN with a ``KIND_BAD_LENGTH`` request; a frame whose CRC
    does not check gives ``KIND_BAD_CRC``; a frame with no byte for ``timeout`` cycles is dropped.  A
    complete frame that finds the FIFO full is dropped (``overflow``): a host keeps at most ``depth``
    requests unanswered.

    Parameters
    ----------
    payload_bits : int
        Bits of a compute request's payload (sent in :func:`payload_bytes` bytes, at most
        :data:`MAX_PAYLOAD_BYTES`).
    depth : int
        Requests the FIFO holds, 1..256.
    timeout : int
        Idle cycles after which a frame that has not ended is dropped, >= 1.

    Members
    -------
    i : In(stream.Signature(8))
        Received bytes; ``i.ready`` is always high.
    o : Out(stream.Signature(request_layout(payload_bits)))
        Requests in arrival order: ``kind``, ``seq`` and the payload (the low ``payload_bits`` bits of
        the frame's payload bytes, the first byte lowest).
    overflow : Out(1)
        A one-cycle pulse: a frame was complete but the FIFO was full, and it was dropped.
    """

    def __init__(self, payload_bits, depth=4, timeout=1000):
        self.payload_bits = _check("payload bits", payload_bits, 1, 8 * MAX_PAYLOAD_BYTES)
        self.depth = _check("depth", depth, 1, 256)
        self.timeout = _check("timeout", timeout, 1, 1 << 30)
        self.nbytes = payload_bytes(payload_bits)
        super().__init__({"i": In(stream.Signature(8)),
                          "o": Out(stream.Signature(request_layout(payload_bits))),
                          "overflow": Out(1)})

    def elaborate(self, platform):
        m = Module()
        fifo = m.submodules.fifo = SyncFIFOBuffered(width=request_layout(self.payload_bits).size,
                                                     depth=self.depth)
        got, byte = self.i.valid, self.i.payload
        crc, seq, kind = Signal(16), Signal(8), Signal(2)
        shreg = Signal(8 * self.nbytes)
        count = Signal(range(self.nbytes + 1))
        idle = Signal(range(self.timeout + 1))
        done, done_kind = Signal(), Signal(2)
        crc_next = crc16_update(crc, byte)
        m.d.comb += self.i.ready.eq(1)
        m.d.sync += idle.eq(Mux(got, 0, Mux(idle == self.timeout, idle, idle + 1)))
        with m.If(got):
            m.d.sync += crc.eq(crc_next)
        with m.FSM():
            with m.State("HUNT"):
                with m.If(got & (byte == REQUEST_START)):
                    m.d.sync += crc.eq(CRC_INIT)
                    m.next = "SEQ"
            with m.State("SEQ"):
                with m.If(got):
                    m.d.sync += seq.eq(byte)
                    m.next = "LEN"
                self._timeout(m, got, idle)
            with m.State("LEN"):
                with m.If(got):
                    with m.If(byte == self.nbytes):
                        m.d.sync += [kind.eq(KIND_COMPUTE), count.eq(0)]
                        m.next = "PAYLOAD"
                    with m.Elif(byte == 0):
                        m.d.sync += kind.eq(KIND_IDENTIFY)
                        m.next = "CRC_HI"
                    with m.Else():
                        m.d.comb += [done.eq(1), done_kind.eq(KIND_BAD_LENGTH)]
                        m.next = "HUNT"
                self._timeout(m, got, idle)
            with m.State("PAYLOAD"):
                with m.If(got):
                    m.d.sync += [shreg.eq(Cat(shreg[8:], byte)), count.eq(count + 1)]
                    with m.If(count == self.nbytes - 1):
                        m.next = "CRC_HI"
                self._timeout(m, got, idle)
            with m.State("CRC_HI"):
                with m.If(got):
                    m.next = "CRC_LO"
                self._timeout(m, got, idle)
            with m.State("CRC_LO"):
                with m.If(got):
                    # the register over the data and its own CRC is zero when the frame is intact
                    m.d.comb += [done.eq(1), done_kind.eq(Mux(crc_next == 0, kind, KIND_BAD_CRC))]
                    m.next = "HUNT"
                self._timeout(m, got, idle)
        m.d.comb += [
            fifo.w_data.eq(Cat(done_kind, seq, shreg[:self.payload_bits])),
            fifo.w_en.eq(done),
            self.overflow.eq(done & ~fifo.w_rdy),
            self.o.valid.eq(fifo.r_rdy),
            self.o.payload.eq(fifo.r_data),
            fifo.r_en.eq(self.o.ready),
        ]
        return m

    def _timeout(self, m, got, idle):
        """Inside a state of an unfinished frame: back to hunting after ``timeout`` idle cycles."""
        with m.If(~got & (idle == self.timeout)):
            m.next = "HUNT"


class HostLink(wiring.Component):
    """Request frames in, the design's results out as response frames, in order.

    Parameters
    ----------
    in_shape, out_shape : shape or data.Layout
        The design's input and output stream payloads (each at most :data:`MAX_PAYLOAD_BYTES` bytes).
    design_id : int
        32 bits that name the design (its configuration), sent in the identify response so a host
        can tell it talks to the design it encodes for.
    depth : int
        Requests the link holds (its request and tag FIFOs), 1..256: a host keeps at most this many
        unanswered.
    timeout : int
        Idle cycles after which a frame cut short is dropped (:class:`FrameParser`).

    Members
    -------
    rx : In(stream.Signature(8))
        Bytes from the serial receiver; always taken.
    tx : Out(stream.Signature(8))
        Response bytes for the serial transmitter.
    req : Out(stream.Signature(in_shape))
        Compute requests' payloads, to the design's input stream.
    res : In(stream.Signature(out_shape))
        The design's results, taken one at a time as their responses are sent.
    overflow : Out(1)
        A one-cycle pulse: a request frame was dropped because the link held ``depth`` requests.
    """

    def __init__(self, in_shape, out_shape, design_id=0, depth=4, timeout=1000):
        self.in_bits = _check("input payload bits", _size(in_shape), 1, 8 * MAX_PAYLOAD_BYTES)
        self.out_bits = _check("output payload bits", _size(out_shape), 1, 8 * MAX_PAYLOAD_BYTES)
        self.design_id = _check("design_id", design_id, 0, 0xFFFFFFFF)
        self.depth = _check("depth", depth, 1, 256)
        self.timeout = _check("timeout", timeout, 1, 1 << 30)
        self.in_bytes, self.out_bytes = payload_bytes(self.in_bits), payload_bytes(self.out_bits)
        super().__init__({"rx": In(stream.Signature(8)), "tx": Out(stream.Signature(8)),
                          "req": Out(stream.Signature(in_shape)), "res": In(stream.Signature(out_shape)),
                          "overflow": Out(1)})

    def elaborate(self, platform):
        m = Module()
        parser = m.submodules.parser = FrameParser(self.in_bits, self.depth, self.timeout)
        tags = m.submodules.tags = SyncFIFOBuffered(width=10, depth=self.depth)
        wiring.connect(m, wiring.flipped(self.rx), parser.i)
        r = parser.o
        compute = r.payload.kind == KIND_COMPUTE
        m.d.comb += [
            self.overflow.eq(parser.overflow),
            self.req.payload.eq(r.payload.payload),
            self.req.valid.eq(r.valid & compute & tags.w_rdy),
            tags.w_data.eq(Cat(r.payload.kind, r.payload.seq)),
            tags.w_en.eq(r.valid & tags.w_rdy & (~compute | self.req.ready)),
            r.ready.eq(tags.w_en),
        ]
        self._responses(m, tags)
        return m

    def _responses(self, m, tags):
        """The response builder: pops a tag, waits for its result (compute), sends the frame."""
        body_bytes = max(self.out_bytes, IDENTIFY_BYTES)
        body = Signal(8 * body_bytes)
        kind, seq, length, crc = Signal(2), Signal(8), Signal(8), Signal(16)
        k = Signal(range(body_bytes + 6))
        status = Mux(kind[1], kind - 1, STATUS_OK)
        byte = Signal(8)
        ident = identify_payload(self.design_id, self.in_bytes, self.out_bytes, self.depth)
        with m.If(k == 0):
            m.d.comb += byte.eq(RESPONSE_START)
        with m.Elif(k == 1):
            m.d.comb += byte.eq(seq)
        with m.Elif(k == 2):
            m.d.comb += byte.eq(status)
        with m.Elif(k == 3):
            m.d.comb += byte.eq(length)
        with m.Elif(k < length + 4):
            m.d.comb += byte.eq(body[:8])
        with m.Elif(k == length + 4):
            m.d.comb += byte.eq(crc[8:])
        with m.Else():
            m.d.comb += byte.eq(crc[:8])
        with m.FSM():
            with m.State("IDLE"):
                m.d.comb += tags.r_en.eq(1)
                m.d.sync += [k.eq(0), crc.eq(CRC_INIT)]
                with m.If(tags.r_rdy):
                    m.d.sync += [kind.eq(tags.r_data[:2]), seq.eq(tags.r_data[2:])]
                    with m.If(tags.r_data[:2] == KIND_COMPUTE):
                        m.next = "RESULT"
                    with m.Elif(tags.r_data[:2] == KIND_IDENTIFY):
                        m.d.sync += [body.eq(ident), length.eq(IDENTIFY_BYTES)]
                        m.next = "SEND"
                    with m.Else():
                        m.d.sync += length.eq(0)
                        m.next = "SEND"
            with m.State("RESULT"):
                m.d.comb += self.res.ready.eq(1)
                with m.If(self.res.valid):
                    m.d.sync += [body.eq(Value.cast(self.res.payload)), length.eq(self.out_bytes)]
                    m.next = "SEND"
            with m.State("SEND"):
                m.d.comb += [self.tx.valid.eq(1), self.tx.payload.eq(byte)]
                with m.If(self.tx.ready):
                    m.d.sync += k.eq(k + 1)
                    with m.If((k >= 1) & (k < length + 4)):
                        m.d.sync += crc.eq(crc16_update(crc, byte))
                    with m.If((k >= 4) & (k < length + 4)):
                        m.d.sync += body.eq(body >> 8)
                    with m.If(k == length + 5):
                        m.next = "IDLE"


def _size(shape):
    if isinstance(shape, data.Layout):
        return shape.size
    return Shape.cast(shape).width
