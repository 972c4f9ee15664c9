"""``LegoWheel-Flat-v0``: track random (vx, wz) commands on flat ground (paper Fig. 4).

Command (``obs["command"]``, 2): commanded forward speed ``vx`` (m/s, trunk heading frame) and
yaw rate ``wz`` (rad/s). A new command is drawn every ``command_period_s`` seconds, uniformly
from ``vx_range`` x ``wz_range``; with probability ``zero_command_prob`` it is (0, 0).

Reward terms (``info["reward_<term>"]``; rate terms are multiplied by the step ``dt``):

===================  =======  =================================================================
term                 scale    value
===================  =======  =================================================================
tracking_lin_vel     1.0      ``exp(-((vx - vx*)^2 + vy^2) / tracking_sigma)``
tracking_ang_vel     0.5      ``exp(-(wz - wz*)^2 / tracking_sigma)``
lin_vel_z            -0.5     ``vz^2`` (trunk frame)
ang_vel_xy           -0.05    ``wx^2 + wy^2`` (trunk frame)
orientation          -5.0     squared horizontal components of the trunk's up axis
energy               -0.002   mechanical power ``Σ|τ·ω|``, W
action_rate          -0.01    ``|a - a_prev|^2``
termination          -10.0    event: 1 on the step that tips or touches the body down
===================  =======  =================================================================

Success (``info["success"]``): at the end of the episode (``episode_duration_s``, default 20 s),
the RMS tracking errors over the episode are below ``success_vx_rms`` (m/s) and
``success_wz_rms`` (rad/s) and the episode did not terminate. ``info`` also reports
``command`` (current), ``vx``/``wz`` (measured) and ``rms_vx_error``/``rms_wz_error``.

Arguments: those of :class:`legowheel_gym.base.LegoWheelEnv` and the ones above.

Version history: v0, first release.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from legowheel_gym.base import LegoWheelEnv
from legowheel_gym.terrain import Flat

__all__ = ["FlatEnv"]


class FlatEnv(LegoWheelEnv):
    """Velocity-command tracking on flat ground; see the module docstring."""

    default_reward_scales = {
        "tracking_lin_vel": 1.0,
        "tracking_ang_vel": 0.5,
        "lin_vel_z": -0.5,
        "ang_vel_xy": -0.05,
        "orientation": -5.0,
        "energy": -0.002,
        "action_rate": -0.01,
        "termination": -10.0,
    }
    event_terms = ("termination",)
    default_episode_duration_s = 20.0
    command_size = 2

    def __init__(
        self,
        vx_range: tuple[float, float] = (-1.0, 1.0),
        wz_range: tuple[float, float] = (-2.5, 2.5),
        command_period_s: float = 4.0,
        zero_command_prob: float = 0.1,
        tracking_sigma: float = 0.25,
        success_vx_rms: float = 0.25,
        success_wz_rms: float = 0.5,
        **kwargs: Any,
    ) -> None:
        for name, rng in (("vx_range", vx_range), ("wz_range", wz_range)):
            if len(rng) != 2 or not rng[0] <= rng[1] or not all(map(math.isfinite, rng)):
                raise ValueError(f"{name} must be (low, high) with low <= high, got {rng!r}")
        if not tracking_sigma > 0:
            raise ValueError(f"tracking_sigma must be > 0, got {tracking_sigma!r}")
        if command_period_s <= 0:
            raise ValueError(f"command_period_s must be > 0, got {command_period_s}")
        if not 0 <= zero_command_prob <= 1:
            raise ValueError(f"zero_command_prob must be in [0, 1], got {zero_command_prob}")
        self.vx_range = tuple(float(v) for v in vx_range)
        self.wz_range = tuple(float(v) for v in wz_range)
        self.command_period_s = float(command_period_s)
        self.zero_command_prob = float(zero_command_prob)
        self.tracking_sigma = float(tracking_sigma)
        self.success_vx_rms = float(success_vx_rms)
        self.success_wz_rms = float(success_wz_rms)
        self._command = np.zeros(2)
        task_kwargs = dict(
            vx_range=vx_range, wz_range=wz_range, command_period_s=command_period_s,
            zero_command_prob=zero_command_prob, tracking_sigma=tracking_sigma,
            success_vx_rms=success_vx_rms, success_wz_rms=success_wz_rms,
        )
        super().__init__(_terrain=Flat(), _task_kwargs=task_kwargs, **kwargs)

    # -- command -----------------------------------------------------------------------------
    def set_command(self, vx: float, wz: float, hold: bool = True) -> None:
        """Override the command (e.g. for scripted experiments); ``hold`` stops resampling."""
        self._command = np.array([vx, wz], dtype=float)
        if hold:
            self._next_resample = math.inf

    def _sample_command(self) -> None:
        rng = self.np_random
        if rng.uniform() < self.zero_command_prob:
            self._command = np.zeros(2)
        else:
            self._command = np.array([rng.uniform(*self.vx_range), rng.uniform(*self.wz_range)])

    def _task_reset(self) -> None:
        self._sample_command()
        self._next_resample = self.command_period_s
        self._sq_err = np.zeros(2)
        self._terminated = False
        self._vel_now = self.measured_velocity()

    def _task_update(self) -> None:
        self._vel_now = vx, wz = self.measured_velocity()
        cx, cz = self._command.tolist()
        ex, ez = vx - cx, wz - cz
        sq_err = self._sq_err
        sq_err[0] += ex * ex  # x * x, as numpy squares arrays (pow(x, 2) can differ in the last bit)
        sq_err[1] += ez * ez

    def _task_advance(self) -> None:
        if self._steps * self._dt >= self._next_resample - 1e-9:
            self._sample_command()
            self._next_resample += self.command_period_s

    def measured_velocity(self) -> tuple[float, float]:
        """Forward speed in the heading frame (m/s) and world yaw rate (rad/s) of the trunk."""
        w = self._trunk_xmat.tolist()
        yaw = math.atan2(w[3], w[0])
        v = self._qvel[0:6].tolist()
        vx = math.cos(yaw) * v[0] + math.sin(yaw) * v[1]
        wz = w[6] * v[3] + w[7] * v[4] + w[8] * v[5]  # body angular velocity to world z
        return vx, wz

    def _task_obs(self) -> np.ndarray:
        return self._command.copy()

    def _get_task_state(self) -> dict[str, Any]:
        return {"command": self._command.copy(), "next_resample": self._next_resample,
                "sq_err": self._sq_err.copy(), "terminated": self._terminated}

    def _set_task_state(self, state: dict[str, Any]) -> None:
        self._command = np.array(state["command"], dtype=float)
        self._next_resample = float(state["next_resample"])
        self._sq_err = np.array(state["sq_err"], dtype=float)
        self._terminated = bool(state["terminated"])
        self._vel_now = self.measured_velocity()

    # -- reward and status -------------------------------------------------------------------
    def _reward_terms(self, action, prev_xy, terminated):
        vx, wz = self._vel_now
        yaw = self._rpy[2]
        qx, qy = self._qvel[0:2].tolist()
        cx, cz = self._command.tolist()
        vy = -math.sin(yaw) * qx + math.cos(yaw) * qy
        self._terminated = self._terminated or terminated
        terms = {
            "tracking_lin_vel": math.exp(-((vx - cx) ** 2 + vy**2) / self.tracking_sigma),
            "tracking_ang_vel": math.exp(-((wz - cz) ** 2) / self.tracking_sigma),
        }
        terms.update(self._common_penalties(action))
        terms["termination"] = float(terminated)
        return terms

    def _task_info(self) -> dict[str, Any]:
        n = max(self._steps, 1)
        ex, ez = self._sq_err.tolist()
        rms_vx, rms_wz = math.sqrt(ex / n), math.sqrt(ez / n)
        dt = self._dt
        done = self._steps * dt >= self.episode_duration_s - 0.5 * dt
        vx, wz = self._vel_now
        return {
            "command": self._command.copy(),
            "vx": vx,
            "wz": wz,
            "rms_vx_error": rms_vx,
            "rms_wz_error": rms_wz,
            "success": bool(done and not self._terminated and rms_vx < self.success_vx_rms
                            and rms_wz < self.success_wz_rms),
        }
