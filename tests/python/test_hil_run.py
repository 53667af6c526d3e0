"""The tools that start a HIL run (cosim/uvms_cosim/hil_run.py and `python -m uvms_cosim
twin-run`) neither hang nor take a wrong file for the right one.

- The runner's configuration is derived by parsing hil/config/twin.toml and writing TOML: the
  rate's fields follow the rate, the rest is the shipped file's, and a file of another shape is
  a ValueError, also under `python -O`.
- The twin's standard error goes to a file: a flood of warnings does not block it, and an early
  exit names the file's tail.
- The start-up waits for the ports file of the twin just started: a stale one, or one naming
  another pid, is not taken.
- `twin-run --rate R` runs the runner at R, the rate the twin steps at.
"""
import json
import shlex
import subprocess
import sys
import tomllib

import pytest

from conftest import ROOT, hil_binary

sys.path.insert(0, str(ROOT / "cosim"))
from uvms_cosim import hil_run  # noqa: E402

SHIPPED = ROOT / "hil" / "config" / "twin.toml"


def load(path):
    with open(path, "rb") as f:
        return tomllib.load(f)


def changes(a, b, prefix=""):
    """The dotted keys whose values differ between the tables `a` and `b`."""
    out = set()
    for k in set(a) | set(b):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            out |= changes(va, vb, f"{prefix}{k}.")
        elif va != vb:
            out.add(prefix + k)
    return out


@pytest.mark.parametrize("rate_hz", [100, 1000])
def test_the_config_follows_the_rate_and_keeps_the_rest(tmp_path, rate_hz):
    shipped = load(SHIPPED)
    got = load(hil_run.twin_config(tmp_path / "run.toml", rate_hz, "/t", duration=3.0))
    assert got["loop"]["rate_hz"] == rate_hz and got["imu"]["output_hz"] == rate_hz
    assert got["loop"]["duration_s"] == 3.0
    assert got["controller"]["fmu"] == "/t/fmu/UvmsZmpController.fmu"
    assert got["twin"]["ports_file"] == "/t/twin/ports.toml"
    tolerant = {"loop.rate_hz", "loop.duration_s", "imu.output_hz", "servos.max_missed",
                "imu.max_age_ms", "controller.fmu", "log.path", "twin.ports_file"}
    if rate_hz > 250:
        assert got["servos"]["baud"] == 4000000 and got["servos"]["turnaround_us"] == 0
        assert got["servos"]["timeout_ms"] == 0.8
        tolerant |= {"servos.baud", "servos.turnaround_us", "servos.timeout_ms",
                     "safety.max_late_periods", "safety.max_overruns"}
    else:
        assert got["servos"]["baud"] == shipped["servos"]["baud"]
    assert changes(shipped, got) == tolerant


def test_an_edit_comes_last(tmp_path):
    def edit(cfg):
        cfg["servos"]["max_missed"] = 5
        cfg["signals"] = {"log": []}

    got = load(hil_run.twin_config(tmp_path / "run.toml", 200, "/t", edit=edit))
    assert got["servos"]["max_missed"] == 5 and got["signals"] == {"log": []}


@pytest.mark.parametrize("optimize", [[], ["-O"]], ids=["plain", "python_O"])
def test_a_config_of_another_shape_is_an_error(tmp_path, optimize):
    text = SHIPPED.read_text()
    other = tmp_path / "other.toml"
    other.write_text(text.replace("\nmax_missed = 5 ", "\nmax_misses = 5 ", 1))
    assert other.read_text() != text
    code = ("import sys; from uvms_cosim import hil_run\n"
            "try:\n"
            f"    hil_run.twin_config({str(tmp_path / 'run.toml')!r}, 200, '/t',"
            f" source={str(other)!r})\n"
            "except ValueError as e:\n"
            "    print(e); sys.exit(3)\n")
    p = subprocess.run([sys.executable, *optimize, "-c", code], cwd=ROOT / "cosim",
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 3, p.stdout + p.stderr
    assert "[servos] has no max_missed" in p.stdout
    assert not (tmp_path / "run.toml").exists()


def wrapper(tmp_path, body):
    """An executable standing in for Python: runs the shell lines `body`, then the real Python
    in the same process (exec), so the twin keeps the pid that Popen saw."""
    w = tmp_path / "python"
    w.write_text(f"#!/bin/sh\n{body}\nexec {shlex.quote(sys.executable)} \"$@\"\n")
    w.chmod(0o755)
    return str(w)


# 32 bytes a line: 320 KiB of warnings, five times a pipe's 64 KiB
FLOOD = (f"{shlex.quote(sys.executable)} -c "
         "'import sys; sys.stderr.write(\"warning: one line of a flood\\n\" * 10240)'")


def test_a_flood_on_stderr_does_not_block_the_twin(plant_fmu, tmp_path):
    twin = hil_run.Twin(plant_fmu, tmp_path, 200, {}, python=wrapper(tmp_path, FLOOD))
    try:
        assert twin.proc.poll() is None
        assert hil_run._ports_pid(twin.ports) == twin.proc.pid
    finally:
        twin.close()
    assert twin.stderr_path == tmp_path / "twin.stderr"
    assert twin.stderr_path.read_text().count("warning: one line of a flood\n") == 10240


def test_an_early_exit_gives_the_tail_of_stderr(plant_fmu, tmp_path):
    python = wrapper(tmp_path, f"{FLOOD}\necho 'the last words' >&2\nexit 7")
    with pytest.raises(RuntimeError) as e:
        hil_run.Twin(plant_fmu, tmp_path, 200, {}, python=python)
    msg = str(e.value)
    assert "exited with status 7" in msg and msg.rstrip().endswith("the last words"), msg
    assert str(tmp_path / "twin.stderr") in msg
    assert len(msg) < 5000


def test_a_twin_that_cannot_start_says_why(tmp_path):
    with pytest.raises(RuntimeError, match="no plant FMU at"):
        hil_run.Twin(str(tmp_path / "missing.fmu"), tmp_path, 200, {})


def test_a_stale_ports_file_is_not_taken(plant_fmu, tmp_path):
    ports = tmp_path / "ports.toml"
    ports.write_text('servo_port = "/dev/pts/999999"\npid = 1\n')
    twin = hil_run.Twin(plant_fmu, tmp_path, 200, {})
    try:
        info = load(ports)
        assert info["pid"] == twin.proc.pid
        assert info["servo_port"] != "/dev/pts/999999"
    finally:
        twin.close()


def test_a_ports_file_of_another_pid_is_not_taken(plant_fmu, tmp_path):
    # written after the stale file's removal, before the twin writes its own
    ports = tmp_path / "ports.toml"
    python = wrapper(tmp_path, f"printf 'pid = 1\\n' > {shlex.quote(str(ports))}")
    twin = hil_run.Twin(plant_fmu, tmp_path, 200, {}, python=python)
    try:
        assert load(ports)["pid"] == twin.proc.pid
    finally:
        twin.close()


@pytest.fixture(scope="module")
def hil_bin():
    return hil_binary("release")


def test_twin_run_runs_the_runner_at_the_rate(hil_bin, controller_fmu, plant_fmu, tmp_path):
    """100 Hz, not the 200 Hz of hil/config/twin.toml: the log's period is 10 ms, and x_zmp
    follows the co-simulation at 10 ms."""
    work, out = tmp_path / "work", tmp_path / "figures"
    p = subprocess.run([sys.executable, "-m", "uvms_cosim", "--controller", controller_fmu,
                        "--plant", plant_fmu, "twin-run", "--hil", hil_bin, "--rate", "100",
                        "--work", str(work), "--out", str(out)],
                       cwd=ROOT / "cosim", capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    log = hil_run.read_log(work / "twin_section_iv_rr.csv")
    assert log["t"][1] - log["t"][0] == pytest.approx(0.01)
    assert 590 <= len(log["t"]) <= 601, len(log["t"])
    assert load(work / "twin.toml")["loop"]["rate_hz"] == 100.0
    figs = json.loads((out / "hil_twin_section_iv_rr.json").read_text())
    print(figs)
    assert figs["x_zmp_max_difference"] <= 2e-3, figs
    assert figs["input_refused_cycles"] == 0, figs
