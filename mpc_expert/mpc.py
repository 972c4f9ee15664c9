"""The real-time MPC: problem + solver + references + mode schedule, one call per control tick.

``LegoWheelMPC.solve(x, t)`` runs one real-time SQP iteration (warm-started from the previous
plan shifted to ``t``) and returns a :class:`~mpc_expert.solver.Plan`; ``solve_offline`` iterates
to convergence. A solve never raises inside a control loop: a non-finite or failed result
falls back to the previous good plan (shifted), and every outcome is counted in
``status_counts``; only a bad *input* (wrong shape, NaN in the state) raises ``ValueError``.

:func:`state_from_mujoco` turns the simulator state into the MPC's 24-vector.
"""

from __future__ import annotations

import math
import time
from collections import Counter

import mujoco
import numpy as np

from legowheel_gym import robot
from mpc_expert.codegen import BufferedFunction
from mpc_expert.modes import ModeSchedule
from mpc_expert.params import vehicle_params
from mpc_expert.problem import NX, LegoWheelOCP, X
from mpc_expert.reference import VelocityReference, input_reference, standing_com_height
from mpc_expert.solver import Plan, SolveStatus, SqpSolver
from mpc_expert.timing import CallTimes

__all__ = ["LegoWheelMPC", "StateReader", "state_from_mujoco", "standing_state", "VELOCITY_RAMP", "VELOCITY_RAMP_LEAD"]

VELOCITY_RAMP = (5.0, 8.0)  # m/s^2, rad/s^2: how fast the sliding tire's reference takes a new command
VELOCITY_RAMP_LEAD = 0.05  # m/s: how far that ramp may run ahead of the measured speed (VelocityReference)


class StateReader:
    """Reads the MPC state (Eq. 15) from a MuJoCo simulation of ``model``, with its body and joint
    addresses looked up once (the lookups by name were most of a read's 26 us)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.trunk = model.body(robot.TRUNK_BODY).id
        self.leg_qadr = np.array([model.joint(j).qposadr[0] for j in robot.LEG_JOINTS])
        self.wheel_dadr = np.array([model.joint(j).dofadr[0] for j in robot.WHEEL_JOINTS])
        self.leg_dadr = np.array([model.joint(j).dofadr[0] for j in robot.LEG_JOINTS])
        self._jac = np.zeros((3, model.nv))

    def __call__(self, data: mujoco.MjData) -> np.ndarray:
        """The state of ``data`` (after ``mj_forward`` or a step)."""
        mujoco.mj_jacSubtreeCom(self.model, data, self._jac, self.trunk)
        R = data.xmat[self.trunk].reshape(3, 3)
        x = np.empty(NX)
        x[X.v] = self._jac @ data.qvel
        x[X.omega] = R @ data.qvel[3:6]  # the free joint's angular velocity is in the trunk frame
        x[X.p] = data.subtree_com[self.trunk]
        x[X.theta] = robot.euler_zyx(R)
        x[X.q] = data.qpos[self.leg_qadr]
        x[X.w] = data.qvel[self.wheel_dadr]
        return x

    def leg_velocities(self, data: mujoco.MjData) -> np.ndarray:
        """The leg joints' velocities, in the state's joint order (the MPC's ``uj``)."""
        return data.qvel[self.leg_dadr]


def state_from_mujoco(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The MPC state (Eq. 15) of the vehicle in a MuJoCo simulation (after ``mj_forward``)."""
    return StateReader(model)(data)


def standing_state(ocp: LegoWheelOCP, trunk_height: float | None = None) -> np.ndarray:
    """The vehicle standing still on flat ground at the origin."""
    if trunk_height is None:
        trunk_height = robot.vehicle_info(robot.load_spec().compile()).standing_height_m
    x = np.zeros(NX)
    x[X.p_z] = standing_com_height(ocp.params, trunk_height)
    x[X.q] = ocp.params.q_stand
    return x


class LegoWheelMPC:
    """Switched-system MPC in velocity mode (Eqs. 19-22) or with any reference object.

    Args:
        ocp: the problem (default: :class:`LegoWheelOCP` with the paper's weights, 1 s, 25 nodes).
        schedule: the mode schedule (default all-stance driving).
        reference: a callable ``(times, x0, schedule) -> (x_ref, u_ref)``; default velocity mode.
        ramp_lead: with the saturating tire, how far the default velocity reference's ramp may
            run ahead of the measured forward speed (m/s; see
            :class:`~mpc_expert.reference.VelocityReference`), or None.
    """

    def __init__(self, ocp: LegoWheelOCP | None = None, schedule: ModeSchedule | None = None,
                 reference=None, ground: str = "flat", ramp_lead: float | None = VELOCITY_RAMP_LEAD) -> None:
        if ground not in ("flat", "plane"):
            raise ValueError(f"ground must be 'flat' or 'plane', got {ground!r}")
        self.ground = ground
        self.ocp = ocp or LegoWheelOCP(params=vehicle_params())
        self.solver = SqpSolver(self.ocp)
        self.schedule = schedule or ModeSchedule.stance()
        info = robot.vehicle_info(robot.load_spec().compile())
        self.com_height = standing_com_height(self.ocp.params, info.standing_height_m)
        # the saturating tire: Eq. (8) with the model's steady slip, reached along a ramp
        sliding = self.ocp.tire_model == "saturating"
        self.reference = reference or VelocityReference(self.ocp.params, self.com_height,
                                                        tire=self.ocp.tire if sliding else None,
                                                        accel_limits=VELOCITY_RAMP if sliding else None,
                                                        ramp_lead=ramp_lead if sliding else None)
        self.plan: Plan | None = None
        self._last_t: float | None = None
        self.status_counts: Counter = Counter()
        self._last_command: tuple[float, float] | None = None  # the velocity command of the last call
        self.solve_times = CallTimes()  # wall time of each solve (bounded window)
        self.ground_normal = np.array([0.0, 0.0, 1.0])  # unit normal of the last call's ground estimate (world)
        self._wheel_centres = BufferedFunction(self.ocp.wheel_centres)  # casadi's plain call took 47 us

    def set_command(self, vx: float, wz: float) -> None:
        """Velocity-mode command: forward speed (m/s) and yaw rate (rad/s)."""
        if not isinstance(self.reference, VelocityReference):
            raise TypeError("set_command needs the velocity-mode reference")
        self.reference.set_command(vx, wz)

    def reset(self) -> None:
        """Forget the warm start (e.g. at an episode start)."""
        self.solver.has_solution = False
        self.plan = None
        self._last_t = None
        self._last_command = None
        if hasattr(self.reference, "reset"):
            self.reference.reset()

    def set_reference(self, reference) -> None:
        """Switch the reference (e.g. velocity mode after a terrain plan), forgetting the old
        one's command and the new one's command filter: it ramps again from the measured speeds."""
        self.reference = reference
        self._last_command = None
        if hasattr(reference, "reset"):
            reference.reset()

    def solve(self, x: np.ndarray, t: float, iterations: int = 1, ground_height: float | None = None,
              cold_start_iterations: int = 20) -> Plan:
        """One MPC call at time ``t`` (s) from state ``x``; see the module docstring.

        Without a warm start (first call, after :meth:`reset`) it iterates up to
        ``cold_start_iterations`` times: one real-time iteration from a flat guess is poor.
        """
        x = self._checked_state(x)
        start = time.perf_counter()
        if self.solver.has_solution:  # measured yaw is in (-pi, pi]; the plan's is continuous
            x = x.copy()
            x[X.yaw] += 2 * math.pi * round((self.solver.x[0, X.yaw] - x[X.yaw]) / (2 * math.pi))
        if self._last_t is not None:
            self.solver.shift(t - self._last_t)
        normal = self._update_ground(x)
        if self._command_changed() and self.solver.has_solution:
            self._seed_from_reference(x, t)
        backup = (self.solver.x.copy(), self.solver.u.copy(), self.solver.has_solution)
        if not self.solver.has_solution:
            iterations = max(iterations, cold_start_iterations)
        plan = self.solver.solve(x, t, self.reference, self.schedule, max_iterations=iterations,
                                 ground_height=ground_height, ground_normal=normal)
        good = np.all(np.isfinite(plan.u)) and np.all(np.isfinite(plan.x)) and plan.status != SolveStatus.NUMERICAL_ERROR
        if not good:
            self.solver.x, self.solver.u, self.solver.has_solution = backup
            if self.plan is not None:
                plan = Plan(plan.times, backup[0], backup[1], plan.stance, status=plan.status,
                            iterations=plan.iterations)
        self.status_counts[plan.status] += 1
        self.plan = plan
        self._last_t = t
        self.solve_times.add(time.perf_counter() - start)
        return plan

    def hold(self, x: np.ndarray, t: float) -> Plan:
        """The ablation's frozen plan in place of a solve: every node the measured state ``x``, the
        inputs gravity shared equally by the wheels in contact, everything else zero. The ground
        estimate and the bookkeeping are a solve's (status ``"frozen"``)."""
        x = self._checked_state(x)
        self._update_ground(x)
        times = self._node_times(t)
        stance = self.schedule.flags_array(times[:-1])
        self.plan = Plan(times, np.tile(x, (len(times), 1)), input_reference(self.ocp.params, stance), stance,
                         status="frozen")
        self.status_counts["frozen"] += 1
        self._last_t = t
        self.solver.has_solution = False  # a solve after a hold starts cold, from its measured state
        return self.plan

    @staticmethod
    def _checked_state(x) -> np.ndarray:
        """``x`` as a float vector; a wrong shape or a NaN/inf raises ``ValueError`` naming it."""
        x = np.asarray(x, dtype=float)
        if x.shape != (NX,):
            raise ValueError(f"MPC state must have shape ({NX},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"MPC state contains NaN or inf at indices {np.flatnonzero(~np.isfinite(x)).tolist()}")
        return x

    def _update_ground(self, x: np.ndarray) -> np.ndarray | None:
        """With ``ground="plane"`` in velocity mode: the ground plane through the wheels, given to
        the reference; returns its normal (None: flat, or a reference with its own wheel heights)."""
        if self.ground != "plane" or hasattr(self.reference, "wheel_heights"):
            self.ground_normal = np.array([0.0, 0.0, 1.0])
            return None
        normal, plane = self.estimate_ground_plane(x)
        if hasattr(self.reference, "ground_plane"):
            self.reference.ground_plane = plane
        self.ground_normal = normal
        return normal

    def _node_times(self, t: float) -> np.ndarray:
        """The horizon's node times from ``t``."""
        return t + np.arange(self.ocp.num_nodes + 1) * self.ocp.dt

    def _command_changed(self) -> bool:
        """Whether the sliding reference's command moved since the last call (by more than 0.2 m/s
        or 0.5 rad/s)."""
        ref = self.reference
        if not (isinstance(ref, VelocityReference) and ref.accel_limits is not None):
            return False
        now, before = (ref.vx, ref.wz), self._last_command
        self._last_command = now
        return before is not None and (abs(now[0] - before[0]) > 0.2 or abs(now[1] - before[1]) > 0.5)

    def _seed_from_reference(self, x: np.ndarray, t: float) -> None:
        """Warm start from the reference instead of the shifted plan. A plan turning one way,
        shifted, stayed a local minimum for 0.3 s after the command reversed the turn (the one
        real-time iteration a call could not leave it, and passed through not turning at all)."""
        xr, ur = self.reference(self._node_times(t), x, self.schedule)
        self.solver.x[1:] = xr[1:]
        self.solver.u[:] = ur[:-1]

    def estimate_ground_plane(self, x: np.ndarray) -> tuple[np.ndarray, tuple[float, float, float]]:
        """Perception-free ground estimate: the plane ``z = a + b x + c y`` through the wheel
        centres (least squares; the paper's "estimated through the state estimation"), and its
        unit normal. Falls back to flat when the fit is ill-conditioned."""
        c = self._wheel_centres(x)[0]
        A = np.column_stack([np.ones(4), c[0], c[1]])
        coef, *_ = np.linalg.lstsq(A, c[2], rcond=None)
        a, b, cc = (float(v) for v in coef)
        if not np.all(np.isfinite(coef)) or abs(b) > 2 or abs(cc) > 2:
            return np.array([0.0, 0.0, 1.0]), (float(np.mean(c[2])), 0.0, 0.0)
        n = np.array([-b, -cc, 1.0])
        return n / np.linalg.norm(n), (a, b, cc)

    def solve_offline(self, x: np.ndarray, t: float = 0.0, max_iterations: int = 100) -> Plan:
        """Iterate to convergence (cold start) and return the plan."""
        self.reset()
        plan = self.solver.solve(x, t, self.reference, self.schedule, max_iterations=max_iterations)
        self.status_counts[plan.status] += 1
        self.plan = plan
        self._last_t = t
        return plan
