"""A sweep spec: its TOML parsed into frozen, typed values, refused before anything runs with
an error naming the TOML field (`SpecError`). docs/sweeps.md describes the format.

    [sweep]       seed, n, sampling, step, metrics, description
    [sizes]       named alternatives to n (`--size small`)
    [[scenarios]] scenario, methods, claims and the plant options
    [parameters.controller] / [parameters.plant]
                  FMU parameters by their modelDescription names, each fixed (a number), on a
                  grid ({ grid = [...] }), drawn ({ dist = ... }, `distributions`) or tied to
                  another ({ follows = "plant.floater_mass", scale = ..., offset = ... })
"""
from __future__ import annotations

import inspect
import tomllib
from dataclasses import dataclass
from typing import Any, List, Mapping, Optional, Tuple

from .. import master, paper, scenarios as sc
from .errors import SpecError
from .fields import boolean, integer, number, only, strings, table
from .metrics import METRICS
from .parameters import Derived, Drawn, Fixed, Grid, Parameter, parse_parameters
from .variables import Catalog

__all__ = ["Derived", "Drawn", "Fixed", "Grid", "Parameter", "Scenario", "Spec", "SpecError",
           "load", "parse", "t_end"]

SCENARIOS = {"section_iv": sc.section_iv, "pitch_experiment": sc.pitch_experiment}
SCENARIO_METHODS = {"section_iv": ("PI", "RR"), "pitch_experiment": ("RR", "pitch_feedback")}
PLANT_OPTIONS = ("realistic", "thruster", "payload", "payload_in_model")
SCENARIO_KEYS = ("scenario", "methods", "claims") + PLANT_OPTIONS
SAMPLINGS = ("monte_carlo", "lhs", "sobol")
SWEEP_KEYS = ("seed", "n", "sampling", "step", "metrics", "description")
SECTIONS = ("sweep", "sizes", "scenarios", "parameters")


def t_end(scenario: str) -> float:
    """[s] how long the scenario runs (its builder's default)."""
    return inspect.signature(SCENARIOS[scenario]).parameters["t_end"].default


@dataclass(frozen=True)
class Scenario:
    """One scenario of the paper on one plant, each of its methods run on every case."""
    scenario: str                # "section_iv" or "pitch_experiment"
    methods: Tuple[str, ...]     # "PI", "RR" (section_iv); "RR", "pitch_feedback" (V.2)
    claims: Tuple[str, ...]      # ids of paper.CASE_CLAIMS judged on each case
    realistic: bool = False
    thruster: bool = False
    payload: float = 0.0         # [kg] at the EE
    payload_in_model: bool = False

    @property
    def method(self) -> str:
        """The methods as one label: "PI+RR"."""
        return "+".join(self.methods)




@dataclass(frozen=True)
class Spec:
    seed: int
    n: int                                  # draws; each scenario runs on each (x the grid)
    sampling: str                           # "monte_carlo", "lhs" or "sobol"
    step: float                             # [s] the communication step
    metrics: Tuple[str, ...]                # the metrics kept (metrics.METRICS names)
    scenarios: Tuple[Scenario, ...]
    parameters: Tuple[Parameter, ...]       # controller's, then plant's, each in spec order
    integer: Tuple[str, ...] = ()           # the parameters of Integer type
    sizes: Tuple[Tuple[str, int], ...] = ()
    size: Optional[str] = None              # the size n was taken from
    description: str = ""

    def parameter(self, name: str) -> Parameter:
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(name)

    def drawn(self) -> Tuple[Drawn, ...]:
        return tuple(p for p in self.parameters if isinstance(p, Drawn))

    def grids(self) -> Tuple[Grid, ...]:
        return tuple(p for p in self.parameters if isinstance(p, Grid))


def load(path: str, catalog: Catalog, size: Optional[str] = None) -> Spec:
    """The spec in the TOML file `path`, with n from its size `size` if given."""
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as e:
        raise SpecError(str(path), f"not valid TOML: {e}") from None
    return parse(data, catalog, size)


def parse(data: Mapping[str, Any], catalog: Catalog, size: Optional[str] = None) -> Spec:
    """The spec of the parsed TOML `data`; SpecError naming the field if it is refused."""
    for key in data:
        if key not in SECTIONS:
            raise SpecError(key, f"unknown section ({', '.join(SECTIONS)})")
    sweep = table(data.get("sweep", {}), "sweep")
    only(sweep, SWEEP_KEYS, "sweep")
    if "seed" not in sweep:
        raise SpecError("sweep.seed", "a sweep needs a seed (an integer >= 0)")
    seed = integer(sweep["seed"], "sweep.seed", low=0)
    sizes = _sizes(data.get("sizes", {}))
    n, n_field = integer(sweep.get("n", 1), "sweep.n", low=1), "sweep.n"
    if size is not None:
        if size not in dict(sizes):
            raise SpecError(f"sizes.{size}", f"no such size (the spec has: "
                                             f"{', '.join(k for k, _ in sizes) or 'none'})")
        n, n_field = dict(sizes)[size], f"sizes.{size}"
    sampling = sweep.get("sampling", "monte_carlo")
    if sampling not in SAMPLINGS:
        raise SpecError("sweep.sampling", f"unknown sampling {sampling!r} ({', '.join(SAMPLINGS)})")
    if "scenarios" not in data:
        raise SpecError("scenarios", "a sweep needs at least one [[scenarios]] entry")
    scenarios = _scenarios(data["scenarios"])
    step = number(sweep.get("step", 1e-3), "sweep.step")
    for s in {s.scenario for s in scenarios}:
        try:
            master.step_count(t_end(s), step)
        except master.CosimError as e:
            raise SpecError("sweep.step", f"{s}: {e}") from None
    params, integers = parse_parameters(table(data.get("parameters", {}), "parameters"), catalog)
    if sampling == "sobol" and any(isinstance(p, Drawn) for p in params) and n & (n - 1):
        raise SpecError(n_field, f"a Sobol plan needs n a power of two (its balance), got {n}")
    metrics = _metrics(sweep.get("metrics"), scenarios)
    description = sweep.get("description", "")
    if not isinstance(description, str):
        raise SpecError("sweep.description", f"a string, got {description!r}")
    return Spec(seed=seed, n=n, sampling=sampling, step=step, metrics=metrics,
                scenarios=scenarios, parameters=params, integer=integers, sizes=sizes,
                size=size, description=description)




def _sizes(value: Any) -> Tuple[Tuple[str, int], ...]:
    sizes = table(value, "sizes")
    return tuple((k, integer(v, f"sizes.{k}", low=1)) for k, v in sizes.items())


def _scenarios(value: Any) -> Tuple[Scenario, ...]:
    if not isinstance(value, list) or not value:
        raise SpecError("scenarios", "a sweep needs at least one [[scenarios]] entry")
    return tuple(_scenario(table(v, f"scenarios[{i}]"), f"scenarios[{i}]")
                 for i, v in enumerate(value))


def _scenario(t: Mapping[str, Any], field: str) -> Scenario:
    only(t, SCENARIO_KEYS, field, "key or plant option")
    if "scenario" not in t:
        raise SpecError(f"{field}.scenario", f"needed ({', '.join(SCENARIOS)})")
    name = t["scenario"]
    if name not in SCENARIOS:
        raise SpecError(f"{field}.scenario", f"unknown scenario {name!r} ({', '.join(SCENARIOS)})")
    allowed = SCENARIO_METHODS[name]
    if "methods" not in t:
        raise SpecError(f"{field}.methods", f"needed, some of {', '.join(allowed)}")
    methods = strings(t["methods"], f"{field}.methods")
    if not methods:
        raise SpecError(f"{field}.methods", f"at least one of {', '.join(allowed)}")
    for i, m in enumerate(methods):
        if m not in allowed:
            raise SpecError(f"{field}.methods[{i}]",
                            f"unknown method {m!r} of {name} ({', '.join(allowed)})")
    realistic = boolean(t.get("realistic", False), f"{field}.realistic")
    thruster = boolean(t.get("thruster", False), f"{field}.thruster")
    payload = number(t.get("payload", 0.0), f"{field}.payload")
    if payload < 0.0:
        raise SpecError(f"{field}.payload", f"a mass >= 0 kg, got {payload:g}")
    in_model = boolean(t.get("payload_in_model", False), f"{field}.payload_in_model")
    if "claims" in t:
        claims = strings(t["claims"], f"{field}.claims")
        for i, c in enumerate(claims):
            _applicable(c, name, methods, thruster, f"{field}.claims[{i}]")
    else:
        claims = [c.id for c in paper.CASE_CLAIMS.values() if _applies(c, name, methods, thruster)]
    return Scenario(name, tuple(methods), tuple(claims), realistic, thruster, payload, in_model)


def _applies(c: paper.CaseClaim, scenario: str, methods, thruster: bool) -> bool:
    return (c.scenario == scenario and set(c.methods) <= set(methods)
            and c.thruster in (None, thruster))


def _applicable(cid: str, scenario: str, methods, thruster: bool, field: str) -> None:
    c = paper.CASE_CLAIMS.get(cid)
    if c is None:
        known = [k for k, v in paper.CASE_CLAIMS.items() if v.scenario == scenario]
        raise SpecError(field, f"unknown claim {cid!r} ({scenario}'s: {', '.join(known)})")
    if c.scenario != scenario:
        raise SpecError(field, f"{cid} is a claim of {c.scenario}, not of {scenario}")
    missing = [m for m in c.methods if m not in methods]
    if missing:
        raise SpecError(field, f"{cid} needs the runs {', '.join(c.methods)}: add "
                               f"{', '.join(missing)} to the methods")
    if c.thruster is not None and c.thruster != thruster:
        raise SpecError(field, f"{cid} is judged with the thruster "
                               f"{'on' if c.thruster else 'off'} (thruster = {str(c.thruster).lower()})")


def _metrics(value: Any, scenarios: Tuple[Scenario, ...]) -> Tuple[str, ...]:
    present = [s for s in METRICS if any(x.scenario == s for x in scenarios)]
    known = [m for s in present for m in METRICS[s]]
    if value is None:
        return tuple(dict.fromkeys(known))
    out: List[str] = []
    for i, m in enumerate(strings(value, "sweep.metrics")):
        expanded = [k for k in known if k == m or k.startswith(m + ".")]
        if not expanded:
            raise SpecError(f"sweep.metrics[{i}]", f"unknown metric {m!r} of "
                                                   f"{' and '.join(present)} (docs/sweeps.md)")
        out += [k for k in expanded if k not in out]
    return tuple(out)
