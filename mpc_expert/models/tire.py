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

__all__ = ["tire_speed", "tire_residuals"]


def tire_speed(params: TireParams, v_forward):
    """The slip denominator ``|V_x|``, smoothed: ``sqrt(V_x^2 + v_low^2)``."""
    return ca.sqrt(v_forward**2 + params.low_speed_m_s**2)


def tire_residuals(params: TireParams, fx, fy, v_forward, v_lateral, wheel_speed, radius, fmax=None):
    """Eq. (7) as two equality residuals, multiplied through by the slip denominator (N m/s).

    ``F_x sqrt(V^2 + v_low^2) = C_x (w r - V_x)`` and ``F_y sqrt(...) = -C_y V_y``, i.e.
    ``F_x = C_x s``, ``F_y = C_y alpha`` with the smoothed slips. With ``fmax`` (``mu F_z``) the
    combined force saturates along the slip direction: the denominator gains
    ``|C v_slip|^2 / fmax^2`` and ``F = C s / sqrt(1 + |C s|^2 / fmax^2)``.
    """
    slip_x, slip_y = wheel_speed * radius - v_forward, -v_lateral  # slip velocities
    den2 = tire_speed(params, v_forward) ** 2
    if fmax is not None:
        den2 = den2 + ((params.cx_N * slip_x) ** 2 + (params.cy_N_per_rad * slip_y) ** 2) / fmax**2
    den = ca.sqrt(den2)
    return fx * den - params.cx_N * slip_x, fy * den - params.cy_N_per_rad * slip_y
