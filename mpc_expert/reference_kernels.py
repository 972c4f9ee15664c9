"""Compiled helpers of the MPC's references (:mod:`mpc_expert.reference`).

``np.gradient`` over the horizon's node times was 40 % of the velocity reference's call
(~30 us each, three a call, two calls per MPC tick); :func:`node_gradient` is its arithmetic
for the case the reference uses, in the same order, so the results are identical.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["node_gradient"]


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
