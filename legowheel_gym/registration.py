"""The registered environment ids and their entry points.

Each id's entry point is an import string naming a module-level factory
(``"legowheel_gym.registration:make_flat"``, ...), so that ``env.spec`` can be rebuilt in any
process (``gym.make(env.spec)``, ``gym.make_vec(..., vectorization_mode="async")``) and a made
environment pickles.

The factory wraps the task in :class:`gymnasium.wrappers.TimeLimit` of
``episode_duration_s * control_freq`` steps, computed from the constructed environment, so
that the limit stays a duration when ``control_freq`` changes; ``env.spec.max_episode_steps``
reports that count. The registrations themselves carry no step count (one fixed number could
not follow ``control_freq``). ``gym.make(id, max_episode_steps=n)`` adds Gymnasium's own
limit on top, which can shorten an episode but not lengthen it: ``episode_duration_s`` sets
the length.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium.wrappers import TimeLimit

from legowheel_gym.base import LegoWheelEnv
from legowheel_gym.tasks import FlatEnv, SlopeEnv, StairsEnv, TrenchEnv

__all__ = ["ENTRY_POINTS", "make_timed", "make_flat", "make_slope", "make_trench", "make_stairs", "register_all"]


def make_timed(env_cls: type[LegoWheelEnv], **kwargs: Any) -> TimeLimit:
    """Build ``env_cls(**kwargs)`` wrapped in its time limit of ``episode_duration_s * control_freq`` steps."""
    env = env_cls(**kwargs)
    steps = int(round(env.episode_duration_s * env.control_freq))
    return TimeLimit(env, max_episode_steps=steps)


def make_flat(**kwargs: Any) -> TimeLimit:
    """Entry point of ``LegoWheel-Flat-v0``: :class:`FlatEnv` in its time limit."""
    return make_timed(FlatEnv, **kwargs)


def make_slope(**kwargs: Any) -> TimeLimit:
    """Entry point of ``LegoWheel-Slope-v0``: :class:`SlopeEnv` in its time limit."""
    return make_timed(SlopeEnv, **kwargs)


def make_trench(**kwargs: Any) -> TimeLimit:
    """Entry point of ``LegoWheel-Trench-v0``: :class:`TrenchEnv` in its time limit."""
    return make_timed(TrenchEnv, **kwargs)


def make_stairs(**kwargs: Any) -> TimeLimit:
    """Entry point of ``LegoWheel-Stairs-v0``: :class:`StairsEnv` in its time limit."""
    return make_timed(StairsEnv, **kwargs)


ENTRY_POINTS: dict[str, str] = {
    "LegoWheel-Flat-v0": f"{__name__}:make_flat",
    "LegoWheel-Slope-v0": f"{__name__}:make_slope",
    "LegoWheel-Trench-v0": f"{__name__}:make_trench",
    "LegoWheel-Stairs-v0": f"{__name__}:make_stairs",
}
"""Environment id to the import string of its factory."""


def register_all() -> None:
    """Register every id of :data:`ENTRY_POINTS` that Gymnasium does not know yet."""
    for env_id, entry_point in ENTRY_POINTS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=entry_point)
