"""The conventional baseline: the HAA robot with wheels as moving contact points (paper Ref. [20]).

What the paper compares the LegoWheel against (Sections 4.7-4.9, Tables 2-3, Fig. 9): a
wheeled-legged robot with a hip abduction (HAA) joint per leg whose MPC treats each wheel as a
contact point that rolls along the wheel's heading, with no wheel dynamics, no tire model and no
feed-forward wheel torque; the wheels only track the contact points' speed.

:class:`ContactPointOCP` — same solver, same sizes (24 states, 28 inputs), other meaning:

* state ``x = [v (3), omega (3), p (3), theta (3), q_j (12)]``: CoM velocity and angular
  velocity (world), CoM position, ZYX angles, leg angles (HAA, HFE, KFE per leg); no wheel
  speeds (no wheel dynamics);
* input ``u = [lambda (12), u_j (12), w (4)]``: contact forces (world), joint velocities, and the
  wheels' rolling speeds (rad/s), which set the contact points' speed along the heading;
* dynamics: the same single rigid body (Eqs. 1-2) with the 12-joint kinematics, explicit Euler;
* per leg in contact: the wheel centre's normal velocity (with the same Baumgarte term as the
  LegoWheel's), its velocity along the heading ``= r w`` (rolling), and across it ``= 0`` (the
  moving contact point does not slide sideways) unless ``lateral_free`` — a spot turn needs the
  wheels to slide sideways (HAA cannot steer a wheel), and the paper's HAA robot skid-steered;
  in swing, ``lambda = 0`` and the normal velocity on the swing profile;
* inequalities (relaxed barriers): friction cones (Eq. 37 form) and joint limits; no wheel
  torque limit (no wheel torque in the model).

:class:`ContactPointController` runs it at 100 Hz with the same whole-body controller
(:class:`~mpc_expert.wbc.WholeBodyController`, 16 actuators) at the control rate: its base and
force feed-forward from the plan, the reference height, level attitude and standing posture as
the LegoWheel expert's WBC on flat ground; the lateral contact row hard unless
``lateral_free``, and then the tangential forces pinned to the tires' as for the LegoWheel's
skid steering. On top, the impedance law of the paper's Section 4.8: leg torques
``tau_wbc + kp (q* - q) + kd (qd* - qd)`` on the MPC's planned joints, HAA ``kp = 200, kd = 10``
and HFE/KFE ``kp = 20, kd = 2``; wheel torques ``kd_wheel (w* - w)`` only (``kp = 0``;
``kd_wheel = 1`` for the straight line, 3 for the spot-turn robot), no feed-forward, ``w*``
the contact points' speed.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import mujoco
import numpy as np

from legowheel_gym import robot
from legowheel_gym.base import LegoWheelEnv
from mpc_expert.models.kinematics import euler_rates_zyx, wheel_velocity_world
from mpc_expert.models.skid_steer import wheel_speed_reference
from mpc_expert.modes import ModeSchedule
from mpc_expert.mpc import LegoWheelMPC, state_from_mujoco
from mpc_expert.params import VehicleParams, vehicle_params
from mpc_expert.problem import NU, NX, U, X, LegoWheelOCP, default_Q
from mpc_expert.reference import VelocityReference, input_reference
from mpc_expert.timing import ControllerTiming
from mpc_expert.wbc import PinocchioRobot, WbcTarget, WholeBodyController

__all__ = ["haa_vehicle_params", "ContactPointX", "ContactPointU", "ContactPointOCP", "ContactPointReference",
           "contact_point_state", "ImpedanceGains", "ContactPointController"]

# per-leg equality rows
_EQ_NORMAL, _EQ_LATERAL, _EQ_ROLL, _EQ_LAM = 0, 1, 2, 3  # _EQ_LAM: 3 rows
_EQ_PER_LEG = 6


class ContactPointX:
    """Slices of the contact-point state: the trunk as in :class:`~mpc_expert.problem.X` (whose
    component indices, ``X.yaw`` and the rest, hold here too), then 12 leg angles."""

    v, omega, p, theta, q = X.v, X.omega, X.p, X.theta, slice(12, 24)
    trunk = slice(0, 12)
    """``v, omega, p, theta``: the first 12 entries, as in the LegoWheel's state."""


class ContactPointU:
    """Slices of the contact-point input: contact forces, 12 joint velocities, rolling speeds (rad/s)."""

    lam, uj, w = U.lam, slice(12, 24), slice(24, 28)


def haa_vehicle_params() -> VehicleParams:
    """:class:`VehicleParams` of ``assets/legowheel_haa.xml`` (12 leg angles, ``haa=True``)."""
    return vehicle_params(mujoco.MjModel.from_xml_path(str(robot.HAA_ASSET_PATH)))


def default_contact_point_Q() -> np.ndarray:
    """Table 4's trunk weights; joints HAA 500, HFE 500, KFE 400 (Table 4's HFE and KFE)."""
    return np.concatenate([default_Q()[:12], np.tile([500.0, 500.0, 400.0], 4)])


def default_contact_point_R() -> np.ndarray:
    """Table 5's force weights, 1000 on the joint velocities, 1 on the rolling speeds.

    Table 5's 80 000 on the joint velocities (fine for the LegoWheel, whose legs hold its roll
    with no motion) froze the HAA legs' plan: the robot's roll drifted to -0.45 rad with the
    legs splaying within 8 s at 1 m/s; with 1000 |roll| stays below 0.01 (5 seeds).
    """
    return np.array([10, 10, 1] * 4 + [1000] * 12 + [1] * 4, dtype=float)


@dataclass
class ContactPointOCP(LegoWheelOCP):
    """The contact-point problem (see the module docstring); the solver's interface of
    :class:`~mpc_expert.problem.LegoWheelOCP`."""

    params: VehicleParams = field(default_factory=haa_vehicle_params)
    Q: np.ndarray = field(default_factory=default_contact_point_Q)
    R: np.ndarray = field(default_factory=default_contact_point_R)
    lateral_free: bool = False  # ContactPointController sets it at every call (turning or not)
    tire_model: str = "linear"  # no tire here: the wheels roll (hard rows), so no Eq. (8) reference

    def _build(self) -> None:
        P = self.params
        if not P.haa:
            raise ValueError("ContactPointOCP models the HAA variant: pass haa_vehicle_params()")
        x = ca.SX.sym("x", NX)
        u = ca.SX.sym("u", NU)
        wheel_ref = ca.SX.sym("wheel_ref", 11)
        vz_ref, z_ref, normal = wheel_ref[0:4], wheel_ref[4:8], wheel_ref[8:11]
        v, omega, p, theta = x[ContactPointX.v], x[ContactPointX.omega], x[ContactPointX.p], x[ContactPointX.theta]
        qj = x[ContactPointX.q]
        lam = ca.reshape(u[ContactPointU.lam], 3, 4)
        uj, roll = u[ContactPointU.uj], u[ContactPointU.w]
        r = P.wheel_radius
        centres, v_dot, omega_dot = self.rigid_body(p, theta, omega, qj, lam, normal, None)  # no I_dot here
        xdot = ca.vertcat(v_dot, omega_dot, v, euler_rates_zyx(theta, omega), uj)
        x_next = x + self.dt * xdot
        ex, ey = self.terrain_frame(theta, normal)
        eq, ineq = [], []
        for i in range(4):
            vel = wheel_velocity_world(P, i, v, omega, theta, qj, uj)
            fx, fy, fz = ca.dot(ex, lam[:, i]), ca.dot(ey, lam[:, i]), ca.dot(normal, lam[:, i])
            eq += [self.normal_velocity_row(normal, vel, centres[:, i], vz_ref[i], z_ref[i]),
                   ca.dot(ey, vel),                 # the contact point does not slide sideways
                   ca.dot(ex, vel) - r * roll[i],   # it rolls at the wheel's speed
                   lam[0, i], lam[1, i], lam[2, i]]
            ineq.append(self.friction_cone(fx, fy, fz))
        self._finish_build(x, u, wheel_ref, x_next, xdot, centres, eq, ineq + [self.joint_limits(qj)], _EQ_PER_LEG,
                           [(self.friction_barrier, slice(0, 4)), (self.joint_barrier, slice(4, 28))])

    def active_rows(self, stance: np.ndarray, first_node: bool = False, positions: bool = False) -> np.ndarray:
        """Equality rows for contact flags ``stance``: normal, (lateral,) rolling in contact;
        normal and ``lambda = 0`` in swing. No wheel-position rows (``positions``) here."""
        if positions:
            raise ValueError("ContactPointOCP has no wheel-position rows")
        # at the first node (the measured state) no lateral row: there it turned the measured
        # sideways velocity of the wheels into HAA velocities, which the impedance law's HAA
        # damping (kd = 10) then fed back (it spun the standing robot at 2 rad/s within 0.6 s)
        lateral = not (self.lateral_free or first_node)
        contact = (_EQ_NORMAL, _EQ_LATERAL, _EQ_ROLL) if lateral else (_EQ_NORMAL, _EQ_ROLL)
        swing = (_EQ_NORMAL, _EQ_LAM, _EQ_LAM + 1, _EQ_LAM + 2)
        return np.array([i * _EQ_PER_LEG + k for i, s in enumerate(stance) for k in (contact if s else swing)])


class ContactPointReference(VelocityReference):
    """Velocity mode for the contact-point model: the trunk as Eqs. (19-20), the standing
    posture (12 angles), and Eq. (22)'s no-slip rolling speeds as the input reference."""

    def __call__(self, times: np.ndarray, x0: np.ndarray, schedule: ModeSchedule) -> tuple[np.ndarray, np.ndarray]:
        P = self.params
        xr = self.trunk_reference(times, x0)
        xr[:, ContactPointX.q] = P.q_stand
        stance = schedule.flags_array(np.asarray(times))
        ur = input_reference(P, stance)
        ur[:, ContactPointU.w] = wheel_speed_reference(self.vx, self.wz, P.wheel_radius, P.track_width) * stance
        return xr, ur


def contact_point_state(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The contact-point MPC's state of the HAA vehicle in a MuJoCo simulation."""
    x = np.empty(NX)
    x[ContactPointX.trunk] = state_from_mujoco(model, data)[ContactPointX.trunk]
    x[ContactPointX.q] = [data.qpos[model.joint(j).qposadr[0]] for j in robot.HAA_LEG_JOINTS]
    return x


@dataclass
class ImpedanceGains:
    """The paper's joint gains for the HAA robot (Section 4.8): HAA kp 200, kd 10; HFE and KFE
    kp 20, kd 2; wheels kp 0, kd 1 (3 for the spot turn, Section 4.9)."""

    kp_haa: float = 200.0
    kd_haa: float = 10.0
    kp_joint: float = 20.0
    kd_joint: float = 2.0
    kd_wheel: float = 1.0

    def leg_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(kp, kd) for the 12 leg joints in action order (HAA, HFE, KFE per leg)."""
        return (np.tile([self.kp_haa, self.kp_joint, self.kp_joint], 4),
                np.tile([self.kd_haa, self.kd_joint, self.kd_joint], 4))


class ContactPointController:
    """The conventional controller as a policy (SB3-style ``predict``) on the HAA vehicle.

    Args:
        env: ``LegoWheel-Flat-v0`` made with ``vehicle="haa"`` and ``control_mode="torque"``
            (500 Hz is the paper's architecture; the MPC runs at ``mpc_rate`` on a fixed grid).
        gains: the impedance gains (default the paper's straight-line ones).
        lateral_free: drop the no-sideways-slip row (a spot turn needs it; see the module
            docstring). ``None``: free while the commanded yaw rate is at least 0.02 rad/s.
        yaw_rate_loop: raise the commanded yaw rate by an integrator on the measured one (time
            constant 0.3 s, gain within [1, 5], back to 1 at each new command). Ours, not [20]'s: the contact-point model has no
            slip, so a skid-steer turn reaches about half the command, and the paper's Table 3
            compares the robots at the same measured 2.5 rad/s.
        wheel_speed: what the wheels' speed loop tracks: ``"reference"``, the contact points'
            speeds in the velocity reference (Eq. 22's no-slip kinematics, the turn scaled by the
            yaw-rate loop), or ``"plan"``, the MPC's planned rolling speeds one node (40 ms)
            ahead. With ``"plan"`` the spot turn reached 1.6 rad/s and drifted backwards at
            0.65 m/s (the plan turns with lateral forces the tires do not give), so the default
            is the reference; on the straight line "plan" rises in 0.92 s and stays 5.7 % short
            of 0.8 m/s (``docs/paper/fig9_speed_tracking.md``).
    """

    def __init__(self, env: Any, gains: ImpedanceGains | None = None, mpc_rate: float = 100.0,
                 lateral_free: bool | None = None, yaw_rate_loop: bool = True, wheel_speed: str = "reference") -> None:
        u: LegoWheelEnv = env.unwrapped
        if not isinstance(u, LegoWheelEnv):
            raise TypeError(f"ContactPointController needs a LegoWheel environment, got {type(u).__name__}")
        if u.vehicle != "haa":
            raise ValueError(f"ContactPointController drives the HAA variant (vehicle='haa'), got vehicle={u.vehicle!r}")
        if u.command_size != 2:
            raise ValueError(f"ContactPointController drives velocity commands on flat ground "
                             f"(LegoWheel-Flat-v0), the paper's comparisons; got the {u.terrain.name!r} task")
        if u.control_mode != "torque":
            raise ValueError(f"ContactPointController outputs motor torques: make the env with "
                             f"control_mode='torque', got {u.control_mode!r}")
        if wheel_speed not in ("reference", "plan"):
            raise ValueError(f"wheel_speed must be 'reference' or 'plan', got {wheel_speed!r}")
        self.wheel_speed = wheel_speed
        self.env = u
        self.gains = gains or ImpedanceGains()
        self.ocp = ContactPointOCP(tire=u.tire_params)
        params = self.ocp.params
        self.mpc = LegoWheelMPC(self.ocp)
        self.reference = ContactPointReference(params, self.mpc.com_height)
        self.mpc.reference = self.reference
        self.wbc = WholeBodyController(PinocchioRobot(robot.HAA_ASSET_PATH), wheel_radius=u.info.wheel_radius_m,
                                       torque_limit=u.info.torque_limit_Nm)
        self.lateral_free = lateral_free
        self.yaw_rate_loop = yaw_rate_loop
        self.mpc_period = 1.0 / mpc_rate
        self.timing = ControllerTiming()
        self.reset()

    def reset(self) -> None:
        """Forget the warm start and the yaw-rate loop (call at every episode start)."""
        self.mpc.reset()
        self._next_mpc = -1.0
        self._plan_t = 0.0
        self._ground = None
        self.yaw_gain = 1.0
        self._last_wz = 0.0

    def _command(self) -> tuple[float, float]:
        cmd = self.env.command_vector()
        return float(cmd[0]), float(cmd[1])

    def predict(self, obs: Any = None, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Motor torques (normalised) for the environment's current (privileged) state."""
        u = self.env
        m, d = u.model, u.data
        t = u.time_s
        if t >= self._next_mpc - 1e-9:
            start = time.perf_counter()
            vx, wz = self._command()
            x = contact_point_state(m, d)
            if wz != self._last_wz:  # a new command: the slip of the last one does not carry over
                self.yaw_gain, self._last_wz = 1.0, wz
            turning = abs(wz) >= 0.02
            if self.yaw_rate_loop and turning:
                err = (wz - float(x[X.yaw_rate])) / max(abs(wz), 0.1) * math.copysign(1.0, wz)
                self.yaw_gain = float(np.clip(self.yaw_gain + self.mpc_period / 0.3 * err, 1.0, 5.0))
            self.reference.set_command(vx, wz * self.yaw_gain)
            # fixed-heading wheels turn only by sliding sideways (with the row hard a 0.15 rad/s
            # command turned at 0.05)
            self.ocp.lateral_free = turning if self.lateral_free is None else bool(self.lateral_free)
            self.mpc.solve(x, t)
            self._plan_t = t
            self._next_mpc = (math.floor(t / self.mpc_period + 1e-9) + 1) * self.mpc_period
            self.timing.mpc.add(time.perf_counter() - start)
        start = time.perf_counter()
        plan = self.mpc.plan
        tp = t - self._plan_t + plan.times[0]
        xs, us = plan.state_at(tp), plan.input_at(tp)
        w_cmd = self._wheel_command(plan)
        target = self._wbc_target(xs, us, tp, w_cmd)
        q, v = self.wbc.robot.from_mujoco(m, d)
        tau = self.wbc.compute(q, v, target, u.tire_params.mu)
        # the impedance law: WBC feed-forward plus joint PD on the plan; wheels speed-damped only
        kp, kd = self.gains.leg_arrays()
        qj, qdj = d.qpos[u.leg_qadr], d.qvel[u.leg_dadr]
        out = np.empty(16)
        out[:12] = tau[:12] + kp * (xs[ContactPointX.q] - qj) + kd * (us[ContactPointU.uj] - qdj)
        out[12:] = self.gains.kd_wheel * (w_cmd - d.qvel[u.wheel_dadr])
        self.timing.wbc.add(time.perf_counter() - start)
        lim = u.info.torque_limit_Nm
        return (np.clip(out, -lim, lim) / lim).astype(np.float32), state

    def _wheel_command(self, plan) -> np.ndarray:
        """The wheels' speed targets (rad/s): the contact points' rolling speed (see ``wheel_speed``)."""
        if self.wheel_speed == "plan":
            # one node ahead: node 0's is the measured state's by construction (its rolling row),
            # so it never asks a wheel to speed up
            return plan.u[min(1, len(plan.u) - 1), ContactPointU.w]
        P = self.ocp.params
        return wheel_speed_reference(self.reference.vx, self.reference.wz, P.wheel_radius, P.track_width)

    def _wbc_target(self, xs: np.ndarray, us: np.ndarray, t: float, wheel_speed: np.ndarray) -> WbcTarget:
        u, d, P = self.env, self.env.data, self.ocp.params
        com_offset = d.subtree_com[u.trunk_id] - d.xpos[u.trunk_id]
        lam = us[ContactPointU.lam].reshape(4, 3).T
        sched = self.mpc.schedule
        stance = np.array(sched.flags_array(np.array([t]))[0], dtype=bool)
        if self._ground is None:
            self._ground = float(np.min(u.wheel_positions()[:, 2])) - P.wheel_radius
        # as the LegoWheel expert's WBC on flat ground: the reference's height, level attitude
        # and standing posture (tracking the plan's, which starts at the measured state each
        # call, let a spot turn roll the trunk 0.5-0.7 rad with two HAA joints at their limit)
        base_pos = xs[ContactPointX.p] - com_offset
        base_pos[2] = self._ground + self.mpc.com_height - com_offset[2]
        rpy = np.array([0.0, 0.0, xs[X.yaw]])
        omega = np.array([0.0, 0.0, xs[X.yaw_rate]])
        base_vel = np.array([xs[X.v_x], xs[X.v_y], 0.0])
        free = self.ocp.lateral_free
        return WbcTarget(
            base_pos=base_pos, base_vel=base_vel, base_acc=P.gravity + lam.sum(axis=1) / P.total_mass,
            base_rpy=rpy, base_omega=omega, base_omega_dot=np.zeros(3),
            q=P.q_stand.copy(), qd=np.zeros(12), wheel_speed=wheel_speed,
            wheel_acc=np.zeros(4),
            forces=lam, wheel_torque=np.zeros(4), stance=stance,
            swing_z=np.array([self._ground + P.wheel_radius + sched.swing_height(t, i) for i in range(4)]),
            swing_vz=np.array([sched.swing_velocity(t, i) for i in range(4)]),
            # sliding sideways (lateral rows free) the tangential forces are the tires', as for the
            # LegoWheel's skid steering (the QP's own lateral forces let the trunk sink 17 cm)
            tire_forces=np.stack([u.tires.fx, u.tires.fy], axis=1) if free else None,
            contact_normals=u.tires.contact_normal, lateral_no_slip=not free)

    def stats(self) -> dict[str, Any]:
        """Per-call timing (median over the last calls and maximum, ms) and solver status counts."""
        return {**self.timing.stats(),
                "mpc_status": dict(Counter(self.mpc.status_counts)), "wbc_failures": self.wbc.failures}
