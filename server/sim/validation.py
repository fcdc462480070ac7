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
