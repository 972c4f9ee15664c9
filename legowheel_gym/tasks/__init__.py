"""The four tasks of the suite, one module each."""

from legowheel_gym.tasks.flat import FlatEnv
from legowheel_gym.tasks.slope import SlopeEnv
from legowheel_gym.tasks.stairs import StairsEnv
from legowheel_gym.tasks.trench import TrenchEnv

__all__ = ["FlatEnv", "SlopeEnv", "TrenchEnv", "StairsEnv"]
