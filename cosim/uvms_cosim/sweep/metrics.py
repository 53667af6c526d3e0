"""The metrics a sweep keeps: the figures of `uvms_cosim.claims` for each run, flattened to
floats (a share of the status bits per bit, `status_share.damped`; a time that never came, NaN).
"""
from __future__ import annotations

import dataclasses
import math
import typing
from typing import Dict, Mapping, Tuple

from .. import claims

FIGURES = {"section_iv": claims.SectionIV, "pitch_experiment": claims.PitchExperiment}


def _names(cls) -> Tuple[str, ...]:
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if typing.get_origin(hints[f.name]) is dict:  # a share per status bit
            out += [f"{f.name}.{bit}" for bit in claims.STATUS_BITS.values()]
        else:
            out.append(f.name)
    return tuple(out)


METRICS: Dict[str, Tuple[str, ...]] = {s: _names(cls) for s, cls in FIGURES.items()}


def flatten(figures: Mapping[str, object]) -> Dict[str, float]:
    """A run's figures (`paper.figures_of`) as {metric name: float}."""
    out: Dict[str, float] = {}
    for name, value in figures.items():
        if isinstance(value, dict):
            for k, v in value.items():
                out[f"{name}.{k}"] = float(v)
        else:
            out[name] = math.nan if value is None else float(value)
    return out


def column(scenario: str, method: str, metric: str) -> str:
    """The table's column of a metric: `section_iv.RR.ee_error_max`."""
    return f"{scenario}.{method}.{metric}"
