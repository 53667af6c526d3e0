"""`python -m uvms_cosim sweep SPEC --out DIR`: the command's arguments and its summary."""
from __future__ import annotations

import argparse
import sys
from typing import List

import pyarrow as pa

from . import engine, spec as spec_mod
from .errors import SpecError, SweepError
from .variables import Catalog


def add_parser(sub) -> None:
    sw = sub.add_parser("sweep", help="Monte Carlo and parameter sweeps of the closed loop "
                                      "on Dask (docs/sweeps.md)")
    sw.add_argument("spec", help="the sweep's TOML spec (sweeps/*.toml)")
    sw.add_argument("--out", required=True, help="the sweep's folder (target/sweeps/NAME); "
                                                 "a second run resumes it")
    sw.add_argument("--size", help="one of the spec's [sizes] instead of its n (small: for CI)")
    sw.add_argument("--workers", type=int, help="LocalCluster worker processes "
                                                "(default: one per core)")
    sw.add_argument("--scheduler", help="an existing Dask scheduler, tcp://host:8786, "
                                        "instead of a LocalCluster")
    sw.add_argument("--batch-size", type=int,
                    help=f"cases per task (default {engine.DEFAULT_BATCH_SIZE}; a resumed "
                         "sweep keeps its own)")


def summary(t: pa.Table) -> List[str]:
    """How many cases failed to run and how often each claim held."""
    errors = t.num_rows - t.column("error").null_count
    lines = [f"{t.num_rows} cases, {errors} failed to run"]
    for name in t.column_names:
        if name.startswith("claim."):
            values = [v for v in t.column(name).to_pylist() if v is not None]
            lines.append(f"  {name[len('claim.'):]}: holds in {sum(values)} of {len(values)}")
    return lines


def main(args: argparse.Namespace) -> int:
    try:
        catalog = Catalog.from_fmus(args.controller, args.plant)
        spec = spec_mod.load(args.spec, catalog, args.size)
        outcome = engine.run(spec, args.controller, args.plant, args.out,
                             workers=args.workers, scheduler=args.scheduler,
                             batch_size=args.batch_size, spec_path=args.spec,
                             progress=sys.stderr)
    except SpecError as e:
        print(f"error: {args.spec}: {e}", file=sys.stderr)
        return 2
    except SweepError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"ran {outcome.ran} batches, {outcome.skipped} already done; "
          f"wrote {outcome.out / engine.RESULTS}")
    print("\n".join(summary(outcome.table)))
    return 0
