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
import math
import tomllib
from dataclasses import dataclass
from typing import Any, List, Mapping, Optional, Tuple, Union

from .. import master, paper, scenarios as sc
from .distributions import Distribution, LogNormal, Normal, number, parse_distribution
from .errors import SpecError
from .metrics import METRICS
from .variables import FMUS, Catalog, Variable

SCENARIOS = {"section_iv": sc.section_iv, "pitch_experiment": sc.pitch_experiment}
SCENARIO_METHODS = {"section_iv": ("PI", "RR"), "pitch_experiment": ("RR", "pitch_feedback")}
PLANT_OPTIONS = ("realistic", "thruster", "payload", "payload_in_model")
SCENARIO_KEYS = ("scenario", "methods", "claims") + PLANT_OPTIONS
SAMPLINGS = ("monte_carlo", "lhs", "sobol")
SWEEP_KEYS = ("seed", "n", "sampling", "step", "metrics", "description")
SECTIONS = ("sweep", "sizes", "scenarios", "parameters")
# parameters a case's scenario sets itself, not to be swept
RESERVED = {"controller.mode": "the scenario's methods choose the control law"}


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
class Fixed:
    name: str                    # "plant.floater_mass"
    value: Union[int, float]


@dataclass(frozen=True)
class Grid:
    name: str
    values: Tuple[Union[int, float], ...]


@dataclass(frozen=True)
class Drawn:
    name: str
    dist: Distribution


@dataclass(frozen=True)
class Derived:
    """value = scale * (the case's value of `source`) + offset."""
    name: str
    source: str
    scale: float
    offset: float


Parameter = Union[Fixed, Grid, Drawn, Derived]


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
    sweep = _table(data.get("sweep", {}), "sweep")
    _only(sweep, SWEEP_KEYS, "sweep")
    if "seed" not in sweep:
        raise SpecError("sweep.seed", "a sweep needs a seed (an integer >= 0)")
    seed = _integer(sweep["seed"], "sweep.seed", low=0)
    sizes = _sizes(data.get("sizes", {}))
    n, n_field = _integer(sweep.get("n", 1), "sweep.n", low=1), "sweep.n"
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
    params, integer = _parameters(_table(data.get("parameters", {}), "parameters"), catalog)
    if sampling == "sobol" and any(isinstance(p, Drawn) for p in params) and n & (n - 1):
        raise SpecError(n_field, f"a Sobol plan needs n a power of two (its balance), got {n}")
    metrics = _metrics(sweep.get("metrics"), scenarios)
    description = sweep.get("description", "")
    if not isinstance(description, str):
        raise SpecError("sweep.description", f"a string, got {description!r}")
    return Spec(seed=seed, n=n, sampling=sampling, step=step, metrics=metrics,
                scenarios=scenarios, parameters=params, integer=integer, sizes=sizes,
                size=size, description=description)


def _table(value: Any, field: str) -> Mapping[str, Any]:
    if not isinstance(value, dict):
        raise SpecError(field, f"a table, got {value!r}")
    return value


def _only(table: Mapping[str, Any], allowed: Tuple[str, ...], field: str, what: str = "key"):
    for key in table:
        if key not in allowed:
            raise SpecError(f"{field}.{key}", f"unknown {what} ({', '.join(allowed)})")


def _integer(value: Any, field: str, low: Optional[int] = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SpecError(field, f"an integer, got {value!r}")
    if low is not None and value < low:
        raise SpecError(field, f"an integer >= {low}, got {value}")
    return value


def _boolean(value: Any, field: str) -> bool:
    if not isinstance(value, bool):
        raise SpecError(field, f"true or false, got {value!r}")
    return value


def _strings(value: Any, field: str) -> List[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise SpecError(field, f"a list of names, got {value!r}")
    for i, v in enumerate(value):
        if v in value[:i]:
            raise SpecError(f"{field}[{i}]", f"{v!r} is listed twice")
    return value


def _sizes(value: Any) -> Tuple[Tuple[str, int], ...]:
    table = _table(value, "sizes")
    return tuple((k, _integer(v, f"sizes.{k}", low=1)) for k, v in table.items())


def _scenarios(value: Any) -> Tuple[Scenario, ...]:
    if not isinstance(value, list) or not value:
        raise SpecError("scenarios", "a sweep needs at least one [[scenarios]] entry")
    return tuple(_scenario(_table(v, f"scenarios[{i}]"), f"scenarios[{i}]")
                 for i, v in enumerate(value))


def _scenario(t: Mapping[str, Any], field: str) -> Scenario:
    _only(t, SCENARIO_KEYS, field, "key or plant option")
    if "scenario" not in t:
        raise SpecError(f"{field}.scenario", f"needed ({', '.join(SCENARIOS)})")
    name = t["scenario"]
    if name not in SCENARIOS:
        raise SpecError(f"{field}.scenario", f"unknown scenario {name!r} ({', '.join(SCENARIOS)})")
    allowed = SCENARIO_METHODS[name]
    if "methods" not in t:
        raise SpecError(f"{field}.methods", f"needed, some of {', '.join(allowed)}")
    methods = _strings(t["methods"], f"{field}.methods")
    if not methods:
        raise SpecError(f"{field}.methods", f"at least one of {', '.join(allowed)}")
    for i, m in enumerate(methods):
        if m not in allowed:
            raise SpecError(f"{field}.methods[{i}]",
                            f"unknown method {m!r} of {name} ({', '.join(allowed)})")
    realistic = _boolean(t.get("realistic", False), f"{field}.realistic")
    thruster = _boolean(t.get("thruster", False), f"{field}.thruster")
    payload = number(t.get("payload", 0.0), f"{field}.payload")
    if payload < 0.0:
        raise SpecError(f"{field}.payload", f"a mass >= 0 kg, got {payload:g}")
    in_model = _boolean(t.get("payload_in_model", False), f"{field}.payload_in_model")
    if "claims" in t:
        claims = _strings(t["claims"], f"{field}.claims")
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
    for i, m in enumerate(_strings(value, "sweep.metrics")):
        expanded = [k for k in known if k == m or k.startswith(m + ".")]
        if not expanded:
            raise SpecError(f"sweep.metrics[{i}]", f"unknown metric {m!r} of "
                                                   f"{' and '.join(present)} (docs/sweeps.md)")
        out += [k for k in expanded if k not in out]
    return tuple(out)


def _parameters(table: Mapping[str, Any], catalog: Catalog):
    _only(table, FMUS, "parameters", "FMU")
    raw: List[Tuple[Parameter, Variable, str]] = []
    for fmu in FMUS:
        group = _table(table.get(fmu, {}), f"parameters.{fmu}")
        for var, value in group.items():
            field = f"parameters.{fmu}.{var}"
            v = _variable(fmu, var, field, catalog)
            raw.append((_parameter(f"{fmu}.{var}", v, value, field), v, field))
    by_name = {p.name: (p, v, f) for p, v, f in raw}
    out = []
    for p, v, field in raw:
        if isinstance(p, Derived):
            p = _resolve(p, v, field, by_name, catalog)
        out.append(p)
    integer = tuple(p.name for p, v, _ in raw if v.is_integer)
    return tuple(out), integer


def _variable(fmu: str, var: str, field: str, catalog: Catalog) -> Variable:
    v = catalog.of(fmu).get(var)
    if v is None:
        raise SpecError(field, f"the {fmu} FMU has no variable {var!r}")
    if v.causality != "parameter":
        raise SpecError(field, f"{fmu}.{var} is an {v.causality}, not a parameter")
    if f"{fmu}.{var}" in RESERVED:
        raise SpecError(field, f"{fmu}.{var} is not swept: {RESERVED[f'{fmu}.{var}']}")
    return v


def _value(x: Any, v: Variable, field: str) -> Union[int, float]:
    if v.is_integer:
        if isinstance(x, bool) or not isinstance(x, int):
            raise SpecError(field, f"{v.name} is an {v.type}: an integer, got {x!r}")
        value: Union[int, float] = x
    else:
        value = number(x, field)
    _within(value, value, v, field)
    return value


def _within(low: float, high: float, v: Variable, field: str) -> None:
    if low < v.min or high > v.max:
        span = f"{low:g}" if low == high else f"[{low:g}, {high:g}]"
        raise SpecError(field, f"{span} is outside {v.name}'s declared range {v.bounds_text()}")


def _parameter(name: str, v: Variable, value: Any, field: str) -> Parameter:
    if not isinstance(value, dict):
        return Fixed(name, _value(value, v, field))
    if "dist" in value:
        if v.is_integer:
            raise SpecError(f"{field}.dist", f"{name} is an {v.type}: fix it or put it on a grid")
        dist = parse_distribution(value, field)
        low, high = dist.support()
        if low < v.min or high > v.max:
            if isinstance(dist, (Normal, LogNormal)):
                if dist.truncate is None:
                    raise SpecError(f"{field}.truncate", f"{value['dist']} reaches beyond "
                                    f"{name}'s declared range {v.bounds_text()}: truncate it")
                _within(low, high, v, f"{field}.truncate")
            _within(low, high, v, f"{field}.{'low' if low < v.min else 'high'}")
        return Drawn(name, dist)
    if "grid" in value:
        _only(value, ("grid",), field)
        g = value["grid"]
        if not isinstance(g, list) or not g:
            raise SpecError(f"{field}.grid", f"a non-empty list of values, got {g!r}")
        values = tuple(_value(x, v, f"{field}.grid[{i}]") for i, x in enumerate(g))
        for i, x in enumerate(values):
            if x in values[:i]:
                raise SpecError(f"{field}.grid[{i}]", f"{x!r} is on the grid twice")
        return Grid(name, values)
    if "follows" in value:
        _only(value, ("follows", "scale", "offset"), field)
        if v.is_integer:
            raise SpecError(f"{field}.follows", f"{name} is an {v.type}: only Real parameters follow")
        src = value["follows"]
        if not isinstance(src, str):
            raise SpecError(f"{field}.follows", f"a parameter's name, got {src!r}")
        scale = number(value["scale"], f"{field}.scale") if "scale" in value else math.nan
        offset = number(value.get("offset", 0.0), f"{field}.offset")
        return Derived(name, src, scale, offset)
    raise SpecError(field, "a number, { grid = [...] }, { dist = ... } or { follows = ... }")


def _resolve(p: Derived, v: Variable, field: str, by_name, catalog: Catalog) -> Derived:
    """The tie checked against its source: scale defaulted to the two defaults' ratio, the
    range it gives within the derived variable's declared one."""
    if p.source not in by_name:
        raise SpecError(f"{field}.follows", f"{p.source!r} is not a parameter of this spec")
    src, sv, _ = by_name[p.source]
    if isinstance(src, Derived):
        raise SpecError(f"{field}.follows", f"{p.source} follows a parameter itself: "
                                            "follow a fixed, grid or drawn one")
    scale = p.scale
    if math.isnan(scale):
        if not sv.start or v.start is None:
            raise SpecError(f"{field}.scale", f"needed: {p.source}'s default is "
                                              f"{sv.start}, no ratio of the defaults")
        scale = v.start / sv.start
    if isinstance(src, Fixed):
        lo = hi = float(src.value)
    elif isinstance(src, Grid):
        lo, hi = float(min(src.values)), float(max(src.values))
    else:
        lo, hi = src.dist.support()
    ends = [p.offset] if scale == 0.0 else [scale * lo + p.offset, scale * hi + p.offset]
    _within(min(ends), max(ends), v, field)
    return Derived(p.name, p.source, scale, p.offset)
