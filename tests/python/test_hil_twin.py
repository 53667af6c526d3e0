"""The HIL runner against the digital twin, end to end: `uvms-hil run` (release build, real
time) talks Dynamixel Protocol 2.0 and Xsens MTData2 over pseudo-terminals to hil/twin, which
steps the plant FMU in lock-step with the runner's Sync Writes.

- The paper's Section IV RR run at 200 Hz and at 1 kHz: EE tracking within the paper's 5 mm,
  x_zmp within 2 mm of the co-simulation of the same system at the same step (the fmpy master,
  cosim/uvms_cosim), no fault.
- Fault injections through the twin's switches, each ending as docs/hil.md says: a dropped reply
  now and then is retried and the run completes; a servo that stops answering, a stream of bad
  CRCs, a hardware error, a stopped IMU: the safe stop, exit 1, the message naming the device,
  the log complete up to the fault.
"""
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT, cargo_target_dir, hil_binary

sys.path.insert(0, str(ROOT / "cosim"))
from uvms_cosim import hil_run  # noqa: E402



@pytest.fixture(scope="module")
def hil_bin():
    return hil_binary("release")


plant_params = hil_run.section_iv_plant_params
Twin = hil_run.Twin


def config(workdir, rate_hz, edit=None, plant_fmu=None, params=None):
    """The runner's configuration for the twin at `rate_hz`; with `plant_fmu` and `params`
    (the twin plant's), the servo lead of those servos at that rate."""
    lead = hil_run.servo_lead(plant_fmu, params, rate_hz) if plant_fmu else None
    return hil_run.twin_config(workdir / "twin.toml", rate_hz, str(cargo_target_dir()),
                               edit=edit, lead=lead)


def shipped_limits(cfg):
    """The shipped limits, not the tolerant ones: a fault must trip at the configured counts."""
    cfg["servos"]["max_missed"] = 5
    cfg["imu"]["max_age_ms"] = 100.0


def run(hil_bin, cfg, twin, controller_fmu, log, duration):
    return subprocess.run([hil_bin, "run", "--config", str(cfg), "--fmu", controller_fmu,
                           "--ports-file", str(twin.ports), "--log", str(log),
                           "--duration", str(duration)],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("rate_hz", [200, 1000])
def test_the_papers_rr_run_against_the_twin(hil_bin, controller_fmu, plant_fmu, tmp_path,
                                            rate_hz):
    params = plant_params(controller_fmu, plant_fmu)
    twin = Twin(plant_fmu, tmp_path, rate_hz, params)
    try:
        p = run(hil_bin, config(tmp_path, rate_hz, plant_fmu=plant_fmu, params=params), twin,
                controller_fmu, tmp_path / "log.csv", 6.0)
    finally:
        twin.close()
    print(p.stdout)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "ending: finished" in p.stdout, p.stdout
    # the summary's split of a cycle: the device system calls counted (about five a cycle: the
    # Sync Read out, its wait and its reply, the IMU, the Sync Write; a reply that comes in
    # pieces adds a wait and a read per piece, and the twin, Python on a shared machine, writes
    # one in pieces when it is descheduled: up to about ten a cycle seen under a parallel
    # build), the runner's own time
    calls = float(re.search(r"device system calls per cycle: ([\d.]+) calls", p.stdout)[1])
    assert 4.0 <= calls <= 12.0, p.stdout
    assert "of it without the controller FMU's step (the runner's code alone)" in p.stdout
    log = hil_run.read_log(tmp_path / "log.csv")
    ref = hil_run.reference(controller_fmu, plant_fmu, 1.0 / rate_hz, params, 6.0)
    figs = hil_run.compare(log, ref)
    print(figs)
    assert figs["ee_error_max"] <= 5e-3, figs
    # (a skipped deadline puts the twin's plant, stepped once per Sync Write, a step behind the
    # controller's time: still well inside 2 mm at the overrun counts seen here)
    assert figs["x_zmp_max_difference"] <= 2e-3, figs
    assert figs["x_zmp_end"] <= 2e-3, figs
    assert figs["input_refused_cycles"] == 0


FAULTS = [
    # (switch, exit code, what stdout/stderr must say); a servo that answers nothing cannot
    # confirm its torque off: the stop failed, exit 3
    ("drop=2,every=25", 0, "ending: finished"),
    ("drop=2,after=0.5", 3, "servo 2 (id 2)"),
    ("corrupt_crc=all,after=0.5", 3, "CRC"),
    ("hw_error=3,bits=0x20,after=0.5", 1, "servo 3 (id 3): hardware error"),
    ("imu_stop=0.5", 1, "imu "),
]


@pytest.mark.parametrize("switch,code,says", FAULTS, ids=[f[0].split("=")[0] + f"_{i}"
                                                          for i, f in enumerate(FAULTS)])
def test_a_fault_ends_as_documented(hil_bin, controller_fmu, plant_fmu, tmp_path, switch, code,
                                    says):
    twin = Twin(plant_fmu, tmp_path, 200, plant_params(controller_fmu, plant_fmu), [switch])
    cfg = config(tmp_path, 200, shipped_limits)
    try:
        p = run(hil_bin, cfg, twin, controller_fmu, tmp_path / "log.csv", 2.0)
    finally:
        twin.close()
    out = p.stdout + p.stderr
    assert p.returncode == code, out
    assert says in out, out
    log = hil_run.read_log(tmp_path / "log.csv")
    assert log["cycle"] == [float(k) for k in range(len(log["cycle"]))], "a cycle is missing"
    if code == 1:
        # the fault came after 0.5 s of plant time: the log holds every cycle before it
        assert 0.45 <= log["t"][-1] < 2.0, log["t"][-1]
        assert "safe stop after a fault" in p.stderr, p.stderr
    elif code == 3:
        assert 0.45 <= log["t"][-1] < 2.0, log["t"][-1]
        assert "the stop (held the last goals 1 s, then torque off) FAILED" in p.stderr, p.stderr
        assert "check the arm; exit 3" in p.stderr, p.stderr
    else:
        assert log["bus_missed"][-1] > 0, "the switch dropped nothing"
        assert len(log["t"]) >= 390


def test_the_shipped_servo_lead_holds_on_the_twins_dynamixel_like_servos(
        hil_bin, controller_fmu, plant_fmu, tmp_path):
    """hil/config/twin.toml as shipped (its servo lead for the twin's default servos at 200 Hz)
    against the realistic plant (Dynamixel-like servos, 4096-tick encoders, IMU noise): the
    controller's EE error stays within 1.5 mm, Section IV's bound in co-simulation. Without
    the lead, the same run lags by more (the check can fail)."""
    params = plant_params(controller_fmu, plant_fmu, realistic=True)
    worst = {}
    for name, lead in (("shipped", None), ("none", 0.0)):
        work = tmp_path / name
        work.mkdir()
        twin = Twin(plant_fmu, work, 200, params)
        try:
            cfg = hil_run.twin_config(work / "twin.toml", 200, str(cargo_target_dir()),
                                      lead=lead)
            p = run(hil_bin, cfg, twin, controller_fmu, work / "log.csv", 6.0)
        finally:
            twin.close()
        assert p.returncode == 0, p.stdout + p.stderr
        worst[name] = max(hil_run.read_log(work / "log.csv")["ee_error"])
    print(worst)
    assert worst["shipped"] <= 1.5e-3, worst
    assert worst["none"] > 1.5e-3, worst
