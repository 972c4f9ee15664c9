"""Compiled kernels of the anti-slip control (:mod:`mpc_expert.anti_slip`), wheel by wheel.

The same arithmetic as the NumPy formulas they replace, in the same order (``np.maximum`` and
``np.sign`` keep NumPy's NaN behaviour), so the torques are identical; one call instead of two
dozen ufunc calls on 4-vectors, which took 30-40 us a control tick.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["unplanned_slip_into", "slip_correction_into", "limited_sum_into"]


@njit(cache=True)
def unplanned_slip_into(wheel_speed, planned_speed, forward_speed, radius, min_speed, out):
    """``out`` = each wheel's slip beyond the plan, ``r (w - w_ref) / max(|V_x|, r |w|, r |w_ref|, min_speed)``."""
    for i in range(out.shape[0]):
        rim, planned = radius * wheel_speed[i], radius * planned_speed[i]
        scale = np.maximum(np.maximum(abs(forward_speed[i]), abs(rim)), np.maximum(abs(planned), min_speed))
        out[i] = (rim - planned) / scale


@njit(cache=True)
def slip_correction_into(slip, dt, kp, ki, s_safe, integral, excess, delta):
    """Eq. (35) on each wheel: ``excess`` = ``|s| - s_safe``, ``integral`` (in place) its
    anti-windup integral, ``delta`` = ``-sign(s) (kp excess + ki integral)`` where the excess is
    positive, else 0."""
    for i in range(slip.shape[0]):
        e = abs(slip[i]) - s_safe
        excess[i] = e
        integral[i] = np.maximum(integral[i] + e * dt, 0.0)
        t_slip = kp * e + ki * integral[i] if e > 0.0 else 0.0
        delta[i] = -np.sign(slip[i]) * t_slip


@njit(cache=True)
def limited_sum_into(a, b, limit, out):
    """``out`` = ``a + b`` clipped to ``[-limit, limit]``; returns whether any ``b`` is non-zero."""
    changed = False
    for i in range(out.shape[0]):
        changed = changed or b[i] != 0.0
        out[i] = np.minimum(np.maximum(a[i] + b[i], -limit), limit)
    return changed
