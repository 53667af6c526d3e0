"""The floater plant FMU (UvmsFloaterPlant.fmu) stepped with fmpy at a fixed step.

The same calls as cosim/uvms_cosim/master.py makes on the plant: fmi2SetupExperiment from 0,
parameters set in initialization mode (Real or Integer by the variable's type), fixed steps on
the integer-nanosecond grid t_k = k h_ns / 1e9, inputs q_cmd_i set before a step.
"""
from __future__ import annotations

import shutil
from typing import Dict, List, Mapping, Optional

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

JOINTS = 3


class PlantError(RuntimeError):
    pass


class Plant:
    def __init__(self, fmu_path: str, step: float, params: Optional[Mapping[str, float]] = None):
        self.path = fmu_path
        self.md = read_model_description(fmu_path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.h_ns = round(step * 1e9)
        if self.h_ns <= 0 or abs(self.h_ns - step * 1e9) > 1e-6:
            raise PlantError(f"step {step} s must be a positive whole number of nanoseconds")
        self.k = 0
        self.unzipdir = extract(fmu_path)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName="uvms_twin_plant")
        self._freed = False
        try:
            self.fmu.instantiate(loggingOn=False)
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            for name, value in (params or {}).items():
                self.set(name, value)
            self.fmu.exitInitializationMode()
        except Exception:
            self.close()
            raise
        self.output_names: List[str] = [v.name for v in self.md.modelVariables
                                        if v.causality == "output" and v.type == "Real"]
        self._out_vr = [self.vr(n) for n in self.output_names]
        self._cmd_vr = [self.vr(f"q_cmd_{i + 1}") for i in range(JOINTS)]
        self.commands: List[Optional[float]] = [None] * JOINTS  # last set, None = never
        self.outputs: Dict[str, float] = {}
        self._read_outputs()

    def vr(self, name: str) -> int:
        v = self.vars.get(name)
        if v is None:
            raise PlantError(f"{self.path} has no variable '{name}'")
        return v.valueReference

    def set(self, name: str, value) -> None:
        v = self.vars.get(name)
        if v is None:
            raise PlantError(f"{self.path} has no variable '{name}'")
        if v.causality not in ("parameter", "input"):
            raise PlantError(f"'{name}' is a{'n' if v.causality[0] in 'aeiou' else ''} "
                             f"{v.causality}, not a parameter")
        try:
            if v.type == "Real":
                self.fmu.setReal([v.valueReference], [float(value)])
            elif v.type == "Boolean":
                self.fmu.setBoolean([v.valueReference], [bool(int(float(value)))])
            else:
                self.fmu.setInteger([v.valueReference], [int(float(value))])
        except Exception as e:
            raise PlantError(f"setting {name} = {value} refused: {e}") from e

    def start_value(self, name: str) -> float:
        return float(self.vars[name].start)

    @property
    def t(self) -> float:
        return (self.k * self.h_ns) / 1e9

    @property
    def h(self) -> float:
        return self.h_ns / 1e9

    def set_command(self, joint: int, q: float) -> None:
        if self.commands[joint] != q:
            self.fmu.setReal([self._cmd_vr[joint]], [q])
            self.commands[joint] = q

    def step(self) -> None:
        t = (self.k * self.h_ns) / 1e9
        dt = ((self.k + 1) * self.h_ns) / 1e9 - t
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        self.k += 1
        self._read_outputs()

    def _read_outputs(self) -> None:
        self.outputs = dict(zip(self.output_names, self.fmu.getReal(self._out_vr)))

    def joint(self, i: int):
        """Joint i's (0-based) angle q_{i+1} [rad] and rate qd_{i+1} [rad/s]."""
        return self.outputs[f"q_{i + 1}"], self.outputs[f"qd_{i + 1}"]

    def has_outputs(self, pattern: str) -> bool:
        """Whether `pattern` (with `{i}` for the 1-based joint) names a Real output for every
        joint."""
        return all(pattern.format(i=i + 1) in self.outputs for i in range(JOINTS))

    def output(self, pattern: str, i: int) -> float:
        """The output `pattern` names for joint i (0-based)."""
        return self.outputs[pattern.format(i=i + 1)]

    def close(self) -> None:
        if not self._freed:
            self._freed = True
            try:
                self.fmu.terminate()
            except Exception:
                pass
            try:
                self.fmu.freeInstance()
            except Exception:
                pass
            shutil.rmtree(self.unzipdir, ignore_errors=True)
