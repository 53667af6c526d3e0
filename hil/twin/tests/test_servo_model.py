"""The servo model's safety-relevant items on a Servo object, without the plant: Bus Watchdog
(98), Realtime Tick (120), the trapezoidal profile (108, 112), the multi-turn Present Position
(132) and its reset, a reboot's RAM reset, the hold at torque off."""
from __future__ import annotations

import math

import pytest

from uvms_twin import dxl
from uvms_twin.servo import (PROFILE_ACCELERATION_TICKS_PER_S2, PROFILE_VELOCITY_TICKS_PER_S,
                             JointMap, Servo, profile_step)

T0 = 1000.0  # the servo's power-up on the wall clock [s]


def servo(**kw):
    s = Servo(1, 0, JointMap(2048, 1), power_up=T0, **kw)
    s.update(0.25, 0.0, 0.0)
    s.power_up_goal()
    return s


def test_bus_watchdog_trips_freezes_and_clears():
    s = servo()
    assert s.write(98, b"\x80") == dxl.ERR_DATA_RANGE     # 1..127 arm it, 0 disarms
    assert s.write(98, b"\x05") == 0                      # 5 x 20 ms = 100 ms
    s.feed_watchdog(T0 + 1.0)
    assert s.watchdog_deadline() is None                  # not watched with the torque off
    assert not s.check_watchdog(T0 + 5.0)
    assert s.write(64, b"\x01") == 0
    assert s.write(116, dxl.le(s.present_ticks + 300, 4)) == 0
    s.feed_watchdog(T0 + 1.0)
    assert s.watchdog_deadline() == pytest.approx(T0 + 1.1)
    assert not s.check_watchdog(T0 + 1.099)
    s.update(0.3, 0.5, 0.02)                              # the joint on its way
    assert s.check_watchdog(T0 + 1.1005)
    assert s.read(98, 1) == (0, b"\xff")                  # -1: Bus Watchdog Error
    assert s.summary(T0 + 1.2)["bus_watchdog"] == -1
    trip = s.summary()["watchdog_tripped_at"]
    assert trip["monotonic"] == T0 + 1.1005 and trip["t"] == 0.02
    assert trip["last_instruction"] == T0 + 1.0
    assert s.command() == 0.3 and s.torque               # stopped where it was, torque on
    # the Goal Values are read-only: Data Range Error
    for addr, size in ((100, 2), (102, 2), (104, 4), (116, 4)):
        assert s.write(addr, dxl.le(0, size)) == dxl.ERR_DATA_RANGE
    assert s.write(84, dxl.le(500, 2)) == 0               # other items are not
    assert s.write(98, b"\x05") == dxl.ERR_DATA_RANGE     # only 0 clears the error
    assert s.write(98, b"\x00") == 0
    assert s.read(98, 1) == (0, b"\x00") and s.command() == 0.3  # still held ...
    assert s.write(116, dxl.le(2100, 4)) == 0             # ... until a new goal
    assert s.command() == pytest.approx(JointMap().to_rad(2100))
    # the trip of an earlier session stays in the summary
    assert s.summary()["watchdog_tripped_at"] == trip


def test_bus_watchdog_needs_firmware_38():
    s = servo(firmware=37)
    assert s.write(98, b"\x01") == 0 and s.write(64, b"\x01") == 0
    assert s.watchdog_deadline() is None and not s.check_watchdog(T0 + 100)


def test_torque_off_holds_the_joint_where_it_is():
    s = servo()
    assert s.command() is None                            # never driven: the plant's own hold
    assert s.write(64, b"\x01") == 0 and s.write(116, dxl.le(3000, 4)) == 0
    assert s.command() == pytest.approx(JointMap().to_rad(3000))
    s.update(0.4, 1.0, 0.1)
    assert s.write(64, b"\x00") == 0
    assert s.command() == 0.4
    off = s.summary()["torque_off_at"]
    assert off["t"] == 0.1 and off["cause"] == "write"
    s.update(0.45, 0.2, 0.2)
    s.lose_torque()                                       # already off: nothing new
    assert s.summary()["torque_off_at"] == off
    assert s.write(64, b"\x01") == 0                      # on again: the goal drives
    assert s.command() == pytest.approx(JointMap().to_rad(3000))
    s.lose_torque()
    assert not s.torque and s.hardware_error == 0 and s.error_byte() == 0
    assert s.command() == 0.45 and s.summary()["torque_off_at"]["cause"] == "torque_loss"


def test_realtime_tick_is_the_servos_own_clock():
    s = servo()
    assert s.tick_at(T0 + 0.5) == 500
    assert s.tick_at(T0 + 40.0) == 40000 % 32768          # wraps after 32767
    s.sample_tick(T0 + 1.2345)
    assert s.read(120, 2) == (0, dxl.le(1234, 2))
    late = servo(tick_offset_ms=30000)
    assert late.tick_at(T0 + 3.0) == 33000 % 32768
    late.reboot(T0 + 10.0)                                # restarts from 0
    assert late.tick_at(T0 + 10.25) == 250
    p = servo(tick="plant")
    p.update(0.25, 0.0, 1.5)
    assert p.tick_at(T0 + 99.0) == 1500                   # --tick plant: the plant time
    p.reboot(T0)
    p.update(0.25, 0.0, 1.75)
    assert p.tick_at(T0) == 250


def run_profile(s, dt, n):
    """n profile steps of dt; the servo's present values follow the profile."""
    out = []
    for _ in range(n):
        s.advance(dt)
        q = s.command()
        out.append((q, s.traj_v))
        s.update(q, 0.0, 0.0)
    return out


def test_trapezoidal_profile_limits_velocity_and_acceleration():
    s = servo()
    assert s.write(64, b"\x01") == 0
    assert s.write(112, dxl.le(40, 4)) == 0               # 40 x 0.229 rev/min
    assert s.write(108, dxl.le(30, 4)) == 0               # 30 x 214.577 rev/min^2
    start = s.present_ticks
    goal = start + 800
    assert s.write(116, dxl.le(goal, 4)) == 0
    dt = 0.001
    vmax = 40 * 0.229 / 60 * 2 * math.pi                  # rad/s
    amax = 30 * 214.577 / 3600 * 2 * math.pi              # rad/s^2
    assert vmax == pytest.approx(40 * PROFILE_VELOCITY_TICKS_PER_S * 2 * math.pi / 4096)
    assert amax == pytest.approx(30 * PROFILE_ACCELERATION_TICKS_PER_S2 * 2 * math.pi / 4096)
    qs = [q for q, _ in run_profile(s, dt, 2500)]
    v = [(b - a) / dt for a, b in zip(qs, qs[1:])]
    acc = [(b - a) / dt for a, b in zip(v, v[1:])]
    assert max(abs(x) for x in v) <= vmax * (1 + 1e-9)
    assert max(v) == pytest.approx(vmax, rel=1e-6)        # it cruises at Profile Velocity
    assert max(abs(x) for x in acc) <= amax * 1.001
    # accelerating for vmax / amax, cruising, braking: the trapezoid's duration
    d = JointMap().to_rad(goal) - JointMap().to_rad(start)
    t_total = d / vmax + vmax / amax
    k_end = next(k for k, q in enumerate(qs) if q == pytest.approx(JointMap().to_rad(goal)))
    assert (k_end + 1) * dt == pytest.approx(t_total, abs=2 * dt)
    assert s.read(140, 4) == (0, dxl.le(goal, 4)) and s.traj_v == 0.0
    # the e-Manual's t1 = 64 * Profile Velocity / Profile Acceleration [ms]
    assert vmax / amax == pytest.approx(64 * 40 / 30 * 1e-3, rel=1e-3)


def test_profile_velocity_override_and_no_profile():
    s = servo()
    assert s.write(64, b"\x01") == 0
    assert s.write(112, dxl.le(40, 4)) == 0 and s.write(108, dxl.le(30, 4)) == 0
    assert s.write(116, dxl.le(s.present_ticks + 1500, 4)) == 0
    run_profile(s, 0.001, 300)
    v_before = s.traj_v
    assert v_before > 0
    assert s.write(116, dxl.le(s.present_ticks - 500, 4)) == 0  # a new goal behind it
    (_, v_after), = run_profile(s, 0.001, 1)
    assert v_after == pytest.approx(v_before - 0.001 * 30 * PROFILE_ACCELERATION_TICKS_PER_S2)
    # Profile Acceleration 0: a rectangular profile at Profile Velocity
    assert s.write(108, dxl.le(0, 4)) == 0
    _, (_, v) = run_profile(s, 0.001, 2)
    assert abs(v) == pytest.approx(40 * PROFILE_VELOCITY_TICKS_PER_S)
    # Profile Velocity 0: no profile, the goal itself (the twin's behaviour before profiles)
    assert s.write(112, dxl.le(0, 4)) == 0
    goal = s.present_ticks + 1000
    assert s.write(116, dxl.le(goal, 4)) == 0
    s.advance(0.001)
    assert s.command() == pytest.approx(JointMap().to_rad(goal))
    # the time-based profile (Drive Mode bit 2) is not modelled: the goal itself
    assert s.write(64, b"\x00") == 0 and s.write(10, b"\x04") == 0
    assert s.write(64, b"\x01") == 0 and s.write(112, dxl.le(40, 4)) == 0
    assert s.write(116, dxl.le(goal - 700, 4)) == 0
    s.advance(0.001)
    assert s.command() == pytest.approx(JointMap().to_rad(goal - 700))
    # switching the Operating Mode resets the profile (and Goal PWM / Current to the limits)
    assert s.write(64, b"\x00") == 0 and s.write(11, b"\x04") == 0
    assert s.read(112, 4) == (0, dxl.le(0, 4)) and s.read(100, 4) == (0, dxl.le(885, 2) +
                                                                         dxl.le(1193, 2))


def test_profile_step_lands_on_the_goal():
    p, v = 0.0, 0.0
    for _ in range(1000):
        p, v = profile_step(p, v, 100.0, 500.0, 2000.0, 0.001)
    assert (p, v) == (100.0, 0.0)
    # triangular: never reaches vmax; 2 sqrt(d / a)
    p, v, k = 0.0, 0.0, 0
    while (p, v) != (100.0, 0.0):
        p, v = profile_step(p, v, 100.0, 5000.0, 2000.0, 0.001)
        k += 1
    assert k * 0.001 == pytest.approx(2 * math.sqrt(100 / 2000), abs=0.0015)


def test_multi_turn_present_position_and_its_reset():
    s = servo(present_turns=2)
    one = JointMap().to_ticks(0.25)
    assert s.present_ticks == one + 2 * 4096              # torque off: multi-turn
    assert s.read(116, 4) == (0, dxl.le(one + 2 * 4096, 4))  # the power-up goal = present
    assert s.write(64, b"\x01") == 0                      # torque on in Position Control Mode
    assert s.present_ticks == one and s.turns == 0
    s.update(0.25, 0.0, 0.0)
    assert s.present_ticks == one
    # Extended Position Control Mode keeps the turns at torque on
    x = servo(present_turns=-3)
    assert x.write(11, b"\x04") == 0 and x.write(64, b"\x01") == 0
    assert x.present_ticks == one - 3 * 4096
    assert x.write(116, dxl.le(one - 3 * 4096 + 100, 4)) == 0
    x.advance(0.001)
    assert x.command() == pytest.approx(JointMap().to_rad(one + 100))  # goal in the same turns
    # a switch to Position Control Mode resets them
    assert x.write(64, b"\x00") == 0 and x.write(11, b"\x03") == 0
    assert x.present_ticks == one
    # and so does a reboot (as a power-up)
    r = servo(present_turns=5)
    r.reboot(T0)
    assert r.present_ticks == one and r.goal_ticks == one


def test_reboot_returns_the_ram_area():
    s = servo()
    assert s.write(168, dxl.le(132, 2)) == 0              # Indirect Address 1 -> 132
    assert s.write(578, dxl.le(65, 2)) == 0               # Indirect Address 29 -> LED
    assert s.write(98, b"\x0a") == 0 and s.write(64, b"\x01") == 0
    assert s.write(116, dxl.le(2500, 4)) == 0
    s.raise_hw_error(0x04)
    s.reboot(T0 + 5)
    assert s.read(168, 2) == (0, dxl.le(224, 2)) and s.read(578, 2) == (0, dxl.le(634, 2))
    assert s.read(98, 1) == (0, b"\x00") and not s.torque and s.hardware_error == 0
    assert s.goal_ticks == s.present_ticks and not s.goal_written
    assert s.tick_at(T0 + 5.1) == 100
