"""The host driver (:mod:`robocordic.gen.host`, ``robocordic host``) end to end: driver -> bytes -> UART ->
framing -> design, as Verilog under Verilator (``--port sim``), against ``robocordic eval --backend model``
bit for bit; and a line that corrupts and loses bytes, on which every request still gets its right
answer (or the call reports an error), never a wrong one."""

import numpy as np
import pytest

import robocordic.host
from robocordic.gen.cordic_eval import model_outputs, quantise
from robocordic.gen.host import (FrameReader, Host, LinkError, PayloadCodec, SerialLink, SimulatedHost, crc16,
                                 design_id, request_frame, response_frame)
from robocordic.gen.ik_eval import pipeline_solutions, sample_poses
from robocordic.gen.ik_plan import build_ik_plan
from robocordic.hdl.cordic_config import CordicConfig
from robocordic.hdl.host_link import STATUS_BAD_CRC, STATUS_BAD_LENGTH, STATUS_OK, identify_payload
from robocordic.hdl.pipeline import IKPipeline
from robocordic.sim.bitexact.pipeline import pipeline_model
from robocordic.sim.golden import kinematics as kin
from robocordic.sim.stream_run import payload_to_python
from robocordic.sim.verilator import verilator_available

needs_verilator = pytest.mark.skipif(not verilator_available(), reason="Verilator not installed")

#: The PE of the simulated-board tests (one Verilator build for both).
PE = CordicConfig(mode="vectoring")


@pytest.fixture(scope="module")
def build_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("host")


@pytest.fixture
def in_build(build_dir, monkeypatch):
    monkeypatch.chdir(build_dir)
    return build_dir


def test_frame_reader_resynchronises_and_skips_damaged_frames():
    good = [response_frame(k, STATUS_OK, bytes([k, 0x5A, 0xA5])) for k in range(4)]
    damaged = bytearray(good[1])
    damaged[5] ^= 0x01
    stream = b"\x5a\x00\x17" + good[0] + bytes(damaged) + b"\x00\x5a" + good[2] + good[3][:4]
    reader = FrameReader({3})
    frames = reader.feed(stream)
    assert [(f.seq, f.payload) for f in frames] == [(0, bytes([0, 0x5A, 0xA5])), (2, bytes([2, 0x5A, 0xA5]))]
    assert [f.seq for f in reader.feed(good[3][4:])] == [3]
    assert request_frame(7, b"\x01\x02") == bytes([0xA5, 7, 2, 1, 2]) + crc16(b"\x07\x02\x01\x02").to_bytes(2, "big")


def test_public_module_reexports_the_driver():
    assert robocordic.host.connect is robocordic.gen.host.connect
    assert robocordic.host.Host is robocordic.gen.host.Host


def _cordic_rows(n, seed):
    rng = np.random.default_rng(seed)
    rows = rng.uniform(-1.5, 1.5, (n, 3))
    rows[0] = [100.0, 0.0, 0.0]                     # outside Q4.20: NaN, flagged, never sent
    return rows


@needs_verilator
def test_host_cordic_sim_equals_eval_model(in_build, cli):
    np.save("x.npy", _cordic_rows(12, 1))
    cli.ok(["host", "cordic", "--port", "sim", "--mode", "vectoring", "--in", "x.npy", "--out", "h.npy"])
    cli.ok(["eval", "cordic", "--function", "circular", "--mode", "vectoring", "--backend", "model",
            "--in", "x.npy", "--out", "m.npy"])
    host, model = np.load("h.npy"), np.load("m.npy")
    assert np.isnan(host[0, :3]).all() and host[0, 3] == 1
    assert np.array_equal(host, model, equal_nan=True)



@needs_verilator
def test_a_faulty_line_gives_right_answers_or_errors_never_wrong_ones(in_build):
    config = PE
    x, y, z = _cordic_rows(40, 2)[1:].T
    xi, yi, zi = quantise(config, x, y, z)
    expected = np.stack([np.asarray(v, dtype=np.float64) for v in model_outputs(config, xi, yi, zi)], axis=1)
    fmt = config.fmt
    expected[:, :3] = fmt.to_float(expected[:, :3].astype(np.int64))
    with SimulatedHost(corrupt=0.01, drop=0.01, seed=5, timeout=0.3, drain=0.05, retries=20) as host:
        outcomes = []
        for k in range(0, len(x), 13):                 # three calls, each all-or-error
            try:
                outcomes.append((k, host.cordic(x[k:k + 13], y[k:k + 13], z[k:k + 13], config)))
            except LinkError as exc:
                outcomes.append((k, exc))
        resent = host.link.resent
    corrupted, dropped = (int(v) for v in host.report.split()[3::2])
    answered = [(k, out) for k, out in outcomes if not isinstance(out, LinkError)]
    assert answered, outcomes
    for k, out in answered:
        assert np.array_equal(out, expected[k:k + len(out)])
    assert corrupted > 0 and dropped > 0 and resent > 0, host.report   # the faults did hit



class ModelDevice:
    """A pyserial-like port whose far end is a design's bit-exact model behind the frame protocol,
    in Python (the serial IK pipeline's Verilog takes minutes to build; ``docs/host.md`` has the
    ``host ik --port sim`` run)."""

    def __init__(self, dut, model, depth=4):
        self.codec = PayloadCodec(dut.i.payload.shape(), dut.o.payload.shape())
        self.ident, self.model, self.depth = design_id(dut), model, depth
        self.timeout, self.buffer, self.out = 1.0, bytearray(), bytearray()

    @property
    def in_waiting(self):
        return len(self.out)

    def write(self, data):
        self.buffer += data
        while self.buffer:
            if self.buffer[0] != 0xA5:                 # hunt for a start byte, as HostLink does
                del self.buffer[0]
                continue
            if len(self.buffer) < 3:
                break
            if self.buffer[2] not in (0, self.codec.in_bytes):
                self.out += response_frame(self.buffer[1], STATUS_BAD_LENGTH, b"")
                del self.buffer[:3]
                continue
            end = 3 + self.buffer[2] + 2
            if len(self.buffer) < end:
                break
            frame, self.buffer = bytes(self.buffer[:end]), self.buffer[end:]
            if crc16(frame[1:-2]) != int.from_bytes(frame[-2:], "big"):
                self.out += response_frame(frame[1], STATUS_BAD_CRC, b"")
                continue
            payload = frame[3:-2]
            if not payload:
                answer = identify_payload(self.ident, self.codec.in_bytes, self.codec.out_bytes,
                                          self.depth).to_bytes(7, "little")
            else:
                row = payload_to_python(self.codec.in_shape.from_bits(int.from_bytes(payload, "little")))
                answer = PayloadCodec(self.codec.out_shape, self.codec.out_shape).encode(self.model([row]))[0]
            self.out += response_frame(frame[1], STATUS_OK, answer)
        return len(data)

    def read(self, n=1):
        chunk, self.out = bytes(self.out[:n]), self.out[n:]
        return chunk

    def close(self):
        pass


def _ik_model(plan):
    def model(rows):
        inputs = {k: np.array([r[k] for r in rows]) for k in rows[0] if k != "config"}
        inputs["config"] = {b: np.array([r["config"][b] for r in rows]) for b in rows[0]["config"]}
        out = pipeline_model(plan, inputs)
        return [{k: ({b: int(out[k][b][i]) for b in out[k]} if isinstance(out[k], dict) else int(out[k][i]))
                 for k in out} for i in range(len(rows))]
    return model


def test_host_ik_payloads_round_trip_to_the_model():
    """The IK calls of the driver (pose encoding, configuration bits, flags, out-of-range poses,
    every pose in each of K configurations) through frames to a model device: ``eval ik --backend
    model``'s answers, bit for bit."""
    plan = build_ik_plan("puma560", arch="serial")
    poses, _configs = sample_poses("puma560", 3, np.random.default_rng(4))
    poses[1, 0, 3] = 50.0                          # outside the pipeline's input format: never sent
    configs = np.array(kin.CONFIGS[:3])
    pipeline = IKPipeline(plan)
    pipeline._MustUse__silence = True              # only its ports are used
    device = ModelDevice(pipeline, _ik_model(plan))
    with Host(SerialLink(device)) as host:
        q, status = host.ik(poses, configs, plan=plan, every_pose=True)
    q_ref, status_ref = pipeline_solutions(plan, poses, configs, "model", every_pose=True)
    assert q.shape == (3, 3, 6)
    assert np.array_equal(q, q_ref, equal_nan=True) and np.array_equal(status, status_ref)
    assert (status[1] == kin.IK_OUT_OF_RANGE).all() and (status[0] == kin.IK_OK).all()


class FaultyLine:
    """A port between the driver and ``device`` whose lines flip a bit of, or lose, each byte with
    probability ``p`` (each direction)."""

    def __init__(self, device, p, seed):
        self.device, self.p, self.rng = device, p, np.random.default_rng(seed)
        self.timeout, self.faults = 1.0, 0

    def _damage(self, data):
        out = bytearray()
        for b in data:
            u = self.rng.random()
            if u < self.p:                                  # lost
                self.faults += 1
                continue
            if u < 2 * self.p:                              # one bit flipped
                self.faults += 1
                b ^= 1 << int(self.rng.integers(8))
            out.append(b)
        return bytes(out)

    @property
    def in_waiting(self):
        return self.device.in_waiting

    def write(self, data):
        self.device.write(self._damage(data))
        return len(data)

    def read(self, n=1):
        return self._damage(self.device.read(n))

    def close(self):
        pass


def test_host_ik_on_a_faulty_line_gives_right_answers():
    """IK requests (42-byte frames, 25-byte responses) over a line that corrupts and loses 1 % of the
    bytes each way: every answer equals ``eval ik --backend model``'s, with requests sent again."""
    plan = build_ik_plan("puma560", arch="serial")
    poses, _configs = sample_poses("puma560", 3, np.random.default_rng(7))
    configs = np.array(kin.CONFIGS)
    pipeline = IKPipeline(plan)
    pipeline._MustUse__silence = True
    line = FaultyLine(ModelDevice(pipeline, _ik_model(plan)), 0.01, seed=3)
    with Host(SerialLink(line, timeout=0.05, retries=30, drain=0.01)) as host:
        q, status = host.ik(poses, configs, plan=plan, every_pose=True)
        resent, errors = host.link.resent, host.link.errors
    q_ref, status_ref = pipeline_solutions(plan, poses, configs, "model", every_pose=True)
    assert np.array_equal(q, q_ref, equal_nan=True) and np.array_equal(status, status_ref)
    assert line.faults > 5 and resent > 0 and errors > 0, (line.faults, resent, errors)


def test_a_missing_or_silent_port_is_a_clear_error(tmp_path, cli):
    import os
    np.save(tmp_path / "x.npy", _cordic_rows(2, 0))
    argv = ["host", "cordic", "--in", str(tmp_path / "x.npy"), "--out", str(tmp_path / "y.npy")]
    err = cli.error(argv + ["--port", str(tmp_path / "ttyUSB9")])
    assert f"--port {tmp_path / 'ttyUSB9'}: cannot open it (No such file or directory)" in err
    master, slave = os.openpty()                       # a terminal nothing answers on: no bitstream
    try:
        err = cli.error(argv + ["--port", os.ttyname(slave), "--timeout", "0.05", "--retries", "1"])
    finally:
        os.close(master)
        os.close(slave)
    assert "no device answers the identify request" in err and "--baud 115200" in err
    assert not (tmp_path / "y.npy").exists()
