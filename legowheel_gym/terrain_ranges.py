"""Randomised terrain per episode: terrain dimensions and friction given as ``(low, high)`` ranges.

A task's terrain keywords (``length_m=`` and ``depth_m=`` of the trench, ``rise_m=`` and ``run_m=``
of the stairs, ``angle_deg=`` of the slope) and the shared ``friction=`` take a number, as
before, or a range ``(low, high)`` (a tuple or a list: ``gym.make`` keywords stay JSON-friendly):

    gym.make("LegoWheel-Trench-v0", length_m=(0.10, 0.18), friction=(0.4, 0.8))

Each range is drawn uniformly at every ``reset``, from a generator spawned from the environment's
``np_random`` (spawning draws nothing from it, as for :mod:`legowheel_gym.perturbations`), so
``reset(seed=...)`` fixes the episode's terrain and the task's own draws (start, heading,
commands) are those of the same seed without ranges. ``info["terrain"]`` (the episode's
``terrain.as_dict()``) and ``info["friction"]``, at reset and every step, report the draw, and
``env.unwrapped.terrain`` is the episode's terrain (the height scan, the success flags and an
expert read it). With numbers only nothing is spawned, ``info`` has neither key and the
environment behaves bit for bit as before ranges existed. Before the first reset the terrain
and the friction are the ranges' midpoints.

A bad range raises ``ValueError`` naming the keyword: not a pair, not finite, ``low > high``,
outside what the task supports (each task's ``range_limits``: the terrains its expert's planner is
documented to cross, ``docs/trajectory_mode.md``), or a terrain the dimensions' own checks refuse
at either end of the ranges.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace
from numbers import Real
from typing import Any

import numpy as np

from legowheel_gym.terrain import Terrain

__all__ = ["Range", "as_range", "ranged_terrain", "sample_terrain"]

Range = tuple[float, float]


def as_range(name: str, value: Any, limits: Range | None = None) -> Range | None:
    """None when ``value`` is a number (a fixed value); else ``value`` as a ``(low, high)`` pair
    of finite floats with ``low <= high``, inside ``limits`` when given (a ValueError naming
    ``name`` otherwise)."""
    if isinstance(value, Real) and not isinstance(value, bool):
        return None
    if isinstance(value, (str, bytes, dict)) or not hasattr(value, "__len__"):
        raise ValueError(f"{name} must be a number or a (low, high) range, got {value!r}")
    if len(value) != 2:
        raise ValueError(f"{name} range must be a (low, high) pair, got {len(value)} values: {value!r}")
    if any(isinstance(v, bool) or not isinstance(v, Real) for v in value):
        raise ValueError(f"{name} range must hold two numbers, got {value!r}")
    low, high = (float(v) for v in value)
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ValueError(f"{name} range must be finite, got {value!r}")
    if low > high:
        raise ValueError(f"{name} range has low > high: {value!r}")
    if limits is not None and not (limits[0] <= low and high <= limits[1]):
        raise ValueError(f"{name} range {value!r} is outside the supported [{limits[0]:g}, {limits[1]:g}]")
    return low, high


def ranged_terrain(cls: type[Terrain], limits: dict[str, Range], **dims: Any) -> tuple[Terrain, dict[str, Range]]:
    """The terrain ``cls(**dims)`` where a dimension may be a range: returns the terrain at the
    ranges' midpoints and the ranges, by dimension, in the dataclass's field order.

    Only the dimensions named in ``limits`` take a range, within their limits; the terrain at
    the ranges' low ends and at their high ends must pass ``cls``'s own checks (a ValueError
    naming the dimension otherwise)."""
    ranges: dict[str, Range] = {}
    for f in fields(cls):
        if f.name not in dims:
            continue
        if f.name in limits:
            r = as_range(f.name, dims[f.name], limits[f.name])
        elif not isinstance(dims[f.name], Real):
            raise ValueError(f"{f.name} takes a number, not a range (the ranged dimensions of "
                             f"{cls.__name__}: {sorted(limits)}), got {dims[f.name]!r}")
        else:
            r = None
        if r is not None:
            ranges[f.name] = r
    for end in (0, 1):  # the dimensions' own checks, at both ends
        cls(**{**dims, **{k: r[end] for k, r in ranges.items()}})
    return cls(**{**dims, **{k: 0.5 * (r[0] + r[1]) for k, r in ranges.items()}}), ranges


def sample_terrain(nominal: Terrain, ranges: dict[str, Range], rng: np.random.Generator) -> Terrain:
    """``nominal`` with each ranged dimension drawn uniformly from its range (in the order of
    ``ranges``, one draw each)."""
    return replace(nominal, **{k: float(rng.uniform(low, high)) for k, (low, high) in ranges.items()})
