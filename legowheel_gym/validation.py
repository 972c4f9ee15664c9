"""Checks shared by the settings dataclasses: a bad value raises ``ValueError`` naming it."""

from __future__ import annotations

import math
from dataclasses import fields

__all__ = ["require_non_negative_numbers"]


def require_non_negative_numbers(settings) -> None:
    """Every field of the dataclass instance ``settings`` is a finite number >= 0 (not a bool)."""
    owner = type(settings).__name__
    for f in fields(settings):
        value = getattr(settings, f.name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ValueError(f"{owner}.{f.name} must be a finite number >= 0, got {value!r}")
