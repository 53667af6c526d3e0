"""A spec expanded into its cases: one row per (draw, grid point, scenario entry), in that
order (so that a batch of consecutive cases mixes the slow scenarios with the fast ones), every
parameter's value under its FMU's name, a stable id and the case's seed.

The draws: n points in [0, 1)^d for the d drawn parameters (plain Monte Carlo from a numpy
Generator seeded with the spec's seed, or scipy.stats.qmc's scrambled Latin hypercube or Sobol
sequence seeded the same way), each column turned into its parameter's distribution by the
inverse CDF. The grid: the Cartesian product of the grid parameters, in spec order. A parameter
that follows another is computed from that one's value in the same case. Every scenario entry
and every grid point sees the same n draws and the same seeds (common random numbers).

The same spec and seed give the same table, bit for bit.
"""
from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
from typing import Any, Dict, List, Tuple

import numpy as np
import pyarrow as pa
from scipy.stats import qmc

from .spec import Derived, Drawn, Fixed, Grid, Spec

CASE_COLUMNS: Tuple[Tuple[str, pa.DataType], ...] = (
    ("case_id", pa.string()),        # "000012-3fa9c01b2e": the index and a hash of the case
    ("case", pa.int64()),            # the index
    ("sample", pa.int64()),          # the draw (0 .. n-1)
    ("grid_point", pa.int64()),      # the point of the grid (0 without a grid)
    ("scenario_index", pa.int64()),  # the spec's [[scenarios]] entry
    ("scenario", pa.string()),
    ("method", pa.string()),         # the entry's methods, "PI+RR"
    ("realistic", pa.bool_()),
    ("thruster", pa.bool_()),
    ("payload", pa.float64()),
    ("payload_in_model", pa.bool_()),
    ("seed", pa.int64()),            # the plant's imu_seed unless the spec sets plant.imu_seed
)
SEED_LIMIT = 2 ** 31                 # the plant's imu_seed is an Integer in [0, 2^31 - 1]


def unit_samples(spec: Spec) -> np.ndarray:
    """The n x d points in [0, 1)^d of the spec's sampling plan (d drawn parameters)."""
    d, n = len(spec.drawn()), spec.n
    if d == 0:
        return np.empty((n, 0))
    rng = np.random.default_rng(spec.seed)
    if spec.sampling == "monte_carlo":
        return rng.random((n, d))
    if spec.sampling == "lhs":
        return qmc.LatinHypercube(d=d, rng=rng).random(n)
    return qmc.Sobol(d=d, scramble=True, rng=rng).random(n)


def draws(spec: Spec) -> Dict[str, np.ndarray]:
    """Each drawn parameter's n values."""
    u = unit_samples(spec)
    return {p.name: p.dist.ppf(u[:, j]) for j, p in enumerate(spec.drawn())}


def case_seed(seed: int, sample: int) -> int:
    """The seed of draw `sample` of a spec seeded with `seed`."""
    state = np.random.SeedSequence([seed, sample]).generate_state(1, dtype=np.uint32)[0]
    return int(state) % SEED_LIMIT


def _hash(content: Dict[str, Any]) -> str:
    text = json.dumps(content, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:10]


def expand(spec: Spec) -> List[Dict[str, Any]]:
    """The cases of the spec, in case order."""
    drawn = {k: [float(x) for x in v] for k, v in draws(spec).items()}
    grids = spec.grids()
    points = list(itertools.product(*(g.values for g in grids)))
    seeds = [case_seed(spec.seed, i) for i in range(spec.n)]
    total = len(spec.scenarios) * len(points) * spec.n
    width = max(6, len(str(total - 1)))
    cases: List[Dict[str, Any]] = []
    for i in range(spec.n):
        for g_index, point in enumerate(points):
            on_grid = {g.name: x for g, x in zip(grids, point)}
            for s_index, entry in enumerate(spec.scenarios):
                values: Dict[str, Any] = {}
                for p in spec.parameters:
                    if isinstance(p, Fixed):
                        values[p.name] = p.value
                    elif isinstance(p, Grid):
                        values[p.name] = on_grid[p.name]
                    elif isinstance(p, Drawn):
                        values[p.name] = drawn[p.name][i]
                for p in spec.parameters:
                    if isinstance(p, Derived):
                        values[p.name] = p.scale * float(values[p.source]) + p.offset
                values = {p.name: values[p.name] for p in spec.parameters}
                index = len(cases)
                head = {"scenario": dataclasses.asdict(entry), "parameters": values,
                        "seed": seeds[i]}
                cases.append({
                    "case_id": f"{index:0{width}d}-{_hash(head)}", "case": index, "sample": i,
                    "grid_point": g_index, "scenario_index": s_index,
                    "scenario": entry.scenario, "method": entry.method,
                    "realistic": entry.realistic, "thruster": entry.thruster,
                    "payload": entry.payload, "payload_in_model": entry.payload_in_model,
                    "seed": seeds[i], **values})
    return cases


def parameter_columns(spec: Spec) -> Tuple[Tuple[str, pa.DataType], ...]:
    return tuple((p.name, pa.int64() if p.name in spec.integer else pa.float64())
                 for p in spec.parameters)


def case_schema(spec: Spec) -> pa.Schema:
    return pa.schema(list(CASE_COLUMNS + parameter_columns(spec)))


def table(spec: Spec, cases: List[Dict[str, Any]]) -> pa.Table:
    """The cases as an Arrow table."""
    return pa.Table.from_pylist(cases, schema=case_schema(spec))
