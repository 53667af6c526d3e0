"""One case of a sweep: its scenario's methods each run on the fmpy master (`master.run`) with
the case's parameters, the figures of each run (`paper.figures_of`, i.e. `claims.section_iv`
or `claims.pitch_experiment`) kept as metrics, and the scenario entry's claims judged by
`paper.judge`: the same definitions as `python -m uvms_cosim paper`.

What a case sets: the scenario builder's systems (`scenarios.section_iv`,
`scenarios.pitch_experiment`) for the entry's plant options at the spec's step, then the case's
parameters over them (a parameter of the spec wins over what the scenario sets). The plant's
`imu_seed` is the case's seed unless the spec sets `plant.imu_seed`. The controller's own
configuration (its start joints, its joint limits for the claims) is its FMU's defaults with
the case's controller parameters; what the controller is told of the plant (the servo lead of
the realistic plant) comes from the plant FMU's defaults, the nominal plant, not from the
case's plant parameters: a sweep of the plant is a plant off the controller's model.

Each run loads both FMUs afresh (`master.run` instantiates and frees them): about 30 ms a run
on top of the stepping (0.14 s for Section IV at 1 ms, 1.5 s for V.2).
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Tuple

from .. import master, paper, scenarios as sc
from .metrics import METRICS, column, flatten
from .spec import Scenario, Spec

# what a case that fails raises (an FMU refusing a call, a start pose out of reach, a figure
# that cannot be computed); anything else is a bug and fails the batch
CASE_ERRORS = (master.CosimError, ValueError, ArithmeticError)


@dataclass(frozen=True)
class Context:
    """What a worker needs besides the case: the FMUs and the spec."""
    controller_fmu: str
    plant_fmu: str
    spec: Spec


@functools.lru_cache(maxsize=8)
def _defaults(fmu_path: str) -> Dict[str, float]:
    return paper.start_values(fmu_path)


def _of(case: Mapping[str, Any], fmu: str) -> Dict[str, Any]:
    prefix = fmu + "."
    return {k[len(prefix):]: v for k, v in case.items() if k.startswith(prefix)}


def plant_of(entry: Scenario, seed: int) -> sc.Plant:
    return sc.Plant(realistic=entry.realistic, thruster=entry.thruster, payload=entry.payload,
                    payload_in_model=entry.payload_in_model, imu_seed=seed)


def controller_config(case: Mapping[str, Any], ctx: Context) -> Dict[str, float]:
    """The controller's configuration in the case: its FMU's defaults, the case's over them."""
    return {**_defaults(ctx.controller_fmu), **_of(case, "controller")}


def systems(case: Mapping[str, Any], ctx: Context) -> List[Tuple[str, master.System]]:
    """The case's system of each method of its scenario entry."""
    entry = ctx.spec.scenarios[case["scenario_index"]]
    ctl, pl = _of(case, "controller"), _of(case, "plant")
    cdef, pdef = controller_config(case, ctx), _defaults(ctx.plant_fmu)
    build = sc.section_iv if entry.scenario == "section_iv" else sc.pitch_experiment
    plant = plant_of(entry, case["seed"])
    out = []
    for m in entry.methods:
        system = build(m, plant, cdef, pdef, h=ctx.spec.step)
        system.controller.update(ctl)
        system.plant.update(pl)
        out.append((m, system))
    return out


def run_case(case: Mapping[str, Any], ctx: Context) -> Dict[str, Any]:
    """The case's result row: the case's own columns, its metrics, claims, error, wall time."""
    start = time.perf_counter()
    entry = ctx.spec.scenarios[case["scenario_index"]]
    cdef = controller_config(case, ctx)
    row: Dict[str, Any] = dict(case)
    figures: Dict[str, dict] = {}
    error: Optional[str] = None
    try:
        for m, system in systems(case, ctx):
            result = master.run(ctx.controller_fmu, ctx.plant_fmu, system)
            figures[m] = paper.figures_of(paper.Case(entry.scenario, m, plant_of(entry, 0)),
                                          result, cdef)
            kept = flatten(figures[m])
            for metric in ctx.spec.metrics:
                if metric in METRICS[entry.scenario]:
                    row[column(entry.scenario, m, metric)] = kept[metric]
        for c in entry.claims:
            row[f"claim.{c}"] = paper.judge(c, figures, entry.realistic)
    except CASE_ERRORS as e:
        error = f"{type(e).__name__}: {e}"
        for c in entry.claims:
            row[f"claim.{c}"] = False
    row["error"] = error
    row["wall_time"] = time.perf_counter() - start
    return row


def run_batch(cases: List[Mapping[str, Any]], ctx: Context,
              before_case: Optional[Callable[[Mapping[str, Any]], None]] = None):
    """The result rows of a batch of cases as an Arrow table of the sweep's schema.
    `before_case(case)`, if given, is called before each case (the tests' fault injection)."""
    from .table import schema, to_table
    rows = []
    for case in cases:
        if before_case is not None:
            before_case(case)
        rows.append(run_case(case, ctx))
    return to_table(rows, schema(ctx.spec))
