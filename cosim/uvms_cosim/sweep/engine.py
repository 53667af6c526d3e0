"""Runs a sweep's cases on Dask distributed and keeps the results as Parquet.

The cases (`plan.expand`) are cut into batches of `batch_size` in case order; a task runs one
batch in one worker process (`run_case.run_batch`) and returns its rows as an Arrow table. The
client writes each batch's table as `OUT/parts/batch-NNNNN.parquet`, to a temporary name first
and then renamed, so a part on disk is always whole. A restart with the same OUT runs only the
batches without a part (resume). A worker that dies mid-task leaves nothing: the scheduler gives
its batch to another worker (a task may fail on a dead worker `distributed.scheduler.
allowed-failures` times, 3 by default; one that raises is retried `RETRIES` times). When every
batch has its part, the parts are put together, checked to hold every case exactly once, sorted
by case id and written as `OUT/results.parquet`.

`OUT/sweep.json` records what the parts belong to: the hashes of the plan (every case's values)
and of the spec's other settings (the step, the claims, the metrics), the batch size and the
two FMUs' hashes. A restart whose spec, size, batch size or FMUs differ is refused.

The cluster: a LocalCluster of `workers` processes with one thread each (the FMUs are not
thread-safe to share, and a process each keeps one case's failure to itself), or an existing
scheduler by its address. Its workers must see the FMUs at the same paths and import
`uvms_cosim` (PYTHONPATH=cosim); the results come back to the client, so OUT need only be on
the client's machine.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, List, Mapping, Optional, Sequence, TextIO

import pyarrow as pa
import pyarrow.parquet as pq

from . import plan
from .errors import SweepError
from .run_case import Context, run_batch
from .spec import Spec
from .table import schema

DEFAULT_BATCH_SIZE = 4
RETRIES = 2
FORMAT = 1
MANIFEST, CASES, RESULTS, PARTS = "sweep.json", "cases.parquet", "results.parquet", "parts"


@dataclass(frozen=True)
class Outcome:
    """What a call of `run` did: the batches it ran and skipped, and the final table (None
    while batches are missing)."""
    out: Path
    batches: int
    ran: int
    skipped: int
    table: Optional[pa.Table]

    @property
    def complete(self) -> bool:
        return self.table is not None


def batches(cases: Sequence[Mapping[str, Any]], size: int) -> List[List[Mapping[str, Any]]]:
    return [list(cases[i:i + size]) for i in range(0, len(cases), size)]


def part_path(out: Path, index: int) -> Path:
    return out / PARTS / f"batch-{index:05d}.parquet"


def _sha256_file(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def plan_hash(cases: Sequence[Mapping[str, Any]]) -> str:
    text = json.dumps(list(cases), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def settings_hash(spec: Spec) -> str:
    """What the results depend on besides the cases' values: the step, the scenarios' claims,
    the metrics kept (the spec less its sizes and description)."""
    core = dataclasses.replace(spec, sizes=(), size=None, n=0, description="")
    return hashlib.sha256(repr(core).encode()).hexdigest()


def _write_atomic(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def _prepare(out: Path, spec: Spec, cases, batch_size: Optional[int], ctx: Context,
             spec_path: Optional[str]) -> int:
    """Creates OUT or checks that it holds this sweep; the batch size to use."""
    want = {"format": FORMAT, "plan": plan_hash(cases), "settings": settings_hash(spec),
            "cases": len(cases),
            "controller_fmu": _sha256_file(ctx.controller_fmu),
            "plant_fmu": _sha256_file(ctx.plant_fmu)}
    manifest = out / MANIFEST
    if manifest.is_file():
        have = json.loads(manifest.read_text())
        differ = [k for k in want if have.get(k) != want[k]]
        if differ:
            raise SweepError(f"{out} holds another sweep (not the same {', '.join(differ)}): "
                             "give another --out or remove it")
        size = have["batch_size"]
        if batch_size is not None and batch_size != size:
            raise SweepError(f"{out} was started with batch size {size}, not {batch_size}: "
                             "resume with the same batch size (or none)")
        (out / PARTS).mkdir(exist_ok=True)
        for stale in (out / PARTS).glob(".*.tmp"):
            stale.unlink()
        return size
    size = DEFAULT_BATCH_SIZE if batch_size is None else batch_size
    if size < 1:
        raise SweepError(f"the batch size must be at least 1, got {size}")
    (out / PARTS).mkdir(parents=True, exist_ok=True)
    _write_atomic(plan.table(spec, cases), out / CASES)
    tmp = manifest.with_name(manifest.name + ".tmp")
    tmp.write_text(json.dumps({**want, "batch_size": size, "spec": spec_path,
                               "size": spec.size}, indent=1) + "\n")
    os.replace(tmp, manifest)
    return size


class Progress:
    """A line per finished batch on `stream`: batches and cases done, time so far, ETA."""

    def __init__(self, batches: int, cases: int, stream: Optional[TextIO]):
        self.batches, self.cases, self.stream = batches, cases, stream
        self.done_batches = self.done_cases = 0
        self.start = time.monotonic()

    def update(self, cases: int) -> None:
        self.done_batches += 1
        self.done_cases += cases
        if self.stream is None:
            return
        elapsed = time.monotonic() - self.start
        eta = elapsed / self.done_cases * (self.cases - self.done_cases)
        end = "\r" if self.stream.isatty() and self.done_batches < self.batches else "\n"
        self.stream.write(f"sweep: {self.done_batches}/{self.batches} batches, "
                          f"{self.done_cases}/{self.cases} cases, {elapsed:.0f} s, "
                          f"ETA {eta:.0f} s{end}")
        self.stream.flush()


def _client(workers: Optional[int], scheduler: Optional[str]):
    from dask.distributed import Client, LocalCluster
    if scheduler is not None:
        return Client(scheduler), None
    n = workers if workers is not None else (os.cpu_count() or 1)
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def run(spec: Spec, controller_fmu: str, plant_fmu: str, out, *,
        workers: Optional[int] = None, scheduler: Optional[str] = None,
        batch_size: Optional[int] = None, limit: Optional[int] = None,
        progress: Optional[TextIO] = None, spec_path: Optional[str] = None,
        before_case: Optional[Callable[[Mapping[str, Any]], None]] = None) -> Outcome:
    """Runs the spec's cases missing from `out` and, once none is missing, writes and returns
    the results table. `limit` runs at most that many of the missing batches (then stops);
    `progress` is the stream of the progress lines (None: none); `before_case` is passed to
    the workers' `run_batch` (the tests' fault injection)."""
    if workers is not None and scheduler is not None:
        raise SweepError("--workers sizes a LocalCluster: an existing scheduler has its own "
                         "workers")
    if workers is not None and workers < 1:
        raise SweepError(f"--workers must be at least 1, got {workers}")
    out = Path(out)
    ctx = Context(str(controller_fmu), str(plant_fmu), spec)
    cases = plan.expand(spec)
    size = _prepare(out, spec, cases, batch_size, ctx, spec_path)
    parts = batches(cases, size)
    todo = [i for i in range(len(parts)) if not part_path(out, i).is_file()]
    skipped = len(parts) - len(todo)
    if limit is not None:
        todo = todo[:limit]
    if todo:
        _run_batches(parts, todo, ctx, out, workers, scheduler, before_case, progress,
                     plan_hash(cases))
    if skipped + len(todo) < len(parts):
        return Outcome(out, len(parts), len(todo), skipped, None)
    return Outcome(out, len(parts), len(todo), skipped, assemble(out, spec, cases, len(parts)))


def _run_batches(parts, todo, ctx, out, workers, scheduler, before_case, stream, tag):
    from dask.distributed import as_completed
    client, cluster = _client(workers, scheduler)
    failed: List[str] = []
    progress = Progress(len(todo), sum(len(parts[i]) for i in todo), stream)
    try:
        futures = {client.submit(run_batch, parts[i], ctx, before_case,
                                 key=f"uvms-sweep-{tag[:12]}-batch-{i:05d}",
                                 retries=RETRIES): i for i in todo}
        for future in as_completed(futures):
            i = futures[future]
            try:
                result = future.result()
            except Exception as e:  # the batch failed on every try: the others go on
                failed.append(f"batch {i}: {type(e).__name__}: {e}")
                continue
            want = [c["case_id"] for c in parts[i]]
            if result.column("case_id").to_pylist() != want:
                raise SweepError(f"batch {i} came back with other cases than it was given")
            _write_atomic(result, part_path(out, i))
            progress.update(len(want))
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    if failed:
        raise SweepError(f"{len(failed)} batch(es) failed (the others' parts are kept; a "
                         "restart runs only the missing ones):\n  " + "\n  ".join(failed))


def assemble(out: Path, spec: Spec, cases, n_batches: int) -> pa.Table:
    """The parts put together, every case exactly once, sorted by case id; written as
    OUT/results.parquet."""
    tables = [pq.read_table(part_path(out, i), schema=schema(spec)) for i in range(n_batches)]
    t = pa.concat_tables(tables).sort_by("case_id")
    have = t.column("case_id").to_pylist()
    want = sorted(c["case_id"] for c in cases)
    if have != want:
        doubled = sorted(c for c, k in Counter(have).items() if k > 1)
        missing = sorted(set(want) - set(have))
        raise SweepError(f"the parts of {out} do not hold every case once: doubled "
                         f"{doubled[:5]}, missing {missing[:5]}")
    _write_atomic(t, out / RESULTS)
    return t
