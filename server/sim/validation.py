"""Argument checks shared by the simulator's parameter dataclasses."""

from __future__ import annotations

import dataclasses
import math
from typing import Any


def require_non_negative(params: Any) -> None:
    """Raise `ValueError` naming the first field of dataclass `params` that is negative or not
    finite (every field must be a number >= 0)."""
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(
                f"{type(params).__name__}.{f.name} must be >= 0 and finite, got {value}"
            )


def require_fractions(params: Any, names: tuple[str, ...]) -> None:
    """Raise `ValueError` naming the first of the fields `names` of `params` that is not a
    number in [0, 1]."""
    for name in names:
        value = getattr(params, name)
        if not (isinstance(value, int | float) and math.isfinite(value) and 0 <= value <= 1):
            raise ValueError(f"{type(params).__name__}.{name} must be in [0, 1], got {value!r}")
