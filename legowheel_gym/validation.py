"""Checks shared by the settings dataclasses: a bad value raises ``ValueError`` naming it."""

from __future__ import annotations

import math
from dataclasses import MISSING, fields
from typing import Any

__all__ = ["require_non_negative_numbers", "dataclass_from_dict"]


def require_non_negative_numbers(settings) -> None:
    """Every field of the dataclass instance ``settings`` is a finite number >= 0 (not a bool)."""
    owner = type(settings).__name__
    for f in fields(settings):
        value = getattr(settings, f.name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ValueError(f"{owner}.{f.name} must be a finite number >= 0, got {value!r}")


def dataclass_from_dict(cls, values: Any, what: str):
    """``cls(**values)`` for the dict ``values`` of a dataclass's fields; not a dict, an unknown
    name or a missing required one raises ``ValueError`` that names it (``what``: the settings)."""
    if not isinstance(values, dict):
        raise ValueError(f"{what} must be a dict of settings, got {type(values).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"unknown {what} field(s) {unknown}; known: {sorted(known)}")
    missing = sorted(f.name for f in fields(cls)
                     if f.default is MISSING and f.default_factory is MISSING and f.name not in values)
    if missing:
        raise ValueError(f"{what} lacks the field(s) {missing}")
    return cls(**values)
