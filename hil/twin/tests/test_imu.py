"""The emulated Xsens MTi: the MTData2 stream read from its PTY, its checksums, and the pitch it
carries against the plant's pitch output with the sign convention; the configuration messages."""
from __future__ import annotations

import math
import struct
import time

import pytest
import serial
from dynamixel_sdk import GroupSyncRead, GroupSyncWrite

from uvms_twin import xbus


def f32(x: float) -> float:
    return struct.unpack(">f", struct.pack(">f", x))[0]


class ImuReader:
    def __init__(self, path: str):
        self.ser = serial.Serial(path, 115200, timeout=0)
        self.dec = xbus.Decoder()
        self.raw = bytearray()
        time.sleep(0.05)
        self.ser.reset_input_buffer()

    def frames(self, quiet: float = 0.05, limit: float = 2.0):
        """Every frame until nothing has come for `quiet` seconds."""
        out = []
        t_end = time.monotonic() + limit
        last = time.monotonic()
        while time.monotonic() < t_end:
            data = self.ser.read(65536)
            if data:
                self.raw += data
                out += self.dec.feed(data)
                last = time.monotonic()
            elif time.monotonic() - last > quiet:
                break
            else:
                time.sleep(0.002)
        return out

    def drain(self):
        """Drops what has arrived so far."""
        time.sleep(0.005)
        data = self.ser.read(1 << 20)
        self.dec.feed(data)

    def window(self, seconds: float):
        """Every frame that arrives in the next `seconds`."""
        out = []
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            data = self.ser.read(65536)
            if data:
                out += self.dec.feed(data)
            else:
                time.sleep(0.002)
        return out

    def send(self, mid: int, payload: bytes = b""):
        self.ser.write(xbus.frame(mid, payload))

    def expect(self, mid: int, timeout: float = 1.0) -> xbus.Frame:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            data = self.ser.read(65536)
            if data:
                for fr in self.dec.feed(data):
                    if fr.mid == mid:
                        return fr
            else:
                time.sleep(0.002)
        raise AssertionError(f"no message 0x{mid:02x} from the IMU")

    def close(self):
        self.ser.close()


@pytest.fixture
def imu_factory():
    made = []

    def make(path):
        r = ImuReader(path)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def stepper(bus, ids=(1, 2, 3), offsets=(80, -60, 40)):
    """Torque on and a Sync Write of goals `offsets` ticks from the present positions;
    returns a function doing n lock-step cycles (Sync Write, then a Sync Read to synchronise)."""
    ph, port = bus.ph, bus.port
    sr = GroupSyncRead(port, ph, 132, 4)
    for i in ids:
        sr.addParam(i)
    assert sr.txRxPacket() == 0
    start = {i: sr.getData(i, 132, 4) for i in ids}
    for i in ids:
        assert ph.write1ByteTxRx(port, i, 64, 1)[0] == 0
    sw = GroupSyncWrite(port, ph, 116, 4)
    for i, off in zip(ids, offsets):
        v = start[i] + off
        sw.addParam(i, list(v.to_bytes(4, "little")))

    def cycles(n):
        for _ in range(n):
            assert sw.txPacket() == 0
        assert sr.txRxPacket() == 0

    return cycles


def test_stream_checksums_and_pitch_convention(twin_factory, sdk_bus_factory, imu_factory):
    twin = twin_factory("--imu-rate", "step")
    bus = sdk_bus_factory(twin.servo_port)
    imu = imu_factory(twin.imu_port)
    cycles = stepper(bus)
    imu.drain()  # whatever came before the steps (the idle stream at t = 0)
    seen = []
    for _ in range(6):
        cycles(20)
        st = twin.status()
        frames = imu.frames()
        assert frames, "no MTData2 while stepping"
        for fr in frames:
            assert fr.mid == xbus.MTDATA2
            assert sum(fr.raw[1:]) % 256 == 0          # checksum: bytes after FA sum to 0
            seen.append(xbus.decode_mtdata2(fr.payload))
        last = seen[-1]
        # the last packet is the sample of the plant step just taken
        assert last["sample_time_fine"] == round(st["t"] * 10_000)
        pitch, rate = st["outputs"]["pitch"], st["outputs"]["pitch_rate"]
        roll_x, pitch_x, yaw_x = last["euler"]
        assert pitch_x == f32(-math.degrees(pitch))   # Xsens ENU pitch is nose-down positive
        assert (roll_x, yaw_x) == (0.0, 0.0)
        assert xbus.project_pitch_from_euler(last["euler"]) == pytest.approx(pitch, abs=1e-6)
        assert last["rate_of_turn"] == (0.0, f32(-rate), 0.0)  # project rate = -omega_y
        assert xbus.project_pitch_rate(last["rate_of_turn"]) == pytest.approx(rate, abs=1e-6)
    assert imu.dec.bad == 0 and imu.dec.skipped == 0
    counters = [m["packet_counter"] for m in seen]
    assert all((b - a) % 65536 == 1 for a, b in zip(counters, counters[1:]))
    stepped = [m for m in seen if m["sample_time_fine"] > 0]
    times = [m["sample_time_fine"] for m in stepped]
    assert times == list(range(10, 10 * len(times) + 1, 10))  # one packet per 1 ms step
    assert len(stepped) == 120
    assert stepped[0]["xdis"] == [0x1020, 0x1060, 0x2030, 0x8020, 0xE020]
    assert {m["status_word"] for m in seen} == {0x3}  # self test passed, filter valid
    pitches = [m["euler"][1] for m in stepped]
    assert max(pitches) - min(pitches) > 0.01  # the arm moved the floater


def test_default_rate_follows_plant_time(twin, sdk_bus_factory, imu_factory):
    bus = sdk_bus_factory(twin.servo_port)
    imu = imu_factory(twin.imu_port)
    cycles = stepper(bus)
    imu.drain()
    cycles(35)
    frames = [xbus.decode_mtdata2(f.payload) for f in imu.frames()]
    times = [m["sample_time_fine"] for m in frames if m["sample_time_fine"] > 0]
    assert times == [100, 200, 300]  # 100 Hz on the plant's clock: every 10 steps


def test_idle_stream_while_no_step(twin, imu_factory):
    """Lock-step, before the runner's first cycle: the current sample at the IMU rate."""
    imu = imu_factory(twin.imu_port)
    time.sleep(0.15)
    imu.drain()
    frames = [xbus.decode_mtdata2(f.payload) for f in imu.window(0.3)]
    assert 20 <= len(frames) <= 35  # 100 Hz
    assert {m["sample_time_fine"] for m in frames} == {0}
    c = [m["packet_counter"] for m in frames]
    assert c == list(range(c[0], c[0] + len(c)))


def test_configuration_messages(twin_factory, sdk_bus_factory, imu_factory):
    twin = twin_factory("--imu-rate", "step")
    bus = sdk_bus_factory(twin.servo_port)
    imu = imu_factory(twin.imu_port)
    cycles = stepper(bus)
    imu.send(xbus.GO_TO_CONFIG)
    assert imu.expect(xbus.GO_TO_CONFIG_ACK).raw == bytes.fromhex("FAFF3100D0")
    imu.drain()
    cycles(30)
    assert [f for f in imu.frames() if f.mid == xbus.MTDATA2] == []  # config: no stream
    imu.send(xbus.REQ_DID)
    assert imu.expect(xbus.DEVICE_ID).payload == bytes.fromhex("03781234")
    cfg = struct.pack(">HHHHHH", 0x1020, 0xFFFF, 0x2034, 1000, 0x8020, 1000)
    imu.send(xbus.SET_OUTPUT_CONFIGURATION, cfg)
    ack = imu.expect(xbus.OUTPUT_CONFIGURATION)
    assert ack.payload == cfg  # the acknowledge echoes the configuration
    imu.send(xbus.SET_OUTPUT_CONFIGURATION)  # ReqOutputConfiguration
    assert imu.expect(xbus.OUTPUT_CONFIGURATION).payload == cfg
    imu.send(xbus.GO_TO_MEASUREMENT)
    assert imu.expect(xbus.GO_TO_MEASUREMENT_ACK).raw == bytes.fromhex("FAFF1100F0")
    cycles(10)
    st = twin.status()
    frames = [xbus.decode_mtdata2(f.payload) for f in imu.frames() if f.mid == xbus.MTDATA2]
    assert len(frames) == 10
    last = frames[-1]
    assert last["xdis"] == [0x1020, 0x2034, 0x8020]
    assert last["euler_frame"] == xbus.NED
    pitch = st["outputs"]["pitch"]
    assert last["euler"][1] == f32(math.degrees(pitch))  # NED: Xsens pitch = project pitch
    assert last["euler"][0] == pytest.approx(180.0) or last["euler"][0] == pytest.approx(-180.0)
    assert xbus.project_pitch_from_euler(last["euler"], xbus.NED) == pytest.approx(pitch, abs=1e-6)
    # SetOutputConfiguration outside config state is refused
    imu.send(xbus.SET_OUTPUT_CONFIGURATION, cfg)
    assert imu.expect(xbus.ERROR).payload == bytes((xbus.ERROR_INVALID_MESSAGE,))
