"""Skid-steer kinematics, paper Eq. (8), and the simplified inverse used for references, Eq. (22).

Wheels 1, 3 are the left (LF, LH) and 2, 4 the right (RF, RH), as in :data:`legowheel_gym.robot.LEGS`.
"""

from __future__ import annotations

import math

import numpy as np

from legowheel_gym.tire import TireParams
from mpc_expert.models.tire import saturating_denominator

__all__ = ["skid_steer_velocity", "wheel_speed_reference", "steady_turn"]


def skid_steer_velocity(w, s, radius: float, track: float, beta: float = 0.0):
    """Eq. (8): body ``(V_x, V_y, omega_z)`` from wheel speeds ``w`` (4) and slip ratios ``s`` (4).

    The paper writes ``w (1 - s)`` with the driving slip ``s' = (w r - V) / (w r)``; with this
    project's slip ``s = (w r - V) / |V|`` (Eq. 7, the tire model) the same wheel-centre speed
    is ``w r / (1 + s)`` when driving forwards, which is what is used here.
    """
    left = 0.5 * (w[0] / (1 + s[0]) + w[2] / (1 + s[2]))
    right = 0.5 * (w[1] / (1 + s[1]) + w[3] / (1 + s[3]))
    vx = radius / 2 * (left + right)
    return vx, vx * math.tan(beta), radius * (right - left) / track


def wheel_speed_reference(vx: float, wz: float, radius: float, track: float) -> np.ndarray:
    """Eq. (22): wheel speeds (rad/s, LF, RF, LH, RH) for commanded ``vx`` (m/s) and ``wz`` (rad/s)."""
    left = (2 * vx - wz * track) / (2 * radius)
    right = (2 * vx + wz * track) / (2 * radius)
    return np.array([left, right, left, right])


def steady_turn(contacts_xy: np.ndarray, loads_N: np.ndarray, tire: TireParams, mass_kg: float, radius: float,
                vx: float, wz: float, com_height_m: float = 0.0,
                iterations: int = 60) -> tuple[np.ndarray, float, np.ndarray]:
    """Eq. (8) inverted with the slip of a steady skid-steer turn: wheel speeds and sideslip.

    A skid-steer turn slides every wheel sideways, so Eq. (22)'s no-slip wheel speeds turn the
    vehicle at about half the command (a square footprint: ``b^2 / (a^2 + b^2)``). Here the
    slip ratios and the sideslip ``beta`` of Eq. (8) are those of the MPC's own tire model
    (Eq. 7 saturating at ``mu F_z``, as in :func:`mpc_expert.models.tire.tire_residuals`) in a
    steady turn at ``(vx, wz)``: the left and right rim speeds and the lateral CoM velocity
    ``V_y = V_x tan(beta)`` that make the tire forces supply the centripetal force
    (``sum F_y = m V_x wz``, ``sum F_x = -m V_y wz``) with no yaw moment. Newton's method with
    a finite-difference Jacobian, from Eq. (22).

    Args:
        contacts_xy: (4, 2) contact points relative to the CoM in the heading frame (m).
        loads_N: (4,) static normal forces. tire: :class:`~legowheel_gym.tire.TireParams`.
        com_height_m: the CoM's height over the contacts, for the load transfer.
    Returns:
        ``(w (4,) rad/s, V_y m/s, F (4, 2) N)``: the wheel speeds, the lateral CoM velocity and
        each wheel's longitudinal and lateral tire force in the turn.
    """
    xy = np.asarray(contacts_xy, dtype=float)
    static = np.asarray(loads_N, dtype=float)
    left = np.array([True, False, True, False])
    # load transfer: the tire forces act com_height_m below the CoM, and the normal loads
    # carry their moment (least-norm change, like the static loads)
    transfer = np.linalg.pinv(np.vstack([np.ones(4), xy.T]))

    def forces(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rim = np.where(left, z[0], z[1])
        v_x = vx - wz * xy[:, 1]
        v_y = z[2] + wz * xy[:, 0]
        sx, sy = tire.cx_N * (rim - v_x), tire.cy_N_per_rad * (-v_y)
        loads = static
        for _ in range(3):  # the loads depend on the forces: a few fixed-point passes
            fmax = tire.mu * np.maximum(loads, 1e-3)
            den = saturating_denominator(np.sqrt(v_x**2 + tire.low_speed_m_s**2), sx**2 + sy**2, fmax, np.sqrt)
            fx, fy = sx / den, sy / den
            loads = static + transfer @ np.array([0.0, -com_height_m * fx.sum(), -com_height_m * fy.sum()])
        return fx, fy

    def residual(z: np.ndarray) -> np.ndarray:
        fx, fy = forces(z)
        return np.array([fx.sum() + mass_kg * z[2] * wz, fy.sum() - mass_kg * vx * wz,
                         (xy[:, 0] * fy - xy[:, 1] * fx).sum()]) / static.sum()

    half = 0.5 * (xy[left, 1].mean() - xy[~left, 1].mean())
    z = np.array([vx - wz * half, vx + wz * half, 0.0])
    for _ in range(iterations):
        r0 = residual(z)
        if np.max(np.abs(r0)) < 1e-10:
            break
        J = np.empty((3, 3))
        for k in range(3):
            dz = np.zeros(3)
            dz[k] = 1e-7
            J[:, k] = (residual(z + dz) - r0) / 1e-7
        step = np.linalg.lstsq(J, -r0, rcond=None)[0]
        alpha = min(1.0, 0.2 / max(np.max(np.abs(step)), 1e-12))  # at most 0.2 m/s a step
        while alpha > 1e-4 and np.max(np.abs(residual(z + alpha * step))) >= np.max(np.abs(r0)):
            alpha *= 0.5  # backtrack: the saturated tire makes full steps overshoot
        z = z + alpha * step
    rim = np.where(left, z[0], z[1])
    fx, fy = forces(z)
    return rim / radius, float(z[2]), np.column_stack([fx, fy])
