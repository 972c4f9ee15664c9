"""LegoWheel Gymnasium suite: the skid-steer wheeled-legged vehicle in MuJoCo with slip-aware tires.

Importing the package registers ``LegoWheel-Flat-v0``, ``LegoWheel-Slope-v0``,
``LegoWheel-Trench-v0`` and ``LegoWheel-Stairs-v0``::

    import gymnasium as gym
    import legowheel_gym  # noqa: F401
    env = gym.make("LegoWheel-Trench-v0", control_mode="torque", friction=0.6)

The time limit is ``episode_duration_s * control_freq`` steps, applied by the registered
entry point, so that it stays a duration when ``control_freq`` changes.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from gymnasium.wrappers import TimeLimit

from legowheel_gym.base import LegoWheelEnv
from legowheel_gym.tasks import FlatEnv, SlopeEnv, StairsEnv, TrenchEnv
from legowheel_gym.terrain import Flat, Slope, Stairs, Terrain, Trench
from legowheel_gym.tire import TireModel, TireParams, tire_step

__version__ = "0.1.0"

__all__ = [
    "LegoWheelEnv", "FlatEnv", "SlopeEnv", "TrenchEnv", "StairsEnv",
    "Terrain", "Flat", "Slope", "Trench", "Stairs",
    "TireParams", "TireModel", "tire_step", "ENV_IDS", "TASK_IDS", "standard_control_freq", "make_timed",
]

_TASKS: dict[str, type[LegoWheelEnv]] = {
    "LegoWheel-Flat-v0": FlatEnv,
    "LegoWheel-Slope-v0": SlopeEnv,
    "LegoWheel-Trench-v0": TrenchEnv,
    "LegoWheel-Stairs-v0": StairsEnv,
}
ENV_IDS: tuple[str, ...] = tuple(_TASKS)
TASK_IDS: dict[str, str] = {"flat": "LegoWheel-Flat-v0", "slope": "LegoWheel-Slope-v0",
                            "trench": "LegoWheel-Trench-v0", "stairs": "LegoWheel-Stairs-v0"}
"""Short task names (as the scripts take them) to environment ids."""


def standard_control_freq(control_mode: str) -> float:
    """The control rate the scripts use per action mode: 50 Hz for PD targets, 500 Hz (the
    paper's WBC rate) for torques."""
    return 500.0 if control_mode == "torque" else 50.0


def make_timed(env_cls: type[LegoWheelEnv], **kwargs: Any) -> gym.Env:
    """Build ``env_cls(**kwargs)`` wrapped in its time limit (the registered entry point)."""
    env = env_cls(**kwargs)
    steps = int(round(env.episode_duration_s * env.control_freq))
    return TimeLimit(env, max_episode_steps=steps)


def _entry(env_cls: type[LegoWheelEnv]):
    def make(**kwargs: Any) -> gym.Env:
        return make_timed(env_cls, **kwargs)

    make.__name__ = f"make_{env_cls.__name__}"
    return make


for _id, _cls in _TASKS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_entry(_cls))
