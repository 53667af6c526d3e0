"""Fixtures: a twin process on its pseudo-terminals, its control socket, SDK port handles."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
TWIN_DIR = HERE.parent
REPO = TWIN_DIR.parents[1]
sys.path.insert(0, str(TWIN_DIR))

from uvms_twin.control import Control  # noqa: E402
from uvms_twin.twin import read_ports_file  # noqa: E402

PLANT_FMU = Path(os.environ.get("UVMS_TWIN_PLANT") or os.environ.get("UVMS_PLANT_FMU")
                 or REPO / "target" / "fmu" / "UvmsFloaterPlant.fmu")


def pytest_collection_modifyitems(config, items):
    if not PLANT_FMU.is_file():
        if os.environ.get("CI", "") not in ("", "false"):
            raise pytest.UsageError(f"no plant FMU at {PLANT_FMU} under CI: run `cargo xtask fmu` "
                                    "first (tests/run_importer_tests.sh does)")
        skip = pytest.mark.skip(reason=f"no plant FMU at {PLANT_FMU} (cargo xtask fmu)")
        for it in items:
            if "twin" in getattr(it, "fixturenames", ()):
                it.add_marker(skip)


class TwinProcess:
    """`python -m uvms_twin` in a subprocess; stopped with SIGTERM."""

    def __init__(self, tmp: Path, *args: str, log: bool = True):
        self.tmp = tmp
        self.ports_file = tmp / "ports.toml"
        self.log_file = tmp / "twin.log"
        cmd = [sys.executable, "-m", "uvms_twin", "--plant", str(PLANT_FMU),
               "--ports-file", str(self.ports_file), "--quiet"]
        if log:
            cmd += ["--log", str(self.log_file), "--log-imu"]
        cmd += list(args)
        env = dict(os.environ, PYTHONPATH=str(TWIN_DIR))
        # standard error to a file: an unread pipe would block the twin once full
        self.stderr_file = tmp / "twin.stderr"
        with open(self.stderr_file, "wb") as err:
            self.proc = subprocess.Popen(cmd, cwd=str(TWIN_DIR), env=env,
                                         stdout=subprocess.DEVNULL, stderr=err)
        deadline = time.monotonic() + 20
        while not self._started():
            if self.proc.poll() is not None:
                raise RuntimeError(f"twin exited {self.proc.returncode}: "
                                   f"{self.stderr_file.read_text()[-4000:]}")
            if time.monotonic() > deadline:
                self.stop()
                raise RuntimeError("twin did not write its ports file in time")
            time.sleep(0.02)
        self.info = read_ports_file(str(self.ports_file))
        self.servo_port = self.info["servo_port"]
        self.imu_port = self.info["imu_port"]
        self.control = Control(self.info["control_socket"])

    def _started(self) -> bool:
        """The ports file is there and names this twin's pid."""
        try:
            return read_ports_file(str(self.ports_file)).get("pid") == self.proc.pid
        except (OSError, ValueError):
            return False

    def ctl(self, line: str) -> dict:
        reply = self.control(line)
        assert reply.get("ok"), reply
        return reply

    def status(self) -> dict:
        return self.ctl("status")

    def log(self):
        if not self.log_file.exists():
            return []
        return [json.loads(l) for l in self.log_file.read_text().splitlines() if l.strip()]

    def stop(self) -> int:
        try:
            self.control.close()
        except Exception:
            pass
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode


@pytest.fixture
def twin_factory(tmp_path):
    made = []

    def make(*args, **kw):
        d = tmp_path / f"twin{len(made)}"
        d.mkdir()
        t = TwinProcess(d, *args, **kw)
        made.append(t)
        return t

    yield make
    for t in made:
        t.stop()


@pytest.fixture
def twin(twin_factory):
    return twin_factory()


class SdkBus:
    """The official SDK on the twin's servo port, recording every byte both ways."""

    def __init__(self, path: str):
        from dynamixel_sdk import PacketHandler, PortHandler
        self.port = PortHandler(path)
        assert self.port.openPort(), f"cannot open {path}"
        self.ph = PacketHandler(2.0)
        self.tx = []        # each write: bytes
        self.rx = bytearray()
        orig_write, orig_read = self.port.writePort, self.port.readPort

        def write(packet):
            self.tx.append(bytes(packet))
            return orig_write(packet)

        def read(length):
            data = orig_read(length)
            self.rx += bytes(data)
            return data

        self.port.writePort = write
        self.port.readPort = read
        time.sleep(0.05)  # let the twin see the port open

    def mark(self):
        return len(self.tx), len(self.rx)

    def since(self, mark):
        t, r = mark
        return self.tx[t:], bytes(self.rx[r:])

    def close(self):
        self.port.closePort()


@pytest.fixture
def sdk_bus_factory():
    made = []

    def make(path):
        b = SdkBus(path)
        made.append(b)
        return b

    yield make
    for b in made:
        b.close()
