"""``LegoWheel-Slope-v0``: drive over a 25-degree hill (paper Fig. 8).

Terrain: a ramp ``up_length_m`` (2.2 m along the incline) up at ``angle_deg`` (25 deg), a level
top of ``top_length_m`` (2 m), a ramp ``down_length_m`` (2.2 m) down; it starts at
``start_x_m`` (1 m) ahead of the start. The paper drives it perception-free, so there is no
height scan by default (``height_scan=True`` adds it).

Success: every wheel centre is past the foot of the down ramp. ``info["max_abs_roll"]`` is
the largest |roll| so far (paper: within 0.0533 rad). Reward, command and the other
arguments: see :mod:`legowheel_gym.tasks.goal` and :class:`legowheel_gym.base.LegoWheelEnv`.

Randomised terrain: ``angle_deg`` and ``friction`` also take a range ``(low, high)``, drawn at
every reset from the episode's seed (:mod:`legowheel_gym.terrain_ranges`), e.g.
``gym.make("LegoWheel-Slope-v0", angle_deg=(10, 25), friction=(0.5, 0.8))``; the ramps keep their
lengths along the incline, so the rise and the hill's length follow the angle.
``info["terrain"]`` and ``info["friction"]``, at reset and every step, report the draw, and
``env.unwrapped.terrain`` is the episode's hill. The angle range must lie within (0, 25] deg
(:attr:`SlopeEnv.range_limits`: the paper's 25 deg is the steepest the expert is documented to
cross, ``docs/paper/fig8_slope.md``), and with either a range, ``tan(angle) <= friction`` for the
steepest angle and the lowest friction (all-wheel drive climbs no steeper). A number is a fixed
value, as without ranges.

Version history: v0, first release; later in v0, ranges of ``angle_deg`` and ``friction``
(numbers behave as before).
"""

from __future__ import annotations

import math
from typing import Any

from legowheel_gym.tasks.goal import GoalTaskEnv
from legowheel_gym.terrain import Slope
from legowheel_gym.terrain_ranges import ranged_terrain

__all__ = ["SlopeEnv"]


class SlopeEnv(GoalTaskEnv):
    """The 25-degree hill, or one drawn per episode from ranges; see the module docstring."""

    default_episode_duration_s = 30.0
    default_height_scan = False
    range_limits = {"angle_deg": (0.0, 25.0)}

    def __init__(
        self,
        angle_deg: float | tuple[float, float] = 25.0,
        up_length_m: float = 2.2,
        top_length_m: float = 2.0,
        down_length_m: float = 2.2,
        start_x_m: float = 1.0,
        width_m: float = 3.0,
        target_speed: float = 0.5,
        goal_margin_m: float = 0.6,
        **kwargs: Any,
    ) -> None:
        dims = dict(angle_deg=angle_deg, up_length_m=up_length_m, top_length_m=top_length_m,
                    down_length_m=down_length_m, start_x_m=start_x_m, width_m=width_m)
        terrain, ranges = ranged_terrain(Slope, self.range_limits, **dims)
        self._init_goal(target_speed, goal_margin_m)
        task_kwargs = dict(terrain.as_dict(), target_speed=target_speed, goal_margin_m=goal_margin_m)
        task_kwargs.pop("type")
        task_kwargs.update({k: dims[k] for k in ranges})  # the ranges as given (pickling, gym.make(env.spec))
        super().__init__(_terrain=terrain, _terrain_ranges=ranges, _task_kwargs=task_kwargs, **kwargs)
        if ranges or self.friction_range is not None:
            steepest = ranges.get("angle_deg", (terrain.angle_deg,) * 2)[1]
            grip = self.friction if self.friction_range is None else self.friction_range[0]
            if math.tan(math.radians(steepest)) > grip:
                raise ValueError(f"angle_deg up to {steepest:g} deg needs friction >= tan(angle) = "
                                 f"{math.tan(math.radians(steepest)):.3f} in every episode, got friction "
                                 f"down to {grip:g}")

    def _done_now(self) -> bool:
        past = self._feature_end_x + self.info.wheel_radius_m
        return all(x > past for x in self._site_xpos[self._wheel_sites, 0].tolist())
