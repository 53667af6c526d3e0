"""Fault injection switches.

A switch is written `NAME[=VALUE]`, VALUE being a first (positional) value and then
`key=value` options, comma separated: `drop=2,every=3,after=1.5`. Every switch takes
`after=T`: it acts only from plant time T [s] on (default 0: at once). Setting a switch
that is already on replaces it (its counters restart).

  drop=ID|all[,every=N]       drop the status packets of servo ID (or of every servo):
                              every one, or every N-th (the N-th, 2N-th, ... counted from
                              when the switch acts). In a Fast Sync Read reply the combined
                              packet stops where the dropped servo's block would be.
  corrupt_crc=ID|all[,every=N]  the same selection, but the packet is sent with its CRC
                              inverted (the low byte XOR 0xFF); in a Fast Sync Read reply
                              that servo's block CRC (the packet CRC for the last block).
  delay=US[,id=ID]            every status packet (of servo ID only, with id=) goes out US
                              microseconds later than it would (on top of Return Delay Time),
                              each counted from its own request; replies keep their order.
  imu_stop[=T]                the IMU stops sending MTData2 (it still answers messages);
                              imu_stop=T is imu_stop,after=T.
  hw_error=ID[,bits=B]        servo ID raises Hardware Error Status bits B (default 0x20,
                              overload): the alert bit 0x80 is set in the error byte of its
                              every status packet, and Torque Enable is cleared if Shutdown
                              (63) has one of the bits (default 0x34 has overload). A Reboot
                              instruction to that servo (or its reboot fault) clears the error
                              and turns the switch off; turning it off by hand clears the error
                              too.
  latency_timer[=V][,port=servo|imu|both]
                              the fake sysfs latency_timer of the port reads V (default 16)
                              instead of 1 (needs --sysfs-root).
  reboot=ID[,down_ms=MS]      once: servo ID browns out: its RAM area returns to its initial
                              values (torque off, Bus Watchdog 0, Goal Position = present,
                              Indirect Addresses reset, hardware error cleared), it is silent
                              for MS wall-clock milliseconds (default 50), then answers again
                              with the alert bit clear and Realtime Tick from 0.
  torque_loss=ID              once: servo ID's Torque Enable drops to 0, with no hardware error
                              and no alert bit; the joint is held where it is then.
  imu_gap=N                   the next N samples are not sent; their PacketCounter values are
                              used up (the counter jumps by N + 1).
  imu_repeat[=N]              the next N packets (default 1) are each sent twice, the same bytes
                              (same PacketCounter and SampleTimeFine).
  imu_stall=MS                once: from the next sample on the stream is held for MS
                              wall-clock milliseconds, then the held packets are sent in one
                              burst, each with its own PacketCounter and SampleTimeFine.
  imu_filter_invalid[=T]      the filter-valid bit (1) of StatusWord (0xE020) is clear
                              (=T: from plant time T).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, Optional, Tuple

NAMES = ("drop", "corrupt_crc", "delay", "imu_stop", "hw_error", "latency_timer", "reboot",
         "torque_loss", "imu_gap", "imu_repeat", "imu_stall", "imu_filter_invalid")
REBOOT_DOWN_MS = 50


class FaultError(ValueError):
    pass


def _int(text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise FaultError(f"'{text}' is not an integer") from None


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise FaultError(f"'{text}' is not a number") from None


def _ids(text: str) -> Optional[int]:
    if text in ("all", "*"):
        return None
    return _int(text)


@dataclass
class Fault:
    name: str
    spec: str
    after: float = 0.0
    id: Optional[int] = None        # None: every servo
    every: int = 1
    # delay [us], hw_error bits, latency_timer value, reboot down time [ms], imu_gap and
    # imu_repeat packets, imu_stall [ms]
    value: int = 0
    port: str = "servo"
    count: int = 0                  # replies that matched since the switch acts
    hits: int = 0                   # replies (packets, servos) the fault acted on
    consumed: bool = False          # hw_error: cleared by Reboot; imu_stall: over
    until: Optional[float] = None   # imu_stall: the wall time its held packets leave

    def active(self, t: float) -> bool:
        return not self.consumed and t >= self.after

    def matches(self, dxl_id: int) -> bool:
        return self.id is None or self.id == dxl_id

    def describe(self) -> Dict:
        d = {"spec": self.spec, "after": self.after, "hits": self.hits}
        if self.name in ("drop", "corrupt_crc"):
            d.update(id=self.id if self.id is not None else "all", every=self.every,
                     count=self.count)
        elif self.name == "delay":
            d.update(us=self.value, id=self.id if self.id is not None else "all")
        elif self.name == "hw_error":
            d.update(id=self.id, bits=self.value, consumed=self.consumed)
        elif self.name == "latency_timer":
            d.update(value=self.value, port=self.port)
        elif self.name == "reboot":
            d.update(id=self.id, down_ms=self.value)
        elif self.name == "torque_loss":
            d.update(id=self.id)
        elif self.name in ("imu_gap", "imu_repeat"):
            d.update(packets=self.value)
        elif self.name == "imu_stall":
            d.update(ms=self.value, consumed=self.consumed, until=self.until)
        return d


def parse(spec: str) -> Fault:
    spec = spec.strip()
    name, _, value = spec.partition("=")
    name = name.strip().replace("-", "_")
    if name not in NAMES:
        raise FaultError(f"unknown fault '{name}' (known: {', '.join(NAMES)})")
    parts = [p.strip() for p in value.split(",")] if value else []
    positional = None
    opts: Dict[str, str] = {}
    for i, p in enumerate(parts):
        if "=" in p:
            k, _, v = p.partition("=")
            opts[k.strip()] = v.strip()
        elif i == 0:
            positional = p
        else:
            raise FaultError(f"{name}: '{p}' must be key=value")
    f = Fault(name=name, spec=spec)
    allowed = {"after"}
    if "after" in opts:
        f.after = _float(opts["after"])
    if name in ("drop", "corrupt_crc"):
        allowed |= {"every", "id"}
        sel = positional if positional is not None else opts.get("id")
        if sel is None:
            raise FaultError(f"{name} needs a servo id or 'all', e.g. {name}=2")
        f.id = _ids(sel)
        f.every = _int(opts.get("every", "1"))
        if f.every < 1:
            raise FaultError(f"{name}: every must be >= 1")
    elif name == "delay":
        allowed |= {"id", "us"}
        us = positional if positional is not None else opts.get("us")
        if us is None:
            raise FaultError("delay needs microseconds, e.g. delay=2000")
        f.value = _int(us)
        if f.value < 0:
            raise FaultError("delay must be >= 0 us")
        f.id = _ids(opts["id"]) if "id" in opts else None
    elif name in ("imu_stop", "imu_filter_invalid"):
        if positional is not None:  # imu_stop=T is imu_stop,after=T
            f.after = _float(positional)
    elif name in ("reboot", "torque_loss"):
        allowed |= {"id"} | ({"down_ms"} if name == "reboot" else set())
        sel = positional if positional is not None else opts.get("id")
        if sel is None or sel in ("all", "*"):
            raise FaultError(f"{name} needs one servo id, e.g. {name}=2")
        f.id = _int(sel)
        if name == "reboot":
            f.value = _int(opts.get("down_ms", str(REBOOT_DOWN_MS)))
            if f.value < 0:
                raise FaultError("reboot down_ms must be >= 0")
    elif name in ("imu_gap", "imu_repeat"):
        v = positional if positional is not None else ("1" if name == "imu_repeat" else None)
        if v is None:
            raise FaultError("imu_gap needs the number of samples to skip, e.g. imu_gap=3")
        f.value = _int(v)
        if f.value < 1:
            raise FaultError(f"{name} must be >= 1 packet")
    elif name == "imu_stall":
        if positional is None:
            raise FaultError("imu_stall needs milliseconds, e.g. imu_stall=50")
        f.value = _int(positional)
        if f.value < 1:
            raise FaultError("imu_stall must be >= 1 ms")
    elif name == "hw_error":
        allowed |= {"bits", "id"}
        sel = positional if positional is not None else opts.get("id")
        if sel is None or sel in ("all", "*"):
            raise FaultError("hw_error needs one servo id, e.g. hw_error=2")
        f.id = _int(sel)
        f.value = _int(opts.get("bits", "0x20"))
        if not 0 < f.value <= 0xFF:
            raise FaultError("hw_error bits must be 1..0xFF")
    elif name == "latency_timer":
        allowed |= {"port", "value"}
        v = positional if positional is not None else opts.get("value", "16")
        f.value = _int(v)
        f.port = opts.get("port", "servo")
        if f.port not in ("servo", "imu", "both"):
            raise FaultError("latency_timer port must be servo, imu or both")
    unknown = set(opts) - allowed
    if unknown:
        raise FaultError(f"{name}: unknown option(s) {', '.join(sorted(unknown))}")
    return f


@dataclass
class Faults:
    active: Dict[str, Fault] = field(default_factory=dict)

    def set(self, spec: str) -> Fault:
        return self.put(parse(spec))

    @staticmethod
    def parse(spec: str) -> Fault:
        return parse(spec)

    def put(self, f: Fault) -> Fault:
        """Switches `f` on, replacing a switch of the same name."""
        self.active[f.name] = f
        return f

    def clear(self, name: str) -> Optional[Fault]:
        name = name.replace("-", "_")
        if name not in NAMES:
            raise FaultError(f"unknown fault '{name}'")
        return self.active.pop(name, None)

    def get(self, name: str) -> Optional[Fault]:
        return self.active.get(name)

    def _select(self, name: str, dxl_id: int, t: float) -> bool:
        f = self.active.get(name)
        if f is None or not f.active(t) or not f.matches(dxl_id):
            return False
        f.count += 1
        if f.count % f.every == 0:
            f.hits += 1
            return True
        return False

    def reply_fate(self, dxl_id: int, t: float) -> Tuple[bool, bool, int]:
        """For one status packet (or Fast Sync Read block) of servo `dxl_id` at plant time t:
        (drop, corrupt the CRC, extra delay in us). Counts it for every=N."""
        drop = self._select("drop", dxl_id, t)
        corrupt = False if drop else self._select("corrupt_crc", dxl_id, t)
        delay = 0
        f = self.active.get("delay")
        if f is not None and f.active(t) and f.matches(dxl_id):
            delay = f.value
            f.hits += 1
        return drop, corrupt, delay

    def imu_stopped(self, t: float) -> bool:
        f = self.active.get("imu_stop")
        return f is not None and f.active(t)

    def latency_timer(self, port: str, t: float) -> int:
        f = self.active.get("latency_timer")
        if f is not None and f.active(t) and f.port in (port, "both"):
            return f.value
        return 1

    def describe(self) -> Dict:
        return {name: f.describe() for name, f in self.active.items()}
