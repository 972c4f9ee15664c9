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

import casadi as ca
import numpy as np

from mpc_expert.models.kinematics import com_base, leg_angles, wheel_centre_base
from mpc_expert.models.skid_steer import steady_turn, wheel_speed_reference
from mpc_expert.modes import ModeSchedule
from mpc_expert.params import VehicleParams
from mpc_expert.problem import NU, NX, X

__all__ = ["standing_com_height", "standing_contacts", "input_reference", "VelocityReference", "TrajectoryReference"]


def standing_com_height(params: VehicleParams, trunk_height: float) -> float:
    """CoM height (m) over flat ground for the standing posture at ``trunk_height``."""
    return float(trunk_height + np.array(ca.DM(com_base(params, params.q_stand)))[2, 0])


def input_reference(params: VehicleParams, stance: np.ndarray) -> np.ndarray:
    """``u_ref`` for contact flags ``stance`` (n x 4): weight shared by the wheels in contact."""
    stance = np.atleast_2d(stance).astype(float)
    u = np.zeros((len(stance), NU))
    n = np.maximum(stance.sum(axis=1, keepdims=True), 1.0)
    weight = -params.total_mass * params.gravity[2]
    u[:, 2:12:3] = stance * weight / n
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
    """

    def __init__(self, params: VehicleParams, com_height: float, vx: float = 0.0, wz: float = 0.0,
                 tire=None) -> None:
        self.params = params
        self.com_height = float(com_height)
        self.tire = tire
        self._contacts = standing_contacts(params) if tire is not None else None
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

    def steady_state(self) -> tuple[np.ndarray, float, np.ndarray]:
        """The command's reference wheel speeds (4, rad/s), lateral CoM velocity (m/s) and tire
        forces (4 x 2, heading frame, N)."""
        P = self.params
        if self.tire is None:
            return wheel_speed_reference(self.vx / self.drive_efficiency, self.wz / self.turn_efficiency,
                                         P.wheel_radius, P.track_width), 0.0, np.zeros((4, 2))
        key = (round(self.vx, 4), round(self.wz, 4))
        if key not in self._turn_cache:
            if len(self._turn_cache) > 1000:  # bounded: commands are continuous on the goal tasks
                self._turn_cache.clear()
            xy, loads = self._contacts
            self._turn_cache[key] = steady_turn(xy, loads, self.tire, P.total_mass, P.wheel_radius, *key,
                                                com_height_m=self.com_height)
        return self._turn_cache[key]

    def __call__(self, times: np.ndarray, x0: np.ndarray, schedule: ModeSchedule) -> tuple[np.ndarray, np.ndarray]:
        P = self.params
        xr = self.trunk_reference(times, x0)
        xr[:, X.q] = P.q_stand
        w, _, f = self.steady_state()
        xr[:, X.w] = w
        stance = schedule.flags_array(np.asarray(times))
        ur = input_reference(P, stance)
        if np.any(f):  # the turn's sliding tire forces (a skid-steer turn slides every wheel)
            full = np.all(stance, axis=1, keepdims=True)
            c, s = np.cos(xr[:, 11])[:, None], np.sin(xr[:, 11])[:, None]
            ur[:, 0:12:3] = full * (c * f[:, 0] - s * f[:, 1])
            ur[:, 1:12:3] = full * (s * f[:, 0] + c * f[:, 1])
            ur[:, 24:28] = full * P.wheel_radius * f[:, 0]  # Eq. (6) at a steady spin
        return xr, ur

    def trunk_reference(self, times: np.ndarray, x0: np.ndarray) -> np.ndarray:
        """``x_ref`` with its first 12 entries (CoM velocity, angular velocity, position, Euler
        angles: Eqs. 19-20 and the level or ground-plane attitude) filled, the rest zero."""
        P = self.params
        t = np.asarray(times, dtype=float) - times[0]
        yaw = x0[X.theta][2] + self.wz * t
        vx, wz = self.vx, self.wz
        vy = self.steady_state()[1]
        c, s = np.cos(yaw), np.sin(yaw)
        xr = np.zeros((len(t), NX))
        xr[:, 0] = vx * c - vy * s
        xr[:, 1] = vx * s + vy * c
        xr[:, 5] = wz
        if abs(wz) > 1e-9:
            dx = (vx * (s - s[0]) + vy * (c - c[0])) / wz
            dy = (-vx * (c - c[0]) + vy * (s - s[0])) / wz
        else:
            dx, dy = (vx * c[0] - vy * s[0]) * t, (vx * s[0] + vy * c[0]) * t
        xr[:, 6] = x0[X.p][0] + dx
        xr[:, 7] = x0[X.p][1] + dy
        xr[:, 8] = self.com_height
        xr[:, 11] = yaw
        if self.ground_plane is not None:  # follow an estimated ground plane (perception-free)
            a, b, c = self.ground_plane
            n = np.array([-b, -c, 1.0]) / np.sqrt(1 + b * b + c * c)
            r = P.wheel_radius
            xr[:, 8] = a + b * xr[:, 6] + c * xr[:, 7] + (self.com_height - r) / n[2]
            xr[:, 2] = b * xr[:, 0] + c * xr[:, 1]
            nh_x = np.cos(yaw) * n[0] + np.sin(yaw) * n[1]  # the normal in the heading frame
            nh_y = -np.sin(yaw) * n[0] + np.cos(yaw) * n[1]
            xr[:, 10] = np.arctan2(nh_x, n[2])
            xr[:, 9] = -np.arctan2(nh_y, n[2])
        return xr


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
        from mpc_expert.solver import _interp_rows

        times = np.asarray(times, dtype=float)
        return _interp_rows(times, self.times, self.x_ref), _interp_rows(times, self.times, self.u_ref)
