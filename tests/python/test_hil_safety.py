"""The rig stays safe when the runner does not: `uvms-hil run` (release build) against the
digital twin, driven through every hazard of docs/hil.md's safety table.

The twin's servos model what the monitors watch (hil/twin/README.md): the Bus Watchdog on the
wall clock, Realtime Tick as each servo's own millisecond clock, reboots, torque loss, model
numbers, the multi-turn Present Position, replies delayed past a period. The controller is
either the project's FMU or a hostile one (hostile_fmu/hostile.c) that ignores its inputs,
jumps, returns NaN or fmi2Error, blocks in fmi2DoStep or crashes. Each test reads the twin's
state through its control socket, so that "the arm stopped" is what the emulated servos say,
not what the runner says.
"""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT, cargo_target_dir, hil_binary

sys.path.insert(0, str(ROOT / "cosim"))
sys.path.insert(0, str(ROOT / "hil" / "twin"))
from uvms_cosim import hil_run  # noqa: E402
from uvms_twin.control import Control  # noqa: E402

import hostile_fmu  # noqa: E402

IDS = (1, 2, 3)


@pytest.fixture(scope="module")
def hil_bin():
    return hil_binary("release")


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    return str(hostile_fmu.build(tmp_path_factory.mktemp("hostile")))


class Twin:
    """The twin with a control socket, in real time (the plant moves on the wall clock, as the
    floater does) or in lock-step; its standard error goes to a file next to its ports file."""

    def __init__(self, plant_fmu, workdir, params, realtime=True, args=()):
        workdir = Path(workdir).resolve()
        self.ports = workdir / "ports.toml"
        self.control = workdir / "control.sock"
        self.err = open(workdir / "twin.stderr", "w")
        mode = ["--realtime", "--step", "0.001", "--imu-rate", "200"] if realtime else \
            ["--lockstep", "--step", "0.005", "--command-delay", "1", "--imu-rate", "step"]
        cmd = [sys.executable, "-m", "uvms_twin", "--quiet", "--plant", str(Path(plant_fmu).resolve()),
               "--ports-file", str(self.ports), "--sysfs-root", str(workdir / "sys"),
               "--control", str(self.control), *mode, *args]
        for k, v in params.items():
            cmd += ["--plant-param", f"{k}={v}"]
        self.proc = subprocess.Popen(cmd, cwd=ROOT / "hil" / "twin", stdout=subprocess.DEVNULL,
                                     stderr=self.err)
        t0 = time.monotonic()
        while not (self.ports.is_file() and self.control.exists()):
            if self.proc.poll() is not None:
                raise RuntimeError(f"the twin exited: {(workdir / 'twin.stderr').read_text()}")
            if time.monotonic() - t0 > 30:
                self.close()
                raise RuntimeError("no ports file from the twin in 30 s")
            time.sleep(0.05)
        self.ctl = Control(str(self.control))

    def status(self):
        return self.ctl("status")

    def servos(self):
        return {s["id"]: s for s in self.status()["servos"]}

    def close(self):
        try:
            self.ctl.close()
        except Exception:
            pass
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.err.close()


def write_config(workdir, *, fmu_params=None, safety=None, servos=None, duration=30.0):
    """hil/config/twin.toml for the tests: 200 Hz, tolerant IMU age, the shipped safety
    defaults except what `safety` says, the controller's parameters `fmu_params`."""
    def edit(cfg):
        if fmu_params is not None:
            cfg["controller"]["parameters"] = dict(fmu_params)
            cfg["signals"] = {"log": []}
        cfg["safety"].update(safety or {})
        cfg["servos"].update(servos or {})

    return hil_run.twin_config(Path(workdir) / "run.toml", 200, str(cargo_target_dir()),
                               duration, edit=edit)


def start(hil_bin, cfg, twin, fmu, log, duration=None):
    cmd = [hil_bin, "run", "--config", str(cfg), "--fmu", fmu, "--ports-file", str(twin.ports),
           "--log", str(log)]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def run(hil_bin, cfg, twin, fmu, log, duration=None, timeout=60):
    p = start(hil_bin, cfg, twin, fmu, log, duration)
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def wait_until(pred, timeout=5.0, step=0.005):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        v = pred()
        if v:
            return v
        time.sleep(step)
    return pred()


def wait_for_torque(twin, on, timeout=20.0):
    return wait_until(lambda: all(bool(s["torque"]) == on for s in twin.servos().values()),
                      timeout)


@pytest.fixture
def params(controller_fmu, plant_fmu):
    return hil_run.section_iv_plant_params(controller_fmu, plant_fmu)


def hostile_params(mode, t_event=1.0, amplitude=0.1):
    return {"mode": hostile_fmu.MODES[mode], "t_event": t_event, "amplitude": amplitude}


# --- the runner dies or stops -----------------------------------------------------------------

def test_sigkill_the_guardian_switches_the_torque_off(hil_bin, hostile, plant_fmu, params,
                                                      tmp_path):
    twin = Twin(plant_fmu, tmp_path, params)
    try:
        cfg = write_config(tmp_path, fmu_params=hostile_params("follow"))
        p = start(hil_bin, cfg, twin, hostile, tmp_path / "log.csv")
        assert wait_for_torque(twin, True), p.stderr.read() if p.poll() is not None else ""
        time.sleep(1.0)
        killed = time.monotonic()
        p.send_signal(signal.SIGKILL)
        assert wait_for_torque(twin, False, 2.0), twin.servos()
        servos = twin.servos()
        out, err = p.communicate(timeout=10)
        print(err)
        assert p.returncode == -signal.SIGKILL
        for s in servos.values():
            off = s["torque_off_at"]
            assert off is not None and off["cause"] == "write", s
            # the guardian polls every 5 ms; the bound is the Bus Watchdog's 100 ms
            assert off["monotonic"] - killed < 0.1, (off, killed)
        assert "uvms-hil guardian: the runner (pid" in err and "died" in err, err
        assert "the torque-off packet sent" in err, err
    finally:
        twin.close()


def test_sigstop_the_servos_stop_then_the_guardian_acts(hil_bin, hostile, plant_fmu, params,
                                                        tmp_path):
    twin = Twin(plant_fmu, tmp_path, params)
    try:
        cfg = write_config(tmp_path, fmu_params=hostile_params("follow", amplitude=0.3))
        p = start(hil_bin, cfg, twin, hostile, tmp_path / "log.csv")
        assert wait_for_torque(twin, True)
        time.sleep(1.2)
        stopped = time.monotonic()
        os.kill(p.pid, signal.SIGSTOP)
        # the servos' own watchdog first (100 ms), then the guardian (twice stall_ms = 200 ms)
        assert wait_until(lambda: all(s["bus_watchdog"] == -1 for s in twin.servos().values()),
                          1.0), twin.servos()
        assert wait_for_torque(twin, False, 2.0), twin.servos()
        servos = twin.servos()
        out, err = p.communicate(timeout=10)
        print(err)
        assert p.returncode == -signal.SIGKILL, "the guardian kills a stopped runner"
        for s in servos.values():
            trip = s["watchdog_tripped_at"]
            assert trip is not None and trip["monotonic"] - stopped < 0.15, (trip, stopped)
            assert s["torque_off_at"]["monotonic"] - stopped < 0.35, s["torque_off_at"]
        assert "has been" in err and "stopped or hung" in err, err
        # the next run on the same servos: the expired watchdogs are cleared at start-up
        cfg = write_config(tmp_path, fmu_params=hostile_params("follow"), duration=1.0,
                           safety={"hold_s": 0.2})
        code, out, err = run(hil_bin, cfg, twin, hostile, tmp_path / "log2.csv")
        assert code == 0, out + err
        assert "Bus Watchdog was -1 (expired in an earlier session" in err, err
    finally:
        twin.close()


def test_an_fmu_that_never_returns_is_stopped_naming_it(hil_bin, hostile, plant_fmu, params,
                                                        tmp_path):
    twin = Twin(plant_fmu, tmp_path, params)
    try:
        cfg = write_config(tmp_path, fmu_params=hostile_params("block", t_event=1.0))
        t0 = time.monotonic()
        code, out, err = run(hil_bin, cfg, twin, hostile, tmp_path / "log.csv")
        print(err)
        assert code == 4, out + err
        assert time.monotonic() - t0 < 20
        assert re.search(r"emergency stop: cycle \d+ has been in fmi2DoStep of Hostile", err), err
        assert all(not s["torque"] for s in twin.servos().values())
        # the log up to the stall is there: the binary log, as after any crash
        assert (tmp_path / "log.bin").is_file()
    finally:
        twin.close()


def test_a_crash_inside_the_fmu_switches_the_torque_off(hil_bin, hostile, plant_fmu, params,
                                                        tmp_path):
    twin = Twin(plant_fmu, tmp_path, params)
    try:
        cfg = write_config(tmp_path, fmu_params=hostile_params("segfault", t_event=1.0))
        code, out, err = run(hil_bin, cfg, twin, hostile, tmp_path / "log.csv")
        print(err)
        assert code == 4, out + err
        assert "emergency stop (SIGSEGV in the runner or its FMU)" in err, err
        assert wait_for_torque(twin, False, 1.0), twin.servos()
    finally:
        twin.close()


def test_a_second_ctrl_c_stops_at_once(hil_bin, hostile, plant_fmu, params, tmp_path):
    twin = Twin(plant_fmu, tmp_path, params)
    try:
        cfg = write_config(tmp_path, fmu_params=hostile_params("follow"),
                           safety={"hold_s": 10.0})
        p = start(hil_bin, cfg, twin, hostile, tmp_path / "log.csv")
        assert wait_for_torque(twin, True)
        time.sleep(0.5)
        p.send_signal(signal.SIGINT)
        time.sleep(0.5)   # the orderly stop holds for hold_s = 10 s ...
        assert all(s["torque"] for s in twin.servos().values()), "holding"
        p.send_signal(signal.SIGINT)   # ... a second Ctrl-C does not wait
        out, err = p.communicate(timeout=5)
        assert p.returncode == 4, out + err
        assert "emergency stop (a second SIGINT)" in err, err
        assert wait_for_torque(twin, False, 1.0)
    finally:
        twin.close()


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGQUIT, signal.SIGTERM])
def test_sighup_sigquit_sigterm_stop_in_order(hil_bin, hostile, plant_fmu, params, tmp_path,
                                              sig):
    twin = Twin(plant_fmu, tmp_path, params)
    try:
        cfg = write_config(tmp_path, fmu_params=hostile_params("follow"),
                           safety={"hold_s": 0.3})
        p = start(hil_bin, cfg, twin, hostile, tmp_path / "log.csv")
        assert wait_for_torque(twin, True)
        time.sleep(0.5)
        p.send_signal(sig)
        out, err = p.communicate(timeout=10)
        assert p.returncode == 0, out + err
        assert "ending: stopped (signal); stop: held the last goals 0.3 s, then torque off (done)" \
            in out, out
        assert "stopped by a signal;" in err and "exit 0" in err, err
        assert all(not s["torque"] for s in twin.servos().values())
        assert all(s["bus_watchdog"] == 0 for s in twin.servos().values()), "cleared at the end"
    finally:
        twin.close()


# --- a hostile FMU ----------------------------------------------------------------------------

def test_a_first_command_far_from_the_pose_is_refused(hil_bin, hostile, plant_fmu, params,
                                                      tmp_path):
    twin = Twin(plant_fmu, tmp_path, params)
    try:
        cfg = write_config(tmp_path, fmu_params=hostile_params("ignore", amplitude=0.5))
        code, out, err = run(hil_bin, cfg, twin, hostile, tmp_path / "log.csv")
        assert code == 2, out + err
        assert "more than safety.max_start_error = 0.05 rad; the torque was not enabled" in err, err
        assert "(nothing moved)" in err
        assert all(not s["torque"] and not s["goal_written"] for s in twin.servos().values())
    finally:
        twin.close()


@pytest.mark.parametrize("on_limit", ["clamp", "fault"])
def test_a_jump_is_clamped_or_stops_the_run(hil_bin, hostile, plant_fmu, params, tmp_path,
                                            on_limit):
    twin = Twin(plant_fmu, tmp_path, params)
    try:
        cfg = write_config(tmp_path, fmu_params=hostile_params("jump", t_event=1.0,
                                                               amplitude=0.5),
                           safety={"on_limit": on_limit, "hold_s": 0.2}, duration=2.0)
        code, out, err = run(hil_bin, cfg, twin, hostile, tmp_path / "log.csv")
        log = hil_run.read_log(tmp_path / "log.csv")
        q = log["q_cmd_1"]
        steps = [abs(b - a) for a, b in zip(q, q[1:])]
        if on_limit == "clamp":
            assert code == 0, out + err
            assert sum(log["limited"]) > 0
            # every goal sent moves at most max_speed * h from the one before
            assert max(steps) <= 2.0 * 0.005 + 1e-9, max(steps)
            # ... and the goal gets there: the jump is slowed, not dropped
            assert abs(q[-1] - (q[0] + 0.5)) < 0.01, (q[0], q[-1])
        else:
            assert code == 1, out + err
            assert "joint 1: goal" in err and "beyond safety.max_speed" in err, err
            assert max(steps) < 0.05, "the jump was never sent"
    finally:
        twin.close()


@pytest.mark.parametrize("mode,says", [("nan", "q_cmd_1 = NaN is not finite; not sent"),
                                       ("error", "fmi2DoStep returned fmi2Error")])
def test_a_bad_command_or_an_fmu_error_stops_the_run(hil_bin, hostile, plant_fmu, params,
                                                     tmp_path, mode, says):
    twin = Twin(plant_fmu, tmp_path, params)
    try:
        cfg = write_config(tmp_path, fmu_params=hostile_params(mode, t_event=0.5),
                           safety={"hold_s": 0.2})
        code, out, err = run(hil_bin, cfg, twin, hostile, tmp_path / "log.csv")
        assert code == 1, out + err
        assert says in err, err
        assert all(not s["torque"] for s in twin.servos().values())
    finally:
        twin.close()


# --- the servos misbehave -----------------------------------------------------------------------

@pytest.mark.parametrize("read,delay_us", [("sync", 22000), ("fast_sync", 22000),
                                           ("sync", 20000)])
def test_late_replies_are_refused_as_stale(hil_bin, controller_fmu, plant_fmu, params, tmp_path,
                                           read, delay_us):
    # 20 ms is four periods exactly: the late replies come at the start of a later cycle's
    # window, before or after its drain; 22 ms puts them 2 ms into it
    twin = Twin(plant_fmu, tmp_path, params, realtime=False,
                args=["--fault", f"delay={delay_us},id=2,after=0.5"])
    try:
        cfg = write_config(tmp_path, safety={"hold_s": 0.2},
                           servos={"max_missed": 10, "read": read}, duration=3.0)
        code, out, err = run(hil_bin, cfg, twin, controller_fmu, tmp_path / "log.csv")
        print(out, err)
        assert code == 1, out + err
        assert "servo 2 (id 2): 10 replies missed or stale in a row" in err, err
        if read == "sync":
            # servo 2's status packets (and those queued behind them), come into a later
            # cycle's window: their Realtime Tick shows them stale
            if delay_us == 22000:
                assert "(the last one answered an earlier request" in err, err
            stale = int(re.search(r"(\d+) stale replies refused", out)[1])
            assert stale >= 1, out
        log = hil_run.read_log(tmp_path / "log.csv")
        assert log["t"][-1] < 1.0, "the run stopped soon after the delay began"
    finally:
        twin.close()


def test_an_xl320_is_refused(hil_bin, controller_fmu, plant_fmu, params, tmp_path):
    twin = Twin(plant_fmu, tmp_path, params, realtime=False, args=["--model", "2=350"])
    try:
        code, out, err = run(hil_bin, write_config(tmp_path), twin, controller_fmu,
                             tmp_path / "log.csv")
        assert code == 2, out + err
        assert "servo 2 (id 2): Model Number 350 is not one the runner drives" in err, err
        assert "XL-320" in err
        assert all(not s["torque"] for s in twin.servos().values())
    finally:
        twin.close()


@pytest.mark.parametrize("switch,says", [
    ("reboot=2,after=1.0", "servo 2 (id 2): "),
    ("torque_loss=3,after=1.0", "servo 3 (id 3): torque found off"),
])
def test_a_rebooted_or_limp_servo_stops_the_run(hil_bin, controller_fmu, plant_fmu, params,
                                                tmp_path, switch, says):
    twin = Twin(plant_fmu, tmp_path, params, realtime=False, args=["--fault", switch])
    try:
        cfg = write_config(tmp_path, safety={"hold_s": 0.2}, duration=3.0)
        code, out, err = run(hil_bin, cfg, twin, controller_fmu, tmp_path / "log.csv")
        print(err)
        assert code == 1, out + err
        assert says in err, err
        log = hil_run.read_log(tmp_path / "log.csv")
        assert 0.95 <= log["t"][-1] < 1.3, log["t"][-1]
    finally:
        twin.close()


def test_a_multi_turn_position_is_taken_within_one_turn(hil_bin, controller_fmu, plant_fmu,
                                                        params, tmp_path):
    twin = Twin(plant_fmu, tmp_path, params, realtime=False, args=["--present-turns", "1=1"])
    try:
        cfg = write_config(tmp_path, safety={"hold_s": 0.2}, duration=1.0)
        code, out, err = run(hil_bin, cfg, twin, controller_fmu, tmp_path / "log.csv")
        assert code == 0, out + err
        log = hil_run.read_log(tmp_path / "log.csv")
        # the plant's joint 1 starts at q_init_1; 4096 ticks more would read 2 pi more
        assert abs(log["q_meas_1"][0] - params["q_init_1"]) < 2e-3, log["q_meas_1"][0]
    finally:
        twin.close()
