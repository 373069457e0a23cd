"""Small helpers that validate configuration fields and raise ``ValueError`` naming the field."""

from __future__ import annotations

import math
from collections.abc import Iterable


def require(condition: bool, field: str, message: str) -> None:
    """Raise ``ValueError("<field>: <message>")`` unless ``condition`` holds."""
    if not condition:
        raise ValueError(f"{field}: {message}")


def finite(value: float, field: str) -> None:
    require(isinstance(value, (int, float)) and math.isfinite(value), field, f"must be a finite number, got {value!r}")


def positive(value: float, field: str) -> None:
    finite(value, field)
    require(value > 0, field, f"must be > 0, got {value!r}")


def non_negative(value: float, field: str) -> None:
    finite(value, field)
    require(value >= 0, field, f"must be >= 0, got {value!r}")


def ordered(low: float, high: float, field: str) -> None:
    finite(low, field)
    finite(high, field)
    require(low < high, field, f"low end {low!r} must be below high end {high!r}")


def one_of(value: object, choices: Iterable[object], field: str) -> None:
    choices = tuple(choices)
    require(value in choices, field, f"must be one of {choices}, got {value!r}")
