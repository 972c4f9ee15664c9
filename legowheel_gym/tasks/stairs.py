"""``LegoWheel-Stairs-v0``: climb a flight of steps (paper Fig. 5).

Terrain: ``num_steps`` (4) steps of ``rise_m`` (0.08 m) and ``run_m`` (0.40 m), the first riser
``start_x_m`` (1 m) ahead of the start, then a ``landing_m`` (2 m) landing, ``width_m`` (2 m)
wide. The height scan is on by default.

Success: every wheel centre is on the landing (past its edge by a wheel radius, at landing
height). Reward, command and the other arguments: see :mod:`legowheel_gym.tasks.goal` and
:class:`legowheel_gym.base.LegoWheelEnv`.

Randomised terrain: ``rise_m``, ``run_m`` and ``friction`` also take a range ``(low, high)``,
drawn at every reset from the episode's seed (:mod:`legowheel_gym.terrain_ranges`), e.g.
``gym.make("LegoWheel-Stairs-v0", rise_m=(0.04, 0.06), run_m=(0.40, 0.60))``; ``num_steps`` stays
fixed. ``info["terrain"]`` and ``info["friction"]``, at reset and every step, report the draw,
and ``env.unwrapped.terrain`` is the episode's flight. The ranges must lie within
:attr:`StairsEnv.range_limits`, the stairs the expert is measured to climb
(``docs/trajectory_mode.md``): rise 0.04-0.10 m at any run of 0.35-0.60 m (the planner plans
rises up to 0.12 m, ``docs/plan_limits.md``; the closed loop was run up to 0.10 m:
``docs/robustness``, ``docs/expert_variants``), friction 0.3-0.9. A number is a fixed value,
as without ranges.

Version history: v0, first release (time limit 40 s: the expert stops at every riser and lifts
each wheel, 16 swings in all; 30 s did not fit); later in v0, ranges of ``rise_m``, ``run_m``
and ``friction`` (numbers behave as before); later in v0, rises up to 0.10 m at every run of
0.35-0.60 m (had been 0.06 m, or 0.08 m at a fixed 0.40 m run).
"""

from __future__ import annotations

from typing import Any

from legowheel_gym.tasks.goal import GoalTaskEnv
from legowheel_gym.terrain import Stairs
from legowheel_gym.terrain_ranges import ranged_terrain

__all__ = ["StairsEnv"]


class StairsEnv(GoalTaskEnv):
    """The flight of steps, or one drawn per episode from ranges; see the module docstring."""

    default_episode_duration_s = 40.0
    default_height_scan = True
    range_limits = {"rise_m": (0.04, 0.10), "run_m": (0.35, 0.60), "friction": (0.3, 0.9)}

    def __init__(
        self,
        start_x_m: float = 1.0,
        rise_m: float | tuple[float, float] = 0.08,
        run_m: float | tuple[float, float] = 0.40,
        num_steps: int = 4,
        landing_m: float = 2.0,
        width_m: float = 2.0,
        target_speed: float = 0.3,
        goal_margin_m: float = 0.8,
        **kwargs: Any,
    ) -> None:
        dims = dict(start_x_m=start_x_m, rise_m=rise_m, run_m=run_m, num_steps=num_steps, landing_m=landing_m,
                    width_m=width_m)
        terrain, ranges = ranged_terrain(Stairs, self.range_limits, **dims)
        self._init_goal(target_speed, goal_margin_m)
        task_kwargs = dict(terrain.as_dict(), target_speed=target_speed, goal_margin_m=goal_margin_m)
        task_kwargs.pop("type")
        task_kwargs.update({k: dims[k] for k in ranges})  # the ranges as given (pickling, gym.make(env.spec))
        super().__init__(_terrain=terrain, _terrain_ranges=ranges, _task_kwargs=task_kwargs, **kwargs)

    def _done_now(self) -> bool:
        t = self.terrain
        r = self.info.wheel_radius_m
        past, above = t.landing_start_x + r, t.top_height_m + r - 0.03
        return all(x > past and z > above for x, _, z in self._site_xpos[self._wheel_sites].tolist())
