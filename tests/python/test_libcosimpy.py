"""OSP libcosim (through libcosimpy, with the FMI Library inside) loads,
initializes and steps the FMU, and its log (TRACE level, captured from the
runner's process) has no FMIL warning or error line, nor any libcosim
warning/error/fatal line."""
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

RUNNER = Path(__file__).with_name("cosim_runner.py")
# libcosim log lines look like: [date] [thread] [warning] [FMI Library: FMI2XML] text
LEVEL = re.compile(r"\[(trace|debug|info|warning|error|fatal)\]")
FMIL = re.compile(r"\[FMI Library")


def run_cosim(fmu_path, mode=1):
    proc = subprocess.run([sys.executable, str(RUNNER), fmu_path, str(mode)],
                          capture_output=True, text=True, timeout=120)
    log = (proc.stdout + "\n" + proc.stderr).splitlines()
    results = [ln for ln in log if ln.startswith("RESULT ")]
    result = json.loads(results[-1][len("RESULT "):]) if results else None
    return proc.returncode, log, result


def bad_lines(log, fmil_only):
    out = []
    for line in log:
        m = LEVEL.search(line)
        if m and m.group(1) in ("warning", "error", "fatal") and (not fmil_only or FMIL.search(line)):
            out.append(line)
    return out


def check(fmu_path, mode):
    code, log, result = run_cosim(fmu_path, mode)
    tail = "\n".join(log[-60:])
    assert code == 0 and result is not None, f"runner failed ({code}):\n{tail}"
    assert any(FMIL.search(ln) for ln in log), "no FMI Library log line captured: is TRACE logging on?"
    assert result["steps_ok"] == 1000, f"stepped {result['steps_ok']} of 1000 steps:\n{tail}"
    assert result["time_ns"] == 1_000_000_000
    assert result["all_finite"], result["outputs"]
    fmil = bad_lines(log, fmil_only=True)
    assert fmil == [], "FMIL warning/error lines:\n" + "\n".join(fmil)
    other = bad_lines(log, fmil_only=False)
    assert other == [], "libcosim warning/error lines:\n" + "\n".join(other)
    return result


def test_reference_fmu_in_libcosim(reference_fmu):
    check(reference_fmu, 0)


@pytest.mark.parametrize("mode", [0, 1, 2])
def test_controller_fmu_in_libcosim(controller_fmu, mode):
    result = check(controller_fmu, mode)
    outs = result["outputs"]
    if mode in (0, 1):
        # ideal servos through libcosim's override manipulator: the EE stays on the line
        assert outs["ee_error"] < 5e-3, outs


def test_plant_fmu_in_libcosim(plant_fmu):
    """The floater plant FMU, held at its start (q_cmd at its start values): at rest."""
    result = check(plant_fmu, 0)
    outs = result["outputs"]
    assert abs(outs["qd_1"]) < 1e-9 and abs(outs["surge_x"]) < 1e-9, outs
