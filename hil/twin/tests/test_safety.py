"""What the runner's safety monitors watch, on the twin through its pseudo-terminal: the Bus
Watchdog tripping when the host stops talking (killed or stopped), the joints stopping; the
Realtime Tick as the servo's own clock; profiles; the multi-turn Present Position; per-servo
model numbers; the reboot and torque_loss faults; replies delayed beyond a period, queued in
order; the control channel's per-servo status."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS, GroupSyncRead, GroupSyncWrite

from conftest import PLANT_FMU, TWIN_DIR
from test_twin import RawBus, spawn
from uvms_twin import dxl
from uvms_twin.servo import JointMap

pytestmark = pytest.mark.skipif(not PLANT_FMU.is_file(), reason="no plant FMU")

IDS = (1, 2, 3)


def servos(status):
    return {s["id"]: s for s in status["servos"]}


def wait_until(pred, timeout=2.0, step=0.005):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(step)
    return pred()


# a runner in another process: torque on, the Bus Watchdog armed, goals `offset` ticks from the
# joints (toward the middle of the range) and a Sync Read every 5 ms, until it is stopped or
# killed; prints "armed" once armed
RUNNER = textwrap.dedent("""
    import sys, time
    from dynamixel_sdk import GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler
    port = PortHandler(sys.argv[1]); port.openPort(); ph = PacketHandler(2.0)
    units, offset = int(sys.argv[2]), int(sys.argv[3])
    sr = GroupSyncRead(port, ph, 132, 4)
    for i in (1, 2, 3):
        sr.addParam(i)
    assert sr.txRxPacket() == 0
    start = {i: sr.getData(i, 132, 4) for i in (1, 2, 3)}
    for i in (1, 2, 3):
        assert ph.write1ByteTxRx(port, i, 64, 1) == (0, 0)
        assert ph.write1ByteTxRx(port, i, 98, units) == (0, 0)
    sw = GroupSyncWrite(port, ph, 116, 4)
    for i in (1, 2, 3):
        goal = start[i] + (offset if start[i] < 2048 else -offset)
        sw.addParam(i, list(goal.to_bytes(4, "little")))
    print("armed", flush=True)
    while True:
        sw.txPacket()
        sr.txRxPacket()
        time.sleep(0.005)
""")


@pytest.mark.parametrize("how", ["SIGSTOP", "SIGKILL"])
def test_bus_watchdog_trips_when_the_runner_stops(twin_factory, how):
    """Real time: a runner drives the joints with the Bus Watchdog at 100 ms, then is stopped
    (SIGSTOP, the port stays open) or killed (SIGKILL, the port closes): every servo trips within
    100 ms (+ a few ms) of the runner's last packet, reads -1, and its joint stops short of the
    goal; the goals are read-only until Bus Watchdog is written 0."""
    twin = twin_factory("--realtime")
    env = dict(os.environ, PYTHONPATH=str(TWIN_DIR))
    runner = subprocess.Popen([sys.executable, "-c", RUNNER, twin.servo_port, "5", "700"],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert runner.stdout.readline().strip() == "armed", runner.stderr.read()
        time.sleep(0.15)                       # moving, and fed every 5 ms: no trip
        st = twin.status()
        assert [s["bus_watchdog"] for s in st["servos"]] == [5, 5, 5]
        assert all(s["watchdog_tripped_at"] is None for s in st["servos"])
        assert all(abs(s["joint_velocity"]) > 0.3 for s in st["servos"])  # on their way
        os.kill(runner.pid, getattr(signal, how))
        stopped = time.monotonic()
        st = wait_until(lambda: (lambda s: s if all(v["bus_watchdog"] == -1
                                                    for v in s["servos"]) else None)(
            twin.status()), timeout=1.0)
        assert st, "the Bus Watchdog did not trip"
        for s in st["servos"]:
            trip = s["watchdog_tripped_at"]
            # 100 ms after the runner's last packet arrived, plus the twin's timer latency
            assert 0.100 <= trip["monotonic"] - trip["last_instruction"] <= 0.106
            assert trip["monotonic"] - stopped <= 0.110  # (a packet may be on its way)
            assert s["holding"] and s["torque"] == 1
        held = [s["command"] for s in st["servos"]]
        assert held == [s["watchdog_tripped_at"]["q"] for s in st["servos"]]  # as at the trip
        # the plant's servos (velocity-limited, 3 Hz loop) overshoot and settle on them
        st = wait_until(lambda: (lambda s: s if all(
            abs(v["joint_velocity"]) < 0.01 and abs(v["command"] - v["joint_angle"]) < 0.01
            for v in s["servos"]) else None)(twin.status()), timeout=2.0, step=0.05)
        assert st, "the joints did not stop"
        assert [s["command"] for s in st["servos"]] == held
        for s in st["servos"]:
            assert abs(s["goal_position"] - s["present_position"]) > 200  # short of the goal
    finally:
        if runner.poll() is None:
            runner.kill()
        runner.wait()
        runner.stdout.close()
        runner.stderr.close()
    # the host comes back: the goals are read-only (Data Range Error; a Sync Write is dropped)
    bus = RawBus(twin.servo_port)
    try:
        goal = servos(twin.status())[1]["goal_position"]
        (p,) = bus.txrx(dxl.write(1, 116, dxl.le(2048, 4)))
        assert p.error == dxl.ERR_DATA_RANGE
        assert bus.txrx(dxl.sync_write(116, 4, [(1, dxl.le(2048, 4))])) == []
        (p,) = bus.txrx(dxl.read(1, 116, 4))
        assert dxl.from_le(p.data, True) == goal
        (p,) = bus.txrx(dxl.read(1, 98, 1))
        assert p.data == b"\xff"
        (p,) = bus.txrx(dxl.write(1, 98, b"\x00"))   # clears the Bus Watchdog Error
        assert p.error == 0
        (p,) = bus.txrx(dxl.write(1, 116, dxl.le(2048, 4)))
        assert p.error == 0
        s1 = servos(twin.status())[1]
        assert s1["bus_watchdog"] == 0 and not s1["holding"]
        assert s1["watchdog_tripped_at"] is not None  # the trip stays on record
    finally:
        bus.close()


def test_bus_watchdog_in_lockstep_and_only_with_torque(twin, sdk_bus_factory):
    bus = sdk_bus_factory(twin.servo_port)
    ph, port = bus.ph, bus.port
    assert ph.write1ByteTxRx(port, 1, 98, 2) == (COMM_SUCCESS, 0)   # 40 ms, torque off
    assert ph.write1ByteTxRx(port, 2, 98, 2) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 2, 64, 1) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 3, 98, 200) == (COMM_SUCCESS, dxl.ERR_DATA_RANGE)
    for _ in range(10):                        # talking to servo 3 only feeds them all
        assert ph.ping(port, 3)[1] == COMM_SUCCESS
        time.sleep(0.01)
    assert [s["bus_watchdog"] for s in twin.status()["servos"]] == [2, 2, 0]
    time.sleep(0.06)
    st = servos(twin.status())
    assert st[1]["bus_watchdog"] == 2          # torque off: not watched
    assert st[2]["bus_watchdog"] == -1 and st[2]["watchdog_tripped_at"]["t"] == 0.0
    assert twin.status()["counters"]["watchdog_trips"] == 1


def test_realtime_tick_is_the_servos_wall_clock(twin_factory):
    twin = twin_factory("--tick-offset", "2=20000")
    bus = RawBus(twin.servo_port)
    try:
        started = twin.status()["started"]
        samples = []
        for _ in range(5):
            for i in (1, 2):
                t_send = time.monotonic()
                (p,) = bus.txrx(dxl.read(i, 120, 2), wait=0.015)
                samples.append((i, t_send, dxl.from_le(p.data)))
            time.sleep(0.01)
        for i, t_send, tick in samples:
            ms = (t_send - started) * 1000 + (20000 if i == 2 else 0)
            assert ms - 1 <= tick <= ms + 8   # the arrival, ms since the twin started (+ offset)
        st = servos(twin.status())
        assert st[1]["realtime_tick"] == pytest.approx((time.monotonic() - started) * 1000, abs=5)
        # a Reboot restarts it from 0
        time.sleep(0.05)
        t_reboot = time.monotonic()
        bus.txrx(dxl.reboot(1), wait=0.01)
        t_send = time.monotonic()
        (p,) = bus.txrx(dxl.read(1, 120, 2), wait=0.015)
        assert dxl.from_le(p.data) <= (t_send - t_reboot) * 1000 + 8
    finally:
        bus.close()


def test_profile_shapes_the_command_in_lockstep(twin, sdk_bus_factory):
    bus = sdk_bus_factory(twin.servo_port)
    ph, port = bus.ph, bus.port
    pos = ph.read4ByteTxRx(port, 1, 132)[0]
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 1, 112, 20) == (COMM_SUCCESS, 0)   # 4.58 rev/min
    assert ph.write4ByteTxRx(port, 1, 108, 10) == (COMM_SUCCESS, 0)   # 2146 rev/min^2
    sw = GroupSyncWrite(port, ph, 116, 4)
    sw.addParam(1, list((pos + 150).to_bytes(4, "little")))
    vmax = 20 * 0.229 / 60 * 2 * 3.141592653589793
    amax = 10 * 214.577 / 3600 * 2 * 3.141592653589793
    cmds = []
    for _ in range(700):
        assert sw.txPacket() == COMM_SUCCESS
        assert ph.ping(port, 1)[1] == COMM_SUCCESS
        cmds.append(twin.status()["commands"][0])
    h = 1e-3
    v = [(b - a) / h for a, b in zip(cmds, cmds[1:])]
    assert 0 < max(v) <= vmax * (1 + 1e-6) and max(v) == pytest.approx(vmax, rel=1e-3)
    assert max(abs(b - a) / h for a, b in zip(v, v[1:])) <= amax * 1.001
    assert cmds[-1] == pytest.approx(JointMap().to_rad(pos + 150))
    s = servos(twin.status())[1]
    assert (s["profile_velocity"], s["profile_acceleration"]) == (20, 10)
    assert s["position_trajectory"] == pos + 150 and s["velocity_trajectory"] == 0
    # while moving, Velocity Trajectory (136) reads the profile's velocity
    sw.changeParam(1, list(pos.to_bytes(4, "little")))
    for _ in range(250):
        assert sw.txPacket() == COMM_SUCCESS
        assert ph.ping(port, 1)[1] == COMM_SUCCESS
    assert ph.read4ByteTxRx(port, 1, 136) == ((-20) & 0xFFFFFFFF, COMM_SUCCESS, 0)  # cruising


def test_present_turns_and_their_reset(twin_factory, sdk_bus_factory):
    twin = twin_factory("--present-turns", "1=2", "--present-turns", "3=-1")
    bus = sdk_bus_factory(twin.servo_port)
    ph, port = bus.ph, bus.port

    def present(i):
        v = ph.read4ByteTxRx(port, i, 132)[0]
        return v - (1 << 32) if v >= 1 << 31 else v

    one = {s["id"]: JointMap().to_ticks(twin.status()["outputs"][f"q_{s['joint']}"])
           for s in twin.status()["servos"]}
    assert present(1) == one[1] + 8192 and present(2) == one[2] and present(3) == one[3] - 4096
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)   # mode 3: reset at torque on
    assert present(1) == one[1]
    assert ph.write1ByteTxRx(port, 3, 11, 4) == (COMM_SUCCESS, 0)   # extended position mode
    assert ph.write1ByteTxRx(port, 3, 64, 1) == (COMM_SUCCESS, 0)
    assert present(3) == one[3] - 4096                              # kept
    assert servos(twin.status())[3]["present_turns"] == -1
    bad = spawn("--present-turns", "7=1", "--quiet")
    _, err = bad.communicate(timeout=30)
    assert bad.returncode == 2 and "--present-turns" in err


def test_model_number_per_servo(twin_factory, sdk_bus_factory):
    twin = twin_factory("--model", "2=350")
    bus = sdk_bus_factory(twin.servo_port)
    ph, port = bus.ph, bus.port
    assert ph.ping(port, 1) == (1020, COMM_SUCCESS, 0)
    assert ph.ping(port, 2) == (350, COMM_SUCCESS, 0)     # an XL-320's Model Number
    assert ph.read2ByteTxRx(port, 2, 0) == (350, COMM_SUCCESS, 0)
    pings, result = ph.broadcastPing(port)
    assert result == COMM_SUCCESS and pings == {1: [1020, 46], 2: [350, 46], 3: [1020, 46]}
    assert [s["model_number"] for s in twin.status()["servos"]] == [1020, 350, 1020]
    other = twin_factory("--model", "1090", "--model", "3=1060")
    bus2 = sdk_bus_factory(other.servo_port)
    assert [bus2.ph.ping(bus2.port, i)[0] for i in IDS] == [1090, 1090, 1060]
    bad = spawn("--model", "9=350", "--quiet")
    _, err = bad.communicate(timeout=30)
    assert bad.returncode == 2 and "--model" in err


def test_reboot_fault_is_a_brown_out(twin_factory, sdk_bus_factory):
    twin = twin_factory("--return-delay", "0")
    bus = sdk_bus_factory(twin.servo_port)
    ph, port = bus.ph, bus.port
    assert ph.write2ByteTxRx(port, 2, 168, 132) == (COMM_SUCCESS, 0)  # Indirect Address 1
    assert ph.write1ByteTxRx(port, 2, 98, 50) == (COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 2, 64, 1) == (COMM_SUCCESS, 0)
    twin.ctl("fault hw_error=2,bits=0x01")                           # (not a Shutdown bit)
    assert ph.ping(port, 2) == (1020, COMM_SUCCESS, dxl.ALERT)
    t0 = time.monotonic()
    twin.ctl("fault reboot=2,down_ms=120")
    assert ph.ping(port, 2)[1] == COMM_RX_TIMEOUT                     # silent while down
    assert ph.ping(port, 1)[1] == COMM_SUCCESS                        # the others answer
    sr = GroupSyncRead(port, ph, 64, 1)
    for i in IDS:
        sr.addParam(i)
    assert sr.txRxPacket() != COMM_SUCCESS                            # servo 2 is missing
    st = servos(twin.status())[2]
    assert not st["online"] and st["offline_until"] == pytest.approx(t0 + 0.12, abs=0.02)
    while time.monotonic() < st["offline_until"] + 0.005:
        time.sleep(0.005)
    assert ph.ping(port, 2) == (1020, COMM_SUCCESS, 0)                # up again, alert clear
    assert ph.read1ByteTxRx(port, 2, 64) == (0, COMM_SUCCESS, 0)      # RAM at initial values
    assert ph.read1ByteTxRx(port, 2, 98) == (0, COMM_SUCCESS, 0)
    assert ph.read2ByteTxRx(port, 2, 168) == (224, COMM_SUCCESS, 0)
    assert ph.read1ByteTxRx(port, 2, 70) == (0, COMM_SUCCESS, 0)
    assert ph.read4ByteTxRx(port, 2, 116)[0] == ph.read4ByteTxRx(port, 2, 132)[0]
    assert ph.read2ByteTxRx(port, 2, 120)[0] < 40                     # its clock restarted
    st = twin.status()
    s2 = servos(st)[2]
    assert s2["torque_off_at"]["cause"] == "brown_out" and s2["reboots"] == 1
    assert "hw_error" not in st["faults"] and st["faults"]["reboot"]["hits"] == 1
    # after=T: at plant time T, once
    twin.ctl("fault reboot=3,after=0.005,down_ms=0")
    goal = GroupSyncWrite(port, ph, 116, 4)
    goal.addParam(3, list(ph.read4ByteTxRx(port, 3, 132)[0].to_bytes(4, "little")))
    for _ in range(4):
        assert goal.txPacket() == COMM_SUCCESS
    assert ph.ping(port, 3)[1] == COMM_SUCCESS and servos(twin.status())[3]["reboots"] == 0
    assert goal.txPacket() == COMM_SUCCESS
    assert ph.ping(port, 3)[1] == COMM_SUCCESS and servos(twin.status())[3]["reboots"] == 1
    for _ in range(5):
        assert goal.txPacket() == COMM_SUCCESS
    assert servos(twin.status())[3]["reboots"] == 1


def test_torque_loss_holds_the_joint(twin, sdk_bus_factory):
    bus = sdk_bus_factory(twin.servo_port)
    ph, port = bus.ph, bus.port
    pos = ph.read4ByteTxRx(port, 1, 132)[0]
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    sw = GroupSyncWrite(port, ph, 116, 4)
    sw.addParam(1, list((pos + 600).to_bytes(4, "little")))
    for _ in range(60):
        assert sw.txPacket() == COMM_SUCCESS
    assert ph.ping(port, 1)[1] == COMM_SUCCESS
    twin.ctl("fault torque_loss=1")
    assert ph.read1ByteTxRx(port, 1, 64) == (0, COMM_SUCCESS, 0)      # no alert
    assert ph.read1ByteTxRx(port, 1, 70) == (0, COMM_SUCCESS, 0)      # no hardware error
    st = twin.status()
    s1 = servos(st)[1]
    assert s1["torque_off_at"]["cause"] == "torque_loss"
    assert s1["torque_off_at"]["t"] == pytest.approx(0.060)
    held = st["outputs"]["q_1"]
    assert s1["command"] == held
    for k in range(400):
        assert sw.txPacket() == COMM_SUCCESS
        if k % 20 == 19:  # (a reply: the twin has taken every step before it)
            assert ph.ping(port, 1)[1] == COMM_SUCCESS
    st = twin.status()
    assert st["commands"][0] == held and st["faults"]["torque_loss"]["hits"] == 1
    assert abs(st["outputs"]["qd_1"]) < 0.05                          # stopped near there
    assert ph.read4ByteTxRx(port, 1, 132)[0] < pos + 500


def test_delayed_replies_queue_in_order(twin_factory):
    """delay=20000 with a request every 5 ms: four requests outstanding at a time, each reply
    20 ms after its request, in order, with the Realtime Tick of its request's arrival."""
    twin = twin_factory("--return-delay", "0", "--fault", "delay=20000")
    import serial
    ser = serial.Serial(twin.servo_port, 1_000_000, timeout=0)
    try:
        time.sleep(0.05)
        ser.reset_input_buffer()
        n = 12
        sent, got = [], []
        dec = dxl.Decoder()
        t_next = time.monotonic()
        t_end = t_next + n * 0.005 + 0.06
        while time.monotonic() < t_end:
            now = time.monotonic()
            if len(sent) < n and now >= t_next:
                ser.write(dxl.read(1, 120, 2))
                sent.append(now)
                t_next += 0.005
            data = ser.read(4096)
            if data:
                arrived = time.monotonic()
                got += [(arrived, p) for p in dec.feed(data)]
            time.sleep(0.0002)
    finally:
        ser.close()
    assert len(got) == n
    ticks = [dxl.from_le(p.data) for _, p in got]
    assert ticks == sorted(ticks)                                    # in order
    # the twin sends each 20 ms after its request arrived (its log's `due`) ...
    dues = [e["due"] for e in twin.log() if e["port"] == "servo" and e["dir"] == "tx"]
    assert dues == [pytest.approx(0.020, abs=1e-6)] * n
    for (arrived, _), t_sent in zip(got, sent):                  # ... and here they arrive
        assert 0.0195 <= arrived - t_sent <= 0.030
    for tick, t_sent in zip(ticks, sent):                            # the request's arrival
        assert tick - ticks[0] == pytest.approx((t_sent - sent[0]) * 1000, abs=2)
    assert max(sum(1 for t in sent if t <= a) - i for i, (a, _) in enumerate(got)) >= 4


def test_status_reports_what_the_monitors_watch(twin):
    s = twin.status()
    assert {"monotonic", "started", "tick"} <= set(s)
    for v in s["servos"]:
        assert {"torque", "bus_watchdog", "watchdog_tripped_at", "torque_off_at",
                "realtime_tick", "goal_position", "present_position", "profile_velocity",
                "profile_acceleration", "model_number", "joint_velocity", "present_velocity",
                "command", "holding", "online", "present_turns"} <= set(v)
        assert v["watchdog_tripped_at"] is None and v["torque_off_at"] is None
        assert v["bus_watchdog"] == 0 and v["model_number"] == 1020


def test_bad_new_fault_specs(twin):
    for spec in ("reboot", "reboot=all", "reboot=2,down_ms=-1", "torque_loss", "imu_gap",
                 "imu_gap=0", "imu_repeat=0", "imu_stall", "imu_stall=0", "reboot=2,every=3"):
        reply = twin.control(f"fault {spec}")
        assert not reply["ok"] and reply["error"], spec
    assert twin.status()["faults"] == {}
