"""References for the MPC: velocity mode (paper Eqs. 19-22) and a trajectory-mode hook.

A reference maps node times to ``(x_ref, u_ref)``. In velocity mode, from the current state
and a command ``(vx, wz)``: the CoM moves at ``vx`` along the heading while the heading turns
at ``wz`` (Eqs. 19-20, integrated node by node), height and attitude stay level at the
standing values, joints at the standing posture (Eq. 21), wheel speeds from Eq. (8) with the
slip of a steady skid-steer turn in the MPC's tire model (without one, Eq. 22 with its turning
and forward parts divided by ``turn_efficiency`` and ``drive_efficiency``, set from outside); the input
reference shares the weight equally among the wheels in contact, plus the turn's tire forces. Trajectory mode (the
trench and stairs issue fills it) interpolates a full-state plan given at its own times.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from legowheel_gym.tire import TireParams

from mpc_expert.models.kinematics import com_base, leg_angles, wheel_centre_base
from mpc_expert.models.rigid_body import composite_inertia
from mpc_expert.models.skid_steer import steady_turn, wheel_speed_reference
from mpc_expert.modes import ModeSchedule
from mpc_expert.params import VehicleParams
from mpc_expert.problem import NU, NX, U, X
from mpc_expert.reference_kernels import all_constant, node_gradient, sliding_tire_inputs

__all__ = ["standing_com_height", "standing_contacts", "input_reference", "forward_speed", "VelocityReference", "TrajectoryReference"]


def standing_com_height(params: VehicleParams, trunk_height: float) -> float:
    """CoM height (m) over flat ground for the standing posture at ``trunk_height``."""
    return float(trunk_height + np.array(ca.DM(com_base(params, params.q_stand)))[2, 0])


def input_reference(params: VehicleParams, stance: np.ndarray) -> np.ndarray:
    """``u_ref`` for contact flags ``stance`` (n x 4): weight shared by the wheels in contact."""
    stance = np.atleast_2d(stance).astype(float)
    u = np.zeros((len(stance), NU))
    n = np.maximum(stance.sum(axis=1, keepdims=True), 1.0)
    weight = -params.total_mass * params.gravity[2]
    u[:, U.lam_z] = stance * weight / n
    return u


def standing_contacts(params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """The standing posture's contact points relative to the CoM (4 x 2, trunk x-y, m) and the
    static normal loads that carry the weight with no moment (least norm, N)."""
    c = np.array(ca.DM(com_base(params, params.q_stand))).ravel()
    xy = np.array([np.array(ca.DM(wheel_centre_base(leg, *leg_angles(params, params.q_stand, i)[1:]))).ravel()[:2]
                   - c[:2] for i, leg in enumerate(params.legs)])
    weight = -params.total_mass * params.gravity[2]
    loads = np.linalg.lstsq(np.vstack([np.ones(4), xy.T]), [weight, 0.0, 0.0], rcond=None)[0]
    return xy, loads


class VelocityReference:
    """Velocity mode (Eqs. 19-22) for a command ``(vx, wz)`` in the heading frame.

    With ``tire`` (the MPC's tire parameters) the wheel speeds are Eq. (8) inverted with the
    slip of a steady skid-steer turn in the MPC's own saturating tire model
    (:func:`~mpc_expert.models.skid_steer.steady_turn`), and the CoM's lateral velocity is
    Eq. (8)'s ``V_x tan(beta)``: the reference the plan can meet. Without it, Eq. (22)'s speeds
    with its turning and forward parts divided by ``turn_efficiency`` and ``drive_efficiency``
    (1: no slip) and no sideslip.

    ``accel_limits`` (m/s^2, rad/s^2): the reference reaches a new command along a ramp at these
    rates (a command filter, started from the first call's measured speeds), and the horizon
    continues the ramp; the steady-turn wheel speeds, sideslip and forces follow it, linearly
    between the ramp's current value and the command. A 2.5 rad/s step at once asked the plan for
    13 rad/s more wheel speed in one node, and the real-time iteration's step then broke the tire
    rows by 5e4 N m/s and the line search refused it. None: the command at once.

    ``ramp_lead`` (m/s, with ``accel_limits``): the forward ramp is held between the measured
    forward speed and this far ahead of it, so that its acceleration, and with it the ``m a`` of the force
    reference, lasts until the body has the speed. A ramp on its own clock ends (0.16 s for
    0.8 m/s) while the body still lags; the reference forces then drop to the cruise's, and the
    plan's force with them: Fig. 9's step rose to 90 % in 0.306 s, with a 0.05 m/s lead in
    0.216 s (``tests/test_expert.py``). None: the ramp runs on its own clock.
    """

    def __init__(self, params: VehicleParams, com_height: float, vx: float = 0.0, wz: float = 0.0,
                 tire: TireParams | None = None, accel_limits: tuple[float, float] | None = None,
                 ramp_lead: float | None = None) -> None:
        self.params = params
        self.com_height = float(com_height)
        self.tire = tire
        if accel_limits is not None and not (len(accel_limits) == 2 and all(a > 0 for a in accel_limits)):
            raise ValueError(f"accel_limits must be two positive rates (m/s^2, rad/s^2), got {accel_limits!r}")
        if accel_limits is not None and tire is None:
            raise ValueError("accel_limits needs tire: the ramp's forces and wheel speeds are the steady turn's")
        self.accel_limits = accel_limits
        if ramp_lead is not None and not (accel_limits is not None and math.isfinite(ramp_lead) and ramp_lead > 0):
            raise ValueError(f"ramp_lead must be a positive speed (m/s) with accel_limits, got {ramp_lead!r}")
        self.ramp_lead = ramp_lead
        self._ramp: tuple[float, float, float] | None = None  # (time, vx, wz) of the command filter
        self._contacts = standing_contacts(params) if tire is not None else None
        if tire is not None:
            self._left = self._contacts[0][:, 1] > 0.0
            self._yaw_inertia = float(np.array(ca.DM(composite_inertia(params, params.q_stand)))[2, 2])
            # per wheel, the share of a yaw torque in its longitudinal force (f_right - f_left = I_zz alpha / (2 b))
            self._yaw_side = np.where(self._left, -1.0, 1.0) / (2 * params.track_width)
        self._turn_cache: dict[tuple[float, float], tuple[np.ndarray, float, np.ndarray]] = {}
        # without ``tire``: Eq. (8)'s (1 - s) of the turning and the forward part, set from outside
        # (the expert's drive="wbc" adapts them online; 1 = Eq. 22's no-slip reference)
        self.turn_efficiency = 1.0
        self.drive_efficiency = 1.0
        self.ground_plane: tuple[float, float, float] | None = None  # z = a + b x + c y of the wheel centres
        self.set_command(vx, wz)

    def set_command(self, vx: float, wz: float) -> None:
        """Change the command (m/s, rad/s)."""
        if not (np.isfinite(vx) and np.isfinite(wz)):
            raise ValueError(f"command must be finite, got vx={vx}, wz={wz}")
        self.vx, self.wz = float(vx), float(wz)

    def reset(self) -> None:
        """Forget the command filter (an episode start)."""
        self._ramp = None

    def node_commands(self, times: np.ndarray, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per node ``(vx, wz)`` of the ramp towards the command and the ramp's progress (0 at its
        value at ``times[0]``, 1 at the command); without ``accel_limits`` the command throughout."""
        t = np.asarray(times, dtype=float) - times[0]
        ones = np.ones_like(t)
        if self.accel_limits is None:
            return self.vx * ones, self.wz * ones, ones
        if self._ramp is None:  # start from the measured speeds
            self._ramp = (float(times[0]), forward_speed(x0), float(x0[X.yaw_rate]))
        t_ramp, v0, w0 = self._ramp
        dt = max(float(times[0]) - t_ramp, 0.0)
        av, aw = self.accel_limits
        v0 = _step_towards(v0, self.vx, av * dt)
        w0 = _step_towards(w0, self.wz, aw * dt)
        if self.ramp_lead is not None:
            v0 = self._held_near_body(v0, x0)
        self._ramp = (float(times[0]), v0, w0)
        vk, wk = _approach(v0, self.vx, av * t), _approach(w0, self.wz, aw * t)
        # the progress of the components still ramping; of both, the slower one decides
        fractions = [np.abs(k - start) / gap for k, start, gap in ((vk, v0, abs(self.vx - v0)), (wk, w0, abs(self.wz - w0)))
                     if gap > 1e-9]
        progress = np.minimum.reduce(fractions) if fractions else ones
        return vk, wk, progress

    def _held_near_body(self, v_ramp: float, x0: np.ndarray) -> float:
        """The ramp's forward speed kept between the measured one and :attr:`ramp_lead` ahead of
        it, towards the command: a body that is ahead of the ramp carries the ramp with it."""
        v_body = forward_speed(x0)
        towards = math.copysign(1.0, self.vx - v_body)
        ahead = (v_ramp - v_body) * towards
        return v_body + towards * min(max(ahead, 0.0), self.ramp_lead)

    def steady_state(self, vx: float | None = None, wz: float | None = None) -> tuple[np.ndarray, float, np.ndarray]:
        """The reference wheel speeds (4, rad/s), lateral CoM velocity (m/s) and tire forces
        (4 x 2, heading frame, N) of the command, or of ``(vx, wz)``."""
        P = self.params
        vx = self.vx if vx is None else vx
        wz = self.wz if wz is None else wz
        if self.tire is None:
            return wheel_speed_reference(vx / self.drive_efficiency, wz / self.turn_efficiency,
                                         P.wheel_radius, P.track_width), 0.0, np.zeros((4, 2))
        key = (round(vx, 3), round(wz, 3))
        if key not in self._turn_cache:
            if len(self._turn_cache) > 1000:  # bounded: commands are continuous on the goal tasks
                self._turn_cache.clear()
            xy, loads = self._contacts
            self._turn_cache[key] = steady_turn(xy, loads, self.tire, P.total_mass, P.wheel_radius, *key,
                                                com_height_m=self.com_height)
        return self._turn_cache[key]

    def _node_steady_states(self, times: np.ndarray, x0: np.ndarray):
        """Per node: commands ``vx, wz`` and the steady turn's wheel speeds (n x 4), sideslip (n)
        and tire forces (n x 4 x 2), between the ramp's value and the command's."""
        vk, wk, progress = self.node_commands(times, x0)
        w1, vy1, f1 = self.steady_state()
        if self.accel_limits is None or np.all(progress >= 1.0):  # no ramp, or at its end: the command's
            n = len(vk)
            # read-only views of the steady turn, repeated over the nodes
            return vk, wk, np.broadcast_to(w1, (n, len(w1))), np.full(n, vy1), np.broadcast_to(f1, (n, *f1.shape))
        # the ramp's start on a 0.05 grid: the interpolation is approximate anyway, and a steady
        # turn solved afresh at every call cost 1.5-2.5 ms during a ramp
        w0, vy0, f0 = self.steady_state(round(float(vk[0]) * 20) / 20, round(float(wk[0]) * 20) / 20)
        lam = progress[:, None]
        return vk, wk, w0 + lam * (w1 - w0), vy0 + progress * (vy1 - vy0), f0 + lam[:, :, None] * (f1 - f0)

    def __call__(self, times: np.ndarray, x0: np.ndarray, schedule: ModeSchedule) -> tuple[np.ndarray, np.ndarray]:
        P = self.params
        vk, wk, w, vy, f = nodes = self._node_steady_states(times, x0)
        xr = self._states(times, x0, nodes)
        stance = schedule.flags_array(np.asarray(times))
        ur = input_reference(P, stance)
        if self.tire is not None:  # the turn's sliding tire forces (a skid-steer turn slides every wheel)
            # and the ramp's accelerations: m a shared by the wheels, I_zz alpha as a left/right
            # difference of their longitudinal forces; the wheels' torques by Eq. (6)
            yaw = xr[:, X.yaw]
            sliding_tire_inputs(f, w, np.asarray(times, dtype=float), vk, wk, np.all(stance, axis=1).astype(float),
                                np.cos(yaw), np.sin(yaw), P.total_mass, self._yaw_inertia, self._yaw_side,
                                P.wheel_radius, P.wheel_inertia, ur, U.lam_x.start, U.lam_y.start, U.a.start,
                                U.T.start)
        return xr, ur

    def states(self, times: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """``x_ref`` alone: a call's first result, the same numbers (and the same step of the
        command filter), without the inputs."""
        return self._states(times, x0, self._node_steady_states(times, x0))

    def _states(self, times: np.ndarray, x0: np.ndarray, nodes) -> np.ndarray:
        """``x_ref`` from the per-node commands and steady turns ``nodes`` (:meth:`_node_steady_states`)."""
        vk, wk, w, vy, _ = nodes
        xr = self.trunk_reference(times, x0, (vk, wk, vy))
        xr[:, X.q] = self.params.q_stand
        xr[:, X.w] = w
        return xr

    def trunk_reference(self, times: np.ndarray, x0: np.ndarray, node_speeds=None) -> np.ndarray:
        """``x_ref`` with its first 12 entries (CoM velocity, angular velocity, position, Euler
        angles: Eqs. 19-20 and the level or ground-plane attitude) filled, the rest zero.
        ``node_speeds``: per node ``(vx, wz, vy)`` (default: the command and its sideslip)."""
        P = self.params
        t = np.asarray(times, dtype=float) - times[0]
        if node_speeds is None:
            vy = self.steady_state()[1]
            node_speeds = (np.full(len(t), self.vx), np.full(len(t), self.wz), np.full(len(t), vy))
        vx, wz, vy = node_speeds
        xr = np.zeros((len(t), NX))
        if all_constant(vx, wz, vy):  # constant: Eqs. (19)-(20) exactly
            vx, wz, vy = float(vx[0]), float(wz[0]), float(vy[0])
            yaw = x0[X.yaw] + wz * t
            c, s = np.cos(yaw), np.sin(yaw)
            if abs(wz) > 1e-9:
                dx = (vx * (s - s[0]) + vy * (c - c[0])) / wz
                dy = (-vx * (c - c[0]) + vy * (s - s[0])) / wz
            else:
                dx, dy = (vx * c[0] - vy * s[0]) * t, (vx * s[0] + vy * c[0]) * t
        else:  # a ramp: integrate node by node (trapezoids)
            yaw = x0[X.yaw] + _cumulative(wz, t)
            c, s = np.cos(yaw), np.sin(yaw)
            dx, dy = _cumulative(vx * c - vy * s, t), _cumulative(vx * s + vy * c, t)
        xr[:, X.v_x] = vx * c - vy * s
        xr[:, X.v_y] = vx * s + vy * c
        xr[:, X.yaw_rate] = wz
        xr[:, X.p_x] = x0[X.p_x] + dx
        xr[:, X.p_y] = x0[X.p_y] + dy
        xr[:, X.p_z] = self.com_height
        xr[:, X.yaw] = yaw
        if self.ground_plane is not None:  # follow an estimated ground plane (perception-free)
            a, b, c = self.ground_plane
            n = np.array([-b, -c, 1.0]) / np.sqrt(1 + b * b + c * c)
            r = P.wheel_radius
            xr[:, X.p_z] = a + b * xr[:, X.p_x] + c * xr[:, X.p_y] + (self.com_height - r) / n[2]
            xr[:, X.v_z] = b * xr[:, X.v_x] + c * xr[:, X.v_y]
            nh_x = np.cos(yaw) * n[0] + np.sin(yaw) * n[1]  # the normal in the heading frame
            nh_y = -np.sin(yaw) * n[0] + np.cos(yaw) * n[1]
            xr[:, X.pitch] = np.arctan2(nh_x, n[2])
            xr[:, X.roll] = -np.arctan2(nh_y, n[2])
        return xr


def forward_speed(x: np.ndarray) -> float:
    """The CoM's velocity along the heading (m/s) of the MPC state ``x``."""
    yaw = x[X.yaw]
    return math.cos(yaw) * x[X.v_x] + math.sin(yaw) * x[X.v_y]


def _approach(start, target: float, step):
    """``start`` moved towards ``target`` by at most ``step`` (scalars or arrays of steps)."""
    return start + np.clip(target - start, -step, step)


def _step_towards(start: float, target: float, step: float) -> float:
    """:func:`_approach` for one number (numpy's clip of a scalar costs 5 us)."""
    return start + min(max(target - start, -step), step)


def _cumulative(rate: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The integral of ``rate`` over ``t`` from ``t[0]`` (trapezoids), one value per node."""
    out = np.zeros_like(t)
    out[1:] = np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))
    return out


class TrajectoryReference:
    """Trajectory mode: full-state references ``x_ref(t)``, ``u_ref(t)`` given on a time grid
    (e.g. from an offline trajectory optimisation), linearly interpolated; held at the ends."""

    def __init__(self, times: np.ndarray, x_ref: np.ndarray, u_ref: np.ndarray) -> None:
        self.times = np.asarray(times, dtype=float)
        self.x_ref = np.asarray(x_ref, dtype=float)
        self.u_ref = np.asarray(u_ref, dtype=float)
        if self.x_ref.shape != (len(self.times), NX) or self.u_ref.shape != (len(self.times), NU):
            raise ValueError(f"trajectory reference needs x_ref (T, {NX}) and u_ref (T, {NU})")

    def __call__(self, times: np.ndarray, x0: np.ndarray, schedule: ModeSchedule) -> tuple[np.ndarray, np.ndarray]:
        from mpc_expert.solver import interp_rows

        times = np.asarray(times, dtype=float)
        return interp_rows(times, self.times, self.x_ref), interp_rows(times, self.times, self.u_ref)
