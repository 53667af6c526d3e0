"""A run of the HIL runner (`uvms-hil run` against the digital twin, or `uvms-hil sil`) next
to the co-simulation of the same system: the figures the paper's claims are judged on, from
the runner's per-cycle log (docs/hil.md), and one figure.

    python -m uvms_cosim hil --log target/hil/twin_section_iv_rr.csv --step 0.005 \
        --plant-param buoyancy_x=0 ... --out target/figures

The reference is `master.run` of `scenarios.section_iv("RR", ...)` with the same plant
parameters and the runner's step: the runner's log row k holds the reading at t_k and the
controller's outputs at t_{k+1}, so its `x_zmp` and `ee_error` are compared with the master's
sample k + 1.
"""
from __future__ import annotations

import csv
import math
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Callable, Dict, List, Optional, Sequence

import tomli_w

from . import master, paper, scenarios as sc


ROOT = Path(__file__).resolve().parents[2]


def section_iv_plant_params(controller_fmu: str, plant_fmu: str,
                            realistic: bool = False) -> Dict[str, float]:
    """The Section IV RR system's plant parameters as the co-simulation sets them (the ideal
    plant or the realistic one, the Section IV trim, the controller's start joints): what the
    twin's plant takes."""
    cdef, pdef = paper.start_values(controller_fmu), paper.start_values(plant_fmu)
    return sc.section_iv("RR", sc.Plant(realistic=realistic), cdef, pdef).plant


def servo_lead(plant_fmu: str, params: Dict[str, float], rate_hz: float) -> float:
    """The servo lead for the twin's servos at `rate_hz` [s]: their ramp lag 2 zeta / omega
    (joint 1's, from `params` over the plant FMU's defaults) and one loop period, since the twin
    applies a goal one cycle after it is written (--command-delay 1)."""
    pdef = paper.start_values(plant_fmu)
    zeta = params.get("servo_damping_ratio_1", pdef["servo_damping_ratio_1"])
    omega = params.get("servo_natural_frequency_1", pdef["servo_natural_frequency_1"])
    return 2.0 * zeta / omega + 1.0 / rate_hz


# Above this rate the twin's bus runs at 4 Mbaud, and the runner's configuration says so.
FAST_RATE_HZ = 250


def _tail(path: Path, size: int = 4000) -> str:
    """The last `size` bytes of the file `path` as text, or a note that it cannot be read."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(f.tell() - size, 0))
            return f.read().decode(errors="replace")
    except OSError as e:
        return f"({path}: {e.strerror})"


def _ports_pid(path: Path) -> Optional[int]:
    """The pid a twin's ports file names, or None while there is no whole file naming one."""
    try:
        with open(path, "rb") as f:
            pid = tomllib.load(f).get("pid")
    except (OSError, tomllib.TOMLDecodeError):
        return None
    return pid if isinstance(pid, int) else None


class Twin:
    """The digital twin (hil/twin) in lock-step with the runner: one plant step per Sync Write
    of goal positions, the command applied one cycle later (the co-simulation's Jacobi order),
    an IMU sample per step. Started in `workdir`, which gets its ports file, its fake sysfs and
    its standard error (twin.stderr, or `stderr_path`).

    The start-up waits for a ports file that names the pid of the twin just started. A ports
    file already there is an earlier twin's, so it is removed first."""

    def __init__(self, plant_fmu: str, workdir: Path, rate_hz: float, params: Dict[str, float],
                 faults: Sequence[str] = (), python: str = sys.executable,
                 stderr_path: Optional[Path] = None, start_timeout: float = 30.0):
        workdir = Path(workdir).resolve()
        self.ports = workdir / "ports.toml"
        self.stderr_path = Path(stderr_path) if stderr_path else workdir / "twin.stderr"
        cmd = [python, "-m", "uvms_twin", "--quiet", "--plant", str(Path(plant_fmu).resolve()),
               "--baud", "4000000" if rate_hz > FAST_RATE_HZ else "1000000",
               "--ports-file", str(self.ports), "--sysfs-root", str(workdir / "sys"),
               "--lockstep", "--step", repr(1.0 / rate_hz), "--command-delay", "1",
               "--imu-rate", "step"]
        for k, v in params.items():
            cmd += ["--plant-param", f"{k}={v}"]
        for f in faults:
            cmd += ["--fault", f]
        self.ports.unlink(missing_ok=True)
        # A file, not a pipe: nothing reads the twin's standard error while it runs, and a full
        # pipe would block it.
        with open(self.stderr_path, "wb") as err:
            self.proc = subprocess.Popen(cmd, cwd=ROOT / "hil" / "twin",
                                         stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                         stderr=err)
        try:
            self._wait_for_ports(start_timeout)
        except BaseException:
            self.close()
            raise

    def _wait_for_ports(self, timeout: float) -> None:
        t_end = time.monotonic() + timeout
        while _ports_pid(self.ports) != self.proc.pid:
            code = self.proc.poll()
            if code is not None:
                raise RuntimeError(f"the twin exited with status {code} before writing "
                                   f"{self.ports}; {self.stderr_path} ends with:\n"
                                   f"{_tail(self.stderr_path)}")
            if time.monotonic() > t_end:
                raise RuntimeError(f"no ports file naming pid {self.proc.pid} from the twin in "
                                   f"{timeout:g} s; {self.stderr_path} ends with:\n"
                                   f"{_tail(self.stderr_path)}")
            time.sleep(0.05)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _table(cfg: dict, name: str, source: Path) -> dict:
    t = cfg.get(name)
    if not isinstance(t, dict):
        raise ValueError(f"{source}: no [{name}] table")
    return t


def _set(table: dict, name: str, key: str, value, source: Path, new: bool = False) -> None:
    """Sets `key` of the table [`name`]: one the source has, unless `new`."""
    if not new and key not in table:
        raise ValueError(f"{source}: [{name}] has no {key}")
    table[key] = value


def _retarget(value, target_dir: str):
    """`value` with every path under ../../target/ (the repository's target) in `target_dir`."""
    if isinstance(value, str) and value.startswith("../../target/"):
        return str(Path(target_dir) / value[len("../../target/"):])
    if isinstance(value, dict):
        return {k: _retarget(v, target_dir) for k, v in value.items()}
    if isinstance(value, list):
        return [_retarget(v, target_dir) for v in value]
    return value


def twin_config(path, rate_hz: float, target_dir: str, duration: Optional[float] = None,
                source=None, edit: Optional[Callable[[dict], None]] = None,
                lead: Optional[float] = None) -> Path:
    """hil/config/twin.toml (or `source`) at `rate_hz`, written to `path`: the IMU streaming at
    the same rate, tolerant of a loaded machine (the twin is Python on a shared 2-core box: a
    reply can come late: 40 missed replies in a row, a 200 ms old IMU sample), its target paths
    in `target_dir`, optionally a duration. Above 250 Hz a read transaction must fit in the
    period and the bus budget must carry the rate: 4 Mbaud, and no host turnaround on a
    pseudo-terminal (its fake latency timer of 1 ms is an FTDI adapter's best setting; a real rig
    at 1 kHz needs a native UART or a low-latency adapter, and the runner refuses the rate
    otherwise). `lead`, if given, is every joint's `servo_lead_i` (the source's are for its
    own twin servos at 200 Hz). `edit`, if given, changes the parsed configuration last. A source without a
    table or key set here raises ValueError. Used by `python -m uvms_cosim twin-run`,
    tests/python/test_hil_*.py, scripts/bench_hil.sh and scripts/bench_hil_compare.py."""
    source = Path(source) if source else ROOT / "hil" / "config" / "twin.toml"
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate {rate_hz} Hz: must be positive and finite")
    with open(source, "rb") as f:
        cfg = _retarget(tomllib.load(f), target_dir)
    loop, servos, imu, safety = (_table(cfg, n, source) for n in ("loop", "servos", "imu",
                                                                     "safety"))
    _set(loop, "loop", "rate_hz", float(rate_hz), source)
    _set(imu, "imu", "output_hz", max(1, round(rate_hz)), source)
    _set(servos, "servos", "max_missed", 40, source)
    _set(imu, "imu", "max_age_ms", 200.0, source)
    if duration is not None:
        _set(loop, "loop", "duration_s", float(duration), source)
    if rate_hz > FAST_RATE_HZ:
        # a hiccup of a few ms on this shared machine is several periods at 1 kHz
        _set(safety, "safety", "max_late_periods", 20, source)
        _set(safety, "safety", "max_overruns", 20, source)
        _set(servos, "servos", "timeout_ms", round(0.8e3 / rate_hz, 2), source)
        _set(servos, "servos", "baud", 4000000, source)
        _set(servos, "servos", "turnaround_us", 0, source, new=True)
    if lead is not None:
        params = _table(cfg, "controller", source).get("parameters")
        if not isinstance(params, dict):
            raise ValueError(f"{source}: no [controller.parameters] table")
        for i in (1, 2, 3):
            _set(params, "controller.parameters", f"servo_lead_{i}", float(lead), source)
    if edit is not None:
        edit(cfg)
    path = Path(path)
    path.write_text(f"# {source.name} at {rate_hz:g} Hz (uvms_cosim.hil_run.twin_config)\n"
                    + tomli_w.dumps(cfg))
    return path


def read_log(path) -> Dict[str, List[float]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path}: no cycles logged")
    return {k: [float(r[k]) for r in rows] for k in rows[0]}


def reference(controller_fmu: str, plant_fmu: str, h: float, plant_params: Dict[str, float],
              t_end: float, controller_params: Optional[Dict[str, float]] = None
              ) -> master.Result:
    """The co-simulation of Section IV RR at the step `h`, the plant FMU's parameters as given
    (over the ideal plant's), and the controller's."""
    cdef, pdef = paper.start_values(controller_fmu), paper.start_values(plant_fmu)
    system = sc.section_iv("RR", sc.Plant(), cdef, pdef, t_end=t_end, h=h)
    system.plant.update(plant_params)
    system.controller.update(controller_params or {})
    return master.run(controller_fmu, plant_fmu, system)


def compare(log: Dict[str, List[float]], ref: master.Result) -> dict:
    """The runner's figures and their distance to the reference, per cycle."""
    n = min(len(log["t"]), len(ref["t"]) - 1)
    status = [int(v) for v in log["controller_status"][:n]]
    return {
        "cycles": n,
        "ee_error_max": max(log["ee_error"][:n]),
        "ee_error_max_reference": max(ref["controller.ee_error"][1:n + 1]),
        "x_zmp_end": abs(log["x_zmp"][n - 1]),
        "x_zmp_max_difference": max(abs(a - b) for a, b in
                                    zip(log["x_zmp"][:n], ref["controller.x_zmp"][1:n + 1])),
        "pitch_max_difference": max(abs(a - b) for a, b in
                                    zip(log["pitch"][:n], ref["plant.pitch"][:n])),
        "input_refused_cycles": sum(1 for s in status if s & 8),
        "jitter_max": max(log["jitter"][:n]),
        "step_max": max(log["step_s"][:n]),
    }


def figure(log: Dict[str, List[float]], ref: master.Result, out_dir: str, name: str,
           title: str) -> List[str]:
    """PNG and SVG of the run next to the reference: EE error, x_zmp, pitch, the cycle's
    timing."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    n = min(len(log["t"]), len(ref["t"]) - 1)
    t = log["t"][:n]
    t_next = [ti + (log["t"][1] - log["t"][0]) for ti in t]
    fig = Figure(figsize=(10, 9), constrained_layout=True)
    axes = fig.subplots(4, 1, sharex=True)
    ax = axes[0]
    ax.plot(ref["t"][1:n + 1], [v * 1e3 for v in ref["controller.ee_error"][1:n + 1]],
            color="0.6", lw=3, label="co-simulation (fmpy master, same step)")
    ax.plot(t_next, [v * 1e3 for v in log["ee_error"][:n]], lw=1.2, label="uvms-hil run")
    ax.axhline(5.0, ls="--", color="k", lw=0.8, label="5 mm: the paper's hardware error")
    ax.set_ylabel("EE tracking error [mm]\n(as the controller measures it)")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1]
    ax.plot(ref["t"][1:n + 1], [v * 1e3 for v in ref["controller.x_zmp"][1:n + 1]],
            color="0.6", lw=3, label="co-simulation")
    ax.plot(t_next, [v * 1e3 for v in log["x_zmp"][:n]], lw=1.2, label="uvms-hil run")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("x_zmp [mm]\n(controller, earth x from the CG)")
    ax.legend(loc="lower right", fontsize=8)
    ax = axes[2]
    ax.plot(ref["t"][:n], [math.degrees(v) for v in ref["plant.pitch"][:n]], color="0.6", lw=3,
            label="co-simulation")
    ax.plot(t, [math.degrees(v) for v in log["pitch"][:n]], lw=1.2, label="uvms-hil run (IMU)")
    ax.set_ylabel("pitch [deg]\n(+ nose-up)")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[3]
    ax.plot(t, [v * 1e6 for v in log["jitter"][:n]], lw=0.8, label="wake-up jitter")
    ax.plot(t, [v * 1e6 for v in log["read_s"][:n]], lw=0.8, label="read (servo bus + IMU)")
    ax.plot(t, [v * 1e6 for v in log["step_s"][:n]], lw=0.8, label="fmi2DoStep")
    ax.plot(t, [v * 1e6 for v in log["write_s"][:n]], lw=0.8, label="write (Sync Write)")
    ax.set_yscale("log")
    ax.set_ylabel("per cycle [us]")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    fig.suptitle(title)
    paths = []
    for ext in ("png", "svg"):
        p = os.path.join(out_dir, f"{name}.{ext}")
        fig.savefig(p, dpi=130)
        paths.append(p)
    return paths


def parse_params(items: Optional[List[str]]) -> Dict[str, float]:
    out = {}
    for item in items or []:
        k, _, v = item.partition("=")
        if not _:
            raise ValueError(f"--plant-param {item}: expected name=value")
        out[k] = float(v) if any(c in v for c in ".eE") or "inf" in v else int(v)
    return out
