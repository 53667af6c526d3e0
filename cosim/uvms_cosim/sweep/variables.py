"""The parameters of the two FMUs as their modelDescription.xml declares them: what a sweep spec
may set, and within which bounds."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Mapping, Optional

from fmpy import read_model_description

FMUS = ("controller", "plant")


@dataclass(frozen=True)
class Variable:
    name: str
    type: str                 # "Real", "Integer", "Boolean" or "Enumeration"
    causality: str            # "parameter", "input", "output", ...
    start: Optional[float]
    min: float                # -inf where the model description declares none
    max: float                # +inf where it declares none

    @property
    def is_integer(self) -> bool:
        return self.type != "Real"

    def bounds_text(self) -> str:
        return f"[{self.min:g}, {self.max:g}]"


def _number(text, default: float) -> float:
    return default if text is None else float(text)


def read_variables(fmu_path: str) -> Dict[str, Variable]:
    """Every variable of the FMU by name."""
    out = {}
    for v in read_model_description(fmu_path).modelVariables:
        start = None if v.start is None or v.type not in ("Real", "Integer", "Enumeration") \
            else float(v.start)
        out[v.name] = Variable(v.name, v.type, v.causality, start,
                               _number(v.min, -math.inf), _number(v.max, math.inf))
    return out


@dataclass(frozen=True)
class Catalog:
    """The variables of the controller FMU and of the plant FMU."""
    controller: Mapping[str, Variable]
    plant: Mapping[str, Variable]

    @classmethod
    def from_fmus(cls, controller_fmu: str, plant_fmu: str) -> "Catalog":
        return cls(read_variables(controller_fmu), read_variables(plant_fmu))

    def of(self, fmu: str) -> Mapping[str, Variable]:
        return self.controller if fmu == "controller" else self.plant
