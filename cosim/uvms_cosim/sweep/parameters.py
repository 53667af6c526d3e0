"""The parameters of a spec, each in one of four forms, checked against the FMU's variables:

  kappa = 30.0                                             Fixed
  quantise = { grid = [0, 1] }                             Grid (the grids' Cartesian product)
  floater_mass = { dist = "uniform", low = 3.5, high = 6.5 }   Drawn (`distributions`)
  floater_displacement = { follows = "plant.floater_mass", scale = 0.001, offset = 0.0035 }
                                                           Derived: scale * source + offset

A Derived parameter (a tie) follows a fixed, grid or drawn parameter of the same spec; without
`scale` it keeps the ratio of the two FMU defaults. Values, grids, ranges, truncations and a
tie's image must lie within the variable's declared min/max.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, List, Mapping, Tuple, Union

from .distributions import Distribution, LogNormal, Normal, parse_distribution
from .errors import SpecError
from .fields import number, only, table
from .variables import FMUS, Catalog, Variable

# parameters a case's scenario sets itself, not to be swept
RESERVED = {"controller.mode": "the scenario's methods choose the control law"}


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


def parse_parameters(section: Mapping[str, Any],
                     catalog: Catalog) -> Tuple[Tuple[Parameter, ...], Tuple[str, ...]]:
    """The [parameters] section's parameters (the controller's, then the plant's, each in spec
    order) and the names of those of Integer type."""
    only(section, FMUS, "parameters", "FMU")
    raw: List[Tuple[Parameter, Variable, str]] = []
    for fmu in FMUS:
        group = table(section.get(fmu, {}), f"parameters.{fmu}")
        for var, value in group.items():
            field = f"parameters.{fmu}.{var}"
            v = _variable(fmu, var, field, catalog)
            raw.append((_parameter(f"{fmu}.{var}", v, value, field), v, field))
    by_name = {p.name: (p, v, f) for p, v, f in raw}
    out = []
    for p, v, field in raw:
        if isinstance(p, Derived):
            p = _resolve(p, v, field, by_name)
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
        only(value, ("grid",), field)
        g = value["grid"]
        if not isinstance(g, list) or not g:
            raise SpecError(f"{field}.grid", f"a non-empty list of values, got {g!r}")
        values = tuple(_value(x, v, f"{field}.grid[{i}]") for i, x in enumerate(g))
        for i, x in enumerate(values):
            if x in values[:i]:
                raise SpecError(f"{field}.grid[{i}]", f"{x!r} is on the grid twice")
        return Grid(name, values)
    if "follows" in value:
        only(value, ("follows", "scale", "offset"), field)
        if v.is_integer:
            raise SpecError(f"{field}.follows", f"{name} is an {v.type}: only Real parameters follow")
        src = value["follows"]
        if not isinstance(src, str):
            raise SpecError(f"{field}.follows", f"a parameter's name, got {src!r}")
        scale = number(value["scale"], f"{field}.scale") if "scale" in value else math.nan
        offset = number(value.get("offset", 0.0), f"{field}.offset")
        return Derived(name, src, scale, offset)
    raise SpecError(field, "a number, { grid = [...] }, { dist = ... } or { follows = ... }")


def _resolve(p: Derived, v: Variable, field: str, by_name) -> Derived:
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
