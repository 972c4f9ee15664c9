"""What the obstacle tasks (slope, trench, stairs) share: drive along +x to a goal past a feature.

Command (``obs["command"]``, 3): goal position relative to the trunk in its heading frame
(``dx``, ``dy``, m) and the target speed (m/s). The goal lies ``goal_margin_m`` past the end of
the terrain feature, on the line y = 0.

Reward terms (rate terms are multiplied by the step ``dt``):

===============  =======  =====================================================================
term             scale    value
===============  =======  =====================================================================
progress         2.0      forward speed along +x, clipped to [-target_speed, target_speed], m/s
lateral          -1.0     ``y^2`` (distance from the centre line), m^2
heading          -0.5     ``yaw^2``
ang_vel_xy       -0.05    ``wx^2 + wy^2`` (trunk frame)
roll             -2.0     ``roll^2`` (pitch is free: the terrain imposes it)
energy           -0.002   mechanical power ``Σ|τ·ω|``, W
action_rate      -0.01    ``|a - a_prev|^2``
termination      -10.0    event: 1 on the step that tips or touches the body down
success          10.0     event: 1 on the step the task is first completed
===============  =======  =====================================================================

``info["success"]`` is latched: once the task is done it stays True for the episode; the
episode goes on to the time limit (``terminated`` is kept for failures).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from legowheel_gym.base import LegoWheelEnv

__all__ = ["GoalTaskEnv"]


class GoalTaskEnv(LegoWheelEnv):
    """Base of the obstacle tasks; subclasses give the terrain and :meth:`_done_now`."""

    default_reward_scales = {
        "progress": 2.0,
        "lateral": -1.0,
        "heading": -0.5,
        "ang_vel_xy": -0.05,
        "roll": -2.0,
        "energy": -0.002,
        "action_rate": -0.01,
        "termination": -10.0,
        "success": 10.0,
    }
    event_terms = ("termination", "success")
    command_size = 3

    def _init_goal(self, target_speed: float, goal_margin_m: float) -> None:
        if not (math.isfinite(target_speed) and target_speed > 0):
            raise ValueError(f"target_speed must be > 0 m/s, got {target_speed!r}")
        if not (math.isfinite(goal_margin_m) and goal_margin_m >= 0):
            raise ValueError(f"goal_margin_m must be >= 0, got {goal_margin_m!r}")
        self.target_speed = float(target_speed)
        self.goal_margin_m = float(goal_margin_m)

    def _bind(self) -> None:
        super()._bind()
        # the terrain is built: its feature (and so the goal) stays where it is until a new terrain
        self._feature_end_x = self.terrain.feature_end_x

    def _terrain_changed(self) -> None:
        super()._terrain_changed()
        self._feature_end_x = self.terrain.feature_end_x

    @property
    def goal_xy(self) -> np.ndarray:
        """World (x, y) of the goal, m."""
        return np.array([self._feature_end_x + self.goal_margin_m, 0.0])

    def _task_reset(self) -> None:
        self._success = False
        self._max_abs_roll = 0.0
        self._flags: dict[str, bool] = {}

    def _task_update(self) -> None:
        roll = self._rpy[0]
        self._max_abs_roll = max(self._max_abs_roll, abs(roll))
        self._update_flags()
        self._success_now = (not self._success) and self._done_now()
        self._success = self._success or self._success_now

    def _update_flags(self) -> None:
        """Latch task-specific flags (e.g. wheel entrapment)."""

    def _done_now(self) -> bool:
        raise NotImplementedError

    def _task_obs(self) -> np.ndarray:
        yaw = self._rpy[2]
        x, y = self._qpos[0:2].tolist()
        dx, dy = self._feature_end_x + self.goal_margin_m - x, 0.0 - y  # goal_xy - (x, y)
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([c * dx + s * dy, -s * dx + c * dy, self.target_speed])

    def _reward_terms(self, action, prev_xy, terminated):
        roll, _, yaw = self._rpy
        x, y = self._qpos[0:2].tolist()
        speed = (x - prev_xy[0]) / self._dt
        wx, wy = self._qvel[3:5].tolist()
        v_max = self.target_speed
        return {
            "progress": float(min(max(speed, -v_max), v_max)),  # np.clip without its wrapper (~2 us)
            "lateral": y**2,
            "heading": yaw**2,
            "ang_vel_xy": wx**2 + wy**2,
            "roll": roll**2,
            "energy": self._step_energy / self._dt,
            "action_rate": self._action_rate(action),
            "termination": float(terminated),
            "success": float(self._success_now),
        }

    def _task_info(self) -> dict[str, Any]:
        return {"success": self._success, "max_abs_roll": self._max_abs_roll,
                "goal_xy": self.goal_xy, **self._flags}

    def _get_task_state(self) -> dict[str, Any]:
        return {"success": self._success, "max_abs_roll": self._max_abs_roll, "flags": dict(self._flags)}

    def _set_task_state(self, state: dict[str, Any]) -> None:
        self._success = bool(state["success"])
        self._max_abs_roll = float(state["max_abs_roll"])
        self._flags = dict(state["flags"])
