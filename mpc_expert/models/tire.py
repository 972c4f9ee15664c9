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

__all__ = ["tire_speed", "tire_residuals", "slips", "saturating_denominator"]


def tire_speed(params: TireParams, v_forward):
    """The slip denominator ``|V_x|``, smoothed: ``sqrt(V_x^2 + v_low^2)``."""
    return ca.sqrt(v_forward**2 + params.low_speed_m_s**2)


def tire_residuals(params: TireParams, fx, fy, v_forward, slip_x, slip_y, fmax=None):
    """Eq. (7) as two equality residuals, multiplied through by the slip denominator (N m/s).

    ``v_forward`` is the wheel centre's speed along the heading, ``slip_x``, ``slip_y`` minus the
    contact point's velocity along the heading and lateral axes (``w r - V_x`` and ``-V_y`` for
    a wheel that only spins about its axle; see
    :func:`mpc_expert.models.kinematics.contact_point_velocity`).
    ``F_x sqrt(V^2 + v_low^2) = C_x slip_x`` and ``F_y sqrt(...) = C_y slip_y``, i.e.
    ``F_x = C_x s``, ``F_y = C_y alpha`` with the smoothed slips. With ``fmax`` (``mu F_z``) the
    combined force saturates along the slip direction (:func:`saturating_denominator`).
    """
    den = tire_speed(params, v_forward)
    if fmax is not None:
        den = saturating_denominator(den, (params.cx_N * slip_x) ** 2 + (params.cy_N_per_rad * slip_y) ** 2, fmax)
    return fx * den - params.cx_N * slip_x, fy * den - params.cy_N_per_rad * slip_y


def saturating_denominator(speed, cs_squared, fmax, sqrt=ca.sqrt):
    """The slip denominator of the saturating tire: ``F = C v_slip / den`` with
    ``den = sqrt(V^2 + |C v_slip|^2 / fmax^2)``, ``V`` the smoothed speed, i.e.
    ``F = C s / sqrt(1 + |C s|^2 / fmax^2)``.

    Below the cone ``F = C s`` (Eq. 7); far beyond it ``|F| -> fmax`` along the slip (Eq. 37).
    (A sharper knee, ``(1 + |C s / fmax|^4)^(1/4)``, is closer to the simulator's hard clip but
    its steady turn disagreed with the plan by 6 % at 2.5 rad/s.) ``sqrt``: ``numpy.sqrt`` for
    numbers, casadi's for symbols.
    """
    return sqrt(speed**2 + cs_squared / fmax**2)


def slips(params: TireParams, v_forward, slip_x, slip_y):
    """The smoothed slip ratio and slip angle of Eq. (7): ``slip / sqrt(V_x^2 + v_low^2)``."""
    den = tire_speed(params, v_forward)
    return slip_x / den, slip_y / den
