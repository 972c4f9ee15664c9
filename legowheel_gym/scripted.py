"""A scripted driving policy: open-loop skid steering from the command (the paper's Eq. 22).

A baseline: in ``"pd"`` mode it holds the
standing posture and sets the wheel speeds of the inverse skid-steer kinematics,

    w_left  = (2 vx - wz B) / (2 r_w),     w_right = (2 vx + wz B) / (2 r_w),

from the command in the observation. It ignores slip, so it under-turns on real tires: the
gap between commanded and measured yaw rate is the tire model at work.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from legowheel_gym.base import LegoWheelEnv

__all__ = ["SkidSteerDriver"]


class SkidSteerDriver:
    """SB3-style policy (``predict``) for any LegoWheel env in ``"pd"`` mode.

    Args:
        env: the environment (wrapped or not); it must use ``control_mode="pd"``.
        speed: forward speed (m/s) for goal tasks, whose command carries no yaw rate; a yaw
            rate ``heading_gain * (bearing to goal)`` steers towards the goal.
    """

    def __init__(self, env: Any, speed: float | None = None, heading_gain: float = 1.5) -> None:
        u: LegoWheelEnv = env.unwrapped
        if u.control_mode != "pd":
            raise ValueError("SkidSteerDriver drives wheel-speed targets: use control_mode='pd'")
        self.env = u
        self.speed = speed
        self.heading_gain = heading_gain
        self.command = u.obs_layout["command"]

    def wheel_speeds(self, vx: float, wz: float) -> np.ndarray:
        """Eq. (22): wheel speeds (rad/s) for LF, RF, LH, RH."""
        B, r = self.env.info.track_width_m, self.env.info.wheel_radius_m
        left = (2 * vx - wz * B) / (2 * r)
        right = (2 * vx + wz * B) / (2 * r)
        return np.array([left, right, left, right])

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Action for one observation (SB3 signature; ``state`` is passed through)."""
        cmd = np.asarray(obs, dtype=float)[self.command]
        if cmd.size == 2:
            vx, wz = cmd
        else:  # goal tasks: (dx, dy, target speed) in the heading frame
            dx, dy, target = cmd
            vx = self.speed if self.speed is not None else target
            wz = self.heading_gain * float(np.arctan2(dy, max(dx, 1e-3)))
        action = np.zeros(self.env.model.nu, dtype=np.float32)
        action[-4:] = np.clip(self.wheel_speeds(vx, wz) / self.env.max_wheel_speed, -1, 1)
        return action, state
