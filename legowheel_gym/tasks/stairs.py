"""``LegoWheel-Stairs-v0``: climb a flight of steps (paper Fig. 5).

Terrain: ``num_steps`` (4) steps of ``rise_m`` (0.08 m) and ``run_m`` (0.40 m), the first riser
``start_x_m`` (1 m) ahead of the start, then a ``landing_m`` (2 m) landing, ``width_m`` (2 m)
wide. The height scan is on by default.

Success: every wheel centre is on the landing (past its edge by a wheel radius, at landing
height). Reward, command and the other arguments: see :mod:`legowheel_gym.tasks.goal` and
:class:`legowheel_gym.base.LegoWheelEnv`.

Version history: v0, first release (time limit 40 s: the expert stops at every riser and lifts
each wheel, 16 swings in all; 30 s did not fit).
"""

from __future__ import annotations

from typing import Any

from legowheel_gym.tasks.goal import GoalTaskEnv
from legowheel_gym.terrain import Stairs

__all__ = ["StairsEnv"]


class StairsEnv(GoalTaskEnv):
    """The flight of steps; see the module docstring."""

    default_episode_duration_s = 40.0
    default_height_scan = True

    def __init__(
        self,
        start_x_m: float = 1.0,
        rise_m: float = 0.08,
        run_m: float = 0.40,
        num_steps: int = 4,
        landing_m: float = 2.0,
        width_m: float = 2.0,
        target_speed: float = 0.3,
        goal_margin_m: float = 0.8,
        **kwargs: Any,
    ) -> None:
        terrain = Stairs(start_x_m=start_x_m, rise_m=rise_m, run_m=run_m, num_steps=num_steps,
                         landing_m=landing_m, width_m=width_m)
        self._init_goal(target_speed, goal_margin_m)
        task_kwargs = dict(terrain.as_dict(), target_speed=target_speed, goal_margin_m=goal_margin_m)
        task_kwargs.pop("type")
        super().__init__(_terrain=terrain, _task_kwargs=task_kwargs, **kwargs)

    def _done_now(self) -> bool:
        t = self.terrain
        r = self.info.wheel_radius_m
        past, above = t.landing_start_x + r, t.top_height_m + r - 0.03
        return all(x > past and z > above for x, _, z in self._site_xpos[self._wheel_sites].tolist())
