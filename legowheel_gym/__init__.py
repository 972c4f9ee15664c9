"""LegoWheel Gymnasium suite: the skid-steer wheeled-legged vehicle in MuJoCo with slip-aware tires.

Importing the package registers ``LegoWheel-Flat-v0``, ``LegoWheel-Slope-v0``,
``LegoWheel-Trench-v0`` and ``LegoWheel-Stairs-v0``::

    import gymnasium as gym
    import legowheel_gym  # noqa: F401
    env = gym.make("LegoWheel-Trench-v0", control_mode="torque", friction=0.6)

The time limit is ``episode_duration_s * control_freq`` steps, applied by the registered
entry point (:mod:`legowheel_gym.registration`), so that it stays a duration when
``control_freq`` changes.
"""

from __future__ import annotations

from legowheel_gym.base import LegoWheelEnv
from legowheel_gym.registration import ENTRY_POINTS, make_timed, register_all
from legowheel_gym.tasks import FlatEnv, SlopeEnv, StairsEnv, TrenchEnv
from legowheel_gym.terrain import Flat, Slope, Stairs, Terrain, Trench
from legowheel_gym.tire import TireModel, TireParams, tire_step

__version__ = "0.1.0"

__all__ = [
    "LegoWheelEnv", "FlatEnv", "SlopeEnv", "TrenchEnv", "StairsEnv",
    "Terrain", "Flat", "Slope", "Trench", "Stairs",
    "TireParams", "TireModel", "tire_step", "ENV_IDS", "TASK_IDS", "standard_control_freq", "make_timed",
]

ENV_IDS: tuple[str, ...] = tuple(ENTRY_POINTS)
TASK_IDS: dict[str, str] = {"flat": "LegoWheel-Flat-v0", "slope": "LegoWheel-Slope-v0",
                            "trench": "LegoWheel-Trench-v0", "stairs": "LegoWheel-Stairs-v0"}
"""Short task names (as the scripts take them) to environment ids."""


def standard_control_freq(control_mode: str) -> float:
    """The control rate the scripts use per action mode: 50 Hz for PD targets, 500 Hz (the
    paper's WBC rate) for torques."""
    return 500.0 if control_mode == "torque" else 50.0


register_all()
