"""Whole-body controller: a weighted QP (proxsuite, dense) on the floating-base dynamics.

Pinocchio's model is parsed from the same MJCF as the simulator. Variables
``z = [qdd (18), f (12), tau (12)]`` (22, 12, 16 on the HAA variant) — generalized accelerations (Pinocchio's convention: base
linear and angular acceleration in the base frame), contact forces at the four contact
points (world frame) and motor torques (8 legs, 4 wheels).

Hard constraints: the floating-base equations of motion ``M qdd + h = S^T tau + sum J_c^T f``;
for a wheel in contact, zero acceleration of its contact point along the normal and along
the rolling direction (the lateral row is left free: without HAA joints the 12 x 18 stance
Jacobian has rank 11, and skid steering needs lateral slip, which the tire model supplies;
``WbcTarget.lateral_no_slip`` adds it, for the HAA robot's contact-point controller);
with ``WbcTarget.tire_forces`` (sliding wheels, skid steering) the tangential components of a
stance wheel are pinned to the tire's forces instead of the rolling row and the pyramid;
for a wheel in the air, ``f = 0``; friction pyramids in the wheel heading frame
``|f_x|, |f_y| <= mu f_z``, ``f_z >= 0``; torque limits ``|tau| <= 33.5 N m``.

Weighted tasks (least squares, weights in :class:`WbcWeights`): base linear and angular
acceleration from the MPC plan with PD feedback (1), swing-wheel vertical (and in trajectory mode forward) tracking (100), in trajectory mode
the planned x of the rolling wheels (10),
leg joint tracking (0.01: a regulariser; with weight 1 it overrode the base task and the trunk
sank 10 cm while accelerating to 1 m/s; a swinging leg's joints at most 0.01 whatever the weight), wheel speed tracking (1), contact forces towards the
MPC's (0.01), torque regularisation (1e-4); on a diagonal wheel pair (the trot,
:mod:`mpc_expert.balance`) the CoM's acceleration relative to the support line along its
normal (1000). Weighted rather than hierarchical: one QP per tick, as in
legged_control. One QP object per number of equality rows (it depends on the contact mode),
each built once and warm-started; a failed solve returns the previous torques (or zero) and is
counted in ``failures``. The QP's numbers are written each tick by compiled kernels
(:mod:`mpc_expert.wbc_qp`) into arrays allocated once: what is left in Python is Pinocchio's
kinematics and proxsuite's solve. proxsuite solves the QP with the torques eliminated
(:meth:`~mpc_expert.wbc_qp.WbcQp.condense`: the equations of motion's actuated rows give
``tau`` from ``qdd`` and ``f``), 30 variables in place of 42 and 12 equality rows fewer (34,
50 and 16 on the HAA variant), the same minimiser: proxsuite's update and solve took 0.65-0.67
of the full QP's on recorded ticks of straight driving, the spot turn and the trot
(``scripts/bench_wbc.py``; the condensation itself about 7 us), and the actions of 3000
closed-loop ticks stayed equal to float32 rounding. Where proxsuite calls the condensed QP
infeasible, the full one is solved before the tick falls back (``full_qp_solves``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import mujoco
import numpy as np
import pinocchio as pin
import proxsuite

from legowheel_gym import robot
from mpc_expert.wbc_qp import Kinematics, QpLayout, WbcQp, all_finite, clipped

__all__ = ["WbcWeights", "WbcTarget", "PinocchioRobot", "WholeBodyController", "new_qp"]


@dataclass
class WbcWeights:
    """Task weights and feedback gains of the WBC."""

    base: float = 1.0
    swing: float = 100.0
    joints: float = 0.01
    wheels: float = 1.0
    forces: float = 0.01
    torque: float = 1e-4
    kp_base: float = 100.0
    kd_base: float = 20.0
    kp_joint: float = 100.0
    kd_joint: float = 20.0
    kd_wheel: float = 20.0
    kp_swing: float = 400.0
    kd_swing: float = 40.0
    stance_x: float = 1.0
    kp_stance_x: float = 100.0
    kd_stance_x: float = 20.0
    balance: float = 1000.0


@dataclass
class WbcTarget:
    """What the WBC tracks at one tick (world frame unless said otherwise).

    Attributes:
        base_pos, base_vel, base_acc: desired trunk position (m), velocity, acceleration.
        base_rpy, base_omega, base_omega_dot: desired ZYX angles, angular velocity, acceleration.
        q, qd: desired leg joint angles and speeds (8; 12 on the HAA variant).
        wheel_speed, wheel_acc: desired wheel speeds and accelerations (4).
        forces: desired contact forces (3 x 4, world).
        wheel_torque: desired wheel torques (4).
        stance: contact flags (4 bools).
        swing_z, swing_vz: desired wheel-centre height and vertical speed of swing legs (4).
        swing_x, swing_vx: desired wheel-centre x (world) and its speed, or None (velocity mode:
            only swing heights are tracked). In trajectory mode: the planned paths; swinging
            wheels track them with the swing weight, rolling ones with ``stance_x``.
        contact_normals: (4, 3) unit contact normals (world) of the wheels, or None for
            vertical ones (flat ground). The contact rows and friction pyramids use them.
        tire_forces: (4, 2) the tire's current longitudinal and lateral forces per wheel (N,
            heading frame), or None. A wheel in contact gets each finite component pinned
            (a NaN keeps the QP's own: the rolling row for the longitudinal one, a free lateral
            force), in place of that component's rolling row and friction-pyramid rows (the tire
            already limits it to its cone). Both pinned: the wheels may slip, as skid steering
            needs, and the QP chooses normal forces, accelerations and torques around what the
            tires deliver; wheel speeds then act through the tires' slip (the wheel-speed task),
            not through a force the QP picks. Lateral only: the wheel rolls, and the QP cannot
            lean on a lateral force the tire does not deliver.
        pin_forces: pin each stance wheel's tangential components to those of ``forces`` in its
            heading frame instead (both components; ``tire_forces`` is then ignored): the MPC's
            planned tire forces, when its plan slides the wheels.
        lateral_no_slip: also hold a stance wheel's lateral contact acceleration at zero (hard
            row): the contact-point model of the conventional HAA robot, whose 12 x 22 stance
            Jacobian has full rank. Without HAA the 12 x 18 one has rank 11: standing still the
            rows stay consistent, but in motion they over-constrain the trunk (and skid
            steering needs the slide), so the LegoWheel expert leaves the row free. On one
            diagonal pair the 6 x 18 Jacobian has full rank; the trot's balance uses the row
            with ``BalanceGains(lateral="no_slip")`` (by default it pins the tires' lateral
            forces instead, so that the pair can yaw).
        balance: ``(n, acc)``: a task (weight ``WbcWeights.balance``) on the horizontal
            acceleration of the CoM relative to the mean of the stance wheel centres, along the
            unit vector ``n`` (2, world x-y), towards ``acc`` (m/s^2); ``last_balance`` keeps the
            planned and requested values. See :mod:`mpc_expert.balance`.
        base_horizontal: track the base's horizontal position, velocity and acceleration
            (False: only its height; the attitude task is unaffected).
        wheel_weights: (4,) factors on the wheel-speed task's weight per wheel, or None (all 1).
        A NaN in ``swing_x`` means no x task for that wheel.
        swing_x_axis: (2,) world x-y unit vector along which ``swing_x`` / ``swing_vx`` are
            coordinates and speeds, or None (world x). The trot's balance gives the heading.
    """

    base_pos: np.ndarray
    base_vel: np.ndarray
    base_acc: np.ndarray
    base_rpy: np.ndarray
    base_omega: np.ndarray
    base_omega_dot: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    wheel_speed: np.ndarray
    wheel_acc: np.ndarray
    forces: np.ndarray
    wheel_torque: np.ndarray
    stance: np.ndarray
    swing_z: np.ndarray
    swing_vz: np.ndarray
    contact_normals: np.ndarray | None = None
    swing_x: np.ndarray | None = None
    swing_vx: np.ndarray | None = None
    tire_forces: np.ndarray | None = None
    pin_forces: bool = False
    lateral_no_slip: bool = False
    balance: tuple[np.ndarray, float] | None = None
    base_horizontal: bool = True
    wheel_weights: np.ndarray | None = None
    swing_x_axis: np.ndarray | None = None


_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED


def new_qp(n: int, n_eq: int, n_in: int) -> proxsuite.proxqp.dense.QP:
    """A dense proxsuite QP with the WBC's settings: 1e-6 absolute accuracy, at most 200
    iterations (a tick that needs more is a failure: the fallback), warm-started from the
    previous solution."""
    qp = proxsuite.proxqp.dense.QP(n, n_eq, n_in)
    qp.settings.eps_abs = 1e-6
    qp.settings.max_iter = 200
    qp.settings.verbose = False
    qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
    return qp


_PINOCCHIO_QUATERNION = [4, 5, 6, 3]  # MuJoCo's qpos of the base quaternion (w x y z), in Pinocchio's order (x y z w)


class PinocchioRobot:
    """Pinocchio's model of the vehicle, parsed from the MJCF, with MuJoCo conversions.

    MuJoCo's free joint has ``qpos = [p, quat (w x y z)]``, ``qvel = [v_world, omega_body]``;
    Pinocchio's free flyer ``q = [p, quat (x y z w)]``, ``v = [v_body, omega_body]``.
    """

    def __init__(self, path=robot.ASSET_PATH) -> None:
        self.model = pin.buildModelFromMJCF(str(path))
        self.data = self.model.createData()
        self.wheel_frames = [self.model.getFrameId(f"{leg}_wheel_center") for leg in robot.LEGS]
        mj = mujoco.MjModel.from_xml_path(str(path))
        self.leg_joints = robot.leg_joints(mj)  # 8, or 12 on the HAA variant
        info = robot.vehicle_info(mj)
        self.wheel_radius, self.torque_limit = info.wheel_radius_m, info.torque_limit_Nm  # m, N m
        # from_mujoco copies qpos/qvel straight across: Pinocchio's dofs must be MuJoCo's, in
        # MuJoCo's order (two joints in one body, HAA and HFE, become one "Composite_<first>"
        # joint with both dofs)
        for i in range(2, self.model.njoints):
            jm, name = self.model.joints[i], self.model.names[i]
            mj_names = [mj.joint(j).name for j in range(1, mj.njnt)
                        if jm.idx_v <= mj.jnt_dofadr[j] < jm.idx_v + jm.nv]
            if not mj_names or not (mj_names == [name] or (jm.nv > 1 and f"Composite_{mj_names[0]}" == name)):
                raise RuntimeError(f"Pinocchio's joint {name} (dofs {jm.idx_v}..) is MuJoCo's {mj_names}")
        self.leg_v = [int(mj.joint(j).dofadr[0]) for j in self.leg_joints]
        self.wheel_v = [int(mj.joint(j).dofadr[0]) for j in robot.WHEEL_JOINTS]
        self.act_v = self.leg_v + self.wheel_v  # actuated dofs in action order
        self.nv = self.model.nv
        self.trunk_frame = self.model.getFrameId("trunk")
        self._zero_acc = np.zeros(self.nv)
        self._no_com_drift = np.zeros(3)
        self._wheel_centres = np.zeros((len(self.wheel_frames), 3))
        # views of self.data, which Pinocchio updates in place: reading an attribute of data anew
        # costs 0.2-1.5 us (rd.oMf[f] builds the frame vector's wrapper first)
        d = self.data
        self._mass_matrix, self._nonlinear_effects, self._com_jacobian, self._com_acc = d.M, d.nle, d.Jcom, d.acom[0]
        self._trunk_placement = d.oMf[self.trunk_frame]
        self._wheel_placements = [d.oMf[f] for f in self.wheel_frames]
        self._mujoco_model: mujoco.MjModel | None = None
        self._mujoco_trunk = -1

    def from_mujoco(self, m: mujoco.MjModel, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio ``(q, v)`` of the MuJoCo state (same joint order, checked at build)."""
        if m.nq != self.model.nq or m.nv != self.model.nv:
            raise ValueError(f"the MuJoCo model has nq={m.nq}, nv={m.nv}; this Pinocchio model has nq={self.model.nq}, "
                             f"nv={self.model.nv} (the HAA variant needs PinocchioRobot(robot.HAA_ASSET_PATH))")
        if m is not self._mujoco_model:  # the trunk's body id, looked up once per model (by name: 10 us a tick)
            self._mujoco_model, self._mujoco_trunk = m, m.body(robot.TRUNK_BODY).id
        q = d.qpos.copy()
        q[3:7] = d.qpos[_PINOCCHIO_QUATERNION]
        v = d.qvel.copy()
        R = d.xmat[self._mujoco_trunk].reshape(3, 3)
        v[0:3] = R.T @ d.qvel[0:3]
        return q, v

    def kinematics(self, q: np.ndarray, v: np.ndarray, with_com: bool = False,
                   with_centres: bool = False) -> Kinematics:
        """What the WBC's QP needs at ``(q, v)`` (Pinocchio's): the dynamics and the wheel
        Jacobians; the CoM's Jacobian and drift ``with_com``, the wheel centres ``with_centres``
        (else they are stale). Views of ``self.data`` (allocated once), valid until the next call."""
        rm, rd = self.model, self.data
        # these three, not computeAllTerms (which adds energies, centroidal terms, the CoM): 2 us less
        pin.crba(rm, rd, q)
        pin.nonLinearEffects(rm, rd, q, v)
        pin.computeJointJacobiansTimeVariation(rm, rd, q, v)
        pin.updateFramePlacements(rm, rd)
        frames = self.wheel_frames
        jacobians = tuple([pin.getFrameJacobian(rm, rd, f, pin.LOCAL_WORLD_ALIGNED) for f in frames])
        rates = tuple([pin.getFrameJacobianTimeVariation(rm, rd, f, pin.LOCAL_WORLD_ALIGNED) for f in frames])
        if with_centres:
            for i, placement in enumerate(self._wheel_placements):
                self._wheel_centres[i] = placement.translation
        com_drift = self._no_com_drift
        if with_com:  # the CoM's Jacobian and its acceleration at qdd = 0
            pin.jacobianCenterOfMass(rm, rd, q)
            pin.centerOfMass(rm, rd, q, v, self._zero_acc)
            com_drift = self._com_acc
        return Kinematics(self._mass_matrix, self._nonlinear_effects, self._trunk_placement.rotation, jacobians, rates,
                          self._wheel_centres, self._com_jacobian, com_drift)


class WholeBodyController:
    """See the module docstring. ``compute(q, v, target, mu)`` returns the motor torques in action
    order (12; 16 on the HAA variant, whose Pinocchio model ``pin_robot`` must be given).
    ``wheel_radius`` (m) and ``torque_limit`` (N m) default to the vehicle model's."""

    def __init__(self, pin_robot: PinocchioRobot | None = None, weights: WbcWeights | None = None,
                 wheel_radius: float | None = None, torque_limit: float | None = None) -> None:
        self.robot = pin_robot or PinocchioRobot()
        self.w = weights or WbcWeights()
        self.r = self.robot.wheel_radius if wheel_radius is None else wheel_radius
        self.torque_limit = self.robot.torque_limit if torque_limit is None else torque_limit
        self.nv = self.robot.nv
        self.n_leg = len(self.robot.leg_v)
        self.na = len(self.robot.act_v)
        layout = QpLayout(nv=self.nv, leg_v=tuple(self.robot.leg_v), wheel_v=tuple(self.robot.wheel_v))
        self.n = layout.n
        self.n_reduced = layout.torque0  # the QP proxsuite solves: [qdd, f], the torques eliminated
        self._problem = WbcQp(layout, tuple(f.name for f in fields(WbcWeights)), self.torque_limit)
        self._forces = slice(layout.force0, layout.torque0)
        self._qps: dict[int, proxsuite.proxqp.dense.QP] = {}
        self._initialized: set[int] = set()
        self.failures = 0
        self.retries = 0  # solves retried with a fresh QP object (see _solve_qp)
        self.full_qp_solves = 0  # ticks solved with the full QP after the condensed one failed
        self.solves = 0
        self.last_tau = np.zeros(self.na)
        self.last_forces = np.zeros((3, 4))
        self._accelerations = np.zeros(self.nv)  # q̈ of the last solved QP, written in place: no allocation per tick
        self.last_balance = (float("nan"), float("nan"))  # (planned, requested) balance acceleration
        # Pinocchio's terms at the last tick's state, or None: views of Pinocchio's data that the
        # next compute overwrites (copy what must outlive it)
        self.last_kinematics: Kinematics | None = None

    @property
    def last_accelerations(self) -> np.ndarray:
        """Generalised accelerations (nv, Pinocchio's velocity order) of the last solved QP, a copy."""
        return self._accelerations.copy()

    @property
    def problem(self) -> WbcQp:
        """The QP of the last tick that reached the solve, full and condensed (its arrays are
        rewritten by the next)."""
        return self._problem

    def _qp(self, n_eq: int, n_in: int):
        qp = self._qps.get(n_eq)  # keyed by n_eq: one object per active-row count
        if qp is None:
            qp = new_qp(self.n_reduced, n_eq, n_in)
            self._qps[n_eq] = qp
        return qp

    def compute(self, q: np.ndarray, v: np.ndarray, target: WbcTarget, mu: float) -> np.ndarray:
        """Torques for one tick; never raises on a failed QP (returns the previous torques).
        A target of the wrong size for this vehicle raises ``ValueError``."""
        self._problem.set_target(target)
        self.solves += 1
        self.last_kinematics = None
        try:
            tau = self._solve(np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(v, dtype=float), target, mu)
        except (RuntimeError, ValueError, np.linalg.LinAlgError):
            tau = None
        if tau is None or not all_finite(tau):
            self.failures += 1
            return self.last_tau.copy()
        self.last_tau = tau
        return tau

    def _solve(self, q: np.ndarray, v: np.ndarray, t: WbcTarget, mu: float) -> np.ndarray | None:
        if not (all_finite(q) and all_finite(v)):
            return None
        # a wheel's centre enters only its position tasks: swinging, or a planned x (trajectory mode)
        with_centres = t.swing_x is not None or not all(t.stance)
        problem = self._problem
        self.last_kinematics = self.robot.kinematics(q, v, t.balance is not None, with_centres)
        problem.assemble(self.last_kinematics, q, v, mu, self.r, self.w)
        problem.condense()
        y = self._solve_qp(problem)
        if y is None:
            return None
        if t.balance is not None:  # (planned, requested) acceleration of the balance task (its row: qdd only)
            self.last_balance = (float(problem.balance_row[:self.nv] @ y[:self.nv] + problem.balance_drift),
                                 float(t.balance[1]))
        self.last_forces = y[self._forces].reshape(4, 3).T.copy()
        self._accelerations[:] = y[:self.nv]
        return clipped(problem.torques(y), self.torque_limit)

    def _solve_qp(self, problem: WbcQp) -> np.ndarray | None:
        """The condensed QP's solution ``[qdd, f]`` (:meth:`WbcQp.condense`), warm-started from the
        last one with as many equality rows; the full QP's where proxsuite does not solve it; None
        if neither is solved."""
        H, g, A, b, C, lo, up = problem.Hr, problem.gr, problem.Ar, problem.br, problem.Cr, problem.lor, problem.upr
        key = len(A)
        qp = self._qp(key, len(C))
        if key not in self._initialized:
            qp.init(H, g, A, b, C, lo, up)
            self._initialized.add(key)
        else:
            qp.update(H, g, A, b, C, lo, up)
        qp.solve()
        results = qp.results  # each attribute read builds a wrapper
        if results.info.status != _SOLVED:
            # once more with a fresh object: one is shared by every contact mode with this many
            # rows, and warm-started from the other trot diagonal's solution it declared QPs
            # primal infeasible that a fresh object solves in 2 iterations (and an LP confirms
            # feasible); re-initialising the same object did not help
            self.retries += 1
            del self._qps[key]
            qp = self._qp(key, len(C))
            qp.init(H, g, A, b, C, lo, up)
            qp.solve()
            results = qp.results
        if results.info.status != _SOLVED:
            return self._solve_full_qp(problem)
        return results.x

    def _solve_full_qp(self, problem: WbcQp) -> np.ndarray | None:
        """The full QP's ``[qdd, f]`` (cold), when proxsuite called the condensed one infeasible:
        near the torque limits its infeasibility test (at its default tolerance) can flip between
        the two forms of the same problem (random states: 1 in 30 declared infeasible condensed
        and solved full, 4 the other way round)."""
        self.full_qp_solves += 1
        qp = new_qp(problem.layout.n, len(problem.A), len(problem.C))
        qp.init(problem.H, problem.g, problem.A, problem.b, problem.C, problem.lo, problem.up)
        qp.solve()
        if qp.results.info.status != _SOLVED:
            return None
        return qp.results.x[:self.n_reduced].copy()
