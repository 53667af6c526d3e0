"""The IMU stream's freshness items and their faults: every packet of the power-on
configuration carries PacketCounter (0x1020), SampleTimeFine (0x1060) and StatusWord (0xE020);
imu_gap (the counter jumps), imu_repeat (a packet twice), imu_stall (held, then a burst with
the original counters and sample times), imu_filter_invalid (StatusWord bit 1 clear)."""
from __future__ import annotations

import time

import pytest

from conftest import PLANT_FMU
from test_imu import ImuReader, stepper
from uvms_twin import xbus

pytestmark = pytest.mark.skipif(not PLANT_FMU.is_file(), reason="no plant FMU")


def mtdata(frames):
    return [xbus.decode_mtdata2(f.payload) for f in frames if f.mid == xbus.MTDATA2]


def stepped(frames):
    """The MTData2 packets of plant steps (not the idle stream's t = 0 samples)."""
    return [m for m in mtdata(frames) if m["sample_time_fine"] > 0]


@pytest.fixture
def stream(twin_factory, sdk_bus_factory):
    """A lock-step twin with one MTData2 packet per plant step (and no idle stream between
    steps for 5 s), the runner's cycles and the IMU port."""
    twin = twin_factory("--imu-rate", "step", "--imu-idle", "5")
    bus = sdk_bus_factory(twin.servo_port)
    imu = ImuReader(twin.imu_port)
    cycles = stepper(bus)
    imu.drain()
    yield twin, cycles, imu
    imu.close()


def test_every_packet_carries_counter_time_and_status(stream):
    twin, cycles, imu = stream
    cycles(20)
    ms = stepped(imu.frames())
    assert len(ms) == 20
    for m in ms:
        assert {xbus.PACKET_COUNTER, xbus.SAMPLE_TIME_FINE, xbus.STATUS_WORD} <= set(m["xdis"])
        assert m["status_word"] & 0x3 == 0x3          # self test, filter valid
    assert twin.status()["imu"]["status_word"] == 0x3


def test_imu_gap_skips_samples(stream):
    twin, cycles, imu = stream
    cycles(5)
    twin.ctl("fault imu_gap=3")
    cycles(10)
    ms = stepped(imu.frames())
    assert len(ms) == 15 - 3
    c = [m["packet_counter"] for m in ms]
    jumps = [(b - a) % 65536 for a, b in zip(c, c[1:])]
    assert sorted(jumps) == [1] * 10 + [4]             # one jump over the 3 skipped samples
    stf = [m["sample_time_fine"] for m in ms]
    assert stf[jumps.index(4) + 1] - stf[jumps.index(4)] == 40  # 4 steps of 1 ms
    st = twin.status()
    assert st["imu"]["skipped"] == 3 and st["faults"]["imu_gap"]["hits"] == 3
    cycles(5)
    c2 = [m["packet_counter"] for m in stepped(imu.frames())]
    assert c2 == list(range(c[-1] + 1, c[-1] + 6))     # once: then as before


def test_imu_repeat_sends_a_packet_twice(stream):
    twin, cycles, imu = stream
    cycles(3)
    twin.ctl("fault imu_repeat")
    cycles(4)
    frames = [f for f in imu.frames() if f.mid == xbus.MTDATA2
              and xbus.decode_mtdata2(f.payload)["sample_time_fine"] > 0]
    raws = [f.raw for f in frames]
    ms = mtdata(frames)
    c = [m["packet_counter"] for m in ms]
    assert len(c) == 8 and len(set(c)) == 7
    i = next(k for k in range(len(c) - 1) if c[k] == c[k + 1])
    assert raws[i] == raws[i + 1] and i == 3            # the first packet after the switch
    twin.ctl("fault imu_repeat=2")
    cycles(3)
    c = [m["packet_counter"] for m in stepped(imu.frames())]
    assert len(c) == 5 and c[0] == c[1] and c[2] == c[3] and c[4] == c[3] + 1
    assert twin.status()["imu"]["repeated"] == 3


def test_imu_stall_holds_then_bursts(stream):
    twin, cycles, imu = stream
    cycles(5)
    before = stepped(imu.frames())
    twin.ctl("fault imu_stall=150")
    t_fault = time.monotonic()
    arrivals = []                                      # (wall time, packet)

    def read():
        data = imu.ser.read(65536)
        if data:
            now = time.monotonic()
            arrivals.extend((now, m) for m in mtdata(imu.dec.feed(data)))

    for _ in range(20):                                # 20 steps, within the stall
        cycles(1)
        read()
    assert time.monotonic() - t_fault < 0.14
    read()
    assert arrivals == []                              # held
    t_end = t_fault + 0.25
    while time.monotonic() < t_end and len(arrivals) < 20:
        read()
        time.sleep(0.0005)
    assert len(arrivals) == 20
    first, last = arrivals[0][0], arrivals[-1][0]
    assert t_fault + 0.149 <= first <= t_fault + 0.165  # the stall's end
    assert last - first < 0.005                         # one burst
    c = [m["packet_counter"] for _, m in arrivals]
    assert c == list(range(before[-1]["packet_counter"] + 1, before[-1]["packet_counter"] + 21))
    stf = [m["sample_time_fine"] for _, m in arrivals]
    assert stf == list(range(before[-1]["sample_time_fine"] + 10,
                             before[-1]["sample_time_fine"] + 201, 10))  # each its own step
    st = twin.status()
    assert st["imu"]["held"] == 20 and st["faults"]["imu_stall"]["consumed"]
    cycles(3)
    assert len(stepped(imu.frames())) == 3             # once: the stream flows again


def test_imu_filter_invalid_clears_the_bit(stream):
    twin, cycles, imu = stream
    cycles(3)
    twin.ctl("fault imu_filter_invalid")
    cycles(4)
    assert [m["status_word"] for m in stepped(imu.frames())] == [0x3] * 3 + [0x1] * 4
    assert twin.status()["imu"]["status_word"] == 0x1
    twin.ctl("clear imu_filter_invalid")
    cycles(2)
    assert [m["status_word"] for m in stepped(imu.frames())] == [0x3] * 2
    t = twin.status()["t"]
    twin.ctl(f"fault imu_filter_invalid={t + 0.0025:.4f}")  # from plant time T on
    cycles(4)
    assert [m["status_word"] for m in stepped(imu.frames())] == [0x3] * 2 + [0x1] * 2
