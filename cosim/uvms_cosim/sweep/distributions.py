"""The distributions a sweep draws a parameter from, each its own type, each turning uniform
numbers in [0, 1) into draws by its inverse CDF (so that a Latin hypercube or a Sobol sequence
keeps its structure in every marginal).

In a spec (a TOML table, `dist` naming the kind):

  { dist = "uniform", low = 3.5, high = 6.5 }
  { dist = "loguniform", low = 5, high = 80 }            (uniform in log; 0 < low)
  { dist = "normal", mean = 0, sigma = 0.0087, truncate = [-0.0175, 0.0175] }
  { dist = "lognormal", median = 0.26, sigma = 0.3, truncate = [0.1, 0.45] }   (sigma of ln x)

`truncate` is optional for the normal and the log-normal: the draw is then the inverse CDF over
the truncated range, F^-1(F(a) + u (F(b) - F(a))), within [a, b].
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Tuple, Union

import numpy as np
from scipy import stats

from .errors import SpecError
from .fields import number


@dataclass(frozen=True)
class Interval:
    low: float
    high: float


@dataclass(frozen=True)
class Uniform:
    low: float
    high: float

    def ppf(self, u: np.ndarray) -> np.ndarray:
        return self.low + u * (self.high - self.low)

    def support(self) -> Tuple[float, float]:
        return self.low, self.high


@dataclass(frozen=True)
class LogUniform:
    low: float
    high: float

    def ppf(self, u: np.ndarray) -> np.ndarray:
        a, b = math.log(self.low), math.log(self.high)
        return np.clip(np.exp(a + u * (b - a)), self.low, self.high)

    def support(self) -> Tuple[float, float]:
        return self.low, self.high


def _truncated_ppf(frozen, truncate: Optional[Interval], u: np.ndarray) -> np.ndarray:
    if truncate is None:
        return frozen.ppf(u)
    lo, hi = frozen.cdf(truncate.low), frozen.cdf(truncate.high)
    return np.clip(frozen.ppf(lo + u * (hi - lo)), truncate.low, truncate.high)


@dataclass(frozen=True)
class Normal:
    mean: float
    sigma: float
    truncate: Optional[Interval] = None

    def frozen(self):
        return stats.norm(loc=self.mean, scale=self.sigma)

    def ppf(self, u: np.ndarray) -> np.ndarray:
        return _truncated_ppf(self.frozen(), self.truncate, u)

    def support(self) -> Tuple[float, float]:
        t = self.truncate
        return (-math.inf, math.inf) if t is None else (t.low, t.high)


@dataclass(frozen=True)
class LogNormal:
    median: float
    sigma: float              # of ln x
    truncate: Optional[Interval] = None

    def frozen(self):
        return stats.lognorm(s=self.sigma, scale=self.median)

    def ppf(self, u: np.ndarray) -> np.ndarray:
        return _truncated_ppf(self.frozen(), self.truncate, u)

    def support(self) -> Tuple[float, float]:
        t = self.truncate
        return (0.0, math.inf) if t is None else (t.low, t.high)


Distribution = Union[Uniform, LogUniform, Normal, LogNormal]

# each kind: its class, its required keys, its optional keys
KINDS: Dict[str, Tuple[type, Tuple[str, ...], Tuple[str, ...]]] = {
    "uniform": (Uniform, ("low", "high"), ()),
    "loguniform": (LogUniform, ("low", "high"), ()),
    "normal": (Normal, ("mean", "sigma"), ("truncate",)),
    "lognormal": (LogNormal, ("median", "sigma"), ("truncate",)),
}


def _interval(value: Any, field: str) -> Interval:
    if not isinstance(value, list) or len(value) != 2:
        raise SpecError(field, f"[low, high], got {value!r}")
    low, high = number(value[0], f"{field}[0]"), number(value[1], f"{field}[1]")
    if not low < high:
        raise SpecError(field, f"low < high, got [{low:g}, {high:g}]")
    return Interval(low, high)


def parse_distribution(table: Mapping[str, Any], field: str) -> Distribution:
    """The distribution of the spec's table at `field` (it has a `dist` key)."""
    kind = table["dist"]
    if kind not in KINDS:
        raise SpecError(f"{field}.dist", f"unknown distribution {kind!r} ({', '.join(KINDS)})")
    cls, required, optional = KINDS[kind]
    for key in table:
        if key != "dist" and key not in required + optional:
            raise SpecError(f"{field}.{key}",
                            f"{kind} takes {', '.join(required + optional)}, not {key}")
    for key in required:
        if key not in table:
            raise SpecError(f"{field}.{key}", f"{kind} needs {key}")
    args = {k: number(table[k], f"{field}.{k}") for k in required}
    if "truncate" in table:
        args["truncate"] = _interval(table["truncate"], f"{field}.truncate")
    dist = cls(**args)
    _check(dist, kind, field)
    return dist


def _check(d: Distribution, kind: str, field: str) -> None:
    if isinstance(d, (Uniform, LogUniform)):
        if not d.low < d.high:
            raise SpecError(f"{field}.high", f"{kind} needs low < high, got {d.low:g}, {d.high:g}")
        if isinstance(d, LogUniform) and d.low <= 0.0:
            raise SpecError(f"{field}.low", f"loguniform needs low > 0, got {d.low:g}")
        return
    if d.sigma <= 0.0:
        raise SpecError(f"{field}.sigma", f"{kind} needs sigma > 0, got {d.sigma:g}")
    if isinstance(d, LogNormal):
        if d.median <= 0.0:
            raise SpecError(f"{field}.median", f"lognormal needs median > 0, got {d.median:g}")
        if d.truncate is not None and d.truncate.low < 0.0:
            raise SpecError(f"{field}.truncate", "lognormal draws are positive: truncate at "
                                                 f"a low >= 0, got {d.truncate.low:g}")
    t = d.truncate
    if t is not None:
        f = d.frozen()
        if not f.cdf(t.high) - f.cdf(t.low) > 1e-12:
            raise SpecError(f"{field}.truncate", f"[{t.low:g}, {t.high:g}] holds no "
                                                 f"probability of this {kind}")
