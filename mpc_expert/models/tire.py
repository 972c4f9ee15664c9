"""Tire forces from slip, paper Eq. (7): ``F_x = C_x s``, ``F_y = C_y alpha``.

The same physics and parameters as the simulator (:mod:`legowheel_gym.tire`) in steady
state: ``s = (w r - V_x) / |V_x|``, ``alpha = -V_y / |V_x|``. The simulator regularises the
division by ``|V_x|`` with a relaxation length (a state); the MPC uses the same steady-state
slip with ``|V_x|`` smoothed to ``sqrt(V_x^2 + v_low^2)``, ``v_low`` being the simulator's
low-speed blend (0.1 m/s), so that the equality is smooth and defined at standstill.
"""

from __future__ import annotations

import casadi as ca

from legowheel_gym.tire import TireParams

__all__ = ["tire_speed", "slip", "tire_forces"]


def tire_speed(params: TireParams, v_forward):
    """The slip denominator ``|V_x|``, smoothed: ``sqrt(V_x^2 + v_low^2)``."""
    return ca.sqrt(v_forward**2 + params.low_speed_m_s**2)


def slip(params: TireParams, v_forward, v_lateral, wheel_speed, radius):
    """Regularised slip ratio ``s`` and slip angle ``alpha`` (Eq. 7's arguments)."""
    speed = tire_speed(params, v_forward)
    return (wheel_speed * radius - v_forward) / speed, -v_lateral / speed


def tire_forces(params: TireParams, v_forward, v_lateral, wheel_speed, radius):
    """Eq. (7): longitudinal and lateral tire force in the wheel heading frame, N."""
    s, alpha = slip(params, v_forward, v_lateral, wheel_speed, radius)
    return params.cx_N * s, params.cy_N_per_rad * alpha
