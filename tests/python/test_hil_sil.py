"""The HIL runner's SIL mode (`uvms-hil sil`): the controller FMU and the plant FMU through the
runner's own FMU host and loop, in one process.

- Its log equals the fmpy master's run of the same system (cosim/uvms_cosim, Section IV RR,
  ideal plant) to the bit: the runner's read -> step -> write order with the SIL devices' one
  cycle of command delay is the masters' Jacobi order.
- A command outside the configured joint limits is never written: the run stops safely,
  exits 1 naming the joint, and the log is complete up to the fault.
- Refusals before anything runs (exit 2, one line naming the file, field or variable).
- SIGTERM during a real-time run: the orderly stop, exit 0, the log complete.
- SIGKILL during a real-time run (a crash): the binary log keeps every cycle up to the kill,
  and `uvms-hil log-csv` turns it into the CSV the run would have written.
"""
import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT, cargo_target_dir, hil_binary

sys.path.insert(0, str(ROOT / "cosim"))
from uvms_cosim import master, paper, scenarios as sc  # noqa: E402

CONFIG = ROOT / "hil" / "config" / "sil.toml"


@pytest.fixture(scope="module")
def hil_bin():
    return hil_binary("debug")


def sil(hil_bin, controller_fmu, plant_fmu, log, config=CONFIG, *extra, **kw):
    return subprocess.run([hil_bin, "sil", "--config", str(config), "--fmu", controller_fmu,
                           "--plant", plant_fmu, "--log", str(log), *extra],
                          capture_output=True, text=True, timeout=120, **kw)


def read_log(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in rows[0]} if rows else {}


def test_sil_equals_the_fmpy_master(hil_bin, controller_fmu, plant_fmu, tmp_path):
    log = tmp_path / "sil.csv"
    p = sil(hil_bin, controller_fmu, plant_fmu, log)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "cycles 6000" in p.stdout and "ending: finished" in p.stdout, p.stdout
    # no device I/O in SIL: no system call counted, and the plant's step is in the rest
    assert "device system calls: none" in p.stdout, p.stdout
    assert "(the loop, the log and the SIL plant FMU's step)" in p.stdout, p.stdout
    got = read_log(log)
    case = paper.Case("section_iv", "RR", sc.Plant())
    want = master.run(controller_fmu, plant_fmu,
                      paper.system(case, paper.start_values(controller_fmu),
                                   paper.start_values(plant_fmu)))
    assert len(got["t"]) == 6000 and len(want["t"]) == 6001
    # row k: the reading at t_k; the commands and the plant's truth at the step's end t_{k+1}
    pairs = [(f"q_meas_{i}", f"plant.q_{i}", 0) for i in (1, 2, 3)]
    pairs += [(f"q_cmd_{i}", f"controller.q_cmd_{i}", 1) for i in (1, 2, 3)]
    pairs += [(f"qd_cmd_{i}", f"controller.qd_cmd_{i}", 1) for i in (1, 2, 3)]
    pairs += [("pitch", "plant.pitch", 0), ("pitch_rate", "plant.pitch_rate", 0),
              ("x_zmp", "controller.x_zmp", 1), ("ee_error", "controller.ee_error", 1),
              ("xi", "controller.xi", 1), ("controller_status", "controller.controller_status", 1),
              ("plant.pitch_true", "plant.pitch_true", 1),
              ("plant.x_zmp_true", "plant.x_zmp_true", 1),
              ("plant.thruster_pitch_moment", "plant.thruster_pitch_moment", 1)]
    for mine, theirs, shift in pairs:
        worst = max(abs(a - b) for a, b in zip(got[mine], want[theirs][shift:]))
        assert worst <= 1e-9, f"{mine} differs from the master's {theirs} by {worst:.3g}"
    assert got["t"][-1] == pytest.approx(5.999, abs=1e-12)
    # the timing columns: every step is the period; as fast as possible the wake-ups are the
    # deadlines (the run is ahead of them), so the period between them is the step too
    assert all(abs(h - 0.001) < 1e-12 for h in got["h"])  # (the difference of two points)
    # (from the third row: the first wake-up is when the loop started, just after its deadline)
    assert got["period"][0] == 0.0 and all(abs(p - 0.001) < 1e-12 for p in got["period"][2:])


def test_a_command_outside_the_limits_is_never_sent(hil_bin, controller_fmu, plant_fmu,
                                                     tmp_path):
    """RR moves joint 2 from -1.43 rad towards -1.67 rad in the first second: with its lower
    limit at -1.6 rad the runner must stop before writing the first command below it."""
    text = CONFIG.read_text().replace("min = -2.6179938779914944\nmax = 2.6179938779914944\n",
                                      "min = -1.6\nmax = 2.6179938779914944\n", 1)
    cfg = tmp_path / "limits.toml"
    cfg.write_text(text.replace("../../target/", str(cargo_target_dir()) + "/"))
    log = tmp_path / "limits.csv"
    p = sil(hil_bin, controller_fmu, plant_fmu, log, cfg)
    assert p.returncode == 1, p.stdout + p.stderr
    assert "safe stop after a fault: controller: q_cmd_2 = " in p.stderr, p.stderr
    assert "outside joints[1]'s limits [-1.6, " in p.stderr, p.stderr
    got = read_log(log)
    assert 100 < len(got["t"]) < 6000, "the fault happens within the run"
    assert min(got["q_cmd_2"]) >= -1.6, "a command below the limit was logged as sent"
    # the log is complete up to the fault: one row per cycle, none missing
    assert got["cycle"] == [float(k) for k in range(len(got["cycle"]))]
    assert "ending: fault: controller: q_cmd_2" in p.stdout


def test_refusals_name_what_is_wrong(hil_bin, controller_fmu, plant_fmu, tmp_path):
    missing = tmp_path / "nope.fmu"
    p = sil(hil_bin, str(missing), plant_fmu, tmp_path / "x.csv")
    assert p.returncode == 2 and str(missing) in p.stderr and p.stderr.count("\n") == 1, p.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text(CONFIG.read_text().replace("rate_hz = 1000.0", "rate_hz = -5.0"))
    p = sil(hil_bin, controller_fmu, plant_fmu, tmp_path / "x.csv", bad)
    assert p.returncode == 2 and "loop.rate_hz: must be positive" in p.stderr, p.stderr
    assert str(bad) in p.stderr
    unknown = tmp_path / "unknown.toml"
    unknown.write_text(CONFIG.read_text().replace('# pitch = "pitch_meas"', "")
                       .replace("# [signals]", '[signals]\npitch = "pitch_measured"'))
    p = sil(hil_bin, controller_fmu, plant_fmu, tmp_path / "x.csv", unknown)
    assert p.returncode == 2 and "pitch_measured" in p.stderr, p.stderr
    p = sil(hil_bin, controller_fmu, plant_fmu, tmp_path / "x.bin")
    assert p.returncode == 2 and "must not end in .bin" in p.stderr, p.stderr
    assert p.stderr.count("\n") == 1 and not (tmp_path / "x.bin").exists()
    p = sil(hil_bin, controller_fmu, plant_fmu, tmp_path / "no" / "x.csv")
    assert p.returncode == 2 and "does not exist" in p.stderr, p.stderr
    p = subprocess.run([hil_bin, "check", "--config", str(CONFIG), "--fmu", controller_fmu],
                       capture_output=True, text=True)
    assert p.returncode == 0 and "has every mapped variable" in p.stdout, p.stdout + p.stderr


def test_sigterm_stops_in_order(hil_bin, controller_fmu, plant_fmu, tmp_path):
    log = tmp_path / "rt.csv"
    proc = subprocess.Popen([hil_bin, "sil", "--config", str(CONFIG), "--fmu", controller_fmu,
                             "--plant", plant_fmu, "--log", str(log), "--realtime",
                             "--duration", "30"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, out + err
    assert "ending: stopped (signal)" in out, out
    got = read_log(log)
    assert 200 < len(got["t"]) < 30000
    assert got["cycle"] == [float(k) for k in range(len(got["cycle"]))]
    # in real time each step is the period or, after an overrun, a multiple of it, and the
    # steps add up to the time of the last row
    assert all(abs(h / 0.001 - round(h / 0.001)) < 1e-9 and h >= 0.001 - 1e-12 for h in got["h"])
    assert sum(got["h"][:-1]) == pytest.approx(got["t"][-1], abs=1e-9)


def test_a_kill_loses_at_most_the_cycle_in_progress(hil_bin, controller_fmu, plant_fmu,
                                                     tmp_path):
    log = tmp_path / "killed.csv"
    proc = subprocess.Popen([hil_bin, "sil", "--config", str(CONFIG), "--fmu", controller_fmu,
                             "--plant", plant_fmu, "--log", str(log), "--realtime",
                             "--duration", "30"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    bin_log = tmp_path / "killed.bin"
    deadline = time.monotonic() + 20
    while not bin_log.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)
    proc.kill()
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    # the CSV has its header only (written at start-up; its rows come at the end, which
    # never came): not an earlier run's rows
    assert log.read_text().count("\n") == 1 and log.read_text().startswith("cycle,t,h,")
    # the file is still its start-up size (room for 30 s): the records end at the first
    # commit word that does not match
    p = subprocess.run([hil_bin, "log-csv", str(bin_log)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    got = read_log(log)
    n = len(got["cycle"])
    assert 500 < n < 30000, n
    assert got["cycle"] == [float(k) for k in range(n)]
    # every record is whole: the reading, the commands and the plant's truth are there
    last = {k: v[-1] for k, v in got.items()}
    for k in ("q_meas_1", "q_cmd_3", "x_zmp", "plant.x_zmp_true"):
        assert last[k] != 0.0 and last[k] == last[k], (k, last[k])
    # and the same as a run that was not killed, cycle for cycle (real time did not change
    # the numbers unless the loop overran, which skips a step: compare up to the first skip)
    full = tmp_path / "full.csv"
    p = sil(hil_bin, controller_fmu, plant_fmu, full, CONFIG, "--duration", "6")
    assert p.returncode == 0, p.stdout + p.stderr
    want = read_log(full)
    dt = [b - a for a, b in zip(got["t"], got["t"][1:])]
    upto = next((i for i, d in enumerate(dt) if d > 0.0015), n)  # row i stepped longer
    upto = min(upto, len(want["t"]))  # (an early overrun on a busy machine leaves few rows)
    for k in ("q_meas_1", "q_cmd_2", "x_zmp", "plant.pitch_true"):
        assert got[k][:upto] == want[k][:upto], k


def test_log_csv_refuses_what_is_not_a_log(hil_bin, tmp_path):
    bad = tmp_path / "notes.bin"
    bad.write_text("hello")
    p = subprocess.run([hil_bin, "log-csv", str(bad)], capture_output=True, text=True)
    assert p.returncode == 2 and str(bad) in p.stderr and "not a uvms-hil cycle log" in p.stderr
    assert p.stderr.count("\n") == 1, p.stderr
    assert not (tmp_path / "notes.csv").exists()


def test_log_csv_writes_what_the_run_wrote(hil_bin, controller_fmu, plant_fmu, tmp_path):
    log = tmp_path / "run.csv"
    p = sil(hil_bin, controller_fmu, plant_fmu, log, CONFIG, "--duration", "0.5")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "log: 500 records" in p.stdout, p.stdout
    p = subprocess.run([hil_bin, "log-csv", str(tmp_path / "run.bin"), "-o", "-"],
                       capture_output=True, text=True)
    assert p.returncode == 0 and p.stdout == log.read_text(), p.stderr
    # a reader that stops early (`| head -1`) is not an error
    p = subprocess.run(f"'{hil_bin}' log-csv '{tmp_path / 'run.bin'}' -o - | head -1",
                       shell=True, capture_output=True, text=True)
    assert p.returncode == 0 and p.stdout.startswith("cycle,t,h,wall,period,") and not p.stderr


def test_a_second_run_on_the_same_log_is_refused(hil_bin, controller_fmu, plant_fmu, tmp_path):
    log = tmp_path / "shared.csv"
    first = subprocess.Popen([hil_bin, "sil", "--config", str(CONFIG), "--fmu", controller_fmu,
                              "--plant", plant_fmu, "--log", str(log), "--realtime",
                              "--duration", "30"], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 20
        while not (tmp_path / "shared.bin").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)
        p = sil(hil_bin, controller_fmu, plant_fmu, log)
        assert p.returncode == 2 and "in use by another uvms-hil" in p.stderr, p.stderr
        assert str(tmp_path / "shared.bin") in p.stderr and p.stderr.count("\n") == 1
        assert first.poll() is None, "the first run must go on"
    finally:
        first.send_signal(signal.SIGTERM)
        out, err = first.communicate(timeout=30)
    assert first.returncode == 0 and "ending: stopped (signal)" in out, out + err
    got = read_log(log)
    assert got["cycle"] == [float(k) for k in range(len(got["cycle"]))] and len(got["cycle"]) > 200
