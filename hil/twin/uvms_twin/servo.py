"""An X-series servo's control table (XM430-W350 layout, Protocol 2.0) and its behaviour, as far
as a host program sees it through Read and Write.

Addresses, sizes, access and initial values are those of the e-Manual's XM430-W350 page
(https://emanual.robotis.com/docs/en/dxl/x/xm430-w350/#control-table); the X430/X540/X330
series share them. What the twin does with each item:

- Model Number (0), Firmware Version (6): fixed, from the command line (default 1020, 46).
- ID (7): writable with torque off; the servo answers to the new ID after the reply.
- Baud Rate (8): stored (a pseudo-terminal has no line speed).
- Return Delay Time (9): honoured, 2 us per unit, before every status packet (default 250).
- Operating Mode (11): 3 (position), 4 (extended position) and 5 (current-based position)
  drive the plant from Goal Position; any other mode holds the last command.
- Homing Offset (20): Present Position = actual + offset; the goal is taken the same way.
- Min/Max Position Limit (52, 48): in mode 3 a Goal Position outside them is refused with a
  Data Limit Error and not written.
- Shutdown (63): which Hardware Error Status bits clear Torque Enable (default 0x34).
- Torque Enable (64): EEPROM items (addresses < 64) refuse writes while it is 1 (Access
  Error); it cannot be set to 1 while a hardware error is latched (Result Fail): only Reboot
  clears the error, as on the real servo.
- Status Return Level (68): 0 ping only, 1 ping and reads, 2 all (default).
- Hardware Error Status (70): the fault `hw_error` sets bits here and the alert bit (0x80)
  in every status packet's error byte.
- Realtime Tick (120): the plant time in ms, modulo 32768.
- Moving (122): 1 while |Present Velocity| exceeds Moving Threshold (24).
- Present Current (126): the joint torque over the torque constant, in 2.69 mA units
  (XM430/XM540), direction applied, within +-Current Limit (38), when the plant FMU has a joint
  torque output (`--torque-output`, default `tau_{i}` when the plant has it, as
  UvmsFloaterPlant.fmu has); 0 when it has none and while the torque is off.
  Present Velocity (128): the plant's joint rate `qd_i` in 0.229 rpm units, direction applied
  (Homing Offset does not enter). Present Position (132): the plant's joint angle in ticks.
  Current, velocity and position are contiguous (126..135): one Sync Read or Fast Sync Read of
  126, 10 bytes gets all three, as the runner's `servos.present` does.
  Present Input Voltage (144): 12.0 V; Present Temperature (146): 30 C.
- Indirect Address / Data 1-56 (168-251, 578-661): mapped as on the real servo.
Read-only items refuse writes (Access Error); a write that covers only part of a multi-byte
item gets a Data Length Error; reads past the end of the table an Access Error. Everything
else (gains, profiles, LED, watchdog, ...) is stored and read back but has no effect.
"""
from __future__ import annotations

import math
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
CURRENT_LIMIT = 38
GOAL_POSITION, REALTIME_TICK, MOVING = 116, 120, 122
PRESENT_CURRENT, PRESENT_VELOCITY, PRESENT_POSITION = 126, 128, 132
VELOCITY_TRAJECTORY, POSITION_TRAJECTORY = 136, 140
INDIRECT_DATA_1, INDIRECT_ADDRESS_1 = 224, 168
INDIRECT_DATA_29, INDIRECT_ADDRESS_29 = 634, 578

BAUD_CODES = {9600: 0, 57600: 1, 115200: 2, 1000000: 3, 2000000: 4, 3000000: 5,
              4000000: 6, 4500000: 7}
OPERATING_MODES = {0, 1, 3, 4, 5, 16}
POSITION_MODES = {3, 4, 5}

# Hardware Error Status bits
HW_INPUT_VOLTAGE, HW_OVERHEATING, HW_MOTOR_ENCODER = 0x01, 0x04, 0x08
HW_ELECTRICAL_SHOCK, HW_OVERLOAD = 0x10, 0x20

_RANGES = {  # address -> (min, max) checked on write (Data Range Error)
    ID: (0, dxl.MAX_ID), BAUD_RATE: (0, 7), RETURN_DELAY_TIME: (0, 254),
    DRIVE_MODE: (0, 13), TORQUE_ENABLE: (0, 1), STATUS_RETURN_LEVEL: (0, 2),
}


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


class Servo:
    """One servo: its control table bytes and the rules for reading and writing them."""

    def __init__(self, dxl_id: int, joint: int, mapping: JointMap, model: int = 1020,
                 firmware: int = 46, baud_code: int = 3, return_delay: int = 250,
                 torque_constant: float = TORQUE_CONSTANT_NM_PER_A):
        if not (math.isfinite(torque_constant) and torque_constant > 0):
            raise ValueError(f"torque constant {torque_constant} N m/A must be positive")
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

    def error_byte(self, error: int = 0) -> int:
        return error | (dxl.ALERT if self.hardware_error else 0)

    # what the plant gets
    def command(self) -> Optional[float]:
        """The joint command in rad, or None to hold the last one (torque off, not a position
        mode, or Goal Position never written)."""
        if not (self.torque and self.goal_written and self.table[OPERATING_MODE] in POSITION_MODES):
            return None
        return self.mapping.to_rad(self.goal_ticks - self.get(HOMING_OFFSET, 4, True))

    def update(self, q: float, qd: float, t: float, tau: Optional[float] = None) -> None:
        """Present values from the plant's joint angle [rad], rate [rad/s] and, if the plant
        has it, joint torque [N m] at plant time t [s]. Without a torque, or with the torque
        off, Present Current is 0."""
        ticks = self.mapping.to_ticks(q) + self.get(HOMING_OFFSET, 4, True)
        vel = self.mapping.velocity_raw(qd)
        self._put(PRESENT_POSITION, 4, ticks)
        self._put(PRESENT_VELOCITY, 4, vel)
        current = 0
        if tau is not None and self.torque and math.isfinite(tau):
            limit = self.get(CURRENT_LIMIT, 2)
            current = max(-limit, min(limit, self.mapping.current_raw(tau, self.torque_constant)))
        self._put(PRESENT_CURRENT, 2, current)
        self._put(POSITION_TRAJECTORY, 4, self.goal_ticks)
        self._put(REALTIME_TICK, 2, int(round(t * 1000)) % 32768)
        moving = abs(vel) > self.get(MOVING_THRESHOLD, 4)
        self.table[MOVING] = 1 if moving else 0

    def power_up_goal(self) -> None:
        """Goal Position starts at the present position (nothing moves at torque on)."""
        self._put(GOAL_POSITION, 4, self.present_ticks)

    # hardware errors
    def raise_hw_error(self, bits: int) -> None:
        self.hw_error_latched |= bits
        self.table[HARDWARE_ERROR_STATUS] = self.hw_error_latched
        if bits & self.table[SHUTDOWN]:
            self.table[TORQUE_ENABLE] = 0

    def clear_hw_error(self) -> None:
        self.hw_error_latched = 0
        self.table[HARDWARE_ERROR_STATUS] = 0

    def reboot(self) -> None:
        """RAM back to its power-up values (torque off, errors cleared), EEPROM kept."""
        present = bytes(self.table[124:148])
        self.table[64:TABLE_SIZE] = self._ram_defaults[64:TABLE_SIZE]
        self.table[124:148] = present
        self.hw_error_latched = 0
        self.goal_written = False
        self.registered = None
        self.power_up_goal()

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
                self.goal_written = True
        if self.id != old_id:  # answer this packet with the old ID, then take the new one
            self.pending_id = self.id
            self.table[ID] = old_id
        return 0

    def apply_pending_id(self) -> None:
        if self.pending_id is not None:
            self.table[ID] = self.pending_id
            self.pending_id = None

    def summary(self) -> Dict:
        return {
            "id": self.id, "joint": self.joint + 1, "torque": int(self.torque),
            "operating_mode": self.table[OPERATING_MODE],
            "goal_position": self.goal_ticks, "goal_written": self.goal_written,
            "present_position": self.present_ticks,
            "present_velocity": self.get(PRESENT_VELOCITY, 4, True),
            "present_current": self.get(PRESENT_CURRENT, 2, True),
            "hardware_error_status": self.hardware_error,
            "return_delay_time": self.table[RETURN_DELAY_TIME],
            "status_return_level": self.status_return_level,
            "zero_ticks": self.mapping.zero, "direction": self.mapping.direction,
        }
