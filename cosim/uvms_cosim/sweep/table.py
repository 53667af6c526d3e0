"""The results table of a sweep: its columns and the Arrow table of a batch of result rows.

Columns: the case's (`plan.CASE_COLUMNS`), every parameter (`controller.<name>`,
`plant.<name>`), every kept metric of every run (`<scenario>.<method>.<metric>`, float64; NaN
for a time that never came, null where the case has no such run or its run failed), every
judged claim (`claim.<id>`, bool; null where the case's scenario entry does not judge it),
`error` (null, or why the case failed: its claims are then false) and `wall_time` [s].
`wall_time` is the one column that differs from one run of the sweep to the next.
"""
from __future__ import annotations

from typing import Any, Dict, List, Mapping, Sequence

import pyarrow as pa

from . import plan
from .metrics import METRICS, column
from .spec import Spec


def metric_columns(spec: Spec) -> List[str]:
    out: Dict[str, None] = {}
    for entry in spec.scenarios:
        for m in entry.methods:
            for metric in spec.metrics:
                if metric in METRICS[entry.scenario]:
                    out[column(entry.scenario, m, metric)] = None
    return list(out)


def claim_columns(spec: Spec) -> List[str]:
    return list(dict.fromkeys(f"claim.{c}" for entry in spec.scenarios for c in entry.claims))


def schema(spec: Spec) -> pa.Schema:
    fields = list(plan.case_schema(spec))
    fields += [pa.field(c, pa.float64()) for c in metric_columns(spec)]
    fields += [pa.field(c, pa.bool_()) for c in claim_columns(spec)]
    fields += [pa.field("error", pa.string()), pa.field("wall_time", pa.float64())]
    return pa.schema(fields)


def to_table(rows: Sequence[Mapping[str, Any]], schema: pa.Schema) -> pa.Table:
    """Rows (dicts, a column absent from a row is null) as a table of `schema`."""
    return pa.Table.from_pylist([dict(r) for r in rows], schema=schema)


def without_wall_time(t: pa.Table) -> pa.Table:
    """The table less its one run-dependent column, for comparing two runs of a sweep."""
    return t.drop_columns(["wall_time"])
