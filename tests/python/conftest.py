"""Fixtures of the importer tests: the FMU under test, the trivial reference
FMU (built with gcc here), and the core library's own reproduction run.

Paths can be overridden with environment variables (the entry point
tests/run_importer_tests.sh sets them):
  UVMS_FMU            the controller FMU (default <cargo target dir>/fmu/UvmsZmpController.fmu,
                      the target dir as cargo sees it: target/, or $CARGO_TARGET_DIR)
  UVMS_PLANT_FMU      the floater plant FMU (default <cargo target dir>/fmu/UvmsFloaterPlant.fmu)
  UVMS_SSP            the closed loop's SSP (default <cargo target dir>/fmu/UvmsZmp.ssp)
  UVMS_REFERENCE_FMU  a prebuilt trivial reference FMU (default: built into a temp dir)
  UVMS_SIM_CSV        a CSV of the core's reproduction run (default: run the Rust binary)
  UVMS_PITCH_CSV      a CSV of the core's Section V.2 run (default: run the Rust binary's
                      pitch-experiment)
  UVMS_HIL            a prebuilt uvms-hil binary for the HIL tests (default: cargo builds it)
"""
import json
import os
import subprocess
from pathlib import Path

import pytest

import importer_support as sup

ROOT = Path(__file__).resolve().parents[2]


def cargo_target_dir() -> Path:
    """The workspace's target directory as cargo sees it from here, absolute: CARGO_TARGET_DIR
    (a relative one is relative to the current directory), build.target-dir, or ROOT/target."""
    try:
        proc = subprocess.run(["cargo", "metadata", "--format-version", "1", "--no-deps",
                               "--manifest-path", str(ROOT / "Cargo.toml")],
                              capture_output=True, text=True, check=True)
        return Path(json.loads(proc.stdout)["target_directory"])
    except (OSError, subprocess.CalledProcessError, ValueError, KeyError):
        return Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")).resolve()


def hil_binary(profile: str = "release") -> str:
    """The uvms-hil binary of the HIL tests: UVMS_HIL if set, else built by cargo in the
    workspace's target directory with `profile` ("release" or "debug")."""
    given = os.environ.get("UVMS_HIL")
    if given:
        if not Path(given).is_file():
            pytest.fail(f"UVMS_HIL={given}: no such file")
        return given
    cmd = ["cargo", "build", "-q", "-p", "uvms_hil", "--bin", "uvms-hil"]
    if profile == "release":
        cmd.insert(3, "--release")
    subprocess.run(cmd, cwd=ROOT, check=True,
                   env={**os.environ, "CARGO_TARGET_DIR": str(cargo_target_dir())})
    return str(cargo_target_dir() / profile / "uvms-hil")


@pytest.fixture(scope="session")
def controller_fmu() -> str:
    given = os.environ.get("UVMS_FMU")
    path = Path(given) if given else cargo_target_dir() / "fmu" / "UvmsZmpController.fmu"
    if not path.is_file():
        pytest.fail(f"controller FMU {path} not found: run `cargo xtask fmu` first "
                    "(tests/run_importer_tests.sh does)")
    return str(path)


@pytest.fixture(scope="session")
def plant_fmu() -> str:
    given = os.environ.get("UVMS_PLANT_FMU")
    path = Path(given) if given else cargo_target_dir() / "fmu" / "UvmsFloaterPlant.fmu"
    if not path.is_file():
        pytest.fail(f"plant FMU {path} not found: run `cargo xtask fmu` first "
                    "(tests/run_importer_tests.sh does)")
    return str(path)


@pytest.fixture(scope="session")
def ssp() -> str:
    given = os.environ.get("UVMS_SSP")
    path = Path(given) if given else cargo_target_dir() / "fmu" / "UvmsZmp.ssp"
    if not path.is_file():
        pytest.fail(f"SSP {path} not found: run `cargo xtask fmu` first "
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


def run_core(cmd, out):
    """Runs a core simulation command that writes the CSV `out`."""
    # cargo runs in ROOT: an absolute target directory keeps it the one cargo would use from here
    env = {**os.environ, "CARGO_TARGET_DIR": str(cargo_target_dir())}
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if proc.returncode != 0 or not out.is_file():
        pytest.fail(f"core simulation {' '.join(cmd)} failed ({proc.returncode}):\n"
                    f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")


@pytest.fixture(scope="session")
def core_pitch_run(tmp_path_factory) -> dict:
    """The RR run of the core's Section V.2 simulation (config/pitch_experiment.toml on the
    hydrostatic pitch model), {column: [values]}, the columns the tests compare."""
    columns = {"t", "q_cmd_1", "q_cmd_2", "q_cmd_3", "x_zmp", "zmp_target", "ee_z", "pitch"}
    given = os.environ.get("UVMS_PITCH_CSV")
    if given:
        return sup.read_sim_csv(given, methods={"RR"}, columns=columns)["RR"]
    out = tmp_path_factory.mktemp("core_pitch_run") / "pitch_experiment.csv"
    run_core(sup.pitch_experiment_command(out), out)
    runs = sup.read_sim_csv(out, methods={"RR"}, columns=columns)
    out.unlink()  # 50 MB
    return runs["RR"]


@pytest.fixture(scope="session")
def core_run(tmp_path_factory) -> dict:
    """The Rust simulation's rows, {method: {column: [values]}}."""
    given = os.environ.get("UVMS_SIM_CSV")
    if given:
        return sup.read_sim_csv(given)
    out = tmp_path_factory.mktemp("core_run") / "simulation.csv"
    run_core(sup.core_simulation_command(out), out)
    runs = sup.read_sim_csv(out)
    summary = out.with_suffix(".json")
    if summary.is_file():
        runs["_summary"] = json.loads(summary.read_text())
    return runs
