"""Skid-steer kinematics, paper Eq. (8), and the simplified inverse used for references, Eq. (22).

Wheels 1, 3 are the left (LF, LH) and 2, 4 the right (RF, RH), as in :data:`legowheel_gym.robot.LEGS`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["skid_steer_velocity", "wheel_speed_reference"]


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
