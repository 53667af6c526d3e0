"""The sweeps' errors: a refused spec names its TOML field."""
from __future__ import annotations


class SpecError(ValueError):
    """A sweep spec refused before anything runs. `field` is the TOML path of the culprit
    (`parameters.plant.floater_mass.sigma`, `scenarios[1].methods[0]`), `reason` what is wrong
    with it; the message is `field: reason`."""

    def __init__(self, field: str, reason: str):
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


class SweepError(RuntimeError):
    """A sweep that cannot go on: an output folder of another sweep, a lost or doubled case."""
