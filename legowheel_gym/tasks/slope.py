"""``LegoWheel-Slope-v0``: drive over a 25-degree hill (paper Fig. 8).

Terrain: a ramp ``up_length_m`` (2.2 m along the incline) up at ``angle_deg`` (25 deg), a level
top of ``top_length_m`` (2 m), a ramp ``down_length_m`` (2.2 m) down; it starts at
``start_x_m`` (1 m) ahead of the start. The paper drives it perception-free, so there is no
height scan by default (``height_scan=True`` adds it).

Success: every wheel centre is past the foot of the down ramp. ``info["max_abs_roll"]`` is
the largest |roll| so far (paper: within 0.0533 rad). Reward, command and the other
arguments: see :mod:`legowheel_gym.tasks.goal` and :class:`legowheel_gym.base.LegoWheelEnv`.

Version history: v0, first release.
"""

from __future__ import annotations

from typing import Any

from legowheel_gym.tasks.goal import GoalTaskEnv
from legowheel_gym.terrain import Slope

__all__ = ["SlopeEnv"]


class SlopeEnv(GoalTaskEnv):
    """The 25-degree hill; see the module docstring."""

    default_episode_duration_s = 30.0
    default_height_scan = False

    def __init__(
        self,
        angle_deg: float = 25.0,
        up_length_m: float = 2.2,
        top_length_m: float = 2.0,
        down_length_m: float = 2.2,
        start_x_m: float = 1.0,
        width_m: float = 3.0,
        target_speed: float = 0.5,
        goal_margin_m: float = 0.6,
        **kwargs: Any,
    ) -> None:
        terrain = Slope(angle_deg=angle_deg, up_length_m=up_length_m, top_length_m=top_length_m,
                        down_length_m=down_length_m, start_x_m=start_x_m, width_m=width_m)
        self._init_goal(target_speed, goal_margin_m)
        task_kwargs = dict(terrain.as_dict(), target_speed=target_speed, goal_margin_m=goal_margin_m)
        task_kwargs.pop("type")
        super().__init__(_terrain=terrain, _task_kwargs=task_kwargs, **kwargs)

    def _done_now(self) -> bool:
        past = self._feature_end_x + self.info.wheel_radius_m
        return all(x > past for x in self._site_xpos[self._wheel_sites, 0].tolist())
