"""Wheel rotational dynamics, paper Eq. (6): ``(T_i - I_w a_i) / r_w = (tR_w lambda_i)_1``.

The right side is the ground force along the wheel heading. Written as a residual (zero when
satisfied) because the MPC enforces it as a state-input equality.
"""

from __future__ import annotations

from mpc_expert.params import VehicleParams

__all__ = ["wheel_dynamics_residual"]


def wheel_dynamics_residual(params: VehicleParams, torque, accel, f_longitudinal):
    """Eq. (6) residual, N: ``(T - I_w a) / r_w - F_x``."""
    return (torque - params.wheel_inertia * accel) / params.wheel_radius - f_longitudinal
