"""An X-series servo's control table (XM430-W350 layout, Protocol 2.0) and its behaviour, as far
as a host program sees it through Read and Write.

Addresses, sizes, access and initial values are those of the e-Manual's XM430-W350 page
(https://emanual.robotis.com/docs/en/dxl/x/xm430-w350/#control-table, emanual repository
docs/en/dxl/x/xm430-w350.md); the X430/X540/X330 series share them. The item descriptions are the
shared include files `_includes/en/dxl/control_table_*.md` of that repository. What the twin does
with each item:

- Model Number (0), Firmware Version (6): fixed, from the command line (default 1020, 46), one
  value for all servos or one per servo (the rest of the table stays the XM430-W350's).
- ID (7): writable with torque off; the servo answers to the new ID after the reply.
- Baud Rate (8): stored (a pseudo-terminal has no line speed).
- Return Delay Time (9): honoured, 2 us per unit, before every status packet (default 250).
- Drive Mode (10): bit 2 (Profile Configuration) selects the velocity-based profile (0, modelled)
  or the time-based one (1, not modelled: the goal goes to the plant unprofiled).
- Operating Mode (11): 3 (position), 4 (extended position) and 5 (current-based position)
  drive the plant from Goal Position; any other mode holds the last command. Switching the mode
  resets Profile Velocity/Acceleration to 0 and Goal PWM/Current to PWM/Current Limit
  (control_table_opmode_six_2.md); switching to 3 resets the turns of Present Position.
- Homing Offset (20): Present Position = actual + offset; the goal is taken the same way.
- Min/Max Position Limit (52, 48): in mode 3 a Goal Position outside them is refused with a
  Data Limit Error and not written.
- Shutdown (63): which Hardware Error Status bits clear Torque Enable (default 0x34).
- Torque Enable (64): EEPROM items (addresses < 64) refuse writes while it is 1 (Access
  Error); it cannot be set to 1 while a hardware error is latched (Result Fail): only Reboot
  clears the error, as on the real servo. Set to 1 in mode 3 it resets the turns of Present
  Position (control_table_opmode_note.md). When it goes from 1 to 0 (a write, a shutdown, the
  `torque_loss` fault, a reboot) the joint is held where it is then (the plant FMU has no limp
  servo); the time is kept (`torque_off_at`).
- Status Return Level (68): 0 ping only, 1 ping and reads, 2 all (default).
- Hardware Error Status (70): the fault `hw_error` sets bits here and the alert bit (0x80)
  in every status packet's error byte.
- Bus Watchdog (98, firmware 38 and later; control_table_buswatchdog.md): 1..127 arms it in
  units of 20 ms, 0 disarms it and clears its error. While Torque Enable is 1, an interval
  between instruction packets (any valid packet on the bus) longer than the setting trips it:
  it reads -1 (0xFF), the joint stops where it is (profiles not applied) and Goal PWM, Goal
  Current, Goal Velocity and Goal Position become read-only: a write of them gets a Data Range
  Error (none in a Sync/Bulk Write, whose data for them is dropped). Writing 0 clears the error;
  the joint stays held until a new Goal Position is written. The twin checks it on the wall
  clock (time.monotonic) from its event loop, in lock-step as in real time.
- Profile Acceleration (108), Profile Velocity (112): in a position mode with the
  velocity-based profile, the position sent to the plant is the Goal Position through a
  trapezoidal profile stepped with the plant (control_table_profile_velocity.md): velocity at
  most Profile Velocity x 0.229 rev/min, acceleration at most Profile Acceleration x 214.577
  rev/min^2; Profile Velocity 0 is no profile (the goal itself, a step), Profile Acceleration 0
  with a Profile Velocity a rectangular profile. It starts from the present position and
  velocity and keeps its velocity when a new goal comes (velocity override). Velocity
  Trajectory (136) and Position Trajectory (140) read its velocity and position.
- Realtime Tick (120): the servo's millisecond clock modulo 32768 (control_table_realtime_tick.md),
  sampled when an instruction packet arrives: wall-clock milliseconds since the twin started
  (plus a per-servo offset), or with `--tick plant` the plant time in ms; both restart from 0 at
  a reboot.
- Moving (122): 1 while |Present Velocity| exceeds Moving Threshold (24).
- Present Current (126): the joint torque over the torque constant, in 2.69 mA units
  (XM430/XM540), direction applied, within +-Current Limit (38), when the plant FMU has a joint
  torque output (`--torque-output`, default `tau_{i}` when the plant has it, as
  UvmsFloaterPlant.fmu has); 0 when it has none and while the torque is off.
  Present Velocity (128): the plant's joint rate `qd_i` in 0.229 rpm units, direction applied
  (Homing Offset does not enter). Present Position (132): the plant's joint angle in ticks, plus
  4096 per turn of `--present-turns` (a servo turned across turns by hand: Present Position is
  multi-turn with the torque off, control_table_opmode_note.md), until the turns are reset:
  torque on in mode 3, a switch to mode 3, a reboot.
  Current, velocity and position are contiguous (126..135): one Sync Read or Fast Sync Read of
  126, 10 bytes gets all three, as the runner's `servos.present` does.
  Present Input Voltage (144): 12.0 V; Present Temperature (146): 30 C.
- Indirect Address / Data 1-56 (168-251, 578-661): mapped as on the real servo; both are RAM
  (control_table_indirect_data.md), so a reboot returns the Indirect Addresses to 224.., 634...
- Reboot (the instruction, or the `reboot` fault's brown-out): the RAM area (64..) back to its
  initial values (torque off, Bus Watchdog 0, Goal Position = present, hardware error cleared,
  Indirect Addresses reset), Realtime Tick from 0, Present Position within one turn.
Read-only items refuse writes (Access Error); a write that covers only part of a multi-byte
item gets a Data Length Error; reads past the end of the table an Access Error. Everything
else (gains, LED, ...) is stored and read back but has no effect.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

from . import dxl

TICKS_PER_TURN = 4096
VELOCITY_UNIT_RPM = 0.229
# Present Current's unit on XM430/XM540 [mA] (e-Manual, Present Current(126))
CURRENT_UNIT_MA = 2.69
# The default torque constant [N m / A] at the output shaft: XM430-W350's stall torque over its
# stall current at 12 V (e-Manual, Specifications: 4.1 N m, 2.3 A), 1.78 N m/A; an
# approximation (the stall current includes the no-load current), for a plausible current.
TORQUE_CONSTANT_NM_PER_A = 4.1 / 2.3
TABLE_SIZE = 662

EEPROM, RAM = "eeprom", "ram"


@dataclass(frozen=True)
class Item:
    address: int
    size: int
    name: str
    access: str          # "R" or "RW"
    area: str
    initial: int = 0
    signed: bool = False


def _items() -> List[Item]:
    e, r = EEPROM, RAM
    items = [
        Item(0, 2, "Model Number", "R", e, 1020),
        Item(2, 4, "Model Information", "R", e, 0),
        Item(6, 1, "Firmware Version", "R", e, 46),
        Item(7, 1, "ID", "RW", e, 1),
        Item(8, 1, "Baud Rate", "RW", e, 1),
        Item(9, 1, "Return Delay Time", "RW", e, 250),
        Item(10, 1, "Drive Mode", "RW", e, 0),
        Item(11, 1, "Operating Mode", "RW", e, 3),
        Item(12, 1, "Secondary(Shadow) ID", "RW", e, 255),
        Item(13, 1, "Protocol Type", "RW", e, 2),
        Item(20, 4, "Homing Offset", "RW", e, 0, True),
        Item(24, 4, "Moving Threshold", "RW", e, 10),
        Item(31, 1, "Temperature Limit", "RW", e, 80),
        Item(32, 2, "Max Voltage Limit", "RW", e, 160),
        Item(34, 2, "Min Voltage Limit", "RW", e, 95),
        Item(36, 2, "PWM Limit", "RW", e, 885),
        Item(38, 2, "Current Limit", "RW", e, 1193),
        Item(40, 4, "Acceleration Limit", "RW", e, 32767),
        Item(44, 4, "Velocity Limit", "RW", e, 350),
        Item(48, 4, "Max Position Limit", "RW", e, 4095),
        Item(52, 4, "Min Position Limit", "RW", e, 0),
        Item(63, 1, "Shutdown", "RW", e, 52),
        Item(64, 1, "Torque Enable", "RW", r, 0),
        Item(65, 1, "LED", "RW", r, 0),
        Item(68, 1, "Status Return Level", "RW", r, 2),
        Item(69, 1, "Registered Instruction", "R", r, 0),
        Item(70, 1, "Hardware Error Status", "R", r, 0),
        Item(76, 2, "Velocity I Gain", "RW", r, 1920),
        Item(78, 2, "Velocity P Gain", "RW", r, 100),
        Item(80, 2, "Position D Gain", "RW", r, 0),
        Item(82, 2, "Position I Gain", "RW", r, 0),
        Item(84, 2, "Position P Gain", "RW", r, 800),
        Item(88, 2, "Feedforward 2nd Gain", "RW", r, 0),
        Item(90, 2, "Feedforward 1st Gain", "RW", r, 0),
        Item(98, 1, "Bus Watchdog", "RW", r, 0),
        Item(100, 2, "Goal PWM", "RW", r, 885, True),
        Item(102, 2, "Goal Current", "RW", r, 1193, True),
        Item(104, 4, "Goal Velocity", "RW", r, 0, True),
        Item(108, 4, "Profile Acceleration", "RW", r, 0),
        Item(112, 4, "Profile Velocity", "RW", r, 0),
        Item(116, 4, "Goal Position", "RW", r, 0, True),
        Item(120, 2, "Realtime Tick", "R", r, 0),
        Item(122, 1, "Moving", "R", r, 0),
        Item(123, 1, "Moving Status", "R", r, 0),
        Item(124, 2, "Present PWM", "R", r, 0, True),
        Item(126, 2, "Present Current", "R", r, 0, True),
        Item(128, 4, "Present Velocity", "R", r, 0, True),
        Item(132, 4, "Present Position", "R", r, 0, True),
        Item(136, 4, "Velocity Trajectory", "R", r, 0, True),
        Item(140, 4, "Position Trajectory", "R", r, 0, True),
        Item(144, 2, "Present Input Voltage", "R", r, 120),
        Item(146, 1, "Present Temperature", "R", r, 30),
    ]
    for n in range(28):  # Indirect Address 1..28 -> Indirect Data 1..28
        items.append(Item(168 + 2 * n, 2, f"Indirect Address {n + 1}", "RW", r, 224 + n))
        items.append(Item(224 + n, 1, f"Indirect Data {n + 1}", "RW", r, 0))
    for n in range(28):  # Indirect Address 29..56 -> Indirect Data 29..56
        items.append(Item(578 + 2 * n, 2, f"Indirect Address {n + 29}", "RW", r, 634 + n))
        items.append(Item(634 + n, 1, f"Indirect Data {n + 29}", "RW", r, 0))
    return items


ITEMS = _items()
ITEM_AT: Dict[int, Item] = {}
for _it in ITEMS:
    for _a in range(_it.address, _it.address + _it.size):
        ITEM_AT[_a] = _it
BY_NAME = {it.name: it for it in ITEMS}

# addresses used by name
MODEL_NUMBER, FIRMWARE_VERSION, ID, BAUD_RATE, RETURN_DELAY_TIME = 0, 6, 7, 8, 9
DRIVE_MODE, OPERATING_MODE, HOMING_OFFSET, MOVING_THRESHOLD = 10, 11, 20, 24
MAX_POSITION_LIMIT, MIN_POSITION_LIMIT, SHUTDOWN = 48, 52, 63
TORQUE_ENABLE, STATUS_RETURN_LEVEL, REGISTERED_INSTRUCTION, HARDWARE_ERROR_STATUS = 64, 68, 69, 70
PWM_LIMIT, CURRENT_LIMIT = 36, 38
BUS_WATCHDOG, GOAL_PWM, GOAL_CURRENT, GOAL_VELOCITY = 98, 100, 102, 104
PROFILE_ACCELERATION, PROFILE_VELOCITY = 108, 112
GOAL_POSITION, REALTIME_TICK, MOVING = 116, 120, 122
PRESENT_CURRENT, PRESENT_VELOCITY, PRESENT_POSITION = 126, 128, 132
VELOCITY_TRAJECTORY, POSITION_TRAJECTORY = 136, 140
INDIRECT_DATA_1, INDIRECT_ADDRESS_1 = 224, 168
INDIRECT_DATA_29, INDIRECT_ADDRESS_29 = 634, 578

BAUD_CODES = {9600: 0, 57600: 1, 115200: 2, 1000000: 3, 2000000: 4, 3000000: 5,
              4000000: 6, 4500000: 7}
OPERATING_MODES = {0, 1, 3, 4, 5, 16}
POSITION_MODES = {3, 4, 5}
POSITION_CONTROL_MODE = 3

# Drive Mode (10) bit 2: 0 velocity-based profile, 1 time-based profile
DRIVE_MODE_TIME_BASED = 0x04

# Hardware Error Status bits
HW_INPUT_VOLTAGE, HW_OVERHEATING, HW_MOTOR_ENCODER = 0x01, 0x04, 0x08
HW_ELECTRICAL_SHOCK, HW_OVERLOAD = 0x10, 0x20

_RANGES = {  # address -> (min, max) checked on write (Data Range Error)
    ID: (0, dxl.MAX_ID), BAUD_RATE: (0, 7), RETURN_DELAY_TIME: (0, 254),
    DRIVE_MODE: (0, 13), TORQUE_ENABLE: (0, 1), STATUS_RETURN_LEVEL: (0, 2),
    BUS_WATCHDOG: (0, 127),
}

# Bus Watchdog (98): unit 20 ms, -1 (0xFF) once tripped; from firmware v38 on
WATCHDOG_UNIT_S = 0.020
WATCHDOG_TRIPPED = 0xFF
WATCHDOG_FIRMWARE = 38
# the Goal Values that a tripped Bus Watchdog makes read-only (Goal PWM .. Goal Velocity, Goal
# Position)
WATCHDOG_LOCKED = frozenset(range(GOAL_PWM, GOAL_VELOCITY + 4)) | \
    frozenset(range(GOAL_POSITION, GOAL_POSITION + 4))

# Realtime Tick (120): 1 ms, 0 .. 32767
TICK_MODULO = 32768
TICK_WALL, TICK_PLANT = "wall", "plant"

# Profile units (velocity-based profile): Profile Velocity 0.229 rev/min, Profile Acceleration
# 214.577 rev/min^2, in ticks/s and ticks/s^2
PROFILE_VELOCITY_UNIT_RPM = 0.229
PROFILE_ACCELERATION_UNIT_RPM2 = 214.577
PROFILE_VELOCITY_TICKS_PER_S = PROFILE_VELOCITY_UNIT_RPM * TICKS_PER_TURN / 60.0
PROFILE_ACCELERATION_TICKS_PER_S2 = PROFILE_ACCELERATION_UNIT_RPM2 * TICKS_PER_TURN / 3600.0


def profile_step(p: float, v: float, goal: float, vmax: float, amax: float,
                 dt: float) -> Tuple[float, float]:
    """One step of dt [s] of a trapezoidal profile from position p [ticks] and velocity v
    [ticks/s] toward `goal`: |velocity| <= vmax, |acceleration| <= amax (math.inf: a rectangular
    profile). Continuous in time: each phase (accelerate, cruise, brake) is integrated exactly,
    phase changes inside the step included. Returns the new (position, velocity)."""
    eps = 1e-6
    if math.isinf(amax):
        e = goal - p
        if abs(e) <= vmax * dt:
            return goal, 0.0
        s = 1.0 if e > 0 else -1.0
        return p + s * vmax * dt, s * vmax
    left = dt
    for _ in range(16):
        e = goal - p
        if abs(e) < eps and abs(v) < eps:
            return goal, 0.0
        if left <= 0:
            break
        s = (1.0 if e > 0 else -1.0) if abs(e) >= eps else (-1.0 if v > 0 else 1.0)
        u = v * s                        # speed toward the goal (< 0: away from it)
        d = abs(e)
        stop = u * u / (2 * amax) if u > 0 else 0.0
        landing = False
        if u < 0:                        # moving away: brake to a stop
            acc, dur, v_end = s * amax, -u / amax, 0.0
        elif stop >= d - eps:            # on (or past) the braking curve: brake to a stop
            acc, dur, v_end = -s * amax, u / amax, 0.0
            landing = True
        elif u > vmax:                   # faster than the profile velocity: brake to it
            acc, dur, v_end = -s * amax, (u - vmax) / amax, s * vmax
        elif u < vmax:                   # accelerate, up to vmax or the braking curve
            t_v = (vmax - u) / amax
            t_b = (math.sqrt(amax * d + u * u / 2) - u) / amax
            acc, dur = s * amax, min(t_v, t_b)
            v_end = s * vmax if t_v <= t_b else v + acc * t_b
        else:                            # cruise until the braking point
            acc, dur, v_end = 0.0, (d - stop) / vmax, v
        tau = min(left, max(dur, 0.0))
        p += v * tau + 0.5 * acc * tau * tau
        v += acc * tau
        left -= tau
        if tau == max(dur, 0.0):         # the phase completed: its exact end velocity
            v = v_end
            if landing and abs(goal - p) < 1e-3:
                p = goal
    return p, v


@dataclass
class JointMap:
    """How a servo's ticks map to the plant's joint angle (see hil/twin/README.md):
    ticks = zero + direction * q * 4096 / (2 pi), before Homing Offset."""
    zero: int = 2048
    direction: int = 1

    def to_ticks(self, q: float) -> int:
        return self.zero + self.direction * int(round(q * TICKS_PER_TURN / (2 * math.pi)))

    def to_rad(self, ticks: int) -> float:
        return self.direction * (ticks - self.zero) * 2 * math.pi / TICKS_PER_TURN

    def velocity_raw(self, qd: float) -> int:
        rpm = qd * 60.0 / (2 * math.pi)
        return self.direction * int(round(rpm / VELOCITY_UNIT_RPM))

    def current_raw(self, tau: float, torque_constant: float) -> int:
        """Present Current for a joint torque tau [N m]: tau / Kt [A] in CURRENT_UNIT_MA units,
        signed by the direction (positive: torque towards increasing ticks)."""
        amps = tau / torque_constant
        return self.direction * int(round(amps * 1000.0 / CURRENT_UNIT_MA))


def stamp(monotonic: float, t: float, **extra) -> Dict:
    """A moment as the status reports it: the wall clock (time.monotonic) and the plant time."""
    return {"monotonic": monotonic, "t": t, **extra}


class Servo:
    """One servo: its control table bytes, the rules for reading and writing them, its Bus
    Watchdog, its Realtime Tick, its profile generator and what it commands the plant."""

    def __init__(self, dxl_id: int, joint: int, mapping: JointMap, model: int = 1020,
                 firmware: int = 46, baud_code: int = 3, return_delay: int = 250,
                 torque_constant: float = TORQUE_CONSTANT_NM_PER_A, *,
                 tick: str = TICK_WALL, tick_offset_ms: int = 0, present_turns: int = 0,
                 power_up: Optional[float] = None):
        if not (math.isfinite(torque_constant) and torque_constant > 0):
            raise ValueError(f"torque constant {torque_constant} N m/A must be positive")
        if tick not in (TICK_WALL, TICK_PLANT):
            raise ValueError(f"tick '{tick}' must be '{TICK_WALL}' or '{TICK_PLANT}'")
        self.joint = joint                 # 0-based plant joint index
        self.mapping = mapping
        self.torque_constant = torque_constant  # N m / A
        self.table = bytearray(TABLE_SIZE)
        for it in ITEMS:
            self._put(it.address, it.size, it.initial)
        self._put(MODEL_NUMBER, 2, model)
        self._put(FIRMWARE_VERSION, 1, firmware)
        self._put(ID, 1, dxl_id)
        self._put(BAUD_RATE, 1, baud_code)
        self._put(RETURN_DELAY_TIME, 1, return_delay)
        self.goal_written = False          # Goal Position written since power-up / reboot
        self.hw_error_latched = 0
        self.registered: Optional[Tuple[int, bytes]] = None  # Reg Write (address, data)
        self.pending_id: Optional[int] = None
        self._ram_defaults = bytes(self.table)
        # the plant's joint at the latest update: angle [rad], rate [rad/s], plant time [s]
        self.q = 0.0
        self.qd = 0.0
        self.t = 0.0
        self.turns = present_turns         # whole turns added to Present Position
        # the joint angle [rad] held since the torque went off or the Bus Watchdog tripped
        self.hold_q: Optional[float] = None
        # the profile generator's position [ticks, Goal Position's scale] and velocity [ticks/s]
        self.traj_p: Optional[float] = None
        self.traj_v = 0.0
        now = time.monotonic() if power_up is None else power_up
        self.tick_mode = tick
        self.tick_offset_ms = tick_offset_ms
        # the wall (or, --tick plant, plant) time from which Realtime Tick counts up from the
        # offset
        self.tick_zero_wall = now
        self.tick_zero_plant = 0.0
        self.last_instruction = now        # wall time of the latest instruction packet
        self.watchdog_tripped_at: Optional[Dict] = None
        self.torque_off_at: Optional[Dict] = None
        self.offline_until = 0.0           # wall time until which a brown-out keeps it silent
        self.reboots = 0

    # raw access
    def _put(self, address: int, size: int, value: int) -> None:
        self.table[address:address + size] = dxl.le(value, size)

    def get(self, address: int, size: int, signed: bool = False) -> int:
        return dxl.from_le(self.table[address:address + size], signed)

    @property
    def id(self) -> int:
        return self.table[ID]

    @property
    def torque(self) -> bool:
        return self.table[TORQUE_ENABLE] == 1

    @property
    def status_return_level(self) -> int:
        return self.table[STATUS_RETURN_LEVEL]

    @property
    def return_delay_us(self) -> int:
        return 2 * self.table[RETURN_DELAY_TIME]

    @property
    def hardware_error(self) -> int:
        return self.table[HARDWARE_ERROR_STATUS]

    @property
    def goal_ticks(self) -> int:
        return self.get(GOAL_POSITION, 4, True)

    @property
    def present_ticks(self) -> int:
        return self.get(PRESENT_POSITION, 4, True)

    @property
    def firmware(self) -> int:
        return self.table[FIRMWARE_VERSION]

    @property
    def watchdog_tripped(self) -> bool:
        return self.table[BUS_WATCHDOG] == WATCHDOG_TRIPPED

    def online(self, now: float) -> bool:
        """False while a brown-out (the `reboot` fault) keeps the servo silent."""
        return now >= self.offline_until

    def error_byte(self, error: int = 0) -> int:
        return error | (dxl.ALERT if self.hardware_error else 0)

    def _offset_ticks(self) -> int:
        """Homing Offset plus the turns: Present Position minus the one-turn joint ticks."""
        return self.get(HOMING_OFFSET, 4, True) + self.turns * TICKS_PER_TURN

    # what the plant gets
    def driving(self) -> bool:
        """Whether the Goal Position drives the joint: torque on, a position mode, a goal written
        since power-up / reboot, and not held (torque off, Bus Watchdog)."""
        return (self.torque and self.goal_written and self.hold_q is None
                and self.table[OPERATING_MODE] in POSITION_MODES)

    def command(self) -> Optional[float]:
        """The joint command in rad: the held angle after a torque-off or a Bus Watchdog trip,
        the profile's position (the goal without a profile) while driving, or None to keep the
        last one (never driven, not a position mode, or Goal Position never written)."""
        if self.hold_q is not None:
            return self.hold_q
        if not self.driving():
            return None
        p = self.traj_p if self.traj_p is not None else self.goal_ticks
        return self.mapping.to_rad(p - self._offset_ticks())

    def profiled(self) -> bool:
        """Whether a velocity-based profile shapes the goal (Profile Velocity set, Drive Mode
        bit 2 clear)."""
        return (self.get(PROFILE_VELOCITY, 4) != 0
                and not self.table[DRIVE_MODE] & DRIVE_MODE_TIME_BASED)

    def advance(self, dt: float) -> None:
        """Steps the profile generator by dt [s] (one plant step) toward the Goal Position."""
        if not self.driving():
            self.traj_p, self.traj_v = None, 0.0
            return
        goal = float(self.goal_ticks)
        if not self.profiled():
            self.traj_p, self.traj_v = goal, 0.0
            return
        if self.traj_p is None:  # from the present position and velocity
            self.traj_p = float(self.present_ticks)
            self.traj_v = self.mapping.direction * self.qd * TICKS_PER_TURN / (2 * math.pi)
        vmax = self.get(PROFILE_VELOCITY, 4) * PROFILE_VELOCITY_TICKS_PER_S
        a = self.get(PROFILE_ACCELERATION, 4)
        amax = a * PROFILE_ACCELERATION_TICKS_PER_S2 if a else math.inf
        self.traj_p, self.traj_v = profile_step(self.traj_p, self.traj_v, goal, vmax, amax, dt)

    def update(self, q: float, qd: float, t: float, tau: Optional[float] = None) -> None:
        """Present values from the plant's joint angle [rad], rate [rad/s] and, if the plant
        has it, joint torque [N m] at plant time t [s]. Without a torque, or with the torque
        off, Present Current is 0."""
        self.q, self.qd, self.t = q, qd, t
        ticks = self.mapping.to_ticks(q) + self._offset_ticks()
        vel = self.mapping.velocity_raw(qd)
        self._put(PRESENT_POSITION, 4, ticks)
        self._put(PRESENT_VELOCITY, 4, vel)
        current = 0
        if tau is not None and self.torque and math.isfinite(tau):
            limit = self.get(CURRENT_LIMIT, 2)
            current = max(-limit, min(limit, self.mapping.current_raw(tau, self.torque_constant)))
        self._put(PRESENT_CURRENT, 2, current)
        if self.traj_p is not None:
            self._put(POSITION_TRAJECTORY, 4, int(round(self.traj_p)))
            self._put(VELOCITY_TRAJECTORY, 4,
                      int(round(self.traj_v / PROFILE_VELOCITY_TICKS_PER_S)))
        else:
            self._put(POSITION_TRAJECTORY, 4, self.goal_ticks)
            self._put(VELOCITY_TRAJECTORY, 4, 0)
        moving = abs(vel) > self.get(MOVING_THRESHOLD, 4)
        self.table[MOVING] = 1 if moving else 0

    def power_up_goal(self) -> None:
        """Goal Position starts at the present position (nothing moves at torque on)."""
        self._put(GOAL_POSITION, 4, self.present_ticks)

    # Realtime Tick
    def tick_at(self, now: float) -> int:
        """Realtime Tick at wall time `now` (or, with --tick plant, at the current plant time)."""
        if self.tick_mode == TICK_PLANT:
            ms = int(round((self.t - self.tick_zero_plant) * 1000))
        else:
            ms = max(int((now - self.tick_zero_wall) * 1000), 0)
        return (ms + self.tick_offset_ms) % TICK_MODULO

    def sample_tick(self, now: float) -> None:
        """Latches Realtime Tick (120) for the instruction arriving at `now`."""
        self._put(REALTIME_TICK, 2, self.tick_at(now))

    # Bus Watchdog
    def feed_watchdog(self, now: float) -> None:
        """An instruction packet arrived at `now`."""
        self.last_instruction = now

    def watchdog_deadline(self) -> Optional[float]:
        """The wall time at which the Bus Watchdog trips if no instruction packet comes, or None
        while it is not watching (disarmed or tripped, torque off, firmware before v38)."""
        units = self.table[BUS_WATCHDOG]
        if not (1 <= units <= 127 and self.torque and self.firmware >= WATCHDOG_FIRMWARE):
            return None
        return self.last_instruction + units * WATCHDOG_UNIT_S

    def check_watchdog(self, now: float) -> bool:
        """Trips the Bus Watchdog if its deadline has passed at `now`; returns whether it did."""
        deadline = self.watchdog_deadline()
        if deadline is None or now < deadline:
            return False
        self.table[BUS_WATCHDOG] = WATCHDOG_TRIPPED
        self.hold_q = self.q
        self.traj_p, self.traj_v = None, 0.0
        self.watchdog_tripped_at = stamp(now, self.t, last_instruction=self.last_instruction,
                                         deadline=deadline, q=self.q)
        return True

    # torque transitions
    def _torque_went_off(self, cause: str) -> None:
        self.hold_q = self.q
        self.traj_p, self.traj_v = None, 0.0
        self.torque_off_at = stamp(time.monotonic(), self.t, cause=cause, q=self.q)

    def _torque_went_on(self) -> None:
        if not self.watchdog_tripped:
            self.hold_q = None
            self.traj_p, self.traj_v = None, 0.0
        if self.table[OPERATING_MODE] == POSITION_CONTROL_MODE:
            self._reset_turns()

    def _reset_turns(self) -> None:
        """Present Position back within one turn (the turns dropped)."""
        if self.turns:
            self._put(PRESENT_POSITION, 4, self.present_ticks - self.turns * TICKS_PER_TURN)
            self.turns = 0

    def _mode_changed(self) -> None:
        self._put(PROFILE_VELOCITY, 4, 0)
        self._put(PROFILE_ACCELERATION, 4, 0)
        self._put(GOAL_PWM, 2, self.get(PWM_LIMIT, 2))
        self._put(GOAL_CURRENT, 2, self.get(CURRENT_LIMIT, 2))
        if self.table[OPERATING_MODE] == POSITION_CONTROL_MODE:
            self._reset_turns()

    def lose_torque(self) -> None:
        """Torque Enable drops to 0 without a hardware error (the `torque_loss` fault)."""
        if self.torque:
            self.table[TORQUE_ENABLE] = 0
            self._torque_went_off("torque_loss")

    # hardware errors
    def raise_hw_error(self, bits: int) -> None:
        self.hw_error_latched |= bits
        self.table[HARDWARE_ERROR_STATUS] = self.hw_error_latched
        if bits & self.table[SHUTDOWN] and self.torque:
            self.table[TORQUE_ENABLE] = 0
            self._torque_went_off("hw_error")

    def clear_hw_error(self) -> None:
        self.hw_error_latched = 0
        self.table[HARDWARE_ERROR_STATUS] = 0

    def reboot(self, now: Optional[float] = None, cause: str = "reboot") -> None:
        """RAM back to its power-up values (torque off, Bus Watchdog 0, errors cleared, Indirect
        Addresses at their defaults), EEPROM kept; Realtime Tick restarts from 0, Present
        Position within one turn."""
        now = time.monotonic() if now is None else now
        was_on = self.torque
        present = bytes(self.table[124:148])
        self.table[64:TABLE_SIZE] = self._ram_defaults[64:TABLE_SIZE]
        self.table[124:148] = present
        self.hw_error_latched = 0
        self.goal_written = False
        self.registered = None
        if was_on:
            self._torque_went_off(cause)
        self._reset_turns()
        self.tick_zero_wall = now
        self.tick_zero_plant = self.t
        self.tick_offset_ms = 0
        self.last_instruction = now
        self.reboots += 1
        self.power_up_goal()

    def brown_out(self, now: float, down_s: float) -> None:
        """A supply dip: a reboot, then silence for down_s seconds."""
        self.reboot(now, "brown_out")
        self.offline_until = now + down_s
        self.tick_zero_wall = now + down_s  # its clock starts when it is up again

    # Read / Write as the instructions do them
    def read(self, address: int, length: int) -> Tuple[int, bytes]:
        """(error number, data): Access Error (no data) past the end of the table."""
        if length < 0 or address + length > TABLE_SIZE:
            return dxl.ERR_ACCESS, b""
        out = bytearray(self.table[address:address + length])
        for i in range(length):
            a = address + i
            real = self._indirect(a)
            if real is not None:
                out[i] = self.table[real] if real < TABLE_SIZE else 0
        return 0, bytes(out)

    def _indirect(self, address: int) -> Optional[int]:
        if INDIRECT_DATA_1 <= address < INDIRECT_DATA_1 + 28:
            return self.get(INDIRECT_ADDRESS_1 + 2 * (address - INDIRECT_DATA_1), 2)
        if INDIRECT_DATA_29 <= address < INDIRECT_DATA_29 + 28:
            return self.get(INDIRECT_ADDRESS_29 + 2 * (address - INDIRECT_DATA_29), 2)
        return None

    def check_write(self, address: int, data: bytes) -> int:
        """The error number a Write of `data` at `address` gets (0: it may go ahead)."""
        n = len(data)
        if n == 0 or address + n > TABLE_SIZE:
            return dxl.ERR_ACCESS
        # resolve indirect data to its target for the checks
        targets = []
        for i in range(n):
            a = address + i
            real = self._indirect(a)
            targets.append((a if real is None else real, data[i]))
        for a, _ in targets:
            it = ITEM_AT.get(a)
            if it is None:
                continue
            if it.access == "R":
                return dxl.ERR_ACCESS
            if it.area == EEPROM and self.torque:
                return dxl.ERR_ACCESS
        # whole items only (direct writes; indirect ones are byte-wise by design)
        for a in (address, address + n - 1):
            if self._indirect(a) is not None:
                continue
            it = ITEM_AT.get(a)
            if it is not None and not (address <= it.address and it.address + it.size <= address + n):
                return dxl.ERR_DATA_LENGTH
        # a tripped Bus Watchdog makes the Goal Values read-only: Data Range Error
        if self.watchdog_tripped and any(a in WATCHDOG_LOCKED for a, _ in targets):
            return dxl.ERR_DATA_RANGE
        # ranges and limits of the items fully inside the write
        view = bytearray(self.table)
        for a, b in targets:
            if a < TABLE_SIZE:
                view[a] = b
        for it in {ITEM_AT[a] for a, _ in targets if a in ITEM_AT}:
            v = dxl.from_le(view[it.address:it.address + it.size], it.signed)
            if it.address in _RANGES:
                lo, hi = _RANGES[it.address]
                if not lo <= v <= hi:
                    return dxl.ERR_DATA_RANGE
            if it.address == BUS_WATCHDOG and self.watchdog_tripped and v != 0:
                return dxl.ERR_DATA_RANGE  # only 0 clears a Bus Watchdog Error
            if it.address == OPERATING_MODE and v not in OPERATING_MODES:
                return dxl.ERR_DATA_RANGE
            if it.address == TORQUE_ENABLE and v == 1 and self.hw_error_latched:
                return dxl.ERR_RESULT_FAIL
            if it.address == GOAL_POSITION and view[OPERATING_MODE] == 3:
                lo = dxl.from_le(view[MIN_POSITION_LIMIT:MIN_POSITION_LIMIT + 4], True)
                hi = dxl.from_le(view[MAX_POSITION_LIMIT:MAX_POSITION_LIMIT + 4], True)
                if not lo <= v <= hi:
                    return dxl.ERR_DATA_LIMIT
        return 0

    def write(self, address: int, data: bytes) -> int:
        """Writes if `check_write` allows it; returns the error number."""
        err = self.check_write(address, data)
        if err:
            return err
        old_id = self.id
        old_torque = self.torque
        old_mode = self.table[OPERATING_MODE]
        goal = False
        for i, b in enumerate(data):
            a = address + i
            real = self._indirect(a)
            a = a if real is None else real
            if a >= TABLE_SIZE:
                continue
            it = ITEM_AT.get(a)
            if it is not None and it.access == "R":
                continue
            self.table[a] = b
            if it is not None and it.address == GOAL_POSITION:
                goal = True
        if self.table[OPERATING_MODE] != old_mode:
            self._mode_changed()
        if self.torque and not old_torque:
            self._torque_went_on()
        elif old_torque and not self.torque:
            self._torque_went_off("write")
        if goal:
            self.goal_written = True
            if self.hold_q is not None and self.torque:  # a new goal ends the hold
                self.hold_q = None
                self.traj_p, self.traj_v = None, 0.0
        if self.id != old_id:  # answer this packet with the old ID, then take the new one
            self.pending_id = self.id
            self.table[ID] = old_id
        return 0

    def apply_pending_id(self) -> None:
        if self.pending_id is not None:
            self.table[ID] = self.pending_id
            self.pending_id = None

    def summary(self, now: Optional[float] = None) -> Dict:
        now = time.monotonic() if now is None else now
        cmd = self.command()
        return {
            "id": self.id, "joint": self.joint + 1, "torque": int(self.torque),
            "model_number": self.get(MODEL_NUMBER, 2),
            "firmware_version": self.firmware,
            "operating_mode": self.table[OPERATING_MODE],
            "drive_mode": self.table[DRIVE_MODE],
            "goal_position": self.goal_ticks, "goal_written": self.goal_written,
            "present_position": self.present_ticks,
            "present_turns": self.turns,
            "present_velocity": self.get(PRESENT_VELOCITY, 4, True),
            "present_current": self.get(PRESENT_CURRENT, 2, True),
            "joint_angle": self.q, "joint_velocity": self.qd,
            "command": cmd, "holding": self.hold_q is not None,
            "profile_velocity": self.get(PROFILE_VELOCITY, 4),
            "profile_acceleration": self.get(PROFILE_ACCELERATION, 4),
            "position_trajectory": self.get(POSITION_TRAJECTORY, 4, True),
            "velocity_trajectory": self.get(VELOCITY_TRAJECTORY, 4, True),
            "bus_watchdog": self.get(BUS_WATCHDOG, 1, True),
            "watchdog_tripped_at": self.watchdog_tripped_at,
            "torque_off_at": self.torque_off_at,
            "realtime_tick": self.tick_at(now),
            "hardware_error_status": self.hardware_error,
            "return_delay_time": self.table[RETURN_DELAY_TIME],
            "status_return_level": self.status_return_level,
            "online": self.online(now),
            "offline_until": self.offline_until if not self.online(now) else None,
            "reboots": self.reboots,
            "zero_ticks": self.mapping.zero, "direction": self.mapping.direction,
        }
