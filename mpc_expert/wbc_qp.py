"""The whole-body controller's QP, written by compiled kernels into buffers allocated once.

:class:`~mpc_expert.wbc.WholeBodyController` measures the state with Pinocchio
(:class:`Kinematics`) and hands it over with its target; :class:`WbcQp` writes the weighted QP
of :mod:`mpc_expert.wbc` — ``H, g`` (tasks), ``A z = b`` (dynamics, contacts), ``l <= C z <= u``
(friction pyramids, torque limits) — into arrays allocated at construction. What never changes
(the torque-limit rows, the lower bounds, the actuated-dof columns of the dynamics) is written
once; each tick one numba call, :func:`assemble_qp`, rewrites the numbers that do. It equals a
plain NumPy assembly of the same formulas to rounding (a few ulp: BLAS sums 3-term products in
its own order; ``tests/test_wbc.py`` holds one and compares them at random states and targets).
One call with few arguments because numba unboxes each argument (0.1-0.4 us apiece): the
target's one-dimensional fields travel packed in one vector (:data:`TARGET_FIELDS`).

Variables ``z = [qdd (nv), f (3 x 4, wheel by wheel), tau (legs, then wheels)]``.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = ["QpLayout", "Kinematics", "WbcQp", "TARGET_FIELDS", "all_finite", "clipped", "assemble_qp", "condense_torques", "contact_frame",
           "target_offsets"]

N_WHEELS = 4
# rows of a contact frame: the unit normal, the heading (axle x normal: the rolling direction) and
# the lateral direction (normal x heading)
NORMAL, HEADING, LATERAL = 0, 1, 2
PYRAMID_ROWS = 5  # per wheel: +heading, -heading, +lateral, -lateral, -normal
UNBOUNDED = 1e20  # proxsuite's infinity for a bound
EQ_ROWS_PER_WHEEL = 3  # the most a wheel adds: normal, rolling, lateral (or a pinned force)

TARGET_FIELDS = ("base_pos", "base_vel", "base_acc", "base_rpy", "base_omega", "base_omega_dot", "q", "qd",
                 "wheel_speed", "wheel_acc", "wheel_torque", "stance", "swing_z", "swing_vz", "swing_x", "swing_vx",
                 "wheel_weights", "swing_x_axis", "balance_normal", "balance_acc", "flags")
"""The target's packed vector, field by field (:class:`~mpc_expert.wbc.WbcTarget`'s names;
``stance`` and ``flags`` as 0/1; absent optional fields by their meaning, see
:meth:`WbcQp.set_target`); :func:`target_offsets` gives where each starts."""
(BASE_POS, BASE_VEL, BASE_ACC, BASE_RPY, BASE_OMEGA, BASE_OMEGA_DOT, Q_REF, QD_REF, WHEEL_SPEED, WHEEL_ACC,
 WHEEL_TORQUE, STANCE, SWING_Z, SWING_VZ, SWING_X, SWING_VX, WHEEL_WEIGHTS, X_AXIS, BALANCE_NORMAL, BALANCE_ACC,
 FLAGS) = range(len(TARGET_FIELDS))
# entries of the flags field
HAS_NORMALS, PIN_FORCES, LATERAL_NO_SLIP, BASE_HORIZONTAL, HAS_BALANCE = range(5)


@dataclass(frozen=True)
class QpLayout:
    """Where the variables and constraint blocks of the QP sit, for one vehicle.

    Attributes:
        nv: generalized velocities (18; 22 on the HAA variant).
        leg_v, wheel_v: velocity indices of the leg joints (action order) and of the wheels.
    """

    nv: int
    leg_v: tuple[int, ...]
    wheel_v: tuple[int, ...]

    @property
    def n_leg(self) -> int:
        return len(self.leg_v)

    @property
    def n_act(self) -> int:
        return len(self.leg_v) + len(self.wheel_v)

    @property
    def force0(self) -> int:
        """Index of the first contact force variable (wheel 0, x)."""
        return self.nv

    @property
    def torque0(self) -> int:
        """Index of the first motor torque variable (action order: legs, then wheels)."""
        return self.nv + 3 * N_WHEELS

    @property
    def n(self) -> int:
        return self.torque0 + self.n_act

    @property
    def n_in(self) -> int:
        return PYRAMID_ROWS * N_WHEELS + self.n_act

    @property
    def max_eq(self) -> int:
        return self.nv + EQ_ROWS_PER_WHEEL * N_WHEELS


class Kinematics(NamedTuple):
    """What the QP needs of Pinocchio at one state (frames world-aligned, ``LOCAL_WORLD_ALIGNED``).

    Attributes:
        mass_matrix: (nv, nv) joint-space inertia ``M`` (its upper triangle is read).
        nonlinear_effects: (nv,) ``h`` (Coriolis, centrifugal, gravity).
        trunk_rotation: (3, 3) the trunk frame's orientation.
        wheel_jacobians: four (6, nv) wheel-centre Jacobians (linear rows first).
        wheel_jacobian_rates: their time variations, four (6, nv).
        wheel_centres: (4, 3) wheel-centre positions (read only for wheels with a position task).
        com_jacobian: (3, nv) the CoM Jacobian (read only with a balance task).
        com_drift: (3,) the CoM acceleration at ``qdd = 0`` (read only with a balance task).
    """

    mass_matrix: np.ndarray
    nonlinear_effects: np.ndarray
    trunk_rotation: np.ndarray
    wheel_jacobians: tuple[np.ndarray, ...]
    wheel_jacobian_rates: tuple[np.ndarray, ...]
    wheel_centres: np.ndarray
    com_jacobian: np.ndarray
    com_drift: np.ndarray


# -- kernels ------------------------------------------------------------------------------------

@njit(cache=True)
def all_finite(x: np.ndarray) -> bool:
    """Whether every entry of ``x`` is finite (``np.isfinite(x).all()`` costs ~1.5 us)."""
    for value in x:
        if not math.isfinite(value):
            return False
    return True


@njit(cache=True)
def clipped(x: np.ndarray, limit: float) -> np.ndarray:
    """A copy of ``x`` clipped to ``[-limit, limit]``, NaN kept (``np.clip`` costs ~1.5 us)."""
    out = x.copy()
    for j in range(out.shape[0]):
        if out[j] > limit:
            out[j] = limit
        elif out[j] < -limit:
            out[j] = -limit
    return out


@njit(cache=True)
def target_offsets(n_leg: int) -> np.ndarray:
    """Start of each of :data:`TARGET_FIELDS` in the packed target (and its length, last)."""
    lengths = (3, 3, 3, 3, 3, 3, n_leg, n_leg, 4, 4, 4, 4, 4, 4, 4, 4, 4, 2, 2, 1, 5)
    offsets = np.empty(len(lengths) + 1, dtype=np.int64)
    offsets[0] = 0
    for k in range(len(lengths)):
        offsets[k + 1] = offsets[k] + lengths[k]
    return offsets


@njit(cache=True)
def _zero(x):
    """``x[:] = 0`` for a 1-d ``x`` (a loop compiles in a fraction of slice assignment's time)."""
    for k in range(x.shape[0]):
        x[k] = 0.0


@njit(cache=True)
def _zero_rows(X, first, last):
    """``X[first:last] = 0`` for a 2-d ``X``, without a view per row."""
    for r in range(first, last):
        for c in range(X.shape[1]):
            X[r, c] = 0.0


@njit(cache=True)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def _dot3(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@njit(cache=True)
def _contact_jacobian(J, dJ, offset, v, Jc, dJv):
    """Linear Jacobian ``Jc`` (3, nv) of the point ``offset`` (world) from the wheel centre, and
    its drift ``dJv`` = (d/dt Jc) v: ``J_lin - [offset]x J_ang``."""
    skew = np.empty((3, 3))  # [offset]x; np.array of a nested list would build a list (~1 us)
    skew[0, 0], skew[0, 1], skew[0, 2] = 0.0, -offset[2], offset[1]
    skew[1, 0], skew[1, 1], skew[1, 2] = offset[2], 0.0, -offset[0]
    skew[2, 0], skew[2, 1], skew[2, 2] = -offset[1], offset[0], 0.0
    nv = v.shape[0]
    for a in range(3):
        drift = 0.0
        for c in range(nv):
            Jc[a, c] = J[a, c] - (skew[a, 0] * J[3, c] + skew[a, 1] * J[4, c] + skew[a, 2] * J[5, c])
            drift += (dJ[a, c] - (skew[a, 0] * dJ[3, c] + skew[a, 1] * dJ[4, c] + skew[a, 2] * dJ[5, c])) * v[c]
        dJv[a] = drift


@njit(cache=True)
def contact_frame(J, wheel_dof, n, has_normal, cos_yaw, sin_yaw, frame):
    """``frame`` rows NORMAL, HEADING, LATERAL of a wheel with contact normal ``n``: with a given
    normal the heading is axle x normal (the axle: the wheel joint's world axis, its column of
    the angular Jacobian), else (flat ground) the trunk's yaw."""
    for k in range(3):
        frame[NORMAL, k] = n[k]
    if has_normal:
        heading = np.empty(3)
        _cross(J[3:6, wheel_dof], n, heading)
        norm = max(math.sqrt(_dot3(heading, heading)), 1e-9)
        for k in range(3):
            frame[HEADING, k] = heading[k] / norm
        _cross(n, frame[HEADING], frame[LATERAL])
    else:
        frame[HEADING, 0], frame[HEADING, 1], frame[HEADING, 2] = cos_yaw, sin_yaw, 0.0
        frame[LATERAL, 0], frame[LATERAL, 1], frame[LATERAL, 2] = -sin_yaw, cos_yaw, 0.0


@njit(cache=True)
def _contact_model(R, wheel_jacobians, wheel_jacobian_rates, wheel_v, v, normals, has_normals, radius, forces,
                   stance, tire_forces, pin_forces, Jc, dJv, frames, tangential, pinned):
    """Per wheel: the contact point's Jacobian ``Jc[i]`` and drift ``dJv[i]``, its frame
    ``frames[i]`` and its tangential forces (heading, lateral): ``tangential[i]`` the pinned
    values, ``pinned[i]`` which components are pinned.

    The contact point lies ``radius`` below the wheel centre along the normal. The pinned values
    are the target forces in the heading frame (``pin_forces``) or ``tire_forces``; a component
    is pinned where it is finite and the wheel in contact.
    """
    yaw = math.atan2(R[1, 0], R[0, 0])
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    offset = np.empty(3)
    for i in range(N_WHEELS):
        n = normals[i]
        for k in range(3):
            offset[k] = -radius * n[k]
        _contact_jacobian(wheel_jacobians[i], wheel_jacobian_rates[i], offset, v, Jc[i], dJv[i])
        contact_frame(wheel_jacobians[i], wheel_v[i], n, has_normals, cos_yaw, sin_yaw, frames[i])
        for k in range(2):
            if pin_forces:
                tangential[i, k] = _dot3(frames[i, HEADING + k], forces[:, i])
            else:
                tangential[i, k] = tire_forces[i, k]
            pinned[i, k] = stance[i] and math.isfinite(tangential[i, k])


@njit(cache=True)
def _equations_of_motion(M, h, Jc, act_v, force0, torque0, A, b):
    """Rows ``0..nv-1``: ``M qdd - sum_i Jc_i^T f_i - S^T tau = -h``. Only ``M``'s upper triangle
    is read: Pinocchio's CRBA guarantees no more."""
    nv = h.shape[0]
    _zero_rows(A, 0, nv)
    for r in range(nv):
        for c in range(nv):
            A[r, c] = M[r, c] if r <= c else M[c, r]
        for i in range(N_WHEELS):
            for k in range(3):
                A[r, force0 + 3 * i + k] = -Jc[i, k, r]
        b[r] = -h[r]
    for j in range(act_v.shape[0]):
        A[act_v[j], torque0 + j] = -1.0


@njit(cache=True)
def _acceleration_row(direction, Jc, dJv, A, b, row):
    """One hard row: the contact point's acceleration along ``direction`` is zero."""
    _zero_rows(A, row, row + 1)
    nv = Jc.shape[1]
    for c in range(nv):
        A[row, c] = direction[0] * Jc[0, c] + direction[1] * Jc[1, c] + direction[2] * Jc[2, c]
    b[row] = -_dot3(direction, dJv)


@njit(cache=True)
def _force_row(direction, value, col, A, b, row):
    """One hard row: the contact force (columns ``col..col+2``) along ``direction`` is ``value``."""
    _zero_rows(A, row, row + 1)
    for k in range(3):
        A[row, col + k] = direction[k]
    b[row] = value


@njit(cache=True)
def _stance_rows(frame, Jc, dJv, tangential, pinned, lateral_no_slip, col, A, b, row) -> int:
    """A wheel in contact: no normal acceleration, rolling along the heading unless its
    longitudinal force is pinned, no lateral slip with ``lateral_no_slip`` unless its lateral
    force is pinned; then the pinned force components. Returns the next row."""
    _acceleration_row(frame[NORMAL], Jc, dJv, A, b, row)
    row += 1
    if not pinned[0]:
        _acceleration_row(frame[HEADING], Jc, dJv, A, b, row)
        row += 1
    if lateral_no_slip and not pinned[1]:
        _acceleration_row(frame[LATERAL], Jc, dJv, A, b, row)
        row += 1
    for k in range(2):
        if pinned[k]:
            _force_row(frame[HEADING + k], tangential[k], col, A, b, row)
            row += 1
    return row


@njit(cache=True)
def _swing_rows(col, A, b, row) -> int:
    """A wheel in the air: ``f = 0``. Returns the next row."""
    for k in range(3):
        _zero_rows(A, row, row + 1)
        A[row, col + k] = 1.0
        b[row] = 0.0
        row += 1
    return row


@njit(cache=True)
def _friction_pyramids(frames, pinned, mu, force0, C, up):
    """Rows ``PYRAMID_ROWS * i ..``: ``|f . e| <= mu f . n`` for the heading and lateral ``e``,
    ``f . n >= 0``; a pinned component's two rows unbounded (the tire holds its cone)."""
    for i in range(N_WHEELS):
        row, col = PYRAMID_ROWS * i, force0 + 3 * i
        n = frames[i, NORMAL]
        for k in range(2):
            e = frames[i, HEADING + k]
            for side in range(2):
                sign = 1.0 if side == 0 else -1.0
                for j in range(3):
                    C[row + 2 * k + side, col + j] = sign * e[j] - mu * n[j]
                up[row + 2 * k + side] = UNBOUNDED if pinned[i, k] else 0.0
        for j in range(3):
            C[row + 4, col + j] = -n[j]


@njit(cache=True)
def _constraints(mass_matrix, nonlinear_effects, Jc, dJv, frames, stance, tangential, pinned, lateral_no_slip, mu,
                 act_v, force0, torque0, A, b, C, up) -> int:
    """Write the equality rows ``A, b`` (dynamics, then wheel by wheel) and the friction-pyramid
    rows of ``C, up`` (the torque-limit rows and lower bounds are constant). Returns the number
    of equality rows."""
    _equations_of_motion(mass_matrix, nonlinear_effects, Jc, act_v, force0, torque0, A, b)
    row = nonlinear_effects.shape[0]
    for i in range(N_WHEELS):
        col = force0 + 3 * i
        if stance[i]:
            row = _stance_rows(frames[i], Jc[i], dJv[i], tangential[i], pinned[i], lateral_no_slip, col, A, b, row)
        else:
            row = _swing_rows(col, A, b, row)
    _friction_pyramids(frames, pinned, mu, force0, C, up)
    return row


@njit(cache=True)
def _rank_one_task(H, g, row, target, weight):
    """``H += weight row^T row``, ``g -= weight row^T target`` over the row's first ``len(row)`` variables."""
    m = row.shape[0]
    for a in range(m):
        wa = weight * row[a]
        g[a] -= wa * target
        for c in range(m):
            H[a, c] += wa * row[c]


@njit(cache=True)
def _rotation_task(H, g, R, first_row, offset, target, weight):
    """``weight |R[first_row:] x - target[first_row:]|^2`` on the variables ``offset..offset+2``
    (``x`` in the base frame, ``R x`` world)."""
    for a in range(3):
        s = 0.0
        for k in range(first_row, 3):
            s += (weight * R[k, a]) * target[k]
        g[offset + a] -= s
        for c in range(3):
            s = 0.0
            for k in range(first_row, 3):
                s += (weight * R[k, a]) * R[k, c]
            H[offset + a, offset + c] += s


@njit(cache=True)
def _rotate(R, x, out):
    """``out = R x`` for a 3 x 3 ``R``."""
    for a in range(3):
        out[a] = R[a, 0] * x[0] + R[a, 1] * x[1] + R[a, 2] * x[2]


@njit(cache=True)
def _attitude_error(rpy, R, out):
    """``out``: the rotation vector (small-angle) that takes ``R`` to the ZYX angles ``rpy``,
    world frame: half the skew part of ``R_des R^T``."""
    cr, sr = math.cos(rpy[0]), math.sin(rpy[0])
    cp, sp = math.cos(rpy[1]), math.sin(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    R_des = np.empty((3, 3))
    R_des[0, 0], R_des[0, 1], R_des[0, 2] = cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr
    R_des[1, 0], R_des[1, 1], R_des[1, 2] = sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr
    R_des[2, 0], R_des[2, 1], R_des[2, 2] = -sp, cp * sr, cp * cr
    E = np.empty((3, 3))
    for a in range(3):
        for c in range(3):
            E[a, c] = R_des[a, 0] * R[c, 0] + R_des[a, 1] * R[c, 1] + R_des[a, 2] * R[c, 2]
    out[0] = 0.5 * (E[2, 1] - E[1, 2])
    out[1] = 0.5 * (E[0, 2] - E[2, 0])
    out[2] = 0.5 * (E[1, 0] - E[0, 1])


@njit(cache=True)
def _base_tasks(H, g, q, v, R, base_pos, base_vel, base_acc, base_rpy, base_omega, base_omega_dot,
                base_horizontal, w):
    """Trunk linear (all three or only the vertical row) and angular acceleration, PD on the
    plan. Pinocchio's base accelerations are in the base frame: linear ``R (a + omega x v)``."""
    vb_world, omega_world, coriolis, coriolis_world = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    _rotate(R, v[0:3], vb_world)
    _rotate(R, v[3:6], omega_world)
    _cross(v[3:6], v[0:3], coriolis)
    _rotate(R, coriolis, coriolis_world)
    linear = np.empty(3)
    for k in range(3):
        a_des = base_acc[k] + w.kp_base * (base_pos[k] - q[k]) + w.kd_base * (base_vel[k] - vb_world[k])
        linear[k] = a_des - coriolis_world[k]
    _rotation_task(H, g, R, 0 if base_horizontal else 2, 0, linear, w.base)
    rot_err = np.empty(3)
    _attitude_error(base_rpy, R, rot_err)
    angular = np.empty(3)
    for k in range(3):
        angular[k] = base_omega_dot[k] + w.kp_base * rot_err[k] + w.kd_base * (base_omega[k] - omega_world[k])
    _rotation_task(H, g, R, 0, 3, angular, w.base)


@njit(cache=True)
def _posture_tasks(H, g, q, v, q_ref, qd_ref, wheel_speed, wheel_acc, wheel_weights, stance, leg_v, wheel_v, w):
    """Leg joints (PD; a swinging leg's at most the 0.01 regulariser) and wheel speeds, each a
    diagonal entry (a task row scaled by the square root of its weight)."""
    per_leg = leg_v.shape[0] // N_WHEELS
    for k in range(leg_v.shape[0]):
        dof = leg_v[k]
        jw = math.sqrt(w.joints if stance[k // per_leg] else min(w.joints, 0.01))
        target = jw * (w.kp_joint * (q_ref[k] - q[dof + 1]) + w.kd_joint * (qd_ref[k] - v[dof]))  # q: quaternion
        H[dof, dof] += jw * jw
        g[dof] -= jw * target
    for k in range(N_WHEELS):
        dof = wheel_v[k]
        ww = math.sqrt(wheel_weights[k])
        target = ww * (wheel_acc[k] + w.kd_wheel * (wheel_speed[k] - v[dof]))
        H[dof, dof] += (w.wheels * ww) * ww
        g[dof] -= (w.wheels * ww) * target


@njit(cache=True)
def _balance_task(H, g, v, com_jacobian, com_drift, wheel_jacobians, wheel_jacobian_rates, stance, normal_xy,
                  acceleration, weight, row) -> float:
    """The CoM's horizontal acceleration relative to the mean stance wheel centre, along
    ``normal_xy``, towards ``acceleration``; ``row`` receives the task's row. Returns its drift
    (the value at ``qdd = 0``)."""
    nb = np.empty(3)
    nb[0], nb[1], nb[2] = normal_xy[0], normal_xy[1], 0.0
    nv = v.shape[0]
    _zero(row)
    for c in range(nv):
        row[c] = nb[0] * com_jacobian[0, c] + nb[1] * com_jacobian[1, c] + nb[2] * com_jacobian[2, c]
    drift = _dot3(nb, com_drift)
    n_stance = 0
    for i in range(N_WHEELS):
        n_stance += 1 if stance[i] else 0
    for i in range(N_WHEELS):
        if not stance[i]:
            continue
        J, dJ = wheel_jacobians[i], wheel_jacobian_rates[i]
        wheel_drift = 0.0
        for c in range(nv):
            row[c] -= (nb[0] * J[0, c] + nb[1] * J[1, c] + nb[2] * J[2, c]) / n_stance
            wheel_drift += (nb[0] * dJ[0, c] + nb[1] * dJ[1, c] + nb[2] * dJ[2, c]) * v[c]
        drift -= wheel_drift / n_stance
    _rank_one_task(H, g, row[:nv], acceleration - drift, weight)
    return drift


@njit(cache=True)
def _wheel_axis_task(H, g, v, J, dJ, centre, axis, pos, vel, kp, kd, weight):
    """Wheel centre along the world unit vector ``axis`` towards the coordinate ``pos`` and speed
    ``vel`` along it (PD on its acceleration)."""
    nv = v.shape[0]
    row = np.empty(nv)
    speed = 0.0
    drift = 0.0
    for c in range(nv):
        row[c] = axis[0] * J[0, c] + axis[1] * J[1, c] + axis[2] * J[2, c]
        speed += row[c] * v[c]
        drift += (axis[0] * dJ[0, c] + axis[1] * dJ[1, c] + axis[2] * dJ[2, c]) * v[c]
    acc = kp * (pos - _dot3(axis, centre)) + kd * (vel - speed)
    _rank_one_task(H, g, row, acc - drift, weight)


@njit(cache=True)
def _wheel_centre_tasks(H, g, v, wheel_jacobians, wheel_jacobian_rates, wheel_centres, stance, swing_z, swing_vz,
                        swing_x, swing_vx, x_axis, w):
    """Swinging wheels: the centre's height (and its x where ``swing_x`` is finite) on the swing
    path; rolling wheels with a finite ``swing_x``: their planned x (weight ``stance_x``)."""
    z_axis = np.zeros(3)
    z_axis[2] = 1.0
    for i in range(N_WHEELS):
        J, dJ, centre = wheel_jacobians[i], wheel_jacobian_rates[i], wheel_centres[i]
        has_x = math.isfinite(swing_x[i])
        if stance[i]:
            if has_x:
                _wheel_axis_task(H, g, v, J, dJ, centre, x_axis, swing_x[i], swing_vx[i], w.kp_stance_x,
                                 w.kd_stance_x, w.stance_x)
            continue
        _wheel_axis_task(H, g, v, J, dJ, centre, z_axis, swing_z[i], swing_vz[i], w.kp_swing, w.kd_swing, w.swing)
        if has_x:
            _wheel_axis_task(H, g, v, J, dJ, centre, x_axis, swing_x[i], swing_vx[i], w.kp_swing, w.kd_swing,
                             w.swing)


@njit(cache=True)
def _regularisation(H, g, forces, wheel_torque, n_leg, force0, torque0, n_act, w):
    """Contact forces towards the plan's and torques towards ``[0 (legs), wheel_torque]``."""
    for i in range(N_WHEELS):
        for k in range(3):
            col = force0 + 3 * i + k
            H[col, col] += w.forces
            g[col] -= w.forces * forces[k, i]
    for j in range(n_act):
        col = torque0 + j
        H[col, col] += w.torque
        g[col] -= w.torque * (wheel_torque[j - n_leg] if j >= n_leg else 0.0)


@njit(cache=True)
def _tasks(q, v, trunk_rotation, wheel_jacobians, wheel_jacobian_rates, wheel_centres, com_jacobian, com_drift,
          base_pos, base_vel, base_acc, base_rpy, base_omega, base_omega_dot, q_ref, qd_ref, wheel_speed, wheel_acc,
          wheel_torque, forces, stance, swing_z, swing_vz, swing_x, swing_vx, x_axis, wheel_weights,
          base_horizontal, has_balance, balance_normal, balance_acc, leg_v, wheel_v, force0, torque0, w,
          H, g, balance_row) -> float:
    """Write the weighted tasks' ``H`` and ``g`` (see :mod:`mpc_expert.wbc`), summed in the order
    base, posture, balance, wheel centres, regularisation. Returns the balance task's drift (0
    without one); ``balance_row`` receives its row. ``w``: the weights (a record)."""
    _zero_rows(H, 0, H.shape[0])
    _zero(g)
    _base_tasks(H, g, q, v, trunk_rotation, base_pos, base_vel, base_acc, base_rpy, base_omega, base_omega_dot,
                base_horizontal, w)
    _posture_tasks(H, g, q, v, q_ref, qd_ref, wheel_speed, wheel_acc, wheel_weights, stance, leg_v, wheel_v, w)
    drift = 0.0
    if has_balance:
        drift = _balance_task(H, g, v, com_jacobian, com_drift, wheel_jacobians, wheel_jacobian_rates, stance,
                              balance_normal, balance_acc, w.balance, balance_row)
    _wheel_centre_tasks(H, g, v, wheel_jacobians, wheel_jacobian_rates, wheel_centres, stance, swing_z, swing_vz,
                        swing_x, swing_vx, x_axis, w)
    _regularisation(H, g, forces, wheel_torque, leg_v.shape[0], force0, torque0, leg_v.shape[0] + wheel_v.shape[0], w)
    return drift


@njit("float64[::1](float64[::1], int64[::1], int64)", cache=True)
def _field(target, offsets, field):
    """One field of the packed target (the signature stops numba compiling one copy per field)."""
    return target[offsets[field]:offsets[field + 1]]


@njit(cache=True)
def assemble_qp(q, v, mass_matrix, nonlinear_effects, trunk_rotation, wheel_jacobians, wheel_jacobian_rates,
                wheel_centres, com_jacobian, com_drift, target, forces, normals, tire_forces, mu, radius, weights,
                act_v, n_leg, H, g, A, b, C, up, balance_row):
    """Write the QP of the state ``(q, v)`` (Pinocchio's, with its kinematics) and the target
    (``target`` packed as :data:`TARGET_FIELDS`; ``forces`` (3, 4), ``normals`` (4, 3),
    ``tire_forces`` (4, 2)) into ``H, g`` (tasks), ``A, b`` (its first rows) and the pyramid
    rows of ``C, up``. ``weights[0]``: the task weights and gains (a record); ``act_v``: the
    actuated dofs, legs (``n_leg``) then wheels. Returns the number of equality rows and the
    balance task's drift (``balance_row``: its row)."""
    nv = v.shape[0]
    force0, torque0 = nv, nv + 3 * N_WHEELS
    leg_v, wheel_v = act_v[:n_leg], act_v[n_leg:]
    offsets = target_offsets(n_leg)
    flags = _field(target, offsets, FLAGS)
    stance = _field(target, offsets, STANCE) != 0.0
    x_axis = np.zeros(3)
    x_axis[0], x_axis[1] = _field(target, offsets, X_AXIS)
    Jc, dJv = np.empty((N_WHEELS, 3, nv)), np.empty((N_WHEELS, 3))
    frames = np.empty((N_WHEELS, 3, 3))
    tangential, pinned = np.empty((N_WHEELS, 2)), np.empty((N_WHEELS, 2), dtype=np.bool_)
    _contact_model(trunk_rotation, wheel_jacobians, wheel_jacobian_rates, wheel_v, v, normals,
                   flags[HAS_NORMALS] != 0.0, radius, forces, stance, tire_forces, flags[PIN_FORCES] != 0.0, Jc, dJv,
                   frames, tangential, pinned)
    n_eq = _constraints(mass_matrix, nonlinear_effects, Jc, dJv, frames, stance, tangential, pinned,
                        flags[LATERAL_NO_SLIP] != 0.0, mu, act_v, force0, torque0, A, b, C, up)
    drift = _tasks(q, v, trunk_rotation, wheel_jacobians, wheel_jacobian_rates, wheel_centres, com_jacobian,
                   com_drift, _field(target, offsets, BASE_POS), _field(target, offsets, BASE_VEL),
                   _field(target, offsets, BASE_ACC), _field(target, offsets, BASE_RPY),
                   _field(target, offsets, BASE_OMEGA), _field(target, offsets, BASE_OMEGA_DOT),
                   _field(target, offsets, Q_REF), _field(target, offsets, QD_REF),
                   _field(target, offsets, WHEEL_SPEED), _field(target, offsets, WHEEL_ACC),
                   _field(target, offsets, WHEEL_TORQUE), forces, stance, _field(target, offsets, SWING_Z),
                   _field(target, offsets, SWING_VZ), _field(target, offsets, SWING_X),
                   _field(target, offsets, SWING_VX), x_axis, _field(target, offsets, WHEEL_WEIGHTS),
                   flags[BASE_HORIZONTAL] != 0.0, flags[HAS_BALANCE] != 0.0, _field(target, offsets, BALANCE_NORMAL),
                   _field(target, offsets, BALANCE_ACC)[0], leg_v, wheel_v, force0, torque0, weights[0], H, g,
                   balance_row)
    return n_eq, drift


@njit(cache=True)
def condense_torques(H, g, A, b, n_eq, C, lo, up, nv, act_v, HP, T, t0, Hr, gr, Ar, br, Cr, lor, upr) -> int:
    """The QP in ``y = [qdd, f]`` alone: the motor torques eliminated by the equations of
    motion's actuated rows (``M qdd - J^T f - tau = -h`` there), ``tau = T y + t0``.

    With ``z = P y + p`` (``P = [I; T]``, ``p = [0; t0]``): ``Hr = P^T H P``, ``gr = P^T (H p + g)``;
    the unactuated (floating-base) rows of the equations of motion and the contact rows, which
    hold no torque, are ``Ar y = br``; the pyramid rows keep their bounds, and the torque
    limits (``C``'s last ``n_act`` rows, the identity on the torques) become
    ``lo - t0 <= T y <= up - t0``. The same minimiser in 30 variables rather than 42, and 12
    equality rows fewer (HAA: 34, 50, 16): proxsuite's update and solve took 0.65-0.67 of the
    full QP's. ``HP`` is a work array (``n x nt``). Returns the number of rows of ``Ar``."""
    na, nt = T.shape
    for j in range(na):
        r = act_v[j]
        for c in range(nt):
            T[j, c] = A[r, c]
        t0[j] = -b[r]
    _condensed_cost(H, g, T, t0, HP, Hr, gr)
    n_pyr = C.shape[0] - na
    for r in range(n_pyr):
        for c in range(nt):
            Cr[r, c] = C[r, c]
        lor[r], upr[r] = lo[r], up[r]
    for j in range(na):
        for c in range(nt):
            Cr[n_pyr + j, c] = T[j, c]
        lor[n_pyr + j] = lo[n_pyr + j] - t0[j]
        upr[n_pyr + j] = up[n_pyr + j] - t0[j]
    return _unactuated_rows(A, b, n_eq, nv, act_v, nt, Ar, br)


@njit(cache=True)
def _condensed_cost(H, g, T, t0, HP, Hr, gr):
    """``Hr = P^T H P`` (symmetrised) and ``gr = P^T (H p + g)`` for ``P = [I; T]``, ``p = [0; t0]``.
    Products over the nonzeros only: the torques' columns of ``H`` hold just the regulariser's
    diagonal, and a torque row of ``T`` (a joint's row of ``M`` and of its wheel's ``J^T``) has
    11 (a leg joint) or 7 (a wheel) of 30 entries."""
    n, nt = HP.shape
    na = T.shape[0]
    for r in range(n):  # HP = H P, Hp_g = H p + g
        for c in range(nt):
            HP[r, c] = H[r, c]
    Hp_g = g.copy()
    for j in range(na):
        for r in range(n):
            h = H[r, nt + j]
            if h == 0.0:
                continue
            Hp_g[r] += h * t0[j]
            for c in range(nt):
                HP[r, c] += h * T[j, c]
    for a in range(nt):
        gr[a] = Hp_g[a]
        for c in range(nt):
            Hr[a, c] = HP[a, c]
    for j in range(na):  # += T^T (H P)[nt:], (T^T (H p + g))[nt:]
        for a in range(nt):
            t = T[j, a]
            if t == 0.0:
                continue
            gr[a] += t * Hp_g[nt + j]
            for c in range(nt):
                Hr[a, c] += t * HP[nt + j, c]
    for a in range(nt):
        for c in range(a + 1, nt):
            mean = 0.5 * (Hr[a, c] + Hr[c, a])
            Hr[a, c] = mean
            Hr[c, a] = mean


@njit(cache=True)
def _unactuated_rows(A, b, n_eq, nv, act_v, nt, Ar, br) -> int:
    """The equality rows without a torque, over the first ``nt`` columns: the equations of
    motion's unactuated rows, then every contact row. Returns their number."""
    actuated = np.zeros(nv, dtype=np.bool_)
    for j in range(act_v.shape[0]):
        actuated[act_v[j]] = True
    row = 0
    for r in range(n_eq):
        if r < nv and actuated[r]:
            continue
        for c in range(nt):
            Ar[row, c] = A[r, c]
        br[row] = b[r]
        row += 1
    return row


# -- the QP's buffers ---------------------------------------------------------------------------

class WbcQp:
    """The QP's arrays (``H, g, A, b, C, lo, up``), allocated once and refilled by :meth:`assemble`.

    Args:
        layout: the vehicle's variable layout.
        weight_names: the fields of the weights object :meth:`assemble` gets (the kernels read
            them by name from a record).
        torque_limit: ``|tau| <= torque_limit`` (N m), the constant inequality rows.
    """

    def __init__(self, layout: QpLayout, weight_names: tuple[str, ...], torque_limit: float) -> None:
        self.layout = L = layout
        self.H = np.zeros((L.n, L.n))
        self.g = np.zeros(L.n)
        self._A = np.zeros((L.max_eq, L.n))
        self._b = np.zeros(L.max_eq)
        self.C = np.zeros((L.n_in, L.n))
        self.lo = np.full(L.n_in, -UNBOUNDED)
        self.up = np.zeros(L.n_in)
        torque_rows = slice(PYRAMID_ROWS * N_WHEELS, L.n_in)
        self.C[torque_rows, L.torque0:] = np.eye(L.n_act)
        self.lo[torque_rows], self.up[torque_rows] = -torque_limit, torque_limit
        self.n_eq = L.nv
        self.balance_row = np.zeros(L.n)  # the balance task's row (zero beyond qdd)
        self.balance_drift = 0.0
        self._act_v = np.array(L.leg_v + L.wheel_v, dtype=np.int64)
        self._weights = np.zeros(1, dtype=np.dtype([(name, np.float64) for name in weight_names]))
        self._read_weights = operator.attrgetter(*weight_names)
        offsets = target_offsets(L.n_leg)
        self._target = np.zeros(offsets[-1])
        self._lengths = tuple(int(n) for n in np.diff(offsets))
        # what a target's optional fields mean when absent
        self._vertical = np.tile([0.0, 0.0, 1.0], (N_WHEELS, 1))
        self._no_tire_forces = np.full((N_WHEELS, 2), np.nan)
        self._no_x = np.full(N_WHEELS, np.nan)
        self._unit_weights = np.ones(N_WHEELS)
        self._world_x = np.array([1.0, 0.0])
        self._no_balance = (np.zeros(2), 0.0)
        self._forces, self._normals, self._tire_forces = np.zeros((3, N_WHEELS)), self._vertical, self._no_tire_forces
        # the condensed QP in y = [qdd, f] (condense): tau = T y + t0
        nt = L.torque0
        self.Hr, self.gr = np.zeros((nt, nt)), np.zeros(nt)
        self._Ar, self._br = np.zeros((L.max_eq - L.n_act, nt)), np.zeros(L.max_eq - L.n_act)
        self.Cr, self.lor, self.upr = np.zeros((L.n_in, nt)), np.zeros(L.n_in), np.zeros(L.n_in)
        self.T, self.t0 = np.zeros((L.n_act, nt)), np.zeros(L.n_act)
        self._HP = np.zeros((L.n, nt))
        self.n_eq_reduced = L.nv - L.n_act

    @property
    def A(self) -> np.ndarray:
        """The equality rows of the last :meth:`assemble` (``n_eq`` of them)."""
        return self._A[:self.n_eq]

    @property
    def b(self) -> np.ndarray:
        return self._b[:self.n_eq]

    @property
    def Ar(self) -> np.ndarray:
        """The condensed QP's equality rows (``n_eq_reduced`` of them), see :meth:`condense`."""
        return self._Ar[:self.n_eq_reduced]

    @property
    def br(self) -> np.ndarray:
        return self._br[:self.n_eq_reduced]

    def condense(self) -> None:
        """Write the QP of the last :meth:`assemble` without its torques, in ``y = [qdd, f]``
        (:func:`condense_torques`): ``Hr, gr, Ar, br, Cr, lor, upr`` (stale until called after
        each assemble); the torques of a solution ``y`` are ``T y + t0`` (:meth:`torques`)."""
        self.n_eq_reduced = condense_torques(self.H, self.g, self._A, self._b, self.n_eq, self.C, self.lo, self.up,
                                             self.layout.nv, self._act_v, self._HP, self.T, self.t0, self.Hr, self.gr,
                                             self._Ar, self._br, self.Cr, self.lor, self.upr)

    def torques(self, y: np.ndarray) -> np.ndarray:
        """The motor torques (action order) of the condensed QP's solution ``y``."""
        return self.T @ y + self.t0

    def set_target(self, t) -> None:
        """Take the target ``t`` (:class:`~mpc_expert.wbc.WbcTarget`) for the next
        :meth:`assemble`: its one-dimensional fields packed (:data:`TARGET_FIELDS`), absent
        optional ones by their meaning (no x task, unit wheel weights, world x, no balance,
        vertical normals, no pinned force). A field of the wrong shape raises ``ValueError``."""
        if t.swing_x is not None and t.swing_vx is None:
            raise ValueError("WbcTarget.swing_vx must be given with swing_x")
        balance = self._no_balance if t.balance is None else t.balance
        parts = (t.base_pos, t.base_vel, t.base_acc, t.base_rpy, t.base_omega, t.base_omega_dot, t.q, t.qd,
                 t.wheel_speed, t.wheel_acc, t.wheel_torque, t.stance, t.swing_z, t.swing_vz,
                 self._no_x if t.swing_x is None else t.swing_x, self._no_x if t.swing_vx is None else t.swing_vx,
                 self._unit_weights if t.wheel_weights is None else t.wheel_weights,
                 self._world_x if t.swing_x_axis is None else t.swing_x_axis, balance[0], (balance[1],),
                 (t.contact_normals is not None, t.pin_forces, t.lateral_no_slip, t.base_horizontal,
                  t.balance is not None))
        try:  # len() and concatenate's one-dimensional check together check every shape
            packed = tuple(map(len, parts)) == self._lengths
            if packed:
                np.concatenate(parts, out=self._target)
        except (TypeError, ValueError):
            packed = False
        if not packed:
            self._raise_shape_error(parts)
        self._forces = self._checked("forces", t.forces, (3, N_WHEELS))
        self._normals = self._vertical if t.contact_normals is None else self._checked(
            "contact_normals", t.contact_normals, (N_WHEELS, 3))
        self._tire_forces = self._no_tire_forces if t.tire_forces is None else self._checked(
            "tire_forces", t.tire_forces, (N_WHEELS, 2))

    def assemble(self, kin: Kinematics, q: np.ndarray, v: np.ndarray, mu: float, radius: float, weights) -> None:
        """Write the QP of the state ``(q, v)`` (Pinocchio's, with its kinematics ``kin``) and the
        last :meth:`set_target`, friction coefficient ``mu``, wheel radius (m) and ``weights``
        (a :class:`~mpc_expert.wbc.WbcWeights`)."""
        self._weights[0] = self._read_weights(weights)
        self.n_eq, self.balance_drift = assemble_qp(
            q, v, kin.mass_matrix, kin.nonlinear_effects, kin.trunk_rotation, kin.wheel_jacobians,
            kin.wheel_jacobian_rates, kin.wheel_centres, kin.com_jacobian, kin.com_drift, self._target, self._forces,
            self._normals, self._tire_forces, float(mu), float(radius), self._weights, self._act_v,
            self.layout.n_leg, self.H, self.g, self._A, self._b, self.C, self.up, self.balance_row)

    def _raise_shape_error(self, parts) -> None:
        for name, part, length in zip(TARGET_FIELDS, parts, self._lengths):
            self._checked(name, part, (length,))
        raise ValueError("WbcTarget: a field is not a number")

    def _checked(self, name: str, value, shape: tuple[int, ...]) -> np.ndarray:
        array = np.ascontiguousarray(value, dtype=np.float64)
        if array.shape != shape:
            raise ValueError(f"WbcTarget.{name} must have shape {shape} for this vehicle "
                             f"({self.layout.n_leg} leg joints), got {array.shape}")
        return array
