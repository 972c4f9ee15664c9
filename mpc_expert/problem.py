"""The optimal control problem of the switched-system MPC, paper Eqs. (9)-(18).

State (Eq. 15, 24): ``x = [v (3), omega (3), p (3), theta (3), q_j (8), w (4)]`` — CoM velocity
and angular velocity in the world frame, CoM position, ZYX Euler angles (roll, pitch, yaw),
leg joint angles (HFE, KFE per leg, LF RF LH RH) and wheel speeds.
Input (Eq. 16, 28): ``u = [lambda (12), u_j (8), a (4), T (4)]`` — contact forces (world, leg
by leg), joint velocities, wheel accelerations, wheel torques.

Dynamics (Eq. 17): ``v_dot, omega_dot`` from the single rigid body (Eqs. 1-2),
``p_dot = v``, ``theta_dot = T(theta)^-1 omega``, ``q_j_dot = u_j``, ``w_dot = a``; discretised
with explicit Euler at the node spacing. Eq. (2)'s ``I_dot omega`` is kept. The ``B J_com^omega u``
term of Eq. 17, the angular momentum of the leg motion itself, is dropped; measured in MuJoCo
(``scripts/measure_leg_momentum.py``): in the 2.5 rad/s spot turn its rate is RMS 0.02 N m, as
small as the kept rigid-body rate, but in the trot at 0.3 m/s it is RMS 1.2 N m about pitch
(peaks 12 N m), four times the kept term. Negligible for driving, not for the trot.

Constraints per leg, chosen by the contact mode (the switched system):

* both: wheel-centre normal velocity ``n . v = v_ref - (n . c - d_ref) / tau`` with ``n`` the
  ground normal (Eq. 38 in stance with ``v_ref = 0`` and ``d_ref`` the ground plane offset by a
  wheel radius; Eq. 40 in swing with the cubic profile along n; flat ground: n = z) and
  wheel dynamics Eq. (6), ``(T - I_w a) / r_w = F_x``. The ``(z - z_ref) / tau`` term
  (Baumgarte stabilisation, ``tau = height_time_constant``) is ours: with velocities alone
  the Euler-discretised heights drift, and a wheel planned "in contact" hovered 6 mm up;
* stance: tire equalities Eq. (7) in the simulator's heading frame (``e_x = axle x n``,
  ``e_y = n x e_x``), on the slip velocity of the contact point's material (at ``-r n`` from the
  wheel centre, with the wheel's true spin; :func:`~mpc_expert.models.kinematics.contact_point_velocity`),
  either ``F_x = C_x s``, ``F_y = C_y alpha`` (``tire_model="linear"``, the paper's), or with the
  combined force saturating smoothly at ``mu F_z`` along the slip direction like the simulator's
  tire (``tire_model="saturating"``, the default): ``F = C s / sqrt(1 + |C s|^2 / (mu F_z)^2)``.
  The linear model cannot skid-steer: turning needs sliding wheels, and with the friction cone as
  a separate inequality the plan stays in the linear range (0.002 rad/s for 0.3 commanded). The
  saturating one plans the slide; its slip is taken at the end of the node interval (implicit
  Euler: a slow slide is stiff, and explicit Euler at 40 ms kept the wheels stuck), and its
  friction-cone barrier is replaced by ``mu F_z >= 0`` (the law limits itself). The rows are
  multiplied through by the denominator, in N m/s: dividing by a speed that passes near zero
  made the residual after a Newton step hundreds of N in trot;
* swing: zero force Eq. (39), ``lambda = 0``;
* optional (``wheel_position_time_constant``, off by default; trajectory mode's default OCP sets
  0.1 s), with a terrain plan's wheel paths (:class:`~mpc_expert.planner.PlanReference`): each
  wheel centre's velocity along the heading on the planned one,
  ``e_x . (v_c - v_ref) + e_x . (c - c_ref) / tau = 0``, so that the plan says where a wheel is
  along the ground (without it the MPC's rows and cost never do); in stance and swing;
* inequalities, soft: friction cone Eq. (37) in stance (linear tire),
  ``mu F_n - sqrt(F_x^2 + F_y^2 + eps^2) >= 0``, or ``mu F_n >= 0`` (saturating tire);
  wheel torque limits ``|T| <= 33.5 N m``; joint limits.

Equalities are enforced exactly by projection in the solver; inequalities enter the cost as
OCS2's relaxed log-barrier (``mu``, ``delta`` per constraint type). Soft, because the
projected LQ subproblem then stays unconstrained (one Riccati pass, no QP) and an infeasible
start still yields a plan. Cost Eq. (18): ``0.5 |x - x_ref|_Q^2 + 0.5 |u - u_ref|_R^2`` per
node, times the node spacing, with Q and R of the paper's Tables 4 and 5.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from legowheel_gym.tire import TireParams
from mpc_expert.codegen import compiled
from mpc_expert.models.kinematics import (contact_point_velocity, euler_rates_zyx, wheel_axle_world, wheel_centres_world,
                                          wheel_velocity_world)
from mpc_expert.models.rigid_body import srbd_accelerations
from mpc_expert.models.tire import tire_residuals
from mpc_expert.models.wheel_dynamics import wheel_dynamics_residual
from mpc_expert.params import VehicleParams, vehicle_params
from mpc_expert.solver_kernels import relaxed_barriers

__all__ = ["NX", "NU", "X", "U", "default_Q", "default_R", "Barrier", "LegoWheelOCP"]

NX, NU = 24, 28


class X:
    """Slices of the state vector, and indices of the parts used on their own."""

    v, omega, p, theta, q, w = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 20), slice(20, 24)
    v_x, v_y, v_z = 0, 1, 2
    """CoM velocity along world x, y, z (m/s)."""
    v_xy = slice(0, 2)
    """Horizontal CoM velocity (m/s)."""
    omega_xy = slice(3, 5)
    """Angular velocity about world x and y (rad/s)."""
    yaw_rate = 5
    """Angular velocity about world z (rad/s)."""
    p_x, p_y, p_z = 6, 7, 8
    """CoM position, world (m); ``p_z`` the CoM height."""
    p_xy = slice(6, 8)
    """Horizontal CoM position (m)."""
    roll, pitch, yaw = 9, 10, 11
    """ZYX Euler angles (rad)."""
    roll_pitch = slice(9, 11)
    """Roll and pitch (rad): the attitude, zero for a level trunk."""


class U:
    """Slices of the input vector."""

    lam, uj, a, T = slice(0, 12), slice(12, 20), slice(20, 24), slice(24, 28)
    """Contact forces (world, 3 per wheel), leg joint velocities, wheel accelerations, wheel torques."""
    lam_x, lam_y, lam_z = slice(0, 12, 3), slice(1, 12, 3), slice(2, 12, 3)
    """The contact forces' world x, y, z components, one per wheel (N)."""


def default_Q() -> np.ndarray:
    """Diagonal of Q, paper Table 4."""
    return np.array([500, 500, 100, 10, 30, 300, 5000, 1500, 1500, 300, 200, 300]
                    + [500, 400] * 4 + [1000] * 4, dtype=float)


def default_R() -> np.ndarray:
    """Diagonal of R, paper Table 5."""
    return np.array([10, 10, 1] * 4 + [80000] * 8 + [1] * 4 + [1] * 4, dtype=float)


@dataclass(frozen=True)
class Barrier:
    """OCS2's relaxed log-barrier ``-mu ln(h)``, quadratic below ``h = delta``."""

    mu: float = 0.1
    delta: float = 5.0

    def value(self, h: np.ndarray) -> np.ndarray:
        mu, d = self.mu, self.delta
        hs = np.maximum(h, d)
        quad = mu / 2 * (((h - 2 * d) / d) ** 2 - 1) - mu * np.log(d)
        return np.where(h > d, -mu * np.log(hs), quad)

    def derivatives(self, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First and second derivative w.r.t. ``h``."""
        mu, d = self.mu, self.delta
        hs = np.maximum(h, d)
        return (np.where(h > d, -mu / hs, mu * (h - 2 * d) / d**2),
                np.where(h > d, mu / hs**2, mu / d**2))


# rows of the per-leg equality block
_EQ_NORMAL_VEL, _EQ_WHEEL, _EQ_TIRE_X, _EQ_TIRE_Y, _EQ_LAM = 0, 1, 2, 3, 4  # _EQ_LAM: 3 rows
_EQ_PER_LEG = 7
_STANCE_ROWS = (_EQ_NORMAL_VEL, _EQ_WHEEL, _EQ_TIRE_X, _EQ_TIRE_Y)
_SWING_ROWS = (_EQ_NORMAL_VEL, _EQ_WHEEL, _EQ_LAM, _EQ_LAM + 1, _EQ_LAM + 2)
_EQ_POSITION = _EQ_PER_LEG  # with wheel_position_time_constant: one more row per leg

WHEEL_REF_HEIGHTS = 11
"""Per-node wheel reference without positions: ``[v_ref_n (4), d_ref (4), n (3)]``."""
WHEEL_REF_POSITIONS = 27
"""With positions: and the planned wheel centres ``c_ref`` (4 x [x, y]) and velocities ``v_ref`` (4 x [x, y]), world."""
_REF_NORMAL_Z = 10  # the ground normal's z in the wheel reference
_REF_CENTRES, _REF_VELOCITIES = 11, 19  # where the planned centres and their velocities start (x, y per wheel)


@dataclass
class LegoWheelOCP:
    """Problem description: models, cost weights, constraint settings, node spacing.

    Builds casadi functions once (``node_derivatives`` and ``node_values``, mapped over the
    horizon) that the solver calls every iteration; nothing is rebuilt per call. With
    ``compile`` (default) those two are compiled C (:mod:`mpc_expert.codegen`, cached on disk;
    9x faster than casadi's virtual machine, the same numbers).
    """

    params: VehicleParams = field(default_factory=vehicle_params)
    tire: TireParams = field(default_factory=TireParams)
    horizon_s: float = 1.0
    num_nodes: int = 25
    Q: np.ndarray = field(default_factory=default_Q)
    R: np.ndarray = field(default_factory=default_R)
    terminal_scale: float = 1.0
    friction_barrier: Barrier = field(default_factory=lambda: Barrier(5.0, 0.5))
    torque_barrier: Barrier = field(default_factory=lambda: Barrier(0.1, 5.0))
    joint_barrier: Barrier = field(default_factory=lambda: Barrier(0.1, 0.1))
    cone_eps: float = 0.5
    tire_model: str = "saturating"
    height_time_constant: float = 0.08
    wheel_position_time_constant: float | None = None
    compile: bool = True

    def __post_init__(self) -> None:
        if self.num_nodes < 2 or self.horizon_s <= 0:
            raise ValueError("LegoWheelOCP needs num_nodes >= 2 and horizon_s > 0")
        if self.tire_model not in ("linear", "saturating"):
            raise ValueError(f"tire_model must be 'linear' or 'saturating', got {self.tire_model!r}")
        tau = self.wheel_position_time_constant
        if tau is not None and (isinstance(tau, bool) or not isinstance(tau, numbers.Real) or not np.isfinite(tau)
                                or tau <= 0):
            raise ValueError(f"wheel_position_time_constant must be a positive time (s) or None, got {tau!r}")
        self.dt = self.horizon_s / self.num_nodes
        self.Q = np.asarray(self.Q, dtype=float)
        self.R = np.asarray(self.R, dtype=float)
        if self.Q.shape != (NX,) or self.R.shape != (NU,):
            raise ValueError(f"Q and R are diagonals of length {NX} and {NU}")
        self._build()

    # -- symbolic model ----------------------------------------------------------------------
    def _build(self) -> None:
        P, tire = self.params, self.tire
        if P.haa:
            raise ValueError("LegoWheelOCP models the LegoWheel (8 leg joints, wheel dynamics, tires); the HAA "
                             "variant's problem is mpc_expert.contact_point.ContactPointOCP")
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", NU)
        # per leg: v_ref_n (4), d_ref (4); then the ground normal n (3): the rows keep
        # n . v = v_ref_n and n . centre = d_ref (flat ground: n = z, d_ref = height)
        positions = self.wheel_position_time_constant is not None
        wheel_ref = ca.SX.sym("wheel_ref", WHEEL_REF_POSITIONS if positions else WHEEL_REF_HEIGHTS)
        vz_ref, z_ref, normal = wheel_ref[0:4], wheel_ref[4:8], wheel_ref[8:11]
        v, omega, p, theta, qj, w = (x[X.v], x[X.omega], x[X.p], x[X.theta], x[X.q], x[X.w])
        lam = ca.reshape(u[U.lam], 3, 4)
        uj, acc, torque = u[U.uj], u[U.a], u[U.T]
        r = P.wheel_radius

        centres, v_dot, omega_dot = self.rigid_body(p, theta, omega, qj, lam, normal, uj)
        xdot = ca.vertcat(v_dot, omega_dot, v, euler_rates_zyx(theta, omega), uj, acc)
        x_next = x + self.dt * xdot

        ex, ey = self.wheel_frame(theta, normal)
        saturating = self.tire_model == "saturating"
        # the sliding tire's slip at the end of the node interval (implicit Euler): a slow slide
        # is stiff (dF/dv ~ mu F_z / |v_slip|, about 60/s on the trunk at 0.3 rad/s), and
        # explicit Euler at 40 ms made it unstable, so the plan kept its wheels stuck instead
        self.slip_velocities = self._slip_velocities_function()
        slip_at = self.slip_velocities(x_next if saturating else x, uj, normal)
        eq, ineq = [], []
        for i in range(4):
            vel = wheel_velocity_world(P, i, v, omega, theta, qj, uj)
            fx, fy, fz = ca.dot(ex, lam[:, i]), ca.dot(ey, lam[:, i]), ca.dot(normal, lam[:, i])
            fmax = tire.mu * ca.sqrt(fz**2 + self.cone_eps**2) if saturating else None  # Eq. (37)
            res_x, res_y = tire_residuals(tire, fx, fy, slip_at[0, i], slip_at[1, i], slip_at[2, i], fmax)
            eq += [self.normal_velocity_row(normal, vel, centres[:, i], vz_ref[i], z_ref[i]),  # Eqs. (38)/(40)
                   wheel_dynamics_residual(P, torque[i], acc[i], fx),    # Eq. (6)
                   res_x, res_y,                                         # Eq. (7)
                   lam[0, i], lam[1, i], lam[2, i]]                      # Eq. (39)
            if positions:  # the wheel centre along the heading on the plan's path
                c_ref = wheel_ref[_REF_CENTRES + 2 * i:_REF_CENTRES + 2 * i + 2]
                v_ref = wheel_ref[_REF_VELOCITIES + 2 * i:_REF_VELOCITIES + 2 * i + 2]
                eq.append(self.position_row(ex, vel, centres[:, i], v_ref, c_ref))
            # the saturating tire stays inside its cone by itself: only the normal force's sign is
            # a constraint (the smoothed cone row is negative at full slide, and its barrier held
            # the plan off the slide a skid-steer turn needs: 0.01 rad/s planned for 0.3)
            ineq.append(tire.mu * fz if saturating else self.friction_cone(fx, fy, fz))
        lim = P.torque_limit
        ineq_t = ca.vertcat(lim - torque, lim + torque)
        self._finish_build(x, u, wheel_ref, x_next, xdot, centres, eq, ineq + [ineq_t, self.joint_limits(qj)],
                           _EQ_PER_LEG + int(positions), [(self.friction_barrier, slice(0, 4)), (self.torque_barrier, slice(4, 12)),
                                         (self.joint_barrier, slice(12, 28))])

    def _slip_velocities_function(self) -> ca.Function:
        """``(x, uj, n) -> 3 x 4``: per wheel the centre's speed along the heading and the slip
        velocities ``-(v_c . e_x)``, ``-(v_c . e_y)`` of its contact point (Eq. 7's inputs)."""
        P = self.params
        x = ca.SX.sym("x", NX)
        uj = ca.SX.sym("uj", 8)
        n = ca.SX.sym("n", 3)
        v, omega, theta, qj, w = x[X.v], x[X.omega], x[X.theta], x[X.q], x[X.w]
        ex, ey = self.wheel_frame(theta, n)
        cols = []
        for i in range(4):
            vel = wheel_velocity_world(P, i, v, omega, theta, qj, uj)
            vc = contact_point_velocity(P, i, v, omega, theta, qj, uj, w[i], n)
            cols.append(ca.vertcat(ca.dot(ex, vel), -ca.dot(ex, vc), -ca.dot(ey, vc)))
        return ca.Function("slip_velocities", [x, uj, n], [ca.horzcat(*cols)])

    # -- shared by this problem and the contact-point one (mpc_expert.contact_point) ---------
    def rigid_body(self, p, theta, omega, qj, lam, normal, uj):
        """Wheel centres (3 x 4, world) and Eqs. (1)-(2) with the forces at the contact points
        (a wheel radius from the centres along the ground normal ``normal``)."""
        P = self.params
        centres = wheel_centres_world(P, p, theta, qj)
        arms = centres - ca.repmat(p, 1, 4) - ca.repmat(P.wheel_radius * normal, 1, 4)  # contact points
        v_dot, omega_dot = srbd_accelerations(P, theta, omega, qj, lam, arms, uj)
        return centres, v_dot, omega_dot

    @staticmethod
    def wheel_frame(theta, normal):
        """The tire frame of Eq. (7), as the simulator's: heading ``e_x = axle x n`` (normalised)
        and lateral ``e_y = n x e_x``, with the axle the trunk's y axis."""
        ex = ca.cross(wheel_axle_world(theta), normal)
        ex = ex / ca.norm_2(ex)
        return ex, ca.cross(normal, ex)

    @staticmethod
    def terrain_frame(theta, normal):
        """The terrain frame (the paper's tR_w): heading projected on the ground plane, and lateral."""
        heading = ca.vertcat(ca.cos(theta[2]), ca.sin(theta[2]), 0)
        ex = heading - ca.dot(heading, normal) * normal
        ex = ex / ca.norm_2(ex)
        return ex, ca.cross(normal, ex)

    def normal_velocity_row(self, normal, vel, centre, vz_ref, z_ref):
        """Eqs. (38)/(40): the wheel centre's normal velocity on its reference, with Baumgarte
        drift correction towards the planned height."""
        return ca.dot(normal, vel) - vz_ref + (ca.dot(normal, centre) - z_ref) / self.height_time_constant

    def position_row(self, ex, vel, centre, v_ref, c_ref):
        """The wheel centre's velocity along the heading ``ex`` on the planned one, with Baumgarte
        correction of its position error along ``ex`` (planned ``c_ref``, ``v_ref``: world x-y)."""
        return (ex[0] * (vel[0] - v_ref[0]) + ex[1] * (vel[1] - v_ref[1])
                + (ex[0] * (centre[0] - c_ref[0]) + ex[1] * (centre[1] - c_ref[1])) / self.wheel_position_time_constant)

    def friction_cone(self, fx, fy, fz):
        """Eq. (37), smoothed: ``mu F_n - sqrt(F_x^2 + F_y^2 + eps^2) >= 0``."""
        return self.tire.mu * fz - ca.sqrt(fx**2 + fy**2 + self.cone_eps**2)

    def joint_limits(self, qj):
        """Joint limits as ``>= 0`` rows (lower then upper)."""
        return ca.vertcat(qj - ca.DM(self.params.joint_lower), ca.DM(self.params.joint_upper) - qj)

    def _finish_build(self, x, u, wheel_ref, x_next, xdot, centres, eq, ineq, n_eq_leg, barriers) -> None:
        """The casadi functions the solver calls (mapped over the horizon), and the sizes."""
        g = ca.vertcat(*eq)
        h = ca.vertcat(*ineq)
        args = [x, u, wheel_ref]
        outs = [ca.densify(o) for o in (x_next, ca.jacobian(x_next, x), ca.jacobian(x_next, u), g,
                                         ca.jacobian(g, x), ca.jacobian(g, u), h, ca.jacobian(h, x),
                                         ca.jacobian(h, u))]
        opts = {"cse": True}
        build = compiled if self.compile else (lambda f: f)
        self.node_derivatives = build(ca.Function("node_derivatives", args, outs, opts).map(self.num_nodes))
        self.node_values = build(ca.Function("node_values", args, [outs[0], outs[3], outs[6]], opts).map(self.num_nodes))
        self.node_single = ca.Function("node_single", args, outs, opts)
        self.wheel_centres = ca.Function("wheel_centres", [x], [centres])
        flat = ca.DM.zeros(wheel_ref.shape[0])
        flat[_REF_NORMAL_Z] = 1.0  # the wheel reference's ground normal: z
        self.xdot = ca.Function("xdot", [x, u], [ca.substitute(xdot, wheel_ref, flat)])  # on flat ground
        self.n_eq_leg = n_eq_leg
        self.n_g = 4 * n_eq_leg
        self.n_wheel_ref = int(wheel_ref.shape[0])
        self.n_h = int(h.shape[0])
        self._barrier_slices = barriers  # (barrier, rows of h) pairs
        # per row of h, the barrier's constants as Barrier's own expressions compute them
        rows = [(b, j) for b, sl in barriers for j in range(self.n_h)[sl]]
        if sorted(j for _, j in rows) != list(range(self.n_h)):
            raise ValueError("the barriers' slices must cover each inequality row once")
        per_row = sorted(rows, key=lambda bj: bj[1])
        self._barrier_rows = tuple(np.array([f(b) for b, _ in per_row], dtype=float) for f in (
            lambda b: b.mu, lambda b: b.delta, lambda b: b.mu / 2, lambda b: b.mu * np.log(b.delta),
            lambda b: b.delta**2))

    # -- constraint selection ----------------------------------------------------------------
    def active_rows(self, stance: np.ndarray, first_node: bool = False, positions: bool = False) -> np.ndarray:
        """Indices of the equality rows active for contact flags ``stance`` (4 bools).

        With the linear tire the first node's (the measured state's) tire rows are left out:
        there the slip is that of the measurement, and at low speed, where the tire equality is
        a stiff damper (``C_x / v_low`` = 6000 N per m/s), 1 cm/s of velocity noise demanded
        60 N per wheel and drove the real-time iteration unstable on the simulator. The
        saturating tire keeps them: its slip is taken at the node's end (implicit), and its
        first forces are the ones the whole-body controller is given.

        ``positions``: the wheel-position rows too (a problem built with
        ``wheel_position_time_constant``, given the plan's wheel paths).
        """
        if positions and self.n_eq_leg == _EQ_PER_LEG:
            raise ValueError("positions=True needs a problem built with wheel_position_time_constant")
        rows = []
        drop_tire = first_node and self.tire_model != "saturating"
        for i, s in enumerate(stance):
            base = i * self.n_eq_leg
            if s:
                keep = (_EQ_NORMAL_VEL, _EQ_WHEEL) if drop_tire else _STANCE_ROWS
            else:
                keep = _SWING_ROWS
            rows += [base + k for k in keep + ((_EQ_POSITION,) if positions else ())]
        return np.array(rows)

    def ineq_mask(self, stance: np.ndarray) -> np.ndarray:
        """Which inequalities are active (friction cones only for legs in contact)."""
        return np.concatenate([np.asarray(stance, dtype=bool), np.ones(self.n_h - 4, dtype=bool)])

    def barrier_terms(self, h: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Barrier values, first and second derivatives of inequalities ``h`` (28 x N), masked
        by ``mask`` (28 x N, 1 = active); each result has the shape of ``h``."""
        val = np.empty_like(h)
        d1 = np.empty_like(h)
        d2 = np.empty_like(h)
        for b, sl in self._barrier_slices:
            val[sl] = b.value(h[sl])
            d1[sl], d2[sl] = b.derivatives(h[sl])
        return val * mask, d1 * mask, d2 * mask

    def barrier_terms_into(self, h: np.ndarray, mask: np.ndarray, value_t: np.ndarray, d1: np.ndarray,
                           d2: np.ndarray) -> None:
        """:meth:`barrier_terms` for node-major ``h`` and ``mask`` (N x 28), in one compiled pass
        (numpy's dozen ufunc calls took 50-90 us): writes the values transposed into ``value_t``
        (28 x N, :meth:`barrier_terms`' layout, so that their sum is numpy's in the same order)
        and the derivatives node-major into ``d1, d2`` (N x 28); the same numbers."""
        mu, delta, half_mu, mu_log_delta, delta_sq = self._barrier_rows
        log_h = np.log(np.maximum(h, delta))  # numpy's log, as Barrier.value's
        relaxed_barriers(h, log_h, mask, mu, delta, half_mu, mu_log_delta, delta_sq, value_t, d1, d2)
