"""``LegoWheel-Trench-v0``: cross a ditch as long as the wheel diameter (paper Fig. 7).

Terrain: a trench ``length_m`` (0.15 m) long in the driving direction and ``depth_m`` (0.2 m)
deep, across the whole ground, its near edge ``start_x_m`` (1 m) ahead of the start. A wheel
that rolls into it drops in whole: it has to be lifted over (the paper's trajectory mode).
The height scan is on by default.

Randomised terrain: ``length_m``, ``depth_m`` and ``friction`` also take a range ``(low, high)``,
drawn at every reset from the episode's seed (:mod:`legowheel_gym.terrain_ranges`), e.g.
``gym.make("LegoWheel-Trench-v0", length_m=(0.10, 0.18), friction=(0.4, 0.8))``;
``info["terrain"]`` (the trench's dimensions) and ``info["friction"]``, at reset and every step,
report the draw, and ``env.unwrapped.terrain`` is the episode's trench. The ranges must lie within :attr:`TrenchEnv.range_limits`, what the expert's
planner is documented to cross (``docs/trajectory_mode.md``, ``docs/expert_variants``): length
0.10-0.18 m (0.185 m fails on leg reach), depth 0.20-0.40 m, friction 0.3-0.9. A number is a
fixed value, as without ranges (any positive length and depth).

Flags in ``info``: ``entrapped`` (latched) is set when a wheel centre over the trench sinks more
than ``entrapment_depth_m`` (3 cm) below its rolling height on the edges; ``crossed`` when every
wheel centre is past the far edge by a wheel radius. Success: crossed and never entrapped.
Reward, command and the other arguments: see :mod:`legowheel_gym.tasks.goal` and
:class:`legowheel_gym.base.LegoWheelEnv`.

Version history: v0, first release; later in v0, ranges of ``length_m``, ``depth_m`` and
``friction`` (numbers behave as before).
"""

from __future__ import annotations

from typing import Any

from legowheel_gym.tasks.goal import GoalTaskEnv
from legowheel_gym.terrain import Trench
from legowheel_gym.terrain_ranges import ranged_terrain

__all__ = ["TrenchEnv"]


class TrenchEnv(GoalTaskEnv):
    """The 0.15 m trench, or one drawn per episode from ranges; see the module docstring."""

    default_episode_duration_s = 20.0
    default_height_scan = True
    range_limits = {"length_m": (0.10, 0.18), "depth_m": (0.20, 0.40), "friction": (0.3, 0.9)}

    def __init__(
        self,
        start_x_m: float = 1.0,
        length_m: float | tuple[float, float] = 0.15,
        depth_m: float | tuple[float, float] = 0.20,
        entrapment_depth_m: float = 0.03,
        target_speed: float = 0.3,
        goal_margin_m: float = 1.0,
        **kwargs: Any,
    ) -> None:
        terrain, ranges = ranged_terrain(Trench, self.range_limits, start_x_m=start_x_m, length_m=length_m,
                                         depth_m=depth_m)
        if not entrapment_depth_m > 0:
            raise ValueError(f"entrapment_depth_m must be > 0, got {entrapment_depth_m!r}")
        self.entrapment_depth_m = float(entrapment_depth_m)
        self._init_goal(target_speed, goal_margin_m)
        task_kwargs = dict(start_x_m=start_x_m, length_m=length_m, depth_m=depth_m,
                           entrapment_depth_m=entrapment_depth_m, target_speed=target_speed,
                           goal_margin_m=goal_margin_m)
        super().__init__(_terrain=terrain, _terrain_ranges=ranges, _task_kwargs=task_kwargs, **kwargs)

    def _task_reset(self) -> None:
        super()._task_reset()
        self._flags = {"entrapped": False, "crossed": False}

    def _update_flags(self) -> None:
        t, r = self.terrain, self.info.wheel_radius_m
        x0, x1, sunk = t.start_x_m, t.start_x_m + t.length_m, r - self.entrapment_depth_m
        crossed = True
        for x, _, z in self._site_xpos[self._wheel_sites].tolist():
            if x0 < x < x1 and z < sunk:
                self._flags["entrapped"] = True
            crossed = crossed and x > x1 + r
        if crossed:
            self._flags["crossed"] = True

    def _done_now(self) -> bool:
        return self._flags["crossed"] and not self._flags["entrapped"]
