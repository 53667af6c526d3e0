"""Helpers shared by the importer tests: closed-loop runs of the controller
FMU through fmpy, the figures of the paper's section IV computed from a time
series, and reading the core simulation's CSV.

The FMU is driven only through the FMI 2.0 API and its modelDescription.xml
names; the figures are computed by the same function for the FMU's trace and
for the Rust simulation's CSV, so the comparison is like for like.
"""
import csv
import math
import os
import shlex
from dataclasses import dataclass

from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave

H = 1e-3          # communication step [s] (the core simulation runs at 1 kHz)
T_END = 6.0       # the paper's run [s]
Q_MEAS = ["q_meas_1", "q_meas_2", "q_meas_3"]
Q_CMD = ["q_cmd_1", "q_cmd_2", "q_cmd_3"]
MODES = {"PI": 0, "RR": 1}


def core_simulation_command(csv_path) -> list:
    """The command that writes the core's reproduction CSV (every signal, both methods).

    Kept in one place; UVMS_SIM_CMD overrides it ({csv} and {json} are replaced
    by the output paths; the JSON summary goes next to the CSV).
    """
    template = os.environ.get(
        "UVMS_SIM_CMD",
        "cargo run --release --quiet --bin uvms-zmp -- simulate --csv {csv} --json {json}")
    json_path = os.path.splitext(str(csv_path))[0] + ".json"
    return [part.replace("{csv}", str(csv_path)).replace("{json}", json_path)
            for part in shlex.split(template)]


def read_sim_csv(path) -> dict:
    """{method: {column: [float...]}} from the core simulation's CSV."""
    runs = {}
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            cols = runs.setdefault(row["method"], {})
            for key, val in row.items():
                if key == "method":
                    continue
                cols.setdefault(key, []).append(float(val))
    return runs


@dataclass
class Figures:
    """The section IV figures of one run."""
    max_tracking_error: float      # [m]
    x_zmp_zero_crossing: float     # first sign change of x_zmp, linear interpolation [s] (nan if none)
    zmp_error_at_6s: float         # |x_zmp - delta_x| at t = 6 s [m]


def figures(t, tracking_error, x_zmp, delta_x) -> Figures:
    crossing = math.nan
    for i in range(len(t) - 1):
        a, b = x_zmp[i], x_zmp[i + 1]
        if a != 0.0 and math.copysign(1, a) != math.copysign(1, b):
            crossing = t[i] + a / (a - b) * (t[i + 1] - t[i])
            break
    i6 = min(range(len(t)), key=lambda i: abs(t[i] - T_END))
    assert abs(t[i6] - T_END) < H / 2, f"no sample at t = {T_END} s (closest {t[i6]})"
    dx = delta_x[i6] if isinstance(delta_x, (list, tuple)) else delta_x
    return Figures(max(tracking_error), crossing, abs(x_zmp[i6] - dx))


def core_figures(run: dict) -> Figures:
    return figures(run["t"], run["tracking_error"], run["x_zmp"], run["delta_x"])


def variables(fmu_path) -> dict:
    md = read_model_description(fmu_path)
    return {v.name: v for v in md.modelVariables}


def closed_loop_run(fmu_path, mode: int, q0, t_end=T_END, h=H) -> dict:
    """Runs the FMU with fmpy's simulate_fmu, ideal servos: before every step
    q_meas is set to the q_cmd of the step before (step_finished callback).

    Returns {name: [values]} with 't' and every output, sampled at t = 0 and
    after every step, plus the FMU's delta_x parameter under 'delta_x'.
    """
    md = read_model_description(fmu_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outputs = [v.name for v in md.modelVariables
               if v.causality == "output" and v.type == "Real"]
    unzipdir = extract(fmu_path)
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir,
                    modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=f"closed_loop_mode_{mode}")
    fmu.instantiate()
    q_meas_vr = [vr[n] for n in Q_MEAS]
    q_cmd_vr = [vr[n] for n in Q_CMD]

    def ideal_servos(time, recorder):
        fmu.setReal(q_meas_vr, fmu.getReal(q_cmd_vr))
        return True

    try:
        start = {"mode": mode, **{n: float(q) for n, q in zip(Q_MEAS, q0)}}
        result = simulate_fmu(fmu_path, start_time=0.0, stop_time=t_end, output_interval=h,
                              start_values=start, output=outputs, fmu_instance=fmu,
                              step_finished=ideal_servos, model_description=md)
        delta_x = fmu.getReal([vr["delta_x"]])[0]
    finally:
        fmu.freeInstance()
    trace = {name: [float(x) for x in result[name]] for name in result.dtype.names}
    trace["t"] = trace.pop("time")
    trace["delta_x"] = delta_x
    return trace


def fmu_figures(trace: dict) -> Figures:
    return figures(trace["t"], trace["ee_error"], trace["x_zmp"], trace["delta_x"])
