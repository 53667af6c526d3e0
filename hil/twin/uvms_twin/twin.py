"""The digital twin: the plant FMU behind an emulated Dynamixel bus and an emulated Xsens IMU,
each on a pseudo-terminal, served from one single-threaded event loop.

See hil/twin/README.md for the contract (ports file, tick and IMU conventions, lock-step
timing, fault switches, control channel).
"""
from __future__ import annotations

import errno
import heapq
import itertools
import json
import os
import select
import selectors
import signal
import socket
import struct
import sys
import tempfile
import termios
import time
import tty
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Deque, Dict, List, Optional, Sequence, Tuple

from . import dxl, xbus
from .faults import FaultError, Faults
from .plant import JOINTS, Plant
from .servo import (BAUD_CODES, GOAL_POSITION, TICK_PLANT, TICK_WALL, TORQUE_CONSTANT_NM_PER_A,
                    JointMap, Servo)

LOCKSTEP, REALTIME = "lockstep", "realtime"
# The plant outputs taken as the joint torques [N m] for Present Current when the plant FMU has
# them (UvmsFloaterPlant.fmu has: tau_1..3, the torques its servos apply, eq. P15).
DEFAULT_TORQUE_OUTPUT = "tau_{i}"


@dataclass
class Config:
    plant: str
    mode: str = LOCKSTEP
    step: float = 1e-3
    ids: Sequence[int] = (1, 2, 3)
    zero_ticks: Sequence[int] = (2048,)
    directions: Sequence[int] = (1,)
    model: int = 1020
    models: Dict[int, int] = field(default_factory=dict)        # servo id -> Model Number
    firmware: int = 46
    baud: int = 1_000_000
    return_delay: int = 250
    imu_rate: Optional[float] = 100.0          # None: one MTData2 packet every plant step
    imu_idle: float = 0.1
    imu_device_id: int = 0x03781234
    command_delay: int = 0
    faults: Sequence[str] = ()
    plant_params: Dict[str, float] = field(default_factory=dict)
    ports_file: Optional[str] = None
    control: Optional[str] = None
    sysfs_root: Optional[str] = None
    log: Optional[str] = None
    log_imu: bool = False
    quiet: bool = False
    # plant outputs ({i}: the 1-based joint) read as the joint torque [N m] for Present Current;
    # None: DEFAULT_TORQUE_OUTPUT if the plant has it, else Present Current reads 0
    torque_output: Optional[str] = None
    torque_constant: float = TORQUE_CONSTANT_NM_PER_A   # N m / A
    # Realtime Tick: "wall" (milliseconds since the twin started) or "plant" (plant time in ms)
    tick: str = TICK_WALL
    tick_offsets: Dict[int, int] = field(default_factory=dict)  # servo id -> ms added
    present_turns: Dict[int, int] = field(default_factory=dict)  # servo id -> turns at start


class TwinError(RuntimeError):
    pass


# --- pseudo-terminals -----------------------------------------------------------------------

class PtyPort:
    """The master side of a pseudo-terminal whose slave the runner opens.

    The slave is put in raw mode and closed again here, so that the master sees a hang-up
    (POLLHUP) while nobody has the slave open: then nothing is written (a real device's bytes
    are lost while the port is closed) and the master is not watched for input.
    """

    OUT_LIMIT = 8192  # bytes queued for a slow reader before droppable writes are dropped

    def __init__(self, name: str):
        self.name = name
        self.fd, slave = os.openpty()
        self.path = os.ttyname(slave)
        tty.setraw(slave)
        attrs = termios.tcgetattr(slave)
        attrs[3] &= ~(termios.ECHO | termios.ICANON | termios.ISIG | termios.IEXTEN)
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        os.close(slave)
        os.set_blocking(self.fd, False)
        self.out = bytearray()
        self.connected = False
        self.bytes_in = 0
        self.bytes_out = 0
        self.dropped_writes = 0
        self._poll = select.poll()
        self._poll.register(self.fd, select.POLLIN | select.POLLHUP)

    def check_connected(self) -> bool:
        """Whether a process has the slave open (the master is not hung up)."""
        try:
            ev = self._poll.poll(0)
        except OSError:
            return False
        hup = any(e & select.POLLHUP for _, e in ev)
        return not hup

    def read(self) -> bytes:
        try:
            data = os.read(self.fd, 65536)
        except BlockingIOError:
            return b""
        except OSError as e:
            if e.errno == errno.EIO:  # slave closed
                self.connected = False
                return b""
            raise
        self.bytes_in += len(data)
        return data

    def write(self, data: bytes, droppable: bool = False) -> bool:
        """Queues `data`; a droppable write (an IMU packet) is dropped instead when nobody
        reads the port or its queue is full. Returns whether it was queued."""
        if not self.connected:
            self.dropped_writes += 1
            return False
        if droppable and len(self.out) + len(data) > self.OUT_LIMIT:
            self.dropped_writes += 1
            return False
        self.out += data
        self.flush()
        return True

    def flush(self) -> None:
        while self.out and self.connected:
            try:
                n = os.write(self.fd, self.out)
            except BlockingIOError:
                return
            except OSError as e:
                if e.errno == errno.EIO:
                    self.connected = False
                    self.out.clear()
                    return
                raise
            self.bytes_out += n
            del self.out[:n]

    def discard(self) -> None:
        self.out.clear()
        try:
            termios.tcflush(self.fd, termios.TCIOFLUSH)
        except (termios.error, OSError):
            pass

    def close(self) -> None:
        try:
            os.close(self.fd)
        except OSError:
            pass


# --- the IMU --------------------------------------------------------------------------------

SUPPORTED_XDIS = {xbus.PACKET_COUNTER, xbus.SAMPLE_TIME_FINE, xbus.STATUS_WORD}
for _kind in (xbus.EULER_ANGLES, xbus.QUATERNION):
    for _coord in (xbus.ENU, xbus.NED, xbus.NWU):
        for _fmt in (xbus.FLOAT32, xbus.FLOAT64):
            SUPPORTED_XDIS.add(_kind | _coord | _fmt)
for _kind in (xbus.RATE_OF_TURN, xbus.ACCELERATION):
    for _fmt in (xbus.FLOAT32, xbus.FLOAT64):
        SUPPORTED_XDIS.add(_kind | _fmt)


# StatusWord (0xE020) bits (MTi User Manual MT0605P, "Status byte"): bit 0 self test passed,
# bit 1 filter valid (the orientation output is reliable)
STATUS_SELF_TEST = 0x1
STATUS_FILTER_VALID = 0x2


class Imu:
    """An MTi in measurement or config state, its output configuration and its packet
    counter."""

    def __init__(self, rate: Optional[float], step: float, device_id: int, gravity: float):
        self.step = step
        self.per_step = rate is None
        f = int(round(1.0 / step)) if rate is None else int(round(rate))
        if not 1 <= f <= 0xFFFE:
            raise TwinError(f"IMU rate {rate} Hz must be 1..65534 Hz")
        self.power_on_config: List[Tuple[int, int]] = [
            (xbus.PACKET_COUNTER, xbus.FREQ_EVERY_PACKET),
            (xbus.SAMPLE_TIME_FINE, xbus.FREQ_EVERY_PACKET),
            (xbus.EULER_ANGLES, f),
            (xbus.RATE_OF_TURN, f),
            (xbus.STATUS_WORD, xbus.FREQ_EVERY_PACKET),
        ]
        self.config = list(self.power_on_config)
        self.measuring = True
        self.device_id = device_id
        self.gravity = gravity
        self.counter = 0
        self.packets = 0
        self.lost = 0          # packets not delivered (port closed or not read)
        self.suppressed = 0    # packets not sent because of imu_stop
        self.skipped = 0       # samples skipped by imu_gap (their counter values unused)
        self.repeated = 0      # packets sent twice by imu_repeat
        self.held = 0          # packets held back by imu_stall (then sent in a burst)
        self.status_word = STATUS_SELF_TEST | STATUS_FILTER_VALID  # of the latest packet
        self.last_index: Dict[int, int] = {}
        self.h_ns = int(round(step * 1e9))
        self.reset_grid(0)

    def _index(self, f: int, k: int) -> int:
        if self.per_step and f >= round(1e9 / self.h_ns):
            return k
        return (k * self.h_ns * f) // 1_000_000_000

    def reset_grid(self, k: int) -> None:
        """As if a packet had just been sent at step k: the next one comes at the next
        multiple of each item's period."""
        self.last_index = {x: self._index(f, k) for x, f in self.config
                           if f not in (0, xbus.FREQ_EVERY_PACKET)}

    @property
    def rate(self) -> int:
        """Packet rate in Hz: the highest configured item frequency."""
        fs = [f for _, f in self.config if f != xbus.FREQ_EVERY_PACKET and f > 0]
        return max(fs) if fs else 0

    def due_items(self, k: int, force: bool = False) -> List[int]:
        """XDIs due at plant step k; `force` (idle keep-alive) includes all."""
        out = []
        any_due = False
        for xdi, f in self.config:
            if xdi not in SUPPORTED_XDIS or f == 0:
                continue
            if f == xbus.FREQ_EVERY_PACKET:
                out.append(xdi)
                continue
            idx = self._index(f, k)
            if force or self.last_index.get(xdi) != idx:
                self.last_index[xdi] = idx
                out.append(xdi)
                any_due = True
        return out if any_due else []

    def skip(self) -> None:
        """A sample that is not sent: its PacketCounter value is used up."""
        self.counter = (self.counter + 1) & 0xFFFF
        self.skipped += 1

    def packet(self, xdis: Sequence[int], t: float, pitch: float, pitch_rate: float,
               filter_valid: bool = True) -> bytes:
        """The next MTData2 packet: PacketCounter + 1, SampleTimeFine of plant time t, the
        StatusWord with its filter-valid bit as `filter_valid` says."""
        items = []
        self.counter = (self.counter + 1) & 0xFFFF
        self.status_word = STATUS_SELF_TEST | (STATUS_FILTER_VALID if filter_valid else 0)
        for xdi in xdis:
            kind, coord, fmt = xdi & xbus.TYPE_MASK, xdi & xbus.COORD_MASK, xdi & xbus.FORMAT_MASK
            if xdi == xbus.PACKET_COUNTER:
                data = struct.pack(">H", self.counter)
            elif xdi == xbus.SAMPLE_TIME_FINE:
                data = struct.pack(">I", int(round(t * 10_000)) & 0xFFFFFFFF)
            elif xdi == xbus.STATUS_WORD:
                data = struct.pack(">I", self.status_word)
            elif kind == xbus.EULER_ANGLES:
                data = xbus.pack_floats(xbus.euler_deg(xbus.sensor_rotation(pitch, coord)), fmt)
            elif kind == xbus.QUATERNION:
                data = xbus.pack_floats(xbus.quaternion(xbus.sensor_rotation(pitch, coord)), fmt)
            elif kind == xbus.RATE_OF_TURN:
                data = xbus.pack_floats((0.0, -pitch_rate, 0.0), fmt)
            elif kind == xbus.ACCELERATION:
                r = xbus.sensor_rotation(pitch, xbus.ENU)
                g = self.gravity  # specific force at rest: +g along local up, seen in S
                data = xbus.pack_floats((r[2][0] * g, r[2][1] * g, r[2][2] * g), fmt)
            else:
                continue
            items.append((xdi, data))
        self.packets += 1
        return xbus.frame(xbus.MTDATA2, xbus.items_encode(items))

    def handle(self, fr: xbus.Frame, k: int = 0) -> List[bytes]:
        """The replies to one message from the host (k: the plant step now)."""
        self.k = k
        mid, p = fr.mid, fr.payload
        if mid == xbus.GO_TO_CONFIG:
            self.measuring = False
            return [xbus.frame(xbus.GO_TO_CONFIG_ACK)]
        if mid == xbus.GO_TO_MEASUREMENT:
            self.measuring = True
            self.reset_grid(self.k)
            return [xbus.frame(xbus.GO_TO_MEASUREMENT_ACK)]
        if mid == xbus.REQ_DID:
            return [xbus.frame(xbus.DEVICE_ID, struct.pack(">I", self.device_id))]
        if mid == xbus.SET_OUTPUT_CONFIGURATION:
            if not p:  # ReqOutputConfiguration
                return [xbus.frame(xbus.OUTPUT_CONFIGURATION, self._config_bytes())]
            if self.measuring or len(p) % 4:
                return [xbus.frame(xbus.ERROR, bytes((xbus.ERROR_INVALID_MESSAGE,)))]
            self.config = [struct.unpack_from(">HH", p, i) for i in range(0, len(p), 4)]
            return [xbus.frame(xbus.OUTPUT_CONFIGURATION, self._config_bytes())]
        if mid == xbus.WAKE_UP_ACK:
            return []
        if mid == xbus.RESET:
            self.config = list(self.power_on_config)
            self.measuring = True
            self.reset_grid(self.k)
            return [xbus.frame(xbus.RESET_ACK)]
        return [xbus.frame(xbus.ERROR, bytes((xbus.ERROR_INVALID_MESSAGE,)))]

    def _config_bytes(self) -> bytes:
        return b"".join(struct.pack(">HH", x, f) for x, f in self.config)

    def summary(self) -> Dict:
        return {"state": "measurement" if self.measuring else "config",
                "config": [[f"0x{x:04x}", f] for x, f in self.config],
                "rate_hz": self.rate, "packet_counter": self.counter, "packets": self.packets,
                "lost": self.lost, "suppressed": self.suppressed, "skipped": self.skipped,
                "repeated": self.repeated, "held": self.held,
                "status_word": self.status_word}


# --- the twin -------------------------------------------------------------------------------

class Twin:
    def __init__(self, cfg: Config):
        self.cfg = cfg
        self._closed = False
        self.faults = Faults()
        for spec in cfg.faults:
            self.faults.set(spec)
        if cfg.baud not in BAUD_CODES:
            raise TwinError(f"baud {cfg.baud} is not an X-series rate "
                            f"({', '.join(str(b) for b in sorted(BAUD_CODES))})")
        if len(set(cfg.ids)) != len(cfg.ids) or len(cfg.ids) > JOINTS or not cfg.ids:
            raise TwinError(f"--ids needs 1 to {JOINTS} distinct servo ids, one per joint")
        if not 0 <= cfg.return_delay <= 254:
            raise TwinError("--return-delay must be 0..254 (units of 2 us)")
        for i in cfg.ids:
            if not 0 <= i <= dxl.MAX_ID:
                raise TwinError(f"servo id {i} is not in 0..{dxl.MAX_ID}")
        if not (cfg.torque_constant > 0 and cfg.torque_constant < float("inf")):
            raise TwinError(f"--torque-constant {cfg.torque_constant} must be positive (N m/A)")
        if cfg.torque_output is not None and "{i}" not in cfg.torque_output:
            raise TwinError(f"--torque-output '{cfg.torque_output}' needs {{i}} for the joint")
        if cfg.tick not in (TICK_WALL, TICK_PLANT):
            raise TwinError(f"--tick must be {TICK_WALL} or {TICK_PLANT}")
        for flag, per_id in (("--model", cfg.models), ("--tick-offset", cfg.tick_offsets),
                             ("--present-turns", cfg.present_turns)):
            for i in per_id:
                if i not in cfg.ids:
                    raise TwinError(f"{flag} {i}=...: servo {i} is not one of --ids "
                                    f"{' '.join(map(str, cfg.ids))}")
        for m in [cfg.model, *cfg.models.values()]:
            if not 0 <= m <= 0xFFFF:
                raise TwinError(f"Model Number {m} is not 0..65535")
        self.t0_wall = time.monotonic()  # the servos' power-up: Realtime Tick 0
        self.plant = Plant(cfg.plant, cfg.step, cfg.plant_params)
        self.servos: List[Servo] = []
        try:
            self.torque_output: Optional[str] = None
            if cfg.torque_output is not None:
                if not self.plant.has_outputs(cfg.torque_output):
                    names = ", ".join(cfg.torque_output.format(i=i + 1) for i in range(JOINTS))
                    raise TwinError(f"--torque-output: {cfg.plant} has no Real outputs {names}")
                self.torque_output = cfg.torque_output
            elif self.plant.has_outputs(DEFAULT_TORQUE_OUTPUT):
                self.torque_output = DEFAULT_TORQUE_OUTPUT
            for j, dxl_id in enumerate(cfg.ids):
                zero = _per(cfg.zero_ticks, j, "--zero-ticks", len(cfg.ids))
                direction = _per(cfg.directions, j, "--direction", len(cfg.ids))
                if direction not in (1, -1):
                    raise TwinError("--direction values must be 1 or -1")
                s = Servo(dxl_id, j, JointMap(zero, direction),
                          cfg.models.get(dxl_id, cfg.model), cfg.firmware,
                          BAUD_CODES[cfg.baud], cfg.return_delay, cfg.torque_constant,
                          tick=cfg.tick, tick_offset_ms=cfg.tick_offsets.get(dxl_id, 0),
                          present_turns=cfg.present_turns.get(dxl_id, 0),
                          power_up=self.t0_wall)
                s.update(*self.plant.joint(j), self.plant.t, self.joint_torque(j))
                s.power_up_goal()
                self.servos.append(s)
            gravity = self.plant.start_value("gravity") if "gravity" in self.plant.vars else 9.81
            if "gravity" in cfg.plant_params:
                gravity = float(cfg.plant_params["gravity"])
            self.imu = Imu(cfg.imu_rate, cfg.step, cfg.imu_device_id, gravity)
        except Exception:
            self.plant.close()
            raise
        self.cmd_queue: Deque[List[Optional[float]]] = deque()
        self.counters = {k: 0 for k in ("instructions", "crc_errors", "status_packets",
                                        "dropped", "corrupted", "delayed", "sync_writes",
                                        "imu_messages", "watchdog_trips")}
        self.servo_port = self.imu_port = None
        self._heap: List = []
        self._seq = itertools.count()
        self._servo_chain_until = 0.0   # end of the last reply chain (Return Delay Times)
        self._servo_last_due = 0.0      # the latest time a status packet is scheduled for
        self._imu_held: List[bytes] = []  # MTData2 packets held by imu_stall
        self._stop = False
        self._sel = None
        self._listener = None
        self._clients: Dict[socket.socket, bytearray] = {}
        self._tmpdir = None
        self._created_files: List[str] = []
        self._created_dirs: List[str] = []
        self._log = None
        self._latency_written: Dict[str, int] = {}
        self._sysfs_paths: Dict[str, str] = {}
        self._last_step_wall = time.monotonic()
        self._last_imu_wall = 0.0
        self._rt_t0 = None
        self.rt_overruns = 0
        self.rt_max_lag = 0.0
        self.servo_dec = dxl.Decoder()
        self.imu_dec = xbus.Decoder()
        self.control_path = None
        self._wake_r = self._wake_w = None

    # set-up -----------------------------------------------------------------------------

    def open(self) -> Dict[str, object]:
        """Creates the PTYs, the control socket and the sysfs tree; writes the ports file.
        Returns what the ports file says."""
        self.servo_port = PtyPort("servo")
        self.imu_port = PtyPort("imu")
        self._sel = selectors.SelectSelector()  # select(2): microsecond timeouts
        if self.cfg.control:
            self.control_path = os.path.abspath(self.cfg.control)
        else:
            self._tmpdir = tempfile.mkdtemp(prefix="uvms-twin-")
            self.control_path = os.path.join(self._tmpdir, "control.sock")
        if os.path.exists(self.control_path):
            os.unlink(self.control_path)
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._listener.bind(self.control_path)
        self._listener.listen(8)
        self._listener.setblocking(False)
        self._sel.register(self._listener, selectors.EVENT_READ, "listen")
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        if self.cfg.log:
            os.makedirs(os.path.dirname(os.path.abspath(self.cfg.log)), exist_ok=True)
            self._log = open(self.cfg.log, "w", buffering=1)
        if self.cfg.sysfs_root:
            for port in (self.servo_port, self.imu_port):
                d = os.path.join(os.path.abspath(self.cfg.sysfs_root), "bus", "usb-serial",
                                 "devices", os.path.basename(port.path))
                made = []
                p = d
                while not os.path.isdir(p):
                    made.append(p)
                    p = os.path.dirname(p)
                os.makedirs(d, exist_ok=True)
                self._created_dirs.extend(made)
                self._sysfs_paths[port.name] = os.path.join(d, "latency_timer")
            self._update_latency_files()
        info = self.ports_info()
        if self.cfg.ports_file:
            _write_ports_file(self.cfg.ports_file, info)
        return info

    def ports_info(self) -> Dict[str, object]:
        info: Dict[str, object] = {
            "servo_port": self.servo_port.path, "imu_port": self.imu_port.path,
            "control_socket": self.control_path, "mode": self.cfg.mode, "step": self.cfg.step,
            "ids": list(self.cfg.ids), "pid": os.getpid(),
        }
        if self.cfg.sysfs_root:
            info["sysfs_root"] = os.path.abspath(self.cfg.sysfs_root)
            info["servo_latency_timer"] = self._sysfs_paths["servo"]
            info["imu_latency_timer"] = self._sysfs_paths["imu"]
        return info

    # the loop ---------------------------------------------------------------------------

    def request_stop(self) -> None:
        self._stop = True
        if self._wake_w is not None:
            try:
                self._wake_w.send(b"x")
            except OSError:
                pass

    def serve(self, until: Optional[Callable[[], bool]] = None) -> None:
        self._rt_t0 = time.monotonic()
        self._last_step_wall = self._rt_t0
        next_conn_check = 0.0
        while not self._stop and not (until and until()):
            now = time.monotonic()
            if now >= next_conn_check:
                self._check_connections()
                next_conn_check = now + 0.01
            timeout = next_conn_check - now
            if self._heap:
                timeout = min(timeout, self._heap[0][0] - now)
            if self.cfg.mode == REALTIME:
                timeout = min(timeout, self._rt_t0 + (self.plant.k + 1) * self.plant.h - now)
            elif self.imu.measuring:
                idle_due = max(self._last_step_wall + self.cfg.imu_idle,
                               self._last_imu_wall + 1.0 / max(self.imu.rate, 1))
                timeout = min(timeout, idle_due - now)
            if self.servo_port.out or self.imu_port.out:
                timeout = min(timeout, 0.0005)
            watchdog = self._next_watchdog()
            if watchdog is not None:
                timeout = min(timeout, watchdog - now)
            for key, _ in self._sel.select(max(timeout, 0.0)):
                self._on_ready(key)
            now = time.monotonic()
            self._check_watchdogs(now)
            self._run_timers(now)
            if self.cfg.mode == REALTIME:
                self._realtime_steps(now)
            else:
                self._imu_idle(now)
            self._apply_timed_faults()
            self.servo_port.flush()
            self.imu_port.flush()

    def _check_connections(self) -> None:
        for port in (self.servo_port, self.imu_port):
            c = port.check_connected()
            if c and not port.connected:
                port.connected = True
                self._sel.register(port.fd, selectors.EVENT_READ, port.name)
                self._log_event(port.name, "connect", b"")
            elif not c and port.connected:
                port.connected = False
            if not port.connected:
                try:
                    self._sel.unregister(port.fd)
                    port.discard()
                    self._log_event(port.name, "disconnect", b"")
                except (KeyError, ValueError):
                    pass
                if port is self.servo_port:
                    self.servo_dec = dxl.Decoder()
                else:
                    self.imu_dec = xbus.Decoder()

    def _on_ready(self, key) -> None:
        tag = key.data
        if tag == "servo":
            data = self.servo_port.read()
            if data:
                for pkt in self.servo_dec.feed(data):
                    self._on_servo_packet(pkt)
            elif not self.servo_port.connected:
                self._check_connections()
        elif tag == "imu":
            data = self.imu_port.read()
            if data:
                for fr in self.imu_dec.feed(data):
                    self._on_imu_frame(fr)
            elif not self.imu_port.connected:
                self._check_connections()
        elif tag == "listen":
            try:
                conn, _ = self._listener.accept()
            except BlockingIOError:
                return
            conn.setblocking(False)
            self._clients[conn] = bytearray()
            self._sel.register(conn, selectors.EVENT_READ, "client")
        elif tag == "client":
            self._on_client(key.fileobj)
        elif tag == "wake":
            try:
                self._wake_r.recv(4096)
            except OSError:
                pass

    def _next_watchdog(self) -> Optional[float]:
        """The earliest wall time at which a servo's Bus Watchdog trips."""
        due = [d for d in (s.watchdog_deadline() for s in self.servos) if d is not None]
        return min(due) if due else None

    def _check_watchdogs(self, now: float) -> None:
        for s in self.servos:
            if s.check_watchdog(now):
                self.counters["watchdog_trips"] += 1

    def _schedule(self, due: float, fn: Callable[[], None]) -> None:
        heapq.heappush(self._heap, (due, next(self._seq), fn))

    def _run_timers(self, now: float) -> None:
        while self._heap and self._heap[0][0] <= now:
            _, _, fn = heapq.heappop(self._heap)
            fn()

    # plant stepping ---------------------------------------------------------------------

    def step_plant(self) -> None:
        current = [None] * JOINTS
        for s in self.servos:
            s.advance(self.plant.h)
            current[s.joint] = s.command()
        if self.cfg.command_delay:
            self.cmd_queue.append(current)
            apply = self.cmd_queue.popleft() if len(self.cmd_queue) > self.cfg.command_delay \
                else [None] * JOINTS
        else:
            apply = current
        for j, q in enumerate(apply):
            if q is not None:
                self.plant.set_command(j, q)
        self.plant.step()
        t = self.plant.t
        for s in self.servos:
            s.update(*self.plant.joint(s.joint), t, self.joint_torque(s.joint))
        self._last_step_wall = time.monotonic()
        self._apply_timed_faults()
        self._imu_after_step()

    def joint_torque(self, j: int) -> Optional[float]:
        """Joint j's (0-based) torque [N m] from the plant, or None when it has none."""
        if self.torque_output is None:
            return None
        return self.plant.output(self.torque_output, j)

    def _realtime_steps(self, now: float) -> None:
        n = 0
        while now >= self._rt_t0 + (self.plant.k + 1) * self.plant.h and n < 1000:
            lag = now - (self._rt_t0 + (self.plant.k + 1) * self.plant.h)
            self.rt_max_lag = max(self.rt_max_lag, lag)
            if lag > self.plant.h:
                self.rt_overruns += 1
            self.step_plant()
            n += 1

    # the IMU stream ---------------------------------------------------------------------

    def _imu_after_step(self) -> None:
        if not self.imu.measuring:
            return
        xdis = self.imu.due_items(self.plant.k)
        if xdis:
            self._send_imu_packet(xdis)

    def _imu_idle(self, now: float) -> None:
        """Lock-step mode: while no step has come for imu_idle seconds, keep streaming the
        current sample at the IMU rate on the wall clock."""
        if not self.imu.measuring or self.imu.rate <= 0:
            return
        if now - self._last_step_wall < self.cfg.imu_idle:
            return
        if now - self._last_imu_wall < 1.0 / self.imu.rate:
            return
        xdis = self.imu.due_items(self.plant.k, force=True)
        if xdis:
            self._send_imu_packet(xdis)

    def _send_imu_packet(self, xdis: Sequence[int]) -> None:
        """The sample due now, through the IMU faults: imu_stop (not sent), imu_gap (skipped,
        its counter value used up), imu_filter_invalid (filter-valid bit clear), imu_repeat
        (sent twice), imu_stall (held, then sent in a burst)."""
        now = self._last_imu_wall = time.monotonic()
        t = self.plant.t
        if self.faults.imu_stopped(t):
            self.imu.suppressed += 1
            f = self.faults.get("imu_stop")
            if f is not None:
                f.hits += 1
            return
        f = self.faults.get("imu_gap")
        if f is not None and f.active(t) and f.hits < f.value:
            self.imu.skip()
            f.hits += 1
            return
        out = self.plant.outputs
        invalid = self.faults.get("imu_filter_invalid")
        valid = not (invalid is not None and invalid.active(t))
        if not valid:
            invalid.hits += 1
        pkt = self.imu.packet(xdis, t, out["pitch"], out["pitch_rate"], filter_valid=valid)
        copies = 1
        f = self.faults.get("imu_repeat")
        if f is not None and f.active(t) and f.hits < f.value:
            f.hits += 1
            self.imu.repeated += 1
            copies = 2
        f = self.faults.get("imu_stall")
        if f is not None and f.active(t) and not f.consumed:
            if f.until is None:  # the stall starts with this sample
                f.until = now + f.value * 1e-3
                self._schedule(f.until, lambda f=f: self._imu_stall_end(f))
            self._imu_held += [pkt] * copies
            self.imu.held += copies
            f.hits += copies
            return
        for _ in range(copies):
            self._imu_write(pkt)

    def _imu_write(self, pkt: bytes) -> None:
        if self.imu_port.write(pkt, droppable=True):
            if self.cfg.log_imu:
                self._log_event("imu", "tx", pkt)
        else:
            self.imu.lost += 1

    def _imu_stall_end(self, f=None) -> None:
        """The end of an imu_stall: the held packets leave in one burst, each as it was built
        (its own PacketCounter and SampleTimeFine)."""
        if f is not None:
            f.consumed = True
        held, self._imu_held = self._imu_held, []
        for pkt in held:
            self._imu_write(pkt)

    def _on_imu_frame(self, fr: xbus.Frame) -> None:
        self.counters["imu_messages"] += 1
        self._log_event("imu", "rx", fr.raw)
        for reply in self.imu.handle(fr, self.plant.k):
            self.imu_port.write(reply)
            self._log_event("imu", "tx", reply)

    # the servo bus ----------------------------------------------------------------------

    def servo(self, dxl_id: int) -> Optional[Servo]:
        """The servo answering to `dxl_id` on the bus (not one silent after a brown-out)."""
        now = time.monotonic()
        for s in self.servos:
            if s.id == dxl_id and s.online(now):
                return s
        return None

    def servo_by_id(self, dxl_id: int) -> Optional[Servo]:
        """The servo with ID `dxl_id`, online or not."""
        for s in self.servos:
            if s.id == dxl_id:
                return s
        return None

    def _online(self) -> List[Servo]:
        now = time.monotonic()
        return [s for s in self.servos if s.online(now)]

    def _on_servo_packet(self, pkt: dxl.Packet) -> None:
        now = time.monotonic()
        self.counters["instructions"] += 1
        self._log_event("servo", "rx", pkt.raw)
        self._apply_timed_faults()
        if pkt.is_status:
            return  # another device's reply (or our own echo): not for us
        # the servos see every packet on the bus: a Bus Watchdog that has run out trips before
        # this packet is taken, a valid one feeds every watchdog; Realtime Tick is latched now
        self._check_watchdogs(now)
        for s in self.servos:
            if pkt.crc_ok:
                s.feed_watchdog(now)
            s.sample_tick(now)
        if not pkt.crc_ok:
            self.counters["crc_errors"] += 1
            s = self.servo(pkt.id)
            if s is not None and (s.status_return_level == 2 or pkt.instruction in
                                  (dxl.PING, dxl.READ)):
                self._reply([(s, dxl.ERR_CRC, b"")], now)
            return
        inst, p = pkt.instruction, pkt.params
        if pkt.id == dxl.BROADCAST_ID:
            self._on_broadcast(inst, p, now)
            return
        s = self.servo(pkt.id)
        if s is None:
            return
        srl = s.status_return_level
        if inst == dxl.PING:
            if p:
                return
            self._reply([(s, 0, dxl.u16(s.get(0, 2)) + bytes((s.get(6, 1),)))], now)
        elif inst == dxl.READ:
            if len(p) != 4:
                err, data = dxl.ERR_DATA_LENGTH, b""
            else:
                err, data = s.read(p[0] | p[1] << 8, p[2] | p[3] << 8)
            if srl >= 1:
                self._reply([(s, err, data)], now)
        elif inst in (dxl.WRITE, dxl.REG_WRITE):
            if len(p) < 3:
                err = dxl.ERR_DATA_LENGTH
            elif inst == dxl.WRITE:
                err = s.write(p[0] | p[1] << 8, p[2:])
            else:
                err = s.check_write(p[0] | p[1] << 8, p[2:])
                if not err:
                    s.registered = (p[0] | p[1] << 8, bytes(p[2:]))
                    s.table[69] = 1
            if srl == 2:
                self._reply([(s, err, b"")], now)
            s.apply_pending_id()
        elif inst == dxl.ACTION:
            err = self._action(s)
            if srl == 2:
                self._reply([(s, err, b"")], now)
        elif inst == dxl.REBOOT:
            if srl == 2:
                self._reply([(s, 0, b"")], now)
            s.reboot(now)
            f = self.faults.get("hw_error")
            if f is not None and f.id == s.id:
                f.consumed = True
                self.faults.clear("hw_error")
        else:
            if srl == 2:
                self._reply([(s, dxl.ERR_INSTRUCTION, b"")], now)

    def _action(self, s: Servo) -> int:
        if s.registered is None:
            return dxl.ERR_INSTRUCTION
        addr, data = s.registered
        s.registered = None
        s.table[69] = 0
        err = s.write(addr, data)
        s.apply_pending_id()
        return err

    def _on_broadcast(self, inst: int, p: bytes, now: float) -> None:
        if inst == dxl.PING:
            if not p:
                self._reply([(s, 0, dxl.u16(s.get(0, 2)) + bytes((s.get(6, 1),)))
                             for s in sorted(self._online(), key=lambda s: s.id)], now)
        elif inst in (dxl.SYNC_READ, dxl.FAST_SYNC_READ):
            if len(p) < 5:
                return
            addr, length = p[0] | p[1] << 8, p[2] | p[3] << 8
            ids = list(p[4:])
            if inst == dxl.SYNC_READ:
                replies = []
                for i in ids:
                    s = self.servo(i)
                    if s is not None and s.status_return_level >= 1:
                        err, data = s.read(addr, length)
                        replies.append((s, err, data))
                self._reply(replies, now)
            else:
                self._fast_sync_reply(ids, addr, length, now)
        elif inst == dxl.SYNC_WRITE:
            if len(p) < 5:
                return
            addr, length = p[0] | p[1] << 8, p[2] | p[3] << 8
            body = p[4:]
            if length == 0 or len(body) % (length + 1):
                return
            for at in range(0, len(body), length + 1):
                s = self.servo(body[at])
                if s is not None:
                    s.write(addr, body[at + 1:at + 1 + length])
                    s.apply_pending_id()
            self.counters["sync_writes"] += 1
            if self.cfg.mode == LOCKSTEP and addr < GOAL_POSITION + 4 and \
                    addr + length > GOAL_POSITION:
                self.step_plant()
        elif inst == dxl.BULK_READ:
            if len(p) % 5:
                return
            replies = []
            for at in range(0, len(p), 5):
                s = self.servo(p[at])
                if s is not None and s.status_return_level >= 1:
                    err, data = s.read(p[at + 1] | p[at + 2] << 8, p[at + 3] | p[at + 4] << 8)
                    replies.append((s, err, data))
            self._reply(replies, now)
        elif inst == dxl.BULK_WRITE:
            at = 0
            while at + 5 <= len(p):
                n = p[at + 3] | p[at + 4] << 8
                s = self.servo(p[at])
                if s is not None:
                    s.write(p[at + 1] | p[at + 2] << 8, p[at + 5:at + 5 + n])
                    s.apply_pending_id()
                at += 5 + n
        elif inst == dxl.ACTION:
            for s in self._online():
                self._action(s)
        elif inst == dxl.REBOOT:
            for s in self._online():
                s.reboot(now)

    def _reply(self, replies: Sequence[Tuple[Servo, int, bytes]], now: float) -> None:
        """Schedules status packets, one after the other, each after its servo's Return
        Delay Time (and a `delay` fault), through the drop / corrupt_crc faults."""
        t = self.plant.t
        at = max(now, self._servo_chain_until)
        for s, err, data in replies:
            drop, corrupt, delay_us = self.faults.reply_fate(s.id, t)
            pkt = dxl.status(s.id, s.error_byte(err), data)
            at += s.return_delay_us * 1e-6
            if delay_us:
                self.counters["delayed"] += 1
            if drop:
                self.counters["dropped"] += 1
                self._log_event("servo", "drop", pkt)
                continue
            if corrupt:
                pkt = pkt[:-2] + bytes((pkt[-2] ^ 0xFF, pkt[-1]))
                self.counters["corrupted"] += 1
            due = self._due(at, delay_us)
            self.counters["status_packets"] += 1
            self._log_event("servo", "tx", pkt, due=due - now)
            self._schedule(due, lambda b=pkt: self.servo_port.write(b))
        self._servo_chain_until = at

    def _due(self, at: float, delay_us: int) -> float:
        """When a status packet that would leave at `at` leaves with an extra delay of delay_us:
        never before one scheduled earlier (replies keep their order, each delayed from its own
        request, however many are outstanding)."""
        due = max(at + delay_us * 1e-6, self._servo_last_due)
        self._servo_last_due = due
        return due

    def _fast_sync_reply(self, ids: Sequence[int], addr: int, length: int, now: float) -> None:
        """The combined reply: each servo adds its block after its Return Delay Time; a
        servo that is missing or dropped cuts the reply short (those after it keep waiting
        for its block). Never stuffed."""
        t = self.plant.t
        prefix = dxl.fast_sync_prefix(len(ids), length)
        crc = dxl.crc16(prefix)
        at = max(now, self._servo_chain_until)
        sent = bytearray()
        chunks = []
        complete = True
        for i in ids:
            s = self.servo(i)
            if s is None or s.status_return_level < 1:
                complete = False
                break
            drop, corrupt, delay_us = self.faults.reply_fate(s.id, t)
            if delay_us:
                self.counters["delayed"] += 1
            if drop:
                self.counters["dropped"] += 1
                complete = False
                break
            err, data = s.read(addr, length)
            if err:  # a read error: the servo cannot add a block of the announced size
                complete = False
                break
            body = bytes((s.error_byte(0), s.id)) + data
            crc = dxl.crc16(body, crc)
            c = crc ^ 0x00FF if corrupt else crc
            if corrupt:
                self.counters["corrupted"] += 1
            chunk = (prefix if not chunks else b"") + body + bytes((c & 0xFF, c >> 8))
            crc = dxl.crc16(chunk[-2:], crc)
            at += s.return_delay_us * 1e-6
            chunks.append((self._due(at, delay_us), chunk))
            sent += chunk
        self._servo_chain_until = at
        if not chunks:
            self._log_event("servo", "drop", prefix)
            return
        self.counters["status_packets"] += 1
        self._log_event("servo", "tx" if complete else "tx_partial", bytes(sent),
                        due=chunks[0][0] - now)
        for due, chunk in chunks:
            self._schedule(due, lambda b=chunk: self.servo_port.write(b))

    # faults acting on state ------------------------------------------------------------

    def _apply_timed_faults(self) -> None:
        t = self.plant.t
        f = self.faults.get("hw_error")
        if f is not None and f.active(t) and not f.hits:
            s = self.servo_by_id(f.id)
            if s is not None:
                s.raise_hw_error(f.value)
                f.hits = 1
        f = self.faults.get("torque_loss")
        if f is not None and f.active(t) and not f.hits:
            s = self.servo_by_id(f.id)
            if s is not None:
                s.lose_torque()
                f.hits = 1
        f = self.faults.get("reboot")
        if f is not None and f.active(t) and not f.hits:
            s = self.servo_by_id(f.id)
            if s is not None:
                s.brown_out(time.monotonic(), f.value * 1e-3)
                f.hits = 1
                hw = self.faults.get("hw_error")
                if hw is not None and hw.id == s.id:  # the reboot cleared it
                    hw.consumed = True
                    self.faults.clear("hw_error")
        if self._sysfs_paths:
            self._update_latency_files()

    def _update_latency_files(self) -> None:
        t = self.plant.t
        for port, path in self._sysfs_paths.items():
            v = self.faults.latency_timer(port, t)
            if self._latency_written.get(port) != v:
                tmp = path + ".tmp"
                with open(tmp, "w") as fh:
                    fh.write(f"{v}\n")
                os.replace(tmp, path)
                if path not in self._created_files:
                    self._created_files.append(path)
                self._latency_written[port] = v

    def set_fault(self, spec: str) -> Dict:
        f = self.faults.parse(spec)
        if f.name == "imu_stall":
            self._imu_stall_end()  # a replaced stall: what it held leaves now
        self.faults.put(f)
        if f.name == "hw_error":
            for s in self.servos:  # a replaced hw_error switch: start from a clean servo
                if s.hw_error_latched and s.id != f.id:
                    s.clear_hw_error()
        self._apply_timed_faults()
        return f.describe()

    def clear_fault(self, name: str) -> None:
        if name == "all":
            names = list(self.faults.active)
        else:
            names = [name]
        for n in names:
            f = self.faults.clear(n)
            if f is not None and f.name == "hw_error":
                s = self.servo_by_id(f.id)
                if s is not None:
                    s.clear_hw_error()
            if f is not None and f.name == "imu_stall":
                self._imu_stall_end(f)
        self._apply_timed_faults()

    # control channel --------------------------------------------------------------------

    def _on_client(self, conn: socket.socket) -> None:
        try:
            data = conn.recv(65536)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._drop_client(conn)
            return
        buf = self._clients[conn]
        buf += data
        while b"\n" in buf:
            line, _, rest = bytes(buf).partition(b"\n")
            buf[:] = rest
            reply = self.command(line.decode("utf-8", "replace"))
            try:
                conn.setblocking(True)
                conn.sendall((json.dumps(reply) + "\n").encode())
                conn.setblocking(False)
            except OSError:
                self._drop_client(conn)
                return

    def _drop_client(self, conn: socket.socket) -> None:
        try:
            self._sel.unregister(conn)
        except (KeyError, ValueError):
            pass
        self._clients.pop(conn, None)
        conn.close()

    def command(self, line: str) -> Dict:
        """One control command: status | faults | fault SPEC... | clear NAME|all | quit."""
        words = line.split()
        if not words:
            return {"ok": False, "error": "empty command"}
        cmd, args = words[0].lower(), words[1:]
        try:
            if cmd == "status":
                return {"ok": True, **self.status()}
            if cmd == "faults":
                return {"ok": True, "faults": self.faults.describe()}
            if cmd == "fault":
                if not args:
                    raise FaultError("fault needs NAME[=VALUE]")
                for spec in args:
                    self.set_fault(spec)
                return {"ok": True, "faults": self.faults.describe()}
            if cmd == "clear":
                if not args:
                    raise FaultError("clear needs a fault name or 'all'")
                for name in args:
                    self.clear_fault(name)
                return {"ok": True, "faults": self.faults.describe()}
            if cmd in ("quit", "stop", "exit"):
                self.request_stop()
                return {"ok": True}
            if cmd == "help":
                return {"ok": True, "commands": ["status", "faults", "fault NAME[=VALUE]...",
                                                 "clear NAME...|all", "quit"]}
        except FaultError as e:
            return {"ok": False, "error": str(e)}
        return {"ok": False, "error": f"unknown command '{cmd}'"}

    def status(self) -> Dict:
        now = time.monotonic()
        return {
            "mode": self.cfg.mode, "t": self.plant.t, "k": self.plant.k, "step": self.plant.h,
            "monotonic": now, "started": self.t0_wall, "tick": self.cfg.tick,
            "outputs": dict(self.plant.outputs),
            "commands": list(self.plant.commands),
            "servos": [s.summary(now) for s in self.servos],
            "torque_output": self.torque_output, "torque_constant": self.cfg.torque_constant,
            "imu": self.imu.summary(),
            "faults": self.faults.describe(),
            "counters": dict(self.counters),
            "ports": {p.name: {"path": p.path, "connected": p.connected, "bytes_in": p.bytes_in,
                               "bytes_out": p.bytes_out, "dropped_writes": p.dropped_writes}
                      for p in (self.servo_port, self.imu_port)},
            "latency_timer": {k: self._latency_written.get(k) for k in self._sysfs_paths},
            "realtime": {"overruns": self.rt_overruns, "max_lag": self.rt_max_lag},
        }

    # logging and shutdown ---------------------------------------------------------------

    def _log_event(self, port: str, direction: str, data: bytes, **extra) -> None:
        if self._log is None:
            return
        rec = {"wall": round(time.monotonic() - (self._rt_t0 or 0.0), 6), "t": self.plant.t,
               "port": port, "dir": direction, "hex": data.hex()}
        rec.update(extra)
        self._log.write(json.dumps(rec) + "\n")

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for conn in list(self._clients):
            self._drop_client(conn)
        if self._listener is not None:
            self._listener.close()
            try:
                os.unlink(self.control_path)
            except OSError:
                pass
        for sock in (self._wake_r, self._wake_w):
            if sock is not None:
                sock.close()
        for port in (self.servo_port, self.imu_port):
            if port is not None:
                port.close()
        if self._sel is not None:
            self._sel.close()
        for path in self._created_files:
            for p in (path, path + ".tmp"):
                try:
                    os.unlink(p)
                except OSError:
                    pass
        for d in sorted(self._created_dirs, key=lambda d: -d.count(os.sep)):  # deepest first
            try:
                os.rmdir(d)
            except OSError:
                pass
        if self._tmpdir:
            try:
                os.rmdir(self._tmpdir)
            except OSError:
                pass
        if self.cfg.ports_file:
            try:
                os.unlink(self.cfg.ports_file)
            except OSError:
                pass
        if self._log is not None:
            self._log.close()
        self.plant.close()


def _per(values: Sequence[int], j: int, flag: str, n: int) -> int:
    if len(values) == 1:
        return values[0]
    if len(values) != n:
        raise TwinError(f"{flag} takes one value or one per servo id ({n})")
    return values[j]


def _toml_value(v) -> str:
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def ports_text(info: Dict[str, object], fmt: str = "toml") -> str:
    if fmt == "json":
        return json.dumps(info, indent=2) + "\n"
    return "".join(f"{k} = {_toml_value(v)}\n" for k, v in info.items())


def _write_ports_file(path: str, info: Dict[str, object]) -> None:
    fmt = "json" if path.endswith(".json") else "toml"
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as fh:
        fh.write(ports_text(info, fmt))
    os.replace(tmp, path)


def read_ports_file(path: str) -> Dict[str, object]:
    """Reads a ports file (JSON or the flat TOML written here)."""
    text = open(path).read()
    if path.endswith(".json"):
        return json.loads(text)
    try:
        import tomllib
        return tomllib.loads(text)
    except ImportError:  # pragma: no cover - Python < 3.11
        out = {}
        for line in text.splitlines():
            k, _, v = line.partition(" = ")
            out[k] = json.loads(v)
        return out


def run(cfg: Config) -> int:
    """Runs the twin until SIGTERM / SIGINT / the control command quit. Returns 0."""
    # The handlers are in place before the ports file is written: a SIGTERM as soon as it
    # appears stops the twin in order.
    stop = []
    twin: Optional[Twin] = None

    def on_signal(*_) -> None:
        stop.append(True)
        if twin is not None:
            twin.request_stop()

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        twin = Twin(cfg)
        try:
            if stop:  # a signal while the plant FMU loaded
                return 0
            info = twin.open()
            if not cfg.quiet:
                sys.stdout.write(ports_text(info))
                sys.stdout.flush()
            twin.serve()
        finally:
            twin.close()
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
    return 0
