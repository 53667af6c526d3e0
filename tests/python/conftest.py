"""Fixtures of the importer tests: the FMU under test, the trivial reference
FMU (built with gcc here), and the core library's own reproduction run.

Paths can be overridden with environment variables (the entry point
tests/run_importer_tests.sh sets them):
  UVMS_FMU            the controller FMU (default target/fmu/UvmsZmpController.fmu)
  UVMS_REFERENCE_FMU  a prebuilt trivial reference FMU (default: built into a temp dir)
  UVMS_SIM_CSV        a CSV of the core's reproduction run (default: run the Rust binary)
"""
import json
import os
import subprocess
from pathlib import Path

import pytest

import importer_support as sup

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def controller_fmu() -> str:
    path = Path(os.environ.get("UVMS_FMU", ROOT / "target" / "fmu" / "UvmsZmpController.fmu"))
    if not path.is_file():
        pytest.fail(f"controller FMU {path} not found: run `cargo xtask fmu` first "
                    "(tests/run_importer_tests.sh does)")
    return str(path)


@pytest.fixture(scope="session")
def reference_fmu(tmp_path_factory) -> str:
    given = os.environ.get("UVMS_REFERENCE_FMU")
    if given:
        return given
    out = tmp_path_factory.mktemp("reference_fmu")
    subprocess.run(["bash", str(ROOT / "tests" / "reference_fmu" / "build.sh"), str(out)],
                   check=True, stdout=subprocess.DEVNULL)
    return str(out / "TrivialReference.fmu")


@pytest.fixture(scope="session")
def core_run(tmp_path_factory) -> dict:
    """The Rust simulation's rows, {method: {column: [values]}}."""
    given = os.environ.get("UVMS_SIM_CSV")
    if given:
        return sup.read_sim_csv(given)
    out = tmp_path_factory.mktemp("core_run") / "simulation.csv"
    cmd = sup.core_simulation_command(out)
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0 or not out.is_file():
        pytest.fail(f"core simulation {' '.join(cmd)} failed ({proc.returncode}):\n"
                    f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    runs = sup.read_sim_csv(out)
    summary = out.with_suffix(".json")
    if summary.is_file():
        runs["_summary"] = json.loads(summary.read_text())
    return runs
