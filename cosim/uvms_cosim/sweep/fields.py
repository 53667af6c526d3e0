"""Reading a value of the spec's TOML as what it must be, or SpecError naming its field."""
from __future__ import annotations

import math
from typing import Any, List, Mapping, Optional, Tuple

from .errors import SpecError


def number(value: Any, field: str) -> float:
    """A TOML number (an integer or a float, not a boolean) as a float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(field, f"a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise SpecError(field, f"a finite number, got {value!r}")
    return x


def table(value: Any, field: str) -> Mapping[str, Any]:
    if not isinstance(value, dict):
        raise SpecError(field, f"a table, got {value!r}")
    return value


def only(t: Mapping[str, Any], allowed: Tuple[str, ...], field: str, what: str = "key") -> None:
    """Refuses a key of the table `t` at `field` that is not in `allowed`."""
    for key in t:
        if key not in allowed:
            raise SpecError(f"{field}.{key}", f"unknown {what} ({', '.join(allowed)})")


def integer(value: Any, field: str, low: Optional[int] = None) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise SpecError(field, f"an integer, got {value!r}")
    if low is not None and value < low:
        raise SpecError(field, f"an integer >= {low}, got {value}")
    return value


def boolean(value: Any, field: str) -> bool:
    if not isinstance(value, bool):
        raise SpecError(field, f"true or false, got {value!r}")
    return value


def strings(value: Any, field: str) -> List[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise SpecError(field, f"a list of names, got {value!r}")
    for i, v in enumerate(value):
        if v in value[:i]:
            raise SpecError(f"{field}[{i}]", f"{v!r} is listed twice")
    return value
