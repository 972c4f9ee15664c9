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
counted in ``failures``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import pinocchio as pin
import proxsuite

from legowheel_gym import robot

__all__ = ["WbcWeights", "WbcTarget", "PinocchioRobot", "WholeBodyController"]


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


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (``np.cross`` costs ~20 us a call: a tenth of a WBC tick)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    cr, sr = math.cos(rpy[0]), math.sin(rpy[0])
    cp, sp = math.cos(rpy[1]), math.sin(rpy[1])
    cy, sy = math.cos(rpy[2]), math.sin(rpy[2])
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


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

    def from_mujoco(self, m: mujoco.MjModel, d: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio ``(q, v)`` of the MuJoCo state (same joint order, checked at build)."""
        if m.nq != self.model.nq or m.nv != self.model.nv:
            raise ValueError(f"the MuJoCo model has nq={m.nq}, nv={m.nv}; this Pinocchio model has nq={self.model.nq}, "
                             f"nv={self.model.nv} (the HAA variant needs PinocchioRobot(robot.HAA_ASSET_PATH))")
        q = d.qpos.copy()
        q[3:7] = [d.qpos[4], d.qpos[5], d.qpos[6], d.qpos[3]]
        v = d.qvel.copy()
        R = d.xmat[m.body(robot.TRUNK_BODY).id].reshape(3, 3)
        v[0:3] = R.T @ d.qvel[0:3]
        return q, v


class WholeBodyController:
    """See the module docstring. ``compute(q, v, target, mu)`` returns the motor torques in action
    order (12; 16 on the HAA variant, whose Pinocchio model ``pin_robot`` must be given)."""

    def __init__(self, pin_robot: PinocchioRobot | None = None, weights: WbcWeights | None = None,
                 wheel_radius: float = 0.075, torque_limit: float = 33.5) -> None:
        self.robot = pin_robot or PinocchioRobot()
        self.w = weights or WbcWeights()
        self.r = wheel_radius
        self.torque_limit = torque_limit
        self.nv = self.robot.nv
        self.n_leg = len(self.robot.leg_v)
        self.na = len(self.robot.act_v)
        self.n = self.nv + 12 + self.na
        self._qps: dict[int, proxsuite.proxqp.dense.QP] = {}
        self._initialized: set[int] = set()
        self.failures = 0
        self.retries = 0  # solves retried with a fresh QP object (see _solve)
        self.solves = 0
        self.last_tau = np.zeros(self.na)
        self.last_forces = np.zeros((3, 4))
        self.last_balance = (float("nan"), float("nan"))  # (planned, requested) balance acceleration
        self._trunk_frame = self.robot.model.getFrameId("trunk")
        S = np.zeros((self.na, self.nv))
        for i, dof in enumerate(self.robot.act_v):
            S[i, dof] = 1.0
        self.S = S

    def _qp(self, n_eq: int, n_in: int):
        qp = self._qps.get(n_eq)  # keyed by n_eq: one object per active-row count
        if qp is None:
            qp = proxsuite.proxqp.dense.QP(self.n, n_eq, n_in)
            qp.settings.eps_abs = 1e-6
            qp.settings.max_iter = 200  # a tick that needs more is a failure (fallback)
            qp.settings.verbose = False
            qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            self._qps[n_eq] = qp
        return qp

    def compute(self, q: np.ndarray, v: np.ndarray, target: WbcTarget, mu: float) -> np.ndarray:
        """Torques for one tick; never raises on a failed QP (returns the previous torques).
        A target of the wrong size for this vehicle raises ``ValueError``."""
        for name, shape in (("q", (self.n_leg,)), ("qd", (self.n_leg,)), ("wheel_speed", (4,)), ("wheel_acc", (4,)),
                            ("wheel_torque", (4,)), ("stance", (4,)), ("forces", (3, 4))):
            if np.shape(getattr(target, name)) != shape:
                raise ValueError(f"WbcTarget.{name} must have shape {shape} for this vehicle "
                                 f"({self.n_leg} leg joints), got {np.shape(getattr(target, name))}")
        self.solves += 1
        try:
            tau = self._solve(q, v, target, mu)
        except (RuntimeError, ValueError, np.linalg.LinAlgError):
            tau = None
        if tau is None or not np.all(np.isfinite(tau)):
            self.failures += 1
            return self.last_tau.copy()
        self.last_tau = tau
        return tau

    def _solve(self, q, v, t: WbcTarget, mu):
        if not math.isfinite(float(q.sum() + v.sum())):
            return None
        rm, rd, nv, w = self.robot.model, self.robot.data, self.nv, self.w
        pin.computeAllTerms(rm, rd, q, v)
        pin.computeJointJacobiansTimeVariation(rm, rd, q, v)
        pin.updateFramePlacements(rm, rd)
        M, h = rd.M, rd.nle
        R = rd.oMf[self._trunk_frame].rotation
        nz = np.array([0.0, 0.0, 1.0])
        # contact-point Jacobians (world-aligned) and their drift terms
        Jc, dJv = [], []
        Jw_lin, dJw_lin = [], []  # the wheel centres' linear Jacobians and their time variation
        for fid in self.robot.wheel_frames:
            J = pin.getFrameJacobian(rm, rd, fid, pin.LOCAL_WORLD_ALIGNED)
            dJ = pin.getFrameJacobianTimeVariation(rm, rd, fid, pin.LOCAL_WORLD_ALIGNED)
            Jw_lin.append(J[:3])
            dJw_lin.append(dJ[:3])
            k = len(Jc)
            n_k = nz if t.contact_normals is None else np.asarray(t.contact_normals[k], dtype=float)
            off = -self.r * n_k  # contact point relative to the wheel centre
            skew = np.array([[0, -off[2], off[1]], [off[2], 0, -off[0]], [-off[1], off[0], 0]])
            Jp = J[:3] - skew @ J[3:]
            dJp = dJ[:3] - skew @ dJ[3:]
            Jc.append(Jp)
            dJv.append(dJp @ v)
        yaw = math.atan2(R[1, 0], R[0, 0])
        ex0 = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        ey0 = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        normals, exs, eys = [], [], []
        for i in range(4):  # each contact's frame: normal, heading (axle x normal), lateral
            ni = nz if t.contact_normals is None else np.asarray(t.contact_normals[i], dtype=float)
            if t.contact_normals is None:
                exi, eyi = ex0, ey0
            else:
                axle = rd.oMf[self.robot.wheel_frames[i]].rotation[:, 1]
                exi = _cross(axle, ni)
                exi = exi / max(math.sqrt(float(exi @ exi)), 1e-9)
                eyi = _cross(ni, exi)
            normals.append(ni)
            exs.append(exi)
            eys.append(eyi)
        na, nl = self.na, self.n_leg
        n, iq, if_, it = self.n, slice(0, nv), slice(nv, nv + 12), slice(nv + 12, nv + 12 + na)

        # equalities
        A_rows, b_rows = [], []
        eom = np.zeros((nv, n))
        eom[:, iq] = M
        for i in range(4):
            eom[:, nv + 3 * i: nv + 3 * i + 3] = -Jc[i].T
        eom[:, it] = -self.S.T
        A_rows.append(eom)
        b_rows.append(-h)
        pinned = np.zeros((4, 2), dtype=bool)  # tangential components pinned to the tires'
        tire_forces = t.tire_forces
        if t.pin_forces:  # the target forces' tangential components, in each contact's heading frame
            forces = np.asarray(t.forces, dtype=float)
            tire_forces = np.array([[exs[i] @ forces[:, i], eys[i] @ forces[:, i]] for i in range(4)])
        if tire_forces is not None:
            pinned = np.isfinite(np.asarray(tire_forces, dtype=float)) & np.asarray(t.stance, dtype=bool)[:, None]
        for i in range(4):
            if t.stance[i]:
                rows = (normals[i],) if pinned[i, 0] else (normals[i], exs[i])
                if t.lateral_no_slip and not pinned[i, 1]:  # the contact-point model (HAA robot)
                    rows = rows + (eys[i],)
                for d in rows:
                    row = np.zeros(n)
                    row[iq] = d @ Jc[i]
                    A_rows.append(row[None])
                    b_rows.append(np.array([-d @ dJv[i]]))
                for k, d in enumerate((exs[i], eys[i])):  # the tire's tangential forces, not the QP's
                    if pinned[i, k]:
                        row = np.zeros(n)
                        row[nv + 3 * i: nv + 3 * i + 3] = d
                        A_rows.append(row[None])
                        b_rows.append(np.array([float(tire_forces[i][k])]))
            else:
                row = np.zeros((3, n))
                row[:, nv + 3 * i: nv + 3 * i + 3] = np.eye(3)
                A_rows.append(row)
                b_rows.append(np.zeros(3))
        A = np.vstack(A_rows)
        b = np.concatenate(b_rows)

        # inequalities: friction pyramids (all legs; trivial for swing legs with f = 0), torques
        C = np.zeros((4 * 5 + na, n))
        lo = np.full(len(C), -1e20)
        up = np.zeros(len(C))
        for i in range(4):
            base = nv + 3 * i
            ni = normals[i]
            for k, (d, s) in enumerate(((exs[i], 1), (exs[i], -1), (eys[i], 1), (eys[i], -1))):
                C[5 * i + k, base:base + 3] = s * d - mu * ni  # s f.d - mu f_n <= 0
            C[5 * i + 4, base:base + 3] = -ni  # -f_n <= 0
            for k in range(2):
                if pinned[i, k]:  # a pinned tangential component: the tire holds its cone
                    up[5 * i + 2 * k: 5 * i + 2 * k + 2] = 1e20
        C[20:, it] = np.eye(na)
        lo[20:], up[20:] = -self.torque_limit, self.torque_limit

        # weighted tasks: H = sum w J^T J, g = -sum w J^T b
        H = np.zeros((n, n))
        g = np.zeros(n)

        def task(J, target, weight):
            nonlocal H, g
            H += weight * J.T @ J
            g -= weight * J.T @ target

        vb_world = R @ v[0:3]
        omega_world = R @ v[3:6]
        p = q[0:3]
        # base linear: classical acceleration R (a + omega x v_body)
        a_des = t.base_acc + w.kp_base * (t.base_pos - p) + w.kd_base * (t.base_vel - vb_world)
        Jb = np.zeros((3, n))
        Jb[:, 0:3] = R
        rows = slice(0, 3) if t.base_horizontal else slice(2, 3)
        task(Jb[rows], (a_des - R @ _cross(v[3:6], v[0:3]))[rows], w.base)
        # base angular
        R_des = _rpy_matrix(t.base_rpy)
        E = R_des @ R.T
        rot_err = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
        al_des = t.base_omega_dot + w.kp_base * rot_err + w.kd_base * (t.base_omega - omega_world)
        Ja = np.zeros((3, n))
        Ja[:, 3:6] = R
        task(Ja, al_des, w.base)
        # leg joints and wheels
        Jj = np.zeros((nl, n))
        for k, dof in enumerate(self.robot.leg_v):
            Jj[k, dof] = 1.0
        qj = np.array([q[idx + 1] for idx in self.robot.leg_v])  # q index = v index + 1 (quaternion)
        qdj = v[self.robot.leg_v]
        # per leg (HFE, KFE rows; HAA too on the HAA variant): a swinging leg's posture is its swing task's; there the joint
        # task is only the 0.01 regulariser (at weight 1 it held the leg straight and the trunk
        # rose instead of the wheel)
        jw = np.sqrt(np.repeat(np.where(np.asarray(t.stance, dtype=bool), w.joints, min(w.joints, 0.01)), nl // 4))
        task(jw[:, None] * Jj, jw * (w.kp_joint * (t.q - qj) + w.kd_joint * (t.qd - qdj)), 1.0)
        Jw = np.zeros((4, n))
        for k, dof in enumerate(self.robot.wheel_v):
            Jw[k, dof] = 1.0
        ww = np.sqrt(np.ones(4) if t.wheel_weights is None else np.asarray(t.wheel_weights, dtype=float))
        task(ww[:, None] * Jw, ww * (t.wheel_acc + w.kd_wheel * (t.wheel_speed - v[self.robot.wheel_v])), w.wheels)
        if t.balance is not None:
            # balance about a support line: the CoM's horizontal acceleration relative to the
            # stance wheel centres, along the line's normal
            nb = np.zeros(3)
            nb[:2] = t.balance[0]
            pin.centerOfMass(rm, rd, q, v, np.zeros(nv))
            row = np.zeros((1, n))
            row[0, iq] = nb @ rd.Jcom
            drift = float(nb @ rd.acom[0])
            st = np.flatnonzero(np.asarray(t.stance, dtype=bool))
            for i in st:
                row[0, iq] -= nb @ Jw_lin[i] / len(st)
                drift -= float(nb @ dJw_lin[i] @ v) / len(st)
            task(row, np.array([float(t.balance[1]) - drift]), w.balance)
            balance_row = (row, drift)
        def wheel_axis_task(i, axis, pos, vel, kp, kd, weight):
            """Wheel centre ``i`` along the world unit vector ``axis`` towards the coordinate ``pos``
            and speed ``vel`` along it (PD on accelerations)."""
            fid = self.robot.wheel_frames[i]
            J = axis @ Jw_lin[i]
            dJ = axis @ dJw_lin[i]
            row = np.zeros((1, n))
            row[0, iq] = J
            acc = kp * (pos - axis @ rd.oMf[fid].translation) + kd * (vel - J @ v)
            task(row, np.array([acc - dJ @ v]), weight)

        x_axis = np.array([1.0, 0.0, 0.0]) if t.swing_x_axis is None else np.array([t.swing_x_axis[0], t.swing_x_axis[1], 0.0])
        z_axis = np.array([0.0, 0.0, 1.0])

        for i in range(4):
            has_x = t.swing_x is not None and math.isfinite(float(t.swing_x[i]))  # NaN: no x task
            if t.stance[i]:
                # trajectory mode: a wheel in contact rolls to its planned x (the plan's stops and
                # wheelbase changes; nothing else holds a rolling wheel to a place)
                if has_x:
                    wheel_axis_task(i, x_axis, t.swing_x[i], t.swing_vx[i], w.kp_stance_x, w.kd_stance_x, w.stance_x)
                continue
            # swing wheels: the centre's height (and in trajectory mode or trotting its x) on the swing path
            wheel_axis_task(i, z_axis, t.swing_z[i], t.swing_vz[i], w.kp_swing, w.kd_swing, w.swing)
            if has_x:
                wheel_axis_task(i, x_axis, t.swing_x[i], t.swing_vx[i], w.kp_swing, w.kd_swing, w.swing)
        # contact forces and torques
        Jf = np.zeros((12, n))
        Jf[:, if_] = np.eye(12)
        task(Jf, np.asarray(t.forces).T.ravel(), w.forces)
        Jt = np.zeros((na, n))
        Jt[:, it] = np.eye(na)
        tau_ref = np.concatenate([np.zeros(nl), t.wheel_torque])
        task(Jt, tau_ref, w.torque)

        qp = self._qp(len(A), len(C))
        key = len(A)
        if key not in self._initialized:
            qp.init(H, g, A, b, C, lo, up)
            self._initialized.add(key)
        else:
            qp.update(H, g, A, b, C, lo, up)
        qp.solve()
        if qp.results.info.status != _SOLVED:
            # once more with a fresh object: one is shared by every contact mode with this many
            # rows, and warm-started from the other trot diagonal's solution it declared QPs
            # primal infeasible that a fresh object solves in 2 iterations (and an LP confirms
            # feasible); re-initialising the same object did not help
            self.retries += 1
            del self._qps[key]
            qp = self._qp(len(A), len(C))
            qp.init(H, g, A, b, C, lo, up)
            qp.solve()
        if qp.results.info.status != _SOLVED:
            return None
        z = qp.results.x
        if t.balance is not None:  # (planned, requested) acceleration of the balance task
            self.last_balance = (float((balance_row[0] @ z)[0] + balance_row[1]), float(t.balance[1]))
        self.last_forces = z[if_].reshape(4, 3).T.copy()
        return np.clip(z[it], -self.torque_limit, self.torque_limit)
