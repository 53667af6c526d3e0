"""Present Current (126), Present Velocity (128) and Present Position (132) of the twin's
servos, read together as the runner's `servos.present` does: one Sync Read / Fast Sync Read of
126, 10 bytes over the twin's pseudo-terminal, decoded here and compared with the plant's
outputs; the current from a plant torque output through the torque constant; the refusals of
the options."""
from __future__ import annotations

import math
import struct

import pytest
from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, GroupSyncWrite

from conftest import PLANT_FMU
from test_twin import RawBus, spawn
from uvms_twin import dxl
from uvms_twin.servo import (CURRENT_UNIT_MA, TORQUE_CONSTANT_NM_PER_A, VELOCITY_UNIT_RPM,
                             JointMap, Servo)


def decode(data: bytes):
    """The 10 bytes at 126: (current, velocity, position), raw and signed."""
    assert len(data) == 10
    return struct.unpack("<hii", data)


def test_current_from_a_joint_torque():
    kt = TORQUE_CONSTANT_NM_PER_A
    assert kt == pytest.approx(1.783, abs=1e-3)
    s = Servo(1, 0, JointMap(2048, -1))
    s.update(0.2, -1.0, 0.0, tau=-0.5)
    cur, vel, pos = decode(s.read(126, 10)[1])
    assert cur == 0                      # torque off: no current
    assert vel == round(1.0 * 60 / (2 * math.pi) / VELOCITY_UNIT_RPM) > 0  # direction -1
    assert pos == 2048 - round(0.2 * 4096 / (2 * math.pi))
    assert s.write(64, b"\x01") == 0
    s.update(0.2, -1.0, 0.0, tau=-0.5)
    cur, _, _ = decode(s.read(126, 10)[1])
    # -0.5 N m / 1.783 N m/A = -0.2804 A = -104.2 units of 2.69 mA; direction -1: +104
    assert cur == round(0.5 / kt * 1000 / CURRENT_UNIT_MA) == 104
    s.update(0.2, -1.0, 0.0, tau=100.0)  # beyond Current Limit (38), 1193 units = 3.21 A
    assert decode(s.read(126, 10)[1])[0] == -1193
    s.update(0.2, -1.0, 0.0, tau=float("nan"))
    assert decode(s.read(126, 10)[1])[0] == 0
    s.update(0.2, -1.0, 0.0)             # no torque output: 0
    assert decode(s.read(126, 10)[1])[0] == 0
    plus = Servo(2, 1, JointMap(2048, 1), torque_constant=2.0)
    assert plus.write(64, b"\x01") == 0
    plus.update(0.0, 0.3, 0.0, tau=-0.5)
    cur, vel, _ = decode(plus.read(126, 10)[1])
    assert cur == round(-0.25 * 1000 / CURRENT_UNIT_MA) == -93 and vel > 0
    with pytest.raises(ValueError):
        Servo(3, 2, JointMap(), torque_constant=0.0)


needs_fmu = pytest.mark.skipif(not PLANT_FMU.is_file(), reason="no plant FMU")


def _signed(v: int, size: int) -> int:
    return v - (1 << (8 * size)) if v >= 1 << (8 * size - 1) else v


@needs_fmu
def test_sync_read_of_126_10_returns_the_plant_state(twin_factory, sdk_bus_factory):
    directions = (1, -1, 1)
    twin = twin_factory("--direction", *map(str, directions))
    bus = sdk_bus_factory(twin.servo_port)
    ph, port = bus.ph, bus.port
    sr = GroupSyncRead(port, ph, 126, 10)
    for i in (1, 2, 3):
        assert sr.addParam(i)
    assert sr.txRxPacket() == COMM_SUCCESS
    start = {i: _signed(sr.getData(i, 132, 4), 4) for i in (1, 2, 3)}
    for i in (1, 2, 3):
        assert ph.write1ByteTxRx(port, i, 64, 1) == (COMM_SUCCESS, 0)
    # joint 1 down, joint 2's servo up (its joint down: direction -1), joint 3 up
    goal = {1: start[1] - 300, 2: start[2] + 300, 3: start[3] + 300}
    sw = GroupSyncWrite(port, ph, 116, 4)
    for i in (1, 2, 3):
        sw.addParam(i, list(dxl.le(goal[i], 4)))
    for _ in range(60):                  # 60 lock-step plant steps of 1 ms: moving
        assert sw.txPacket() == COMM_SUCCESS
    assert sr.txRxPacket() == COMM_SUCCESS
    out = twin.status()["outputs"]
    vel = {}
    for i, d in zip((1, 2, 3), directions):
        m = JointMap(2048, d)
        q, qd = out[f"q_{i}"], out[f"qd_{i}"]
        cur = _signed(sr.getData(i, 126, 2), 2)
        vel[i] = _signed(sr.getData(i, 128, 4), 4)
        pos = _signed(sr.getData(i, 132, 4), 4)
        # the plant's joint torque over the torque constant, in 2.69 mA units, within the
        # servo's Current Limit (1193 units at power-up: a 300-tick goal step saturates it)
        want = max(-1193, min(1193, m.current_raw(out[f"tau_{i}"], TORQUE_CONSTANT_NM_PER_A)))
        assert cur == want, (i, out[f"tau_{i}"], cur)
        assert vel[i] == m.velocity_raw(qd), (i, qd)
        assert pos == m.to_ticks(q)
    # the signs: joint 1 moves down, joint 2 down with its servo reversed, joint 3 up
    assert out["qd_1"] < -0.1 and out["qd_2"] < -0.1 and out["qd_3"] > 0.1, out
    assert vel[1] < 0 and vel[2] > 0 and vel[3] > 0, vel
    # Fast Sync Read of the same span: the same bytes in one combined reply
    raw = RawBus(twin.servo_port)
    try:
        reply = b"".join(p.raw for p in raw.txrx(dxl.sync_read(126, 10, [1, 2, 3], fast=True)))
        blocks = dxl.parse_fast_sync_reply(reply, 10)
        assert [(b.id, b.error, b.crc_ok) for b in blocks] == [(i, 0, True) for i in (1, 2, 3)]
        for b in blocks:
            cur, v, pos = decode(b.data)
            assert (cur, v, pos) == (_signed(sr.getData(b.id, 126, 2), 2), vel[b.id],
                                     _signed(sr.getData(b.id, 132, 4), 4))
        # and plain Sync Read through our codec: one status packet of 10 bytes per servo
        pkts = raw.txrx(dxl.sync_read(126, 10, [3, 1]))
        assert [(p.id, decode(p.data)[1]) for p in pkts] == [(3, vel[3]), (1, vel[1])]
    finally:
        raw.close()


@needs_fmu
def test_current_from_a_named_plant_output(twin_factory, sdk_bus_factory):
    # Another plant output named as the torque (the plant FMU's own is tau_i): its joint
    # angles stand in for one (q_i [rad] read as tau_i [N m]): Present Current =
    # direction * q_i / Kt in 2.69 mA units, with the torque on.
    kt = 1.5
    twin = twin_factory("--torque-output", "q_{i}", "--torque-constant", str(kt),
                        "--direction", "-1", "1", "1")
    st = twin.status()
    assert st["torque_output"] == "q_{i}" and st["torque_constant"] == kt
    bus = sdk_bus_factory(twin.servo_port)
    ph, port = bus.ph, bus.port
    sr = GroupSyncRead(port, ph, 126, 10)
    for i in (1, 2, 3):
        assert sr.addParam(i)
    assert sr.txRxPacket() == COMM_SUCCESS
    assert [sr.getData(i, 126, 2) for i in (1, 2, 3)] == [0, 0, 0]  # torque off
    for i in (1, 2, 3):
        assert ph.write1ByteTxRx(port, i, 64, 1) == (COMM_SUCCESS, 0)
    pos = {i: _signed(sr.getData(i, 132, 4), 4) for i in (1, 2, 3)}
    sw = GroupSyncWrite(port, ph, 116, 4)
    for i in (1, 2, 3):
        sw.addParam(i, list(dxl.le(pos[i], 4)))
    assert sw.txPacket() == COMM_SUCCESS  # one step with the torque on: the present updated
    assert sr.txRxPacket() == COMM_SUCCESS
    out = twin.status()["outputs"]
    got = [_signed(sr.getData(i, 126, 2), 2) for i in (1, 2, 3)]
    want = [d * round(out[f"q_{i}"] / kt * 1000 / CURRENT_UNIT_MA)
            for i, d in zip((1, 2, 3), (-1, 1, 1))]
    want = [max(-1193, min(1193, w)) for w in want]
    assert got == want and any(g < 0 for g in got) and any(g > 0 for g in got), (got, out)


@needs_fmu
def test_torque_options_are_refused():
    for args in (["--torque-output", "no_such_{i}"], ["--torque-output", "tau"],
                 ["--torque-constant", "0"], ["--torque-constant", "nan"]):
        p = spawn(*args, "--quiet")
        _, err = p.communicate(timeout=30)
        assert p.returncode == 2 and err.startswith("uvms_twin:"), (args, err)
        assert "torque" in err, err
