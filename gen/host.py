"""The host side of the host link: frames, a serial link with retries, and the designs' calls.

:func:`connect` opens a serial port (a device path or any pyserial URL: ``socket://127.0.0.1:PORT`` for
``robocordic host --port sim``) and returns a :class:`Host`, whose :meth:`Host.cordic`, :meth:`Host.ik`
and :meth:`Host.dynamics` take and return numpy arrays in the units and shapes of ``robocordic eval``.  The
conversions are the evaluation modules' (:mod:`robocordic.gen.cordic_eval`, :mod:`robocordic.gen.ik_eval`,
:mod:`robocordic.gen.dynamics_eval`); this module only moves payload bits.

The frame format is that of :mod:`robocordic.hdl.host_link` (``docs/host.md``).  :class:`SerialLink` keeps at
most the device's FIFO depth of requests unanswered; a response with a bad CRC is skipped (the reader
resynchronises on the next start byte), an error response or a missing response (``timeout``) has its
request sent again under a new sequence number, up to ``retries`` times, after the line has been quiet
for ``drain`` seconds; a request that still has no answer raises :class:`LinkError`.  A response is
accepted only for a sequence number in flight, with status ok, the right length and an intact CRC.
"""

import binascii
import os
import time
import zlib
from dataclasses import dataclass

import numpy as np
from amaranth.lib import data

from robocordic.gen.arrayio import representable_rows
from robocordic.gen.cordic_eval import quantise, run_rtl
from robocordic.gen.dynamics_eval import dynamics_for, encodable_states, torque_codes
from robocordic.gen.ik_eval import pipeline_solutions
from robocordic.gen.ik_eval import run_rtl as ik_run_rtl
from robocordic.gen.ik_plan import build_ik_plan
from robocordic.gen.program import DEFAULT_LANES, DEFAULT_WIDTH, dynamics_outputs
from robocordic.gen.robot import load_robot
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.errors import RobocordicError
from robocordic.hdl.host_top import HostTop
from robocordic.hdl.host_link import (IDENTIFY_BYTES, REQUEST_START, RESPONSE_START, STATUS, STATUS_OK,
                                      payload_bytes)
from robocordic.sim.host_sim import SimulatedDevice
from robocordic.sim.stream_run import StreamRun, flatten_payload, payload_to_python

__all__ = ["LinkError", "crc16", "request_frame", "response_frame", "Response", "FrameReader",
           "SerialLink", "PayloadCodec", "design_id", "Host", "SimulatedHost", "SIM_DIVISOR",
           "connect"]


class LinkError(RobocordicError):
    """The device did not answer a request correctly within the retries, or is another design."""


def crc16(data_bytes):
    """CRC-16/CCITT-FALSE (polynomial 0x1021, initial 0xFFFF, no reflection, no final XOR)."""
    return binascii.crc_hqx(bytes(data_bytes), 0xFFFF)


def request_frame(seq, payload):
    """``A5 SEQ LEN PAYLOAD CRC_HI CRC_LO``."""
    body = bytes([seq & 0xFF, len(payload)]) + bytes(payload)
    return bytes([REQUEST_START]) + body + crc16(body).to_bytes(2, "big")


def response_frame(seq, status, payload=b""):
    """``5A SEQ STATUS LEN PAYLOAD CRC_HI CRC_LO`` (what the device sends)."""
    body = bytes([seq & 0xFF, status, len(payload)]) + bytes(payload)
    return bytes([RESPONSE_START]) + body + crc16(body).to_bytes(2, "big")


@dataclass(frozen=True)
class Response:
    seq: int
    status: int
    payload: bytes


class FrameReader:
    """Response frames from a byte stream, resynchronising on the next start byte after garbage.

    Parameters
    ----------
    lengths : iterable of int
        Payload lengths a response may have (others are not frames: the start byte is skipped).
    """

    def __init__(self, lengths):
        self.lengths = set(lengths)
        self.buffer = bytearray()
        self.skipped = 0

    def feed(self, chunk):
        """Append bytes; return the complete, intact frames now in the buffer."""
        self.buffer += chunk
        out = []
        while True:
            start = self.buffer.find(RESPONSE_START)
            if start < 0:
                self.skipped += len(self.buffer)
                self.buffer.clear()
                return out
            if start:
                self.skipped += start
                del self.buffer[:start]
            if len(self.buffer) < 4:
                return out
            length = self.buffer[3]
            if length not in self.lengths:
                self._skip()
                continue
            end = 4 + length + 2
            if len(self.buffer) < end:
                return out
            frame = bytes(self.buffer[:end])
            if crc16(frame[1:end - 2]) != int.from_bytes(frame[end - 2:], "big"):
                self._skip()
                continue
            del self.buffer[:end]
            out.append(Response(frame[1], frame[2], frame[4:4 + length]))

    def _skip(self):
        self.skipped += 1
        del self.buffer[:1]


class SerialLink:
    """Requests and responses over a pyserial port, with a window, retries and resynchronisation.

    Parameters
    ----------
    port : serial.SerialBase
        An open port (``serial.serial_for_url(...)``).
    timeout : float
        Seconds without a response after which the requests in flight are sent again.
    retries : int
        Times a request is sent again before :class:`LinkError`.
    drain : float
        Seconds of silence awaited before requests are sent again.
    """

    def __init__(self, port, *, timeout=1.0, retries=8, drain=0.05):
        self.port = port
        self.timeout, self.retries, self.drain = timeout, retries, drain
        self.seq = 0
        self.resent = 0
        self.errors = 0
        self.identity = None
        self.identity = self.identify()

    def identify(self):
        """``(design_id, in_bytes, out_bytes, depth)`` of the device."""
        window = 1 if self.identity is None else self.identity[3]
        (payload,) = self.transact([b""], lengths={IDENTIFY_BYTES}, window=window)
        return (int.from_bytes(payload[:4], "little"), payload[4], payload[5], payload[6])

    def _next_seq(self):
        self.seq = (self.seq + 1) & 0xFF
        return self.seq

    def _quiet(self):
        """Read and drop bytes until the line has been silent for ``drain`` seconds."""
        self.port.timeout = self.drain
        while self.port.read(4096):
            pass

    def transact(self, payloads, *, lengths=None, window=None):
        """Send each payload as a request; return the response payloads in the same order."""
        if lengths is None:
            lengths = {self.identity[2]}
        window = self.identity[3] if window is None else window
        reader = FrameReader(set(lengths) | {0, IDENTIFY_BYTES})
        results = [None] * len(payloads)
        attempts = [0] * len(payloads)
        queue = list(range(len(payloads)))
        flight = {}
        last = time.monotonic()
        while queue or flight:
            while queue and len(flight) < window:
                index = queue.pop(0)
                seq = self._next_seq()
                flight[seq] = index
                self.port.write(request_frame(seq, payloads[index]))
            self.port.timeout = min(0.02, self.timeout)
            chunk = self.port.read(max(1, self.port.in_waiting))
            responses = reader.feed(chunk) if chunk else []
            for r in responses:
                if r.seq not in flight:
                    continue                          # stale, or a garbled frame's sequence number
                index = flight.pop(r.seq)
                last = time.monotonic()
                if r.status == STATUS_OK and len(r.payload) in lengths:
                    results[index] = r.payload
                else:
                    self.errors += 1
                    self._again(index, attempts, queue, STATUS.get(r.status, f"status {r.status}"))
            if flight and not responses and time.monotonic() - last > self.timeout:
                for index in flight.values():
                    self._again(index, attempts, queue, f"no response within {self.timeout} s")
                flight.clear()
                self._quiet()
                reader.buffer.clear()
                last = time.monotonic()
        return results

    def _again(self, index, attempts, queue, why):
        attempts[index] += 1
        if attempts[index] > self.retries:
            raise LinkError(f"request {index}: {why} after {self.retries} retries")
        self.resent += 1
        queue.insert(0, index)


class PayloadCodec:
    """A design's stream payloads <-> the bytes of the frames (least significant byte first)."""

    def __init__(self, in_shape, out_shape):
        self.in_shape, self.out_shape = in_shape, out_shape
        self.in_bytes = payload_bytes(_size(in_shape))
        self.out_bytes = payload_bytes(_size(out_shape))

    def encode(self, rows):
        return [flatten_payload(self.in_shape, row).to_bytes(self.in_bytes, "little") for row in rows]

    def decode(self, payloads):
        out = []
        for raw in payloads:
            bits = int.from_bytes(raw, "little") & ((1 << _size(self.out_shape)) - 1)
            out.append(payload_to_python(self.out_shape.from_bits(bits)))
        return out


def _size(shape):
    return shape.size if isinstance(shape, data.Layout) else shape.width


def design_id(component):
    """32-bit identity of a stream design: CRC-32 of its class, signature, timing and configuration."""
    text = "|".join([type(component).__name__, repr(component.signature),
                     str(getattr(component, "latency", "")), str(getattr(component, "period", "")),
                     repr(getattr(component, "config", ""))])
    return zlib.crc32(text.encode())


def _silenced(component):
    """A component built only for its ports and identity (never elaborated here)."""
    component._MustUse__silence = True
    return component


class Host:
    """A device behind the host link (see :func:`connect`).

    Every call builds the design it expects (the constructor ``robocordic eval`` uses), checks that the
    device identifies as that design, and runs the rows through the evaluation modules with
    :meth:`simulator` in place of a simulator, so its results are ``eval``'s, bit for bit.

    Parameters
    ----------
    link : SerialLink
    """

    def __init__(self, link):
        self.link = link

    def close(self):
        self.link.port.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def simulator(self, dut, rows):
        """Payload ``rows`` through the device, which must run ``dut``'s design: a
        :class:`robocordic.sim.stream_run.StreamRun` (outputs only; no cycle counts)."""
        expected = design_id(_silenced(dut))
        if self.link.identity[0] != expected:
            raise LinkError(f"the device runs another design (id {self.link.identity[0]:08x}, expected "
                            f"{expected:08x} for this {type(dut).__name__}): build and load it with "
                            f"the same options")
        codec = PayloadCodec(dut.i.payload.shape(), dut.o.payload.shape())
        start = time.perf_counter()
        outputs = codec.decode(self.link.transact(codec.encode(rows)))
        return StreamRun(outputs=outputs, in_cycles=[], out_cycles=[], cycles=0,
                         seconds=time.perf_counter() - start)

    def cordic(self, x, y, z, config=None):
        """Real ``x, y, z`` (N,) through the PE ``config`` (default ``CordicConfig()``): an (N, 4)
        array ``x, y, z, invalid`` as ``eval cordic`` writes it (a row the format cannot hold: NaN,
        flagged invalid)."""
        config = CordicConfig() if config is None else config
        inp = np.stack([np.asarray(v, dtype=np.float64) for v in (x, y, z)], axis=1)
        fmt = config.fmt
        inside = representable_rows(inp, fmt)
        held = np.where(inside[:, None], inp, 0.0)
        xi, yi, zi = quantise(config, held[:, 0], held[:, 1], held[:, 2])
        (ox, oy, oz, inv), _run = run_rtl(config, xi, yi, zi, simulator=self.simulator)
        out = np.stack([fmt.to_float(ox), fmt.to_float(oy), fmt.to_float(oz),
                        np.asarray(inv, dtype=np.float64)], axis=1)
        out[~inside, :3] = np.nan
        out[~inside, 3] = 1.0
        return out

    def ik_backend(self, plan, inputs):
        """A backend of :func:`robocordic.gen.ik_eval.pipeline_solutions`: encoded inputs -> outputs."""
        out, _run = ik_run_rtl(plan, inputs, simulator=self.simulator)
        return out

    def ik(self, poses, config, plan=None, every_pose=None):
        """Joint angles and IK status of poses (N, 4, 4) in ``config`` (4 indicators, N x 4 or K x 4),
        as ``eval ik --backend model`` gives them (:func:`robocordic.gen.ik_eval.pipeline_solutions`);
        ``plan`` default ``build_ik_plan("puma560")``."""
        plan = build_ik_plan("puma560") if plan is None else plan
        return pipeline_solutions(plan, poses, config, self.ik_backend, every_pose=every_pose)

    def dynamics(self, q, qd, qdd, robot="puma560", program=None):
        """Joint torques (N, n) of states ``q, qd, qdd`` (N, n each) on the dynamics unit (the SIMD
        array behind its CORDIC front end; ``program`` default ``eval dynamics``'s,
        :func:`robocordic.gen.dynamics_eval.dynamics_for` ``(robot, 8, 32)``); states outside the input
        formats and overflowed states give NaN rows."""
        robot = load_robot(robot) if isinstance(robot, str) else robot
        program = dynamics_for(robot, DEFAULT_LANES, DEFAULT_WIDTH) if program is None else program
        states = np.stack([np.asarray(v, dtype=np.float64) for v in (q, qd, qdd)], axis=1)
        fits = encodable_states(program, robot, states[:, 0], states[:, 1], states[:, 2])
        held = np.where(fits[:, None, None], states, 0.0)        # a state the formats cannot hold: NaN
        out, ovf, _run = torque_codes(program, robot, held[:, 0], held[:, 1], held[:, 2], rtl=True,
                                      simulator=self.simulator)
        tau = dynamics_outputs(program, robot, out)
        tau[np.asarray(ovf, dtype=bool) | ~fits] = np.nan
        return tau


#: Clock cycles per bit of the simulated device's serial line.
SIM_DIVISOR = 8


class SimulatedHost(Host):
    """``--port sim``: each design a call asks for is built behind the host link
    (:class:`robocordic.hdl.host_top.HostTop`, UART included), run as Verilog under Verilator
    (:class:`robocordic.sim.host_sim.SimulatedDevice`) and driven through a local socket, the same
    bytes a board would get.

    Parameters
    ----------
    corrupt, drop : float
        Probability that a byte on either line has a bit flipped, or is lost.
    seed : int
        Seed of the line faults.
    timeout, retries, drain :
        :class:`SerialLink`'s (seconds of simulated time pass slowly: the defaults are generous).
    divisor : int
        Clock cycles per bit of the simulated line.
    """

    def __init__(self, *, corrupt=0.0, drop=0.0, seed=0, timeout=3.0, retries=8, drain=0.2,
                 divisor=SIM_DIVISOR):
        super().__init__(None)
        self.faults = {"corrupt": corrupt, "drop": drop, "seed": seed}
        self.options = {"timeout": timeout, "retries": retries, "drain": drain}
        self.divisor = divisor
        self.device = None
        self.report = ""

    def simulator(self, dut, rows):
        ident = design_id(_silenced(dut))
        if self.link is None or self.link.identity[0] != ident:
            self.close()
            top = HostTop(dut, self.divisor, design_id=ident)
            self.device = SimulatedDevice(top, **self.faults)
            self.link = SerialLink(_open(self.device.url, 115200, self.options["timeout"]), **self.options)
        return super().simulator(dut, rows)

    def close(self):
        if self.link is not None:
            self.link.port.close()
            self.link = None
        if self.device is not None:
            self.device.close()
            self.report = self.device.report       # the line's fault counts
            self.device = None


def _open(port, baud, timeout):
    try:
        import serial
    except ImportError:
        raise RobocordicError("the host link needs pyserial: pip install 'pyserial>=3.5,<4'") from None
    try:
        return serial.serial_for_url(port, baudrate=baud, timeout=timeout)
    except (serial.SerialException, ValueError) as exc:
        errno = getattr(exc, "errno", None)
        why = os.strerror(errno) if isinstance(errno, int) else str(exc)
        raise LinkError(f"--port {port}: cannot open it ({why})") from None


def connect(port, *, baud=115200, timeout=1.0, retries=8, drain=0.05):
    """Open ``port`` and identify the device: a :class:`Host`.

    ``port``: a serial device path (``/dev/ttyUSB0``), any pyserial URL (``socket://HOST:PORT``,
    ``rfc2217://...``), or ``"sim"``: a :class:`SimulatedHost` (the designs under Verilator, no board).
    """
    if port == "sim":
        return SimulatedHost()
    line = _open(port, baud, timeout)
    try:
        return Host(SerialLink(line, timeout=timeout, retries=retries, drain=drain))
    except LinkError as exc:
        line.close()
        raise LinkError(f"--port {port}: no device answers the identify request ({exc}); is the "
                        f"bitstream loaded, and built for --baud {baud}?") from None
