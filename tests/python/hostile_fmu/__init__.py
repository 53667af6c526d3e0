"""The hostile controller FMU of the HIL safety tests: hostile.c compiled with the system C
compiler and zipped with its modelDescription.xml (see hostile.c for its modes)."""
import os
import subprocess
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
MODES = {"follow": 0, "ignore": 1, "jump": 2, "nan": 3, "error": 4, "block": 5, "segfault": 6}

_VARIABLES = [
    ("q_meas_1", 0, "input", '<Real start="0"/>'),
    ("q_meas_2", 1, "input", '<Real start="0"/>'),
    ("q_meas_3", 2, "input", '<Real start="0"/>'),
    ("pitch_meas", 3, "input", '<Real start="0"/>'),
    ("pitch_rate_meas", 4, "input", '<Real start="0"/>'),
    ("q_cmd_1", 10, "output", "<Real/>"),
    ("q_cmd_2", 11, "output", "<Real/>"),
    ("q_cmd_3", 12, "output", "<Real/>"),
    ("qd_cmd_1", 13, "output", "<Real/>"),
    ("qd_cmd_2", 14, "output", "<Real/>"),
    ("qd_cmd_3", 15, "output", "<Real/>"),
]
_PARAMETERS = [
    ("mode", 100, '<Integer start="0"/>'),
    ("t_event", 101, '<Real start="1"/>'),
    ("amplitude", 102, '<Real start="0.1"/>'),
]


def model_description() -> str:
    rows = []
    outputs = []
    for k, (name, vr, causality, typ) in enumerate(_VARIABLES):
        rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" '
                    f'causality="{causality}">{typ}</ScalarVariable>')
        if causality == "output":
            outputs.append(f'      <Unknown index="{k + 1}"/>')
    for name, vr, typ in _PARAMETERS:
        rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" causality="parameter" '
                    f'variability="fixed">{typ}</ScalarVariable>')
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<fmiModelDescription fmiVersion="2.0" modelName="Hostile" '
            'guid="{hostile-0001}" variableNamingConvention="flat">\n'
            '  <CoSimulation modelIdentifier="Hostile" canHandleVariableCommunicationStepSize="true"/>\n'
            '  <ModelVariables>\n' + "\n".join(rows) + "\n  </ModelVariables>\n"
            '  <ModelStructure>\n    <Outputs>\n' + "\n".join(outputs) +
            "\n    </Outputs>\n  </ModelStructure>\n</fmiModelDescription>\n")


def build(out_dir) -> Path:
    """Compiles hostile.c and writes Hostile.fmu into `out_dir`; returns its path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    so = out_dir / "Hostile.so"
    cc = os.environ.get("CC", "cc")
    subprocess.run([cc, "-std=c99", "-D_DEFAULT_SOURCE", "-shared", "-fPIC", "-O1", "-Wall",
                    "-Wextra", "-Werror", "-o", str(so), str(HERE / "hostile.c"), "-lm"],
                   check=True)
    fmu = out_dir / "Hostile.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", model_description())
        z.write(so, "binaries/linux64/Hostile.so")
    return fmu
