"""Anti-slip control, the paper's Eq. (35): a PI law on each wheel's slip above a safe level.

``T_slip = K_p (s - s_safe) + K_i ∫ (s - s_safe) dt`` is taken off the wheel's torque (in the
direction that reduces the slip) while the slip is above ``s_safe``. On a skid-steer vehicle
the slip it acts on is the slip *the plan did not ask for*:

    s = r (w - w_ref) / max(|V_x|, r |w|, r |w_ref|, min_speed)

with ``w_ref`` the wheel speed the controller means (the command's steady wheel speeds when the
MPC drives: its plan starts at the measured state, so a spinning wheel is in the plan too; else
the WBC's wheel-speed target) and ``V_x`` the wheel centre's measured speed along its heading. Only
wheels in stance are corrected. Anchored to the command, a wheel rolling through a planned speed
change is off its anchor too (behind it while speeding up, ahead of it while slowing down), so
there the expert corrects only slip in the direction of the wheel's torque: a wheel spun ahead
by a driving torque, or dragged behind by a braking one. A skid-steer turn slides every wheel (the measured slip ratio
of a steady 2.5 rad/s spot turn is about 0.48 on every wheel, and 0.2-0.72 at 0.5 m/s and
1 rad/s), and the MPC plans that slide; a law on the plain slip ratio fought every turn. A wheel
that spins up beyond its planned speed (a floor more slippery than the model's, a disturbance)
is brought back; a planned slide is left alone. The denominator bounds ``s`` to [-2, 2] and
keeps it defined at standstill.

The integral has anti-windup: it integrates the excess above ``s_safe`` and never goes below
zero, so it unwinds as soon as the wheel is back below ``s_safe``.

Measured (``LegoWheel-Flat-v0``, torque mode at 500 Hz, a 1.5 m/s step at 0.5 s, 3 s, the MPC
planning for mu = 0.5 on a floor of mu = 0.2, seeds 0 and 1; ``tests/test_anti_slip.py``):

=============================  =================  ==============
                               without            with (default)
=============================  =================  ==============
fastest rim speed, m/s         5.11, 5.06         2.81, 2.81
top speed, m/s                 1.99, 2.01         1.49, 1.49
speed over the last 0.5 s      1.43, 1.42         1.49, 1.49
last tick above ``s_safe``, s  3.0, 3.0 (always)  1.24, 1.23
=============================  =================  ==============

Where model and floor agree it barely acts: the 2.5 rad/s spot turn holds 2.498 rad/s either
way, a 1 m/s step settles at 0.998 instead of 1.003 m/s, a 0.5 m/s / 1 rad/s turn at 0.995
instead of 0.998 rad/s (kp = 1, ki = 5 left the ice case at 1.66 m/s with 3.35 m/s rim speed).
Fig. 9's 0.8 m/s step rises to 90 % in 0.216 s with the law and 0.220 s without; acting on slip
of either sign it pushed the planned-rolling wheels by up to 2.1 N m each and the step rose in
0.184 s against 0.216 s without it (``tests/test_anti_slip.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from legowheel_gym.validation import require_non_negative_numbers
from mpc_expert.anti_slip_kernels import limited_sum_into, slip_correction_into, unplanned_slip_into

__all__ = ["AntiSlipGains", "AntiSlip", "unplanned_slip"]


@dataclass(frozen=True)
class AntiSlipGains:
    """Settings of Eq. (35).

    Attributes:
        kp: N m per unit of slip ratio above ``s_safe``.
        ki: N m per (unit slip ratio x s) of integrated excess.
        s_safe: the slip ratio (beyond the target's) at which the law starts acting (paper: 30 %).
        min_speed: m/s, the floor of the slip ratio's denominator.
    """

    kp: float = 3.0
    ki: float = 30.0
    s_safe: float = 0.3
    min_speed: float = 0.1

    def __post_init__(self) -> None:
        require_non_negative_numbers(self)
        if not 0.0 < self.s_safe < 1.0:
            raise ValueError(f"AntiSlipGains.s_safe must be in (0, 1), got {self.s_safe!r}")
        if self.min_speed <= 0.0:
            raise ValueError(f"AntiSlipGains.min_speed must be > 0, got {self.min_speed!r}")


def unplanned_slip(wheel_speed: np.ndarray, planned_speed: np.ndarray, forward_speed: np.ndarray, radius: float,
                   min_speed: float) -> np.ndarray:
    """Each wheel's slip beyond the plan (see the module docstring), from its measured and
    planned spin (rad/s) and its centre's measured speed along the heading (m/s)."""
    wheel_speed = np.asarray(wheel_speed, dtype=float)
    out = np.empty(wheel_speed.shape)
    unplanned_slip_into(wheel_speed, np.asarray(planned_speed, dtype=float), np.asarray(forward_speed, dtype=float),
                        float(radius), float(min_speed), out)
    return out


class AntiSlip:
    """Eq. (35) on every wheel; :meth:`apply` corrects the wheel torques of one control tick."""

    def __init__(self, gains: AntiSlipGains | None = None, wheels: int = 4) -> None:
        self.gains = gains or AntiSlipGains()
        self.integral = np.zeros(wheels)
        self.active_ticks = 0  # ticks in which the law changed at least one wheel's torque
        self.last_excess = np.zeros(wheels)

    def reset(self) -> None:
        """Forget the integral (an episode start)."""
        self.integral[:] = 0.0
        self.last_excess[:] = 0.0

    def correction(self, slip: np.ndarray, dt: float) -> np.ndarray:
        """The torque (N m) to add to each wheel: ``-sign(s) T_slip``, for the unplanned slip ``s``."""
        g = self.gains
        slip = np.asarray(slip, dtype=float)
        # new arrays each tick: a caller may keep last_excess or integral
        self.last_excess, self.integral, delta = np.empty(slip.shape), self.integral.copy(), np.empty(slip.shape)
        # only while a wheel is above s_safe (below, the integral unwinds without acting: acting
        # on it there flipped its full torque with every sign change of a small slip)
        slip_correction_into(slip, float(dt), g.kp, g.ki, g.s_safe, self.integral, self.last_excess, delta)
        return delta

    def apply(self, wheel_torque: np.ndarray, slip: np.ndarray, dt: float, torque_limit: float) -> np.ndarray:
        """``wheel_torque`` with Eq. (35)'s correction for the unplanned slip, within the motors' limit."""
        delta = self.correction(slip, dt)
        out = np.empty(delta.shape)
        if limited_sum_into(np.asarray(wheel_torque, dtype=float), delta, float(torque_limit), out):
            self.active_ticks += 1
        return out
