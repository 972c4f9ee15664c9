"""Compiled helpers of the MPC's references (:mod:`mpc_expert.reference`).

``np.gradient`` over the horizon's node times was 40 % of the velocity reference's call
(~30 us each, three a call, two calls per MPC tick); :func:`node_gradient` is its arithmetic
for the case the reference uses, in the same order, so the results are identical. Likewise
:func:`sliding_tire_inputs`, the sliding tire's input reference (two dozen ufunc calls on
small arrays, ~35 us), and :func:`all_constant` (three ``np.ptp``, ~10 us).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["node_gradient", "sliding_tire_inputs", "all_constant"]


@njit(cache=True)
def node_gradient(f, t):
    """``np.gradient(f, t, axis=0)`` for ``f`` (n, m) at coordinates ``t`` (n >= 2): central
    differences inside (numpy's formula for uneven spacing unless every spacing is equal) and
    one-sided ones at the ends (``edge_order=1``)."""
    n = t.shape[0]
    out = np.empty(f.shape)
    dx = np.empty(n - 1)
    for k in range(n - 1):
        dx[k] = t[k + 1] - t[k]
    uniform = True
    for k in range(1, n - 1):
        uniform = uniform and dx[k] == dx[0]
    for k in range(1, n - 1):
        if uniform:
            for j in range(f.shape[1]):
                out[k, j] = (f[k + 1, j] - f[k - 1, j]) / (2.0 * dx[0])
        else:
            dx1, dx2 = dx[k - 1], dx[k]
            a = -dx2 / (dx1 * (dx1 + dx2))
            b = (dx2 - dx1) / (dx1 * dx2)
            c = dx1 / (dx2 * (dx1 + dx2))
            for j in range(f.shape[1]):
                out[k, j] = a * f[k - 1, j] + b * f[k, j] + c * f[k + 1, j]
    for j in range(f.shape[1]):
        out[0, j] = (f[1, j] - f[0, j]) / dx[0]
        out[n - 1, j] = (f[n - 1, j] - f[n - 2, j]) / dx[n - 2]
    return out


@njit(cache=True)
def all_constant(a, b, c):
    """Whether each of the 1-d ``a, b, c`` has ``np.ptp(x) == 0`` (max - min: False with a NaN or
    an infinity, as there)."""
    return _ptp_is_zero(a) and _ptp_is_zero(b) and _ptp_is_zero(c)


@njit(cache=True)
def _ptp_is_zero(x):
    lo, hi = x[0], x[0]
    for v in x:
        if v != v:
            return False
        lo, hi = min(lo, v), max(hi, v)
    return hi - lo == 0


@njit(cache=True)
def sliding_tire_inputs(f, w, t, vk, wk, full, c, s, total_mass, yaw_inertia, yaw_side, radius, wheel_inertia, ur,
                        lam_x, lam_y, acc, torque):
    """The velocity reference's inputs of the sliding tire into ``ur`` (n x 28), from the steady
    turns' tire forces ``f`` (n x 4 x 2, heading frame) and wheel speeds ``w`` (n x 4) at the node
    times ``t``, the node commands ``vk, wk``, the all-stance flags ``full`` (n, 0/1) and the
    reference yaw's ``c, s`` (cos, sin from numpy): ``m a / 4`` and ``I_zz alpha`` on the
    longitudinal forces, rotated to world; the wheels' accelerations; Eq. (6)'s torques.
    ``lam_x, lam_y, acc, torque``: the first column of each (4 wheels apart: 3, 3, 1, 1).
    The arithmetic of the NumPy expressions it replaces, in their order."""
    n = t.shape[0]
    if n > 1:
        accel = node_gradient(vk.reshape(n, 1), t)
        yaw_accel = node_gradient(wk.reshape(n, 1), t)
        wheel_acc = node_gradient(w, t)
    else:
        accel, yaw_accel, wheel_acc = np.zeros((n, 1)), np.zeros((n, 1)), np.zeros(w.shape)
    for k in range(n):
        a = total_mass * accel[k, 0] / 4
        b = yaw_inertia * yaw_accel[k, 0]
        for i in range(4):
            fx = f[k, i, 0] + a + b * yaw_side[i]
            fy = f[k, i, 1]
            ur[k, lam_x + 3 * i] = full[k] * (c[k] * fx - s[k] * fy)
            ur[k, lam_y + 3 * i] = full[k] * (s[k] * fx + c[k] * fy)
            ur[k, acc + i] = wheel_acc[k, i]
            ur[k, torque + i] = full[k] * radius * fx + wheel_inertia * wheel_acc[k, i]
