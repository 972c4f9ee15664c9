"""Compiled kernels of the SQP (:mod:`mpc_expert.solver`): the LQ step (per node the stage-cost
expansion with the barriers' Gauss-Newton Hessians, the projection of the active equalities
onto the null space of their input Jacobian; then the Riccati recursion and the rollout) and
the line search's cost and constraint violations; and the warm start's interpolation.

The node derivatives come as casadi writes them (column-major): node ``k``'s Jacobian ``J``
(``rows x cols``) is the C-order block ``Jt[k] = J^T`` (``cols x rows``), so ``Jt[k].T`` is
``J`` without a copy. Affine maps carry their offset as a last column (``[Kc | kc]`` acts on
``[dx, 1]``), so that one product does both.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["householder_basis", "interpolate_rows", "lower_triangular_solve", "lu_solve", "lq_step", "project_node",
           "relaxed_barriers", "riccati_step", "rollout", "tracking_cost_and_violations"]


@njit(cache=True)
def householder_basis(Mt, Qt, R):
    """Householder QR of ``M = Mt^T`` (``n x m``, ``m <= n``; LAPACK's ``geqrf`` and ``orgqr``
    conventions, as ``np.linalg.qr(M, mode="complete")``): writes the orthogonal factor
    transposed, ``Qt = Q^T`` (``n x n``; rows ``:m`` span the columns of ``M``, rows ``m:`` are an
    orthonormal basis of their complement), and the upper factor ``R`` (``m x m``,
    ``M = Q[:, :m] R``). ``Mt`` (``m x n``: ``M`` by columns) is overwritten.

    5.1 us for 28 x 16; numba's ``np.linalg.qr`` of the zero-padded square matrix took 12 us.
    """
    m, n = Mt.shape
    V = np.zeros((m, n))
    tau = np.zeros(m)
    _householder_reflectors(Mt, V, tau)
    _orthogonal_factor_transposed(V, tau, Qt)
    for i in range(m):
        for c in range(m):
            R[i, c] = Mt[c, i] if c >= i else 0.0


@njit(cache=True)
def _householder_reflectors(Mt, V, tau):
    """Reduces ``M = Mt^T`` to upper-triangular form in place (``R`` in ``Mt``'s upper-left,
    transposed), writing the reflectors ``H_j = I - tau_j v_j v_j^T`` (``v_j = V[j]``, one at
    ``j``, zero before).

    The inner loops run over row views from index 0: with a loop start that LLVM cannot prove
    non-negative, numba's negative-index wraparound kept them from vectorising (the whole QR took
    7.3 us against 5.5 us).
    """
    m = Mt.shape[0]
    for j in range(m):
        col = Mt[j, j:]
        length = col.shape[0]
        alpha = col[0]
        xnorm = 0.0
        for i in range(1, length):
            xnorm += col[i] * col[i]
        xnorm = np.sqrt(xnorm)
        if xnorm == 0.0:
            continue  # already triangular in this column: the reflector is the identity
        beta = -np.copysign(np.sqrt(alpha * alpha + xnorm * xnorm), alpha)
        t = (beta - alpha) / beta
        tau[j] = t
        scale = 1.0 / (alpha - beta)
        v = V[j, j:]
        v[0] = 1.0
        for i in range(1, length):
            v[i] = col[i] * scale
        col[0] = beta
        for c in range(j + 1, m):  # the reflector applied to the columns right of j
            row = Mt[c, j:]
            w = 0.0
            for i in range(length):
                w += v[i] * row[i]
            w *= t
            for i in range(length):
                row[i] -= w * v[i]


@njit(cache=True)
def _orthogonal_factor_transposed(V, tau, Qt):
    """``Qt = (H_1 ... H_m)^T`` for the reflectors ``(V[j], tau[j])``, through the compact WY
    form ``H_1 ... H_m = I - V^T T V`` (``T`` upper triangular, LAPACK's ``larft``): two matrix
    products in place of a reflector at a time (5.9 -> 5.1 us for the whole QR)."""
    m, n = V.shape
    gram = V @ V.T
    T = np.zeros((m, m))
    for j in range(m):
        T[j, j] = tau[j]
        for i in range(j):
            acc = 0.0
            for l in range(i, j):
                acc += T[i, l] * gram[l, j]
            T[i, j] = -tau[j] * acc
    np.dot(V.T, T.T @ V, Qt)
    for i in range(n):
        q = Qt[i]
        for c in range(n):
            q[c] = -q[c]
        Qt[i, i] += 1.0


@njit(cache=True)
def lower_triangular_solve(L_t, B):
    """``L^-1 B`` for the lower-triangular ``L = L_t^T`` (forward substitution); raises
    ``LinAlgError`` on a zero pivot, as ``np.linalg.solve`` of a singular matrix."""
    n, r = B.shape
    X = B.copy()
    for i in range(n):
        xi = X[i]
        for j in range(i):
            f = L_t[j, i]
            xj = X[j]
            for c in range(r):
                xi[c] -= f * xj[c]
        if L_t[i, i] == 0.0:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
        for c in range(r):
            xi[c] /= L_t[i, i]
    return X


@njit(cache=True)
def lu_solve(A, B):
    """``A^-1 B`` (``n x n``, ``n x r``) by Gaussian elimination with partial pivoting, as LAPACK's
    ``gesv``; raises ``LinAlgError`` on a non-finite entry or a zero pivot (as ``np.linalg.solve``
    compiled by numba: the solver's callers count it as a numerical error)."""
    n, r = B.shape
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise np.linalg.LinAlgError("Array must not contain infs or NaNs.")
    LU = A.copy()
    X = B.copy()
    for j in range(n):
        p = j
        for i in range(j + 1, n):
            if abs(LU[i, j]) > abs(LU[p, j]):
                p = i
        if LU[p, j] == 0.0:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
        if p != j:
            for c in range(n):
                LU[j, c], LU[p, c] = LU[p, c], LU[j, c]
            for c in range(r):
                X[j, c], X[p, c] = X[p, c], X[j, c]
        inv = 1.0 / LU[j, j]
        pivot_row, pivot_x = LU[j, j + 1:], X[j]
        for i in range(j + 1, n):
            f = LU[i, j] * inv
            row, xi = LU[i, j + 1:], X[i]  # row views: loops from 0 vectorise
            for c in range(n - j - 1):
                row[c] -= f * pivot_row[c]
            for c in range(r):
                xi[c] -= f * pivot_x[c]
    for i in range(n - 1, -1, -1):
        xi = X[i]
        for j in range(i + 1, n):
            f = LU[i, j]
            xj = X[j]
            for c in range(r):
                xi[c] -= f * xj[c]
        for c in range(r):
            xi[c] /= LU[i, i]
    return X


@njit(cache=True)
def _nonzeros(Jt, h, idx):
    """The indices of the nonzeros in column ``h`` of ``Jt`` (row ``h`` of ``J``), into ``idx``;
    returns how many."""
    count = 0
    for i in range(Jt.shape[0]):
        if Jt[i, h] != 0.0:
            idx[count] = i
            count += 1
    return count


@njit(cache=True)
def stage_expansion(k, x, u, xr, ur, Qdt, Rdt, Hxt, Hut, d1, d2, lx, lu, lxx, luu, lux):
    """Node ``k``'s cost gradient ``lx, lu`` and Gauss-Newton Hessian ``lxx, luu, lux``: the
    tracking terms plus the barriers' (first and second derivatives ``d1, d2`` along the
    inequalities' Jacobians ``Hxt, Hut``, transposed). Returns whether any inequality involves
    both states and inputs (else ``lux`` is zero).

    Row by row of the Jacobians, over their nonzeros only: an inequality here (a joint or
    torque limit, a friction cone) involves one to three variables, and the dense products took
    4 us a node against 1 us.
    """
    Hx, Hu = Hxt[k], Hut[k]
    nx, nu = Hx.shape[0], Hu.shape[0]
    for i in range(nx):
        lx[i] = Qdt[i] * (x[k, i] - xr[k, i])
    for i in range(nu):
        lu[i] = Rdt[i] * (u[k, i] - ur[k, i])
    lxx[:] = 0.0
    luu[:] = 0.0
    lux[:] = 0.0
    ix = np.empty(nx, dtype=np.int64)
    iu = np.empty(nu, dtype=np.int64)
    coupled = False
    for h in range(Hx.shape[1]):
        cx, cu = _nonzeros(Hx, h, ix), _nonzeros(Hu, h, iu)
        coupled = coupled or (cx > 0 and cu > 0)
        g1, g2 = d1[k, h], d2[k, h]
        for a in range(cx):
            lx[ix[a]] += Hx[ix[a], h] * g1
            wa = g2 * Hx[ix[a], h]
            for b in range(cx):
                lxx[ix[a], ix[b]] += wa * Hx[ix[b], h]
        for a in range(cu):
            lu[iu[a]] += Hu[iu[a], h] * g1
            wa = g2 * Hu[iu[a], h]
            for b in range(cu):
                luu[iu[a], iu[b]] += wa * Hu[iu[b], h]
            for b in range(cx):
                lux[iu[a], ix[b]] += wa * Hx[ix[b], h]
    for i in range(nx):
        lxx[i, i] += Qdt[i]
    for i in range(nu):
        luu[i, i] += Rdt[i]
    return coupled


@njit(cache=True)
def _gather_active_rows(k, rows, m, Ct, Dt, g):
    """Node ``k``'s active equality rows: their input Jacobian ``D_r`` (``m x nu``) and
    ``[C_r | g_r]`` (``m x (nx + 1)``), from the transposed Jacobians ``Ct, Dt``."""
    nx, nu = Ct.shape[1], Dt.shape[1]
    Dr = np.empty((m, nu))
    rhs = np.empty((m, nx + 1))
    for i in range(m):
        r = rows[k, i]
        Dr[i] = Dt[k][:, r]
        rhs[i, :nx] = Ct[k][:, r]
        rhs[i, nx] = g[k, r]
    return Dr, rhs


@njit(cache=True)
def project_node(k, x, u, xr, ur, Qdt, Rdt, At, Bt, Ct, Dt, Hxt, Hut, g, defects, d1, d2, rows, n_rows, Ka, Ng,
                 stage, Qt, G, KG, LK):
    """Node ``k``'s stage with its active equalities ``rows[k, :n_rows[k]]`` eliminated by
    ``du = Kc dx + kc + Ng dv``: writes the projection ``Ka[k] = [Kc | kc]`` and ``Ng[k]``
    (zero past the projected width ``nv``) and returns the projected stage ``[Lxx | Lx]``,
    ``Lvv``, ``[Lvx | Lv]`` and dynamics ``F = [Ap | cp | Bp]`` (``x+ = Ap x + Bp v + cp``).
    ``stage`` holds the buffers of :func:`stage_expansion`; ``Qt, G, KG, LK`` are work arrays.
    """
    coupled = stage_expansion(k, x, u, xr, ur, Qdt, Rdt, Hxt, Hut, d1, d2, *stage)
    Ngt = _eliminate_active_rows(k, rows, n_rows[k], Ct, Dt, g, Qt, Ka[k])
    Lxa, Lvv, Lva = _projected_stage(Ka[k], Ngt, stage, coupled, G, KG, LK)
    F = _projected_dynamics(At[k], Bt[k], defects[k], Ka[k], Ngt)
    Ng[k] = 0.0
    Ng[k, :, :Ngt.shape[0]] = Ngt.T
    return Lxa, Lvv, Lva, F


@njit(cache=True)
def _eliminate_active_rows(k, rows, m, Ct, Dt, g, Qt, Kak):
    """``C_r dx + D_r du + g_r = 0`` for node ``k``'s ``m`` active rows as ``du = Kc dx + kc +
    Ng dv``: writes ``Kak = [Kc | kc] = -Q1 R^-T [C_r | g_r]`` (``D_r^T = Q1 R``) and returns
    ``Ng^T`` (``nv x nu``), a view of ``Qt``."""
    Dr, rhs = _gather_active_rows(k, rows, m, Ct, Dt, g)
    R = np.empty((m, m))
    householder_basis(Dr, Qt, R)
    sol = lower_triangular_solve(R, rhs)  # R^T sol = [C_r | g_r]
    np.dot(Qt[:m].T, sol, Kak)
    Kak *= -1.0
    return Qt[m:]


@njit(cache=True)
def _projected_stage(Kak, Ngt, stage, coupled, G, KG, LK):
    """The stage cost in the projected input: ``[Lxx | Lx]``, ``Lvv`` and ``[Lvx | Lv]``. With
    ``G = luu [Kc | kc] + [lux | lu]``: ``[Lvx | Lv] = Ng^T G`` and ``[Lxx | Lx]`` from
    ``[Kc | kc]^T G`` and ``lux^T [Kc | kc]``, a few larger products in place of many small ones.
    ``coupled``: whether ``lux`` is nonzero."""
    lx, lu, lxx, luu, lux = stage
    nu, nx = Kak.shape[0], Kak.shape[1] - 1
    np.dot(luu, Kak, G)
    for i in range(nu):
        for j in range(nx if coupled else 0):
            G[i, j] += lux[i, j]
        G[i, nx] += lu[i]
    Lva = Ngt @ G
    np.dot(Kak.T, G, KG)
    if coupled:  # else lux is zero (here: limits on joints, on torques, cones): skip its product
        np.dot(lux.T, Kak, LK)
    else:
        LK[:] = 0.0
    Lxa = np.empty((nx, nx + 1))
    for i in range(nx):
        for j in range(nx):
            Lxa[i, j] = lxx[i, j] + KG[i, j] + LK[i, j]
        Lxa[i, nx] = lx[i] + KG[i, nx] + LK[i, nx]
    Lvv = (Ngt @ luu) @ Ngt.T
    return Lxa, Lvv, Lva


@njit(cache=True)
def _projected_dynamics(At_k, Bt_k, defect, Kak, Ngt):
    """``F = [Ap | cp | Bp] = [A | defect | 0] + B [Kc | kc | Ng]``: one product."""
    nu, nx = Kak.shape[0], At_k.shape[0]
    W = np.empty((nu, nx + 1 + Ngt.shape[0]))
    W[:, :nx + 1] = Kak
    W[:, nx + 1:] = Ngt.T
    F = Bt_k.T @ W
    for i in range(nx):
        for j in range(nx):
            F[i, j] += At_k[j, i]
        F[i, nx] += defect[i]
    return F


@njit(cache=True)
def riccati_step(S, s, Lxa, Lvv, Lva, F):
    """One step of the Riccati recursion on the projected stage (``[Lxx | Lx]``, ``Lvv``,
    ``[Lvx | Lv]``, ``F = [Ap | cp | Bp]``): updates the cost-to-go ``S, s`` in place and returns
    the feedback ``[K | kff]`` of the projected input on ``[dx, 1]``.

    ``F^T [S Ap | S cp + s | S Bp]`` holds every product of the dynamics with the cost-to-go.
    """
    nx, nv = S.shape[0], Lvv.shape[0]
    SF = S @ F
    for i in range(nx):
        SF[i, nx] += s[i]
    H = F.T @ SF
    Qvv = np.empty((nv, nv))
    rhs = np.empty((nv, nx + 1))  # [Qvx | qv]
    for i in range(nv):
        for j in range(nv):
            Qvv[i, j] = 0.5 * ((Lvv[i, j] + H[nx + 1 + i, nx + 1 + j]) + (Lvv[j, i] + H[nx + 1 + j, nx + 1 + i]))
        Qvv[i, i] += 1e-9
        for j in range(nx + 1):
            rhs[i, j] = Lva[i, j] + H[nx + 1 + i, j]
    K = lu_solve(Qvv, rhs)
    K *= -1.0
    T = rhs.T @ K
    S_full = np.empty((nx, nx))
    for i in range(nx):
        for j in range(nx):
            S_full[i, j] = (Lxa[i, j] + H[i, j]) + T[i, j]
        s[i] = (Lxa[i, nx] + H[i, nx]) + T[i, nx]
    for i in range(nx):
        for j in range(nx):
            S[i, j] = 0.5 * (S_full[i, j] + S_full[j, i])
    return K


@njit(cache=True)
def rollout(Ka, Ng, K, At, Bt, defects):
    """The forward pass ``du = Kc dx + kc + Ng (K dx + kff)``, ``dx+ = A dx + B du + defect`` from
    ``dx_0 = 0`` (``Ka = [Kc | kc]``, ``K = [K | kff]``; ``At, Bt`` the Jacobians transposed)."""
    N, nu, nx = Ka.shape[0], Ka.shape[1], At.shape[1]
    dx = np.zeros((N + 1, nx))
    du = np.empty((N, nu))
    dxa = np.ones(nx + 1)  # [dx, 1]
    for k in range(N):
        dxa[:nx] = dx[k]
        du[k] = Ka[k] @ dxa + Ng[k] @ (K[k] @ dxa)
        dx[k + 1] = At[k].T @ dx[k] + Bt[k].T @ du[k] + defects[k]
    return dx, du


@njit(cache=True)
def lq_step(x, u, xr, ur, Qdt, Rdt, At, Bt, Ct, Dt, Hxt, Hut, g, defects, d1, d2, rows, n_rows, S_N, s_N):
    """The SQP's LQ step: the Riccati recursion backwards over the nodes, each projected just
    before its step (its data then still in cache), and the rollout. Node ``k``'s linearisation
    comes transposed (``At, Bt, Ct, Dt, Hxt, Hut``) with the residuals ``g``, ``defects``, the
    barriers' derivatives ``d1, d2`` and its active equality rows ``rows[k, :n_rows[k]]``;
    ``S_N, s_N`` are the terminal cost's Hessian and gradient. Returns ``dx (N+1, nx)``,
    ``du (N, nu)`` and the largest costate magnitude (for the merit weight)."""
    N, nu = u.shape
    nx = x.shape[1]
    Ka = np.empty((N, nu, nx + 1))
    Ng = np.empty((N, nu, nu))
    K = np.zeros((N, nu, nx + 1))  # zero past each node's projected width
    stage = (np.empty(nx), np.empty(nu), np.empty((nx, nx)), np.empty((nu, nu)), np.empty((nu, nx)))
    Qt, G, KG, LK = np.empty((nu, nu)), np.empty((nu, nx + 1)), np.empty((nx + 1, nx + 1)), np.empty((nx, nx + 1))
    S, s = S_N.copy(), s_N.copy()
    max_costate = np.max(np.abs(s))
    for k in range(N - 1, -1, -1):
        Lxa, Lvv, Lva, F = project_node(k, x, u, xr, ur, Qdt, Rdt, At, Bt, Ct, Dt, Hxt, Hut, g, defects, d1, d2,
                                        rows, n_rows, Ka, Ng, stage, Qt, G, KG, LK)
        K[k, :Lvv.shape[0]] = riccati_step(S, s, Lxa, Lvv, Lva, F)
        max_costate = max(max_costate, np.max(np.abs(s)))
    dx, du = rollout(Ka, Ng, K, At, Bt, defects)
    return dx, du, max_costate


@njit(cache=True)
def tracking_cost_and_violations(x, u, xr, ur, Qdt, Rdt, Qf, xn, g, eq_mask):
    """The tracking cost ``sum 0.5 |x - x_ref|_Q^2 dt + 0.5 |u - u_ref|_R^2 dt`` plus the
    terminal term, and per node the dynamics defect ``|xn - x+|_1`` and the active equalities'
    violation ``|g * eq_mask|_1`` (``xn, g`` node-major)."""
    N, nx = xn.shape
    nu = u.shape[1]
    state, inputs, terminal = 0.0, 0.0, 0.0
    defect = np.zeros(N)
    eqv = np.zeros(N)
    for k in range(N):
        for i in range(nx):
            d = x[k, i] - xr[k, i]
            state += d * d * Qdt[i]
            defect[k] += abs(xn[k, i] - x[k + 1, i])
        for i in range(nu):
            d = u[k, i] - ur[k, i]
            inputs += d * d * Rdt[i]
        for i in range(g.shape[1]):
            eqv[k] += abs(g[k, i]) * eq_mask[k, i]
    for i in range(nx):
        d = x[N, i] - xr[N, i]
        terminal += d * d * Qf[i]
    return 0.5 * state + 0.5 * inputs + 0.5 * terminal, defect, eqv


@njit(cache=True)
def relaxed_barriers(h, log_h, mask, mu, delta, half_mu, mu_log_delta, delta_sq, value_t, d1, d2):
    """OCS2's relaxed log-barrier of every inequality (:class:`~mpc_expert.problem.Barrier`, one
    ``mu, delta`` per row ``j``) at the node-major ``h`` (N x n_h), masked by ``mask`` (N x n_h, 1 =
    active): writes the values transposed, ``value_t`` (n_h x N), and the first and second
    derivatives ``d1, d2`` (N x n_h).

    ``log_h`` holds numpy's ``log(max(h, delta))``, and the constants ``mu / 2``, ``mu log(delta)``
    and ``delta ** 2`` come from Python: numba's ``log`` differs from numpy's in the last bit, and
    with those given the rest is :class:`Barrier`'s arithmetic operation by operation, so the
    numbers are the same.
    """
    N, n = h.shape
    for k in range(N):
        for j in range(n):
            hk, d, m, w = h[k, j], delta[j], mu[j], mask[k, j]
            if hk > d:
                v = -m * log_h[k, j]
                g1 = -m / hk
                g2 = m / (hk * hk)
            else:
                r = (hk - 2 * d) / d
                v = half_mu[j] * (r * r - 1) - mu_log_delta[j]
                g1 = m * (hk - 2 * d) / delta_sq[j]
                g2 = m / delta_sq[j]
            value_t[j, k] = v * w
            d1[k, j] = g1 * w
            d2[k, j] = g2 * w


@njit(cache=True)
def interpolate_rows(t_new, t, rows):
    """Row-wise linear interpolation of ``rows`` (``len(t) x n``) at ``t_new``, clamped at the
    ends: the solver's warm-start shift, the same arithmetic as numpy's (38 us a shift there,
    for a few dozen small arrays)."""
    out = np.empty((t_new.shape[0], rows.shape[1]))
    for i in range(t_new.shape[0]):
        tn = min(max(t_new[i], t[0]), t[-1])
        k = min(max(np.searchsorted(t, tn, side="right") - 1, 0), t.shape[0] - 2)
        w = (tn - t[k]) / (t[k + 1] - t[k])
        a, b, o = rows[k], rows[k + 1], out[i]
        for j in range(rows.shape[1]):
            o[j] = a[j] * (1 - w) + b[j] * w
    return out
