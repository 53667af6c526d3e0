"""Fault injection for the sweep tests (tests/python/test_sweep.py): a `before_case` hook that
the engine hands to its workers (`engine.run(..., before_case=...)`). It lives in its own module
so that the Dask workers, which share the test process's sys.path, import it by name."""
import os
from typing import Any, Mapping


class CrashOnce:
    """Kills the worker process (os._exit, no cleanup, as a killed worker dies) the first time
    the case `case_id` is about to run, leaving `marker` behind so that the retry runs it."""

    def __init__(self, marker: str, case_id: str):
        self.marker = marker
        self.case_id = case_id

    def __call__(self, case: Mapping[str, Any]) -> None:
        if case["case_id"] == self.case_id and not os.path.exists(self.marker):
            with open(self.marker, "w") as fh:
                fh.write(f"killed the worker {os.getpid()} at {self.case_id}\n")
            os._exit(17)
