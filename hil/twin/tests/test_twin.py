"""The twin as a program: start-up, ports file, clean exit, lock-step and real-time timing, the
tick convention, plant parameters."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

import pytest
from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS, GroupSyncRead, GroupSyncWrite

from conftest import PLANT_FMU, TWIN_DIR
from test_imu import ImuReader
from uvms_twin import xbus
from uvms_twin.servo import JointMap

pytestmark = pytest.mark.skipif(not PLANT_FMU.is_file(), reason="no plant FMU")


def spawn(*args, stdout=subprocess.PIPE):
    env = dict(os.environ, PYTHONPATH=str(TWIN_DIR))
    return subprocess.Popen([sys.executable, "-m", "uvms_twin", "--plant", str(PLANT_FMU),
                             *args], cwd=str(TWIN_DIR), env=env, stdout=stdout,
                            stderr=subprocess.PIPE, text=True)


def wait_for(path, proc, timeout=20):
    t_end = time.monotonic() + timeout
    while not os.path.exists(path):
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < t_end, "no ports file"
        time.sleep(0.02)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_clean_exit_on_signal(tmp_path, sig):
    ports = tmp_path / "ports.json"
    proc = spawn("--ports-file", str(ports), "--sysfs-root", str(tmp_path / "sys"))
    try:
        wait_for(ports, proc)
        info = json.loads(ports.read_text())
        assert set(info) >= {"servo_port", "imu_port", "control_socket", "mode", "step", "pid",
                             "servo_latency_timer", "imu_latency_timer", "sysfs_root"}
        assert info["pid"] == proc.pid and info["mode"] == "lockstep"
        # stdout: the same, as TOML lines
        first = proc.stdout.readline()
        assert first == f'servo_port = "{info["servo_port"]}"\n'
        for p in (info["servo_port"], info["imu_port"], info["control_socket"]):
            assert os.path.exists(p)
        # a client holding the servo port open does not keep the twin alive
        fd = os.open(info["servo_port"], os.O_RDWR | os.O_NOCTTY)
        proc.send_signal(sig)
        assert proc.wait(10) == 0
        os.close(fd)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert not ports.exists() and not os.path.exists(info["control_socket"])
    assert not os.path.exists(info["servo_latency_timer"])
    assert not os.path.exists(info["servo_port"]) and not os.path.exists(info["imu_port"])


# The twin with its ports file written through a wrapper that sends SIGTERM to the twin itself
# the moment the file is in place: the earliest a watcher of the file could send it.
SIGTERM_ON_PORTS_FILE = """
import os, signal, sys
from uvms_twin import twin
write = twin._write_ports_file
def write_then_sigterm(path, info):
    write(path, info)
    os.kill(os.getpid(), signal.SIGTERM)
twin._write_ports_file = write_then_sigterm
from uvms_twin.__main__ import main
sys.exit(main(sys.argv[1:]))
"""


def test_sigterm_as_soon_as_the_ports_file_appears(tmp_path):
    ports = tmp_path / "ports.toml"
    sysfs = tmp_path / "sys"
    env = dict(os.environ, PYTHONPATH=str(TWIN_DIR))
    p = subprocess.run([sys.executable, "-c", SIGTERM_ON_PORTS_FILE, "--plant", str(PLANT_FMU),
                        "--ports-file", str(ports), "--sysfs-root", str(sysfs),
                        "--control", str(tmp_path / "control.sock")],
                       cwd=str(TWIN_DIR), env=env, capture_output=True, text=True, timeout=60)
    # the orderly stop: exit status 0, everything the twin made removed
    assert p.returncode == 0, (p.returncode, p.stderr)
    assert not ports.exists() and not (tmp_path / "control.sock").exists()
    assert not sysfs.exists()
    # the handler only asks for the stop: the start-up ends (the ports printed), then the loop
    assert "servo_port = " in p.stdout


def test_quit_command_and_bad_arguments(tmp_path):
    ports = tmp_path / "p.toml"
    proc = spawn("--ports-file", str(ports), "--quiet")
    try:
        wait_for(ports, proc)
        from uvms_twin.control import main as control_main
        from uvms_twin.twin import read_ports_file
        assert control_main([read_ports_file(str(ports))["control_socket"], "quit"]) == 0
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    for args in (["--fault", "nonsense"], ["--plant-param", "no_such_parameter=1"],
                 ["--plant-param", "q_1=0.3"], ["--baud", "12345"], ["--ids", "1", "1"],
                 ["--plant", str(tmp_path / "missing.fmu")]):
        p = spawn(*args, "--quiet")
        _, err = p.communicate(timeout=30)
        assert p.returncode == 2 and err.startswith(("uvms_twin:", "usage:")), (args, err)


def test_lockstep_timing(twin_factory, sdk_bus_factory):
    twin = twin_factory("--tick", "plant")
    bus = sdk_bus_factory(twin.servo_port)
    ph, port = bus.ph, bus.port
    sr = GroupSyncRead(port, ph, 132, 4)
    for i in (1, 2, 3):
        sr.addParam(i)
    assert sr.txRxPacket() == COMM_SUCCESS
    start = {i: sr.getData(i, 132, 4) for i in (1, 2, 3)}
    for i in (1, 2, 3):
        assert ph.write1ByteTxRx(port, i, 64, 1) == (COMM_SUCCESS, 0)
    goal = {1: start[1] + 100, 2: start[2] - 100, 3: start[3] + 50}
    # a plain Write of Goal Position sets the command but does not step
    assert ph.write4ByteTxRx(port, 1, 116, goal[1]) == (COMM_SUCCESS, 0)
    st = twin.status()
    assert st["k"] == 0 and st["commands"] == [None, None, None]
    sw = GroupSyncWrite(port, ph, 116, 4)
    for i in (1, 2, 3):
        sw.addParam(i, list(goal[i].to_bytes(4, "little")))
    m = JointMap()
    for k in range(1, 6):
        assert sw.txPacket() == COMM_SUCCESS
        assert sr.txRxPacket() == COMM_SUCCESS
        st = twin.status()
        # each Sync Write of Goal Position: its goals become q_cmd, then exactly one step; the
        # reads after it see the plant's outputs at the end of that step
        assert st["k"] == k and st["t"] == pytest.approx(k * 1e-3)
        assert st["commands"] == [pytest.approx(m.to_rad(goal[i])) for i in (1, 2, 3)]
        for i in (1, 2, 3):
            assert sr.getData(i, 132, 4) == m.to_ticks(st["outputs"][f"q_{i}"])
        assert ph.read2ByteTxRx(port, 1, 120)[0] == k  # --tick plant: plant time in ms
    # a Sync Write of another item does not step
    led = GroupSyncWrite(port, ph, 65, 1)
    for i in (1, 2, 3):
        led.addParam(i, [1])
    assert led.txPacket() == COMM_SUCCESS
    assert ph.ping(port, 1)[1] == COMM_SUCCESS and twin.status()["k"] == 5


def test_command_delay_one_step(twin_factory, sdk_bus_factory):
    twin = twin_factory("--command-delay", "1")
    bus = sdk_bus_factory(twin.servo_port)
    ph, port = bus.ph, bus.port
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
    pos = ph.read4ByteTxRx(port, 1, 132)[0]
    sw = GroupSyncWrite(port, ph, 116, 4)
    sw.addParam(1, list((pos + 30).to_bytes(4, "little")))
    assert sw.txPacket() == COMM_SUCCESS
    assert ph.ping(port, 1)[1] == COMM_SUCCESS
    assert twin.status()["commands"][0] is None  # step 1 ran with the command before
    assert sw.txPacket() == COMM_SUCCESS
    assert ph.ping(port, 1)[1] == COMM_SUCCESS
    st = twin.status()
    assert st["k"] == 2 and st["commands"][0] == pytest.approx(JointMap().to_rad(pos + 30))


def test_torque_off_holds_the_command(twin, sdk_bus_factory):
    bus = sdk_bus_factory(twin.servo_port)
    ph, port = bus.ph, bus.port
    pos = ph.read4ByteTxRx(port, 2, 132)[0]
    sw = GroupSyncWrite(port, ph, 116, 4)
    sw.addParam(2, list((pos + 200).to_bytes(4, "little")))
    for _ in range(20):
        assert sw.txPacket() == COMM_SUCCESS
    assert ph.read4ByteTxRx(port, 2, 116)[0] == pos + 200  # the goal is stored ...
    st = twin.status()
    assert st["k"] == 20 and st["commands"] == [None, None, None]  # ... but not acted on
    assert abs(ph.read4ByteTxRx(port, 2, 132)[0] - pos) <= 1


def test_realtime_mode(twin_factory, sdk_bus_factory):
    twin = twin_factory("--realtime")
    bus = sdk_bus_factory(twin.servo_port)
    imu = ImuReader(twin.imu_port)
    try:
        ph, port = bus.ph, bus.port
        t0 = twin.status()["t"]
        assert ph.write1ByteTxRx(port, 1, 64, 1) == (COMM_SUCCESS, 0)
        pos = ph.read4ByteTxRx(port, 1, 132)[0]
        assert ph.write4ByteTxRx(port, 1, 116, pos + 150) == (COMM_SUCCESS, 0)
        imu.drain()
        w0 = time.monotonic()
        frames = imu.window(0.5)
        wall = time.monotonic() - w0
        t1 = twin.status()["t"]
        assert 0.8 * wall <= t1 - t0 <= wall + 0.2  # the plant follows the monotonic clock
        n = len([f for f in frames if f.mid == xbus.MTDATA2])
        assert 0.7 * 100 * wall <= n <= 1.2 * 100 * wall + 2  # 100 Hz
        assert ph.read4ByteTxRx(port, 1, 132)[0] > pos + 50  # moving without any Sync Write
    finally:
        imu.close()


def test_tick_convention_and_plant_parameters(twin_factory, sdk_bus_factory):
    twin = twin_factory("--plant-param", "q_init_1=0.3", "--plant-param", "quantise=0",
                        "--zero-ticks", "1000", "2048", "3000", "--direction", "-1", "1", "1",
                        "--ids", "11", "12", "13")
    bus = sdk_bus_factory(twin.servo_port)
    ph, port = bus.ph, bus.port
    st = twin.status()
    q1 = st["outputs"]["q_1"]
    assert q1 == 0.3  # quantise = 0: the exact initial angle
    assert ph.read4ByteTxRx(port, 11, 132)[0] == 1000 - round(0.3 * 4096 / (2 * math.pi))
    q3 = st["outputs"]["q_3"]
    assert ph.read4ByteTxRx(port, 13, 132)[0] == 3000 + round(q3 * 4096 / (2 * math.pi))
    assert ph.ping(port, 1)[1] == COMM_RX_TIMEOUT  # not on this bus
    assert [s["id"] for s in st["servos"]] == [11, 12, 13]


def test_port_reopened(twin, sdk_bus_factory):
    bus = sdk_bus_factory(twin.servo_port)
    assert bus.ph.ping(bus.port, 1)[1] == COMM_SUCCESS
    bus.close()
    time.sleep(0.05)
    bus2 = sdk_bus_factory(twin.servo_port)
    assert bus2.ph.ping(bus2.port, 2)[1] == COMM_SUCCESS


class RawBus:
    """uvms_twin.dxl packets over pyserial, for what the SDK does not send."""

    def __init__(self, path):
        import serial
        self.ser = serial.Serial(path, 1_000_000, timeout=0)
        time.sleep(0.05)

    def txrx(self, packet: bytes, wait: float = 0.03):
        from uvms_twin import dxl
        self.ser.reset_input_buffer()
        self.ser.write(packet)
        t_end = time.monotonic() + wait
        buf = b""
        while time.monotonic() < t_end:
            buf += self.ser.read(4096)
            time.sleep(0.001)
        return dxl.split_packets(buf)

    def close(self):
        self.ser.close()


def test_instruction_details(twin):
    from uvms_twin import dxl
    bus = RawBus(twin.servo_port)
    try:
        bad = dxl.ping(1)[:-1] + bytes((dxl.ping(1)[-1] ^ 0x55,))
        (p,) = bus.txrx(bad)
        assert (p.id, p.error, p.data) == (1, dxl.ERR_CRC, b"")  # CRC Error
        (p,) = bus.txrx(dxl.instruction(1, 0x77))
        assert p.error == dxl.ERR_INSTRUCTION                    # undefined instruction
        assert bus.txrx(dxl.write(dxl.BROADCAST_ID, 65, b"\x01")) == []  # broadcast: no reply
        # Reg Write is held until Action
        (p,) = bus.txrx(dxl.reg_write(2, 65, b"\x01"))
        assert p.error == 0
        assert bus.txrx(dxl.read(2, 69, 1))[0].data == b"\x01"   # Registered Instruction
        (p,) = bus.txrx(dxl.action(2))
        assert p.error == 0 and bus.txrx(dxl.read(2, 65, 1))[0].data == b"\x01"
        (p,) = bus.txrx(dxl.action(2))
        assert p.error == dxl.ERR_INSTRUCTION                    # Action without Reg Write
        # Status Return Level 1: reads answered, writes not
        (p,) = bus.txrx(dxl.write(3, 68, b"\x01"))
        assert p.error == 0
        assert bus.txrx(dxl.write(3, 65, b"\x01")) == []
        assert bus.txrx(dxl.read(3, 65, 1))[0].data == b"\x01"
        # Bulk Write, no reply; Bulk Read in the instruction's order
        assert bus.txrx(dxl.bulk_write([(1, 84, dxl.le(700, 2)), (2, 9, b"\x05")])) == []
        pkts = bus.txrx(dxl.bulk_read([(2, 9, 1), (1, 84, 2)]))
        assert [(p.id, p.data) for p in pkts] == [(2, b"\x05"), (1, dxl.le(700, 2))]
        # a new ID: the reply still comes from the old one, then the servo answers to the new
        (p,) = bus.txrx(dxl.write(1, 7, b"\x09"))
        assert (p.id, p.error) == (1, 0)
        assert bus.txrx(dxl.ping(1)) == [] and bus.txrx(dxl.ping(9))[0].id == 9
        # a Sync Read naming an absent servo: the others still answer
        pkts = bus.txrx(dxl.sync_read(7, 1, [2, 1, 9]))
        assert [(p.id, p.data) for p in pkts] == [(2, b"\x02"), (9, b"\x09")]
    finally:
        bus.close()
