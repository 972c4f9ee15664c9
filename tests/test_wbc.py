"""The whole-body controller: Pinocchio's model against MuJoCo, statics, limits, fallback, and its
compiled QP against a plain-NumPy assembly."""

from dataclasses import fields

import gymnasium as gym
import mujoco
import numpy as np
import pinocchio as pin
import proxsuite
import pytest

import legowheel_gym  # noqa: F401
from legowheel_gym import robot
from mpc_expert.wbc import PinocchioRobot, WbcTarget, WbcWeights, WholeBodyController
from mpc_expert.wbc_qp import QpLayout, WbcQp, all_finite, clipped

VEHICLES = pytest.mark.parametrize("vehicle", ["legowheel", "haa"])


def make_env(vehicle="legowheel"):
    return gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0,
                    reset_noise_scale=0.0, start_jitter_m=0.0, heading_jitter_rad=0.0, vehicle=vehicle).unwrapped


def make_wbc(vehicle="legowheel"):
    return WholeBodyController(PinocchioRobot(robot.HAA_ASSET_PATH) if vehicle == "haa" else None)


def standing_target(env, forces, lateral_no_slip=False):
    d = env.data
    return WbcTarget(base_pos=d.qpos[0:3].copy(), base_vel=np.zeros(3), base_acc=np.zeros(3),
                     base_rpy=np.zeros(3), base_omega=np.zeros(3), base_omega_dot=np.zeros(3),
                     q=env.info.default_leg_qpos.copy(), qd=np.zeros(env.n_leg), wheel_speed=np.zeros(4),
                     lateral_no_slip=lateral_no_slip,
                     wheel_acc=np.zeros(4), forces=forces, wheel_torque=np.zeros(4),
                     stance=np.ones(4, bool), swing_z=np.zeros(4), swing_vz=np.zeros(4))


@VEHICLES
def test_pinocchio_model_matches_mujoco(vehicle):
    env = make_env(vehicle)
    env.reset(seed=0)
    pr = make_wbc(vehicle).robot
    rng = np.random.default_rng(0)
    m, d = env.model, env.data
    for _ in range(20):
        d.qpos[env.leg_qadr] = rng.uniform(env.info.joint_range[:, 0], env.info.joint_range[:, 1])
        quat = rng.normal(size=4)
        d.qpos[3:7] = quat / np.linalg.norm(quat)
        mujoco.mj_forward(m, d)
        q, _ = pr.from_mujoco(m, d)
        pin.framesForwardKinematics(pr.model, pr.data, q)
        for i, fid in enumerate(pr.wheel_frames):
            np.testing.assert_allclose(pr.data.oMf[fid].translation, d.site_xpos[env.wheel_site_ids[i]], atol=1e-9)
        M = pin.crba(pr.model, pr.data, q)
        M_mj = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M_mj)
        # joint-space block (same coordinates in both; both include the rotor armature)
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(M[6:, 6:], M_mj[6:, 6:], atol=1e-9)
    assert sum(pr.model.inertias[i].mass for i in range(pr.model.njoints)) == pytest.approx(15.2)


@pytest.mark.parametrize("vehicle,lateral", [("legowheel", False), ("haa", False), ("haa", True)])
def test_standing_torques_match_gravity_compensation(vehicle, lateral):
    env = make_env(vehicle)
    env.reset(seed=0)
    wbc = make_wbc(vehicle)
    q, v = wbc.robot.from_mujoco(env.model, env.data)
    rm, rd = wbc.robot.model, wbc.robot.data
    g = pin.rnea(rm, rd, q, np.zeros(rm.nv), np.zeros(rm.nv))
    pin.computeJointJacobians(rm, rd, q)
    pin.updateFramePlacements(rm, rd)
    Jz = np.stack([pin.getFrameJacobian(rm, rd, f, pin.LOCAL_WORLD_ALIGNED)[2] for f in wbc.robot.wheel_frames])
    # static vertical wheel loads that balance the base (Pinocchio RNEA), then the joint torques
    fz = np.linalg.lstsq(Jz[:, :6].T, g[:6], rcond=None)[0]
    tau_gc = (g - Jz.T @ fz)[wbc.robot.act_v]
    forces = np.vstack([np.zeros((2, 4)), fz[None]])
    tau = wbc.compute(q, v, standing_target(env, forces, lateral_no_slip=lateral), mu=0.5)
    assert wbc.failures == 0
    assert tau.shape == (env.action_space.shape[0],)
    np.testing.assert_allclose(tau, tau_gc, atol=0.05 * np.abs(tau_gc).max())


@VEHICLES
def test_limits_hold_and_failures_fall_back(vehicle):
    env = make_env(vehicle)
    env.reset(seed=0)
    wbc = make_wbc(vehicle)
    target = standing_target(env, np.tile([[0.0], [0.0], [37.0]], (1, 4)), lateral_no_slip=vehicle == "haa")
    target.base_acc = np.array([30.0, 0.0, 0.0])  # ask for far more than friction allows
    target.base_omega_dot = np.array([0.0, 0.0, 200.0])
    q, v = wbc.robot.from_mujoco(env.model, env.data)
    tau = wbc.compute(q, v, target, mu=0.5)
    assert np.abs(tau).max() <= 33.5 + 1e-9
    f = wbc.last_forces
    assert (f[2] >= -1e-6).all()
    assert (np.abs(f[0]) <= 0.5 * f[2] + 1e-4).all() and (np.abs(f[1]) <= 0.5 * f[2] + 1e-4).all()
    before = wbc.failures
    q_bad = q.copy()
    q_bad[0] = np.nan
    tau_bad = wbc.compute(q_bad, v, target, mu=0.5)
    assert wbc.failures == before + 1
    np.testing.assert_array_equal(tau_bad, tau)  # the previous torques


@VEHICLES
def test_standing_closed_loop_is_stable(vehicle):
    env = make_env(vehicle)
    env.reset(seed=0)
    wbc = make_wbc(vehicle)
    target = standing_target(env, np.tile([[0.0], [0.0], [37.3]], (1, 4)), lateral_no_slip=vehicle == "haa")
    start = env.data.qpos[0:3].copy()
    for _ in range(500):
        q, v = wbc.robot.from_mujoco(env.model, env.data)
        _, _, term, _, info = env.step(wbc.compute(q, v, target, mu=0.5) / 33.5)
        assert not term
    assert np.linalg.norm(env.data.qpos[0:3] - start) < 0.01
    assert abs(info["roll"]) < 0.01 and abs(info["pitch"]) < 0.01
    assert wbc.failures == 0


def test_tire_forces_replace_the_rolling_rows():
    """Sliding wheels: the QP's tangential forces are the tires', whatever the tasks ask for."""
    env = make_env()
    env.reset(seed=0)
    wbc = WholeBodyController()
    target = standing_target(env, np.tile([[0.0], [0.0], [37.0]], (1, 4)))
    target.tire_forces = np.array([[5.0, 2.0], [-4.0, -1.0], [3.0, 0.5], [-2.0, 0.0]])  # fx, fy (heading)
    q, v = wbc.robot.from_mujoco(env.model, env.data)
    wbc.compute(q, v, target, mu=0.5)
    assert wbc.failures == 0
    np.testing.assert_allclose(wbc.last_forces[0], target.tire_forces[:, 0], atol=1e-5)  # yaw = 0: e_x = x
    np.testing.assert_allclose(wbc.last_forces[1], target.tire_forces[:, 1], atol=1e-5)
    assert np.all(wbc.last_forces[2] > 0)  # the normal forces still carry the vehicle
    np.testing.assert_allclose(wbc.last_forces[2].sum(), 149.1, rtol=0.05)


def test_tire_forces_pin_only_the_finite_components():
    """A NaN longitudinal component keeps the rolling row: only the lateral force is the tire's."""
    env = make_env()
    env.reset(seed=0)
    wbc = WholeBodyController()
    target = standing_target(env, np.tile([[0.0], [0.0], [37.0]], (1, 4)))
    target.tire_forces = np.array([[np.nan, 2.0], [np.nan, -1.0], [np.nan, 0.5], [np.nan, 0.0]])
    q, v = wbc.robot.from_mujoco(env.model, env.data)
    wbc.compute(q, v, target, mu=0.5)
    assert wbc.failures == 0
    np.testing.assert_allclose(wbc.last_forces[1], target.tire_forces[:, 1], atol=1e-5)
    assert np.all(np.abs(wbc.last_forces[0]) <= 0.5 * wbc.last_forces[2] + 1e-6)  # its pyramid holds


def test_lateral_no_slip_holds_the_contact_points_sideways():
    """HAA robot: with the lateral row hard, a sideways base acceleration request cannot slide
    the contact points (their lateral acceleration stays zero); without it, it does."""
    env = make_env("haa")
    env.reset(seed=0)
    m, d = env.model, env.data
    lateral = {}
    for hard in (False, True):
        wbc = make_wbc("haa")
        target = standing_target(env, np.tile([[0.0], [0.0], [37.3]], (1, 4)), lateral_no_slip=hard)
        target.base_acc = np.array([0.0, 2.0, 0.0])
        q, v = wbc.robot.from_mujoco(m, d)
        wbc.compute(q, v, target, mu=0.5)
        assert wbc.failures == 0
        rm, rd = wbc.robot.model, wbc.robot.data
        qdd = wbc.last_accelerations
        pin.computeJointJacobians(rm, rd, q)
        pin.updateFramePlacements(rm, rd)
        off = np.array([[0, wbc.r, 0], [-wbc.r, 0, 0], [0, 0, 0]])  # skew of (0, 0, -r): the contact point
        acc = []
        for f in wbc.robot.wheel_frames:  # standing still: no velocity terms
            J = pin.getFrameJacobian(rm, rd, f, pin.LOCAL_WORLD_ALIGNED)
            acc.append(((J[:3] - off @ J[3:]) @ qdd)[1])
        lateral[hard] = float(np.max(np.abs(acc)))
    assert lateral[True] < 1e-3
    assert lateral[False] > 0.1


def reference_contacts(wbc, q, v, t):
    """Per wheel in plain NumPy: contact-point Jacobian and drift, frame (normal, heading,
    lateral), pinned tangential forces (values, mask); and the wheel Jacobians."""
    pr, rm, rd = wbc.robot, wbc.robot.model, wbc.robot.data
    pin.computeAllTerms(rm, rd, q, v)
    pin.computeJointJacobiansTimeVariation(rm, rd, q, v)
    pin.updateFramePlacements(rm, rd)
    J6 = [pin.getFrameJacobian(rm, rd, f, pin.LOCAL_WORLD_ALIGNED) for f in pr.wheel_frames]
    dJ6 = [pin.getFrameJacobianTimeVariation(rm, rd, f, pin.LOCAL_WORLD_ALIGNED) for f in pr.wheel_frames]
    normals = np.tile([0.0, 0.0, 1.0], (4, 1)) if t.contact_normals is None else np.asarray(t.contact_normals)
    skew = lambda a: np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])  # noqa: E731
    Jc = [J[:3] - skew(-wbc.r * nk) @ J[3:] for J, nk in zip(J6, normals)]
    dJv = [(dJ[:3] - skew(-wbc.r * nk) @ dJ[3:]) @ v for dJ, nk in zip(dJ6, normals)]
    R = rd.oMf[rm.getFrameId("trunk")].rotation
    yaw = np.arctan2(R[1, 0], R[0, 0])
    if t.contact_normals is None:
        ex = [np.array([np.cos(yaw), np.sin(yaw), 0.0])] * 4
        ey = [np.array([-np.sin(yaw), np.cos(yaw), 0.0])] * 4
    else:  # heading: axle (the wheel frame's y) x normal
        ex = [np.cross(rd.oMf[f].rotation[:, 1], nk) for f, nk in zip(pr.wheel_frames, normals)]
        ex = [e / np.linalg.norm(e) for e in ex]
        ey = [np.cross(nk, e) for nk, e in zip(normals, ex)]
    tire = t.tire_forces
    if t.pin_forces:
        tire = np.array([[ex[i] @ t.forces[:, i], ey[i] @ t.forces[:, i]] for i in range(4)])
    stance = np.asarray(t.stance, dtype=bool)
    pinned = np.zeros((4, 2), bool) if tire is None else np.isfinite(tire) & stance[:, None]
    return J6, dJ6, Jc, dJv, (normals, ex, ey), tire, pinned


def reference_constraints(wbc, contacts, t, mu):
    """``A, b, C, lo, up`` in plain NumPy, as the module docstring of :mod:`mpc_expert.wbc` has them."""
    pr, rd = wbc.robot, wbc.robot.data
    nv, na = wbc.nv, wbc.na
    n, f0, t0 = nv + 12 + na, nv, nv + 12
    _, _, Jc, dJv, (normals, ex, ey), tire, pinned = contacts
    A, b = [np.zeros((nv, n))], [-rd.nle]
    A[0][:, :nv] = rd.M
    for i in range(4):
        A[0][:, f0 + 3 * i:f0 + 3 * i + 3] = -Jc[i].T
    for j, dof in enumerate(pr.act_v):
        A[0][dof, t0 + j] = -1.0
    for i in range(4):
        if not t.stance[i]:  # f = 0
            A.append(np.zeros((3, n)))
            A[-1][:, f0 + 3 * i:f0 + 3 * i + 3] = np.eye(3)
            b.append(np.zeros(3))
            continue
        dirs = [normals[i]] + ([] if pinned[i, 0] else [ex[i]])
        dirs += [ey[i]] if t.lateral_no_slip and not pinned[i, 1] else []
        for d in dirs:  # no contact-point acceleration along d
            A.append(np.concatenate([d @ Jc[i], np.zeros(n - nv)])[None])
            b.append([-d @ dJv[i]])
        for k, d in enumerate((ex[i], ey[i])):
            if pinned[i, k]:
                A.append(np.zeros((1, n)))
                A[-1][0, f0 + 3 * i:f0 + 3 * i + 3] = d
                b.append([tire[i][k]])
    C = np.zeros((20 + na, n))
    lo, up = np.full(20 + na, -1e20), np.zeros(20 + na)
    for i in range(4):
        cols = slice(f0 + 3 * i, f0 + 3 * i + 3)
        for k, (d, s) in enumerate(((ex[i], 1), (ex[i], -1), (ey[i], 1), (ey[i], -1))):
            C[5 * i + k, cols] = s * d - mu * normals[i]
            up[5 * i + k] = 1e20 if pinned[i, k // 2] else 0.0
        C[5 * i + 4, cols] = -normals[i]
    C[20:, t0:] = np.eye(na)
    lo[20:], up[20:] = -wbc.torque_limit, wbc.torque_limit
    return np.vstack(A), np.concatenate(b), C, lo, up


def reference_tasks(wbc, contacts, q, v, t):
    """``H, g`` in plain NumPy: the weighted tasks of the module docstring of :mod:`mpc_expert.wbc`."""
    pr, w = wbc.robot, wbc.w
    rm, rd = pr.model, pr.data
    nv, na, nl = wbc.nv, wbc.na, wbc.n_leg
    n, f0, t0 = nv + 12 + na, nv, nv + 12
    J6, dJ6 = contacts[:2]
    H, g = np.zeros((n, n)), np.zeros(n)

    def task(J, target, weight):  # weight |J z - target|^2, J over the first J.shape[1] variables
        m = J.shape[1]
        H[:m, :m] += weight * J.T @ J
        g[:m] -= weight * J.T @ target

    R = rd.oMf[rm.getFrameId("trunk")].rotation
    a_lin = t.base_acc + w.kp_base * (t.base_pos - q[:3]) + w.kd_base * (t.base_vel - R @ v[:3]) - R @ np.cross(v[3:6], v[:3])
    rows = slice(0, 3) if t.base_horizontal else slice(2, 3)
    task(R[rows], a_lin[rows], w.base)
    E = pin.rpy.rpyToMatrix(*t.base_rpy) @ R.T  # ZYX: Rz(yaw) Ry(pitch) Rx(roll)
    rot_err = 0.5 * np.array([E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]])
    a_ang = t.base_omega_dot + w.kp_base * rot_err + w.kd_base * (t.base_omega - R @ v[3:6])
    task(np.hstack([np.zeros((3, 3)), R]), a_ang, w.base)
    sel = lambda dofs: np.eye(n)[list(dofs)]  # noqa: E731
    stance = np.asarray(t.stance, dtype=bool)
    jw = np.sqrt(np.repeat(np.where(stance, w.joints, min(w.joints, 0.01)), nl // 4))
    q_legs = q[np.array(pr.leg_v) + 1]  # q has the quaternion's extra entry before the joints
    task(jw[:, None] * sel(pr.leg_v), jw * (w.kp_joint * (t.q - q_legs) + w.kd_joint * (t.qd - v[pr.leg_v])), 1.0)
    ww = np.sqrt(np.ones(4) if t.wheel_weights is None else t.wheel_weights)
    task(ww[:, None] * sel(pr.wheel_v), ww * (t.wheel_acc + w.kd_wheel * (t.wheel_speed - v[pr.wheel_v])), w.wheels)
    if t.balance is not None:
        nb = np.array([*t.balance[0], 0.0])
        pin.centerOfMass(rm, rd, q, v, np.zeros(nv))
        st = np.flatnonzero(stance)
        row = nb @ rd.Jcom - sum(nb @ J6[i][:3] for i in st) / len(st)
        drift = nb @ rd.acom[0] - sum(nb @ dJ6[i][:3] @ v for i in st) / len(st)
        task(row[None], np.array([t.balance[1] - drift]), w.balance)
    x_axis = np.array([1.0, 0.0, 0.0]) if t.swing_x_axis is None else np.array([*t.swing_x_axis, 0.0])
    swing_x = np.full(4, np.nan) if t.swing_x is None else t.swing_x

    def axis_task(i, axis, pos, vel, kp, kd, weight):
        J, dJ = axis @ J6[i][:3], axis @ dJ6[i][:3]
        acc = kp * (pos - axis @ rd.oMf[pr.wheel_frames[i]].translation) + kd * (vel - J @ v)
        task(J[None], np.array([acc - dJ @ v]), weight)

    for i in range(4):
        if stance[i] and np.isfinite(swing_x[i]):
            axis_task(i, x_axis, swing_x[i], t.swing_vx[i], w.kp_stance_x, w.kd_stance_x, w.stance_x)
        elif not stance[i]:
            axis_task(i, np.array([0.0, 0.0, 1.0]), t.swing_z[i], t.swing_vz[i], w.kp_swing, w.kd_swing, w.swing)
            if np.isfinite(swing_x[i]):
                axis_task(i, x_axis, swing_x[i], t.swing_vx[i], w.kp_swing, w.kd_swing, w.swing)
    task(sel(range(f0, t0)), t.forces.T.ravel(), w.forces)
    task(sel(range(t0, n)), np.concatenate([np.zeros(nl), t.wheel_torque]), w.torque)
    return H, g


def reference_qp(wbc, q, v, t, mu):
    """The WBC's QP ``(H, g, A, b, C, lo, up)`` assembled in plain NumPy."""
    contacts = reference_contacts(wbc, q, v, t)
    return (*reference_tasks(wbc, contacts, q, v, t), *reference_constraints(wbc, contacts, t, mu))


def random_target(rng, n_leg):
    """A target with every option drawn at random (each optional field absent half the time)."""
    maybe = lambda make: make() if rng.random() < 0.5 else None  # noqa: E731
    normals = rng.normal([0.0, 0.0, 1.0], 0.2, size=(4, 3))
    swing_x = rng.normal(size=4)
    swing_x[rng.random(4) < 0.3] = np.nan  # no x task for those wheels
    tire = rng.normal(0, 10, size=(4, 2))
    tire[rng.random((4, 2)) < 0.3] = np.nan  # not pinned
    stance = rng.random(4) < 0.7
    stance[rng.integers(4)] = True  # the balance task needs a wheel on the ground
    axis = rng.normal(size=2)
    return WbcTarget(
        base_pos=rng.normal(size=3), base_vel=rng.normal(size=3), base_acc=rng.normal(size=3),
        base_rpy=rng.normal(0, 0.3, size=3), base_omega=rng.normal(size=3), base_omega_dot=rng.normal(size=3),
        q=rng.normal(size=n_leg), qd=rng.normal(size=n_leg), wheel_speed=rng.normal(size=4),
        wheel_acc=rng.normal(size=4), forces=rng.normal(0, 30, size=(3, 4)), wheel_torque=rng.normal(size=4),
        stance=stance, swing_z=rng.normal(size=4), swing_vz=rng.normal(size=4),
        contact_normals=maybe(lambda: normals / np.linalg.norm(normals, axis=1, keepdims=True)),
        swing_x=(sx := maybe(lambda: swing_x)), swing_vx=None if sx is None else rng.normal(size=4),
        tire_forces=maybe(lambda: tire), pin_forces=bool(rng.random() < 0.3), lateral_no_slip=bool(rng.random() < 0.5),
        balance=maybe(lambda: (axis / np.linalg.norm(axis), float(rng.normal()))),
        base_horizontal=bool(rng.random() < 0.7), wheel_weights=maybe(lambda: rng.uniform(0.1, 2.0, size=4)),
        swing_x_axis=maybe(lambda: axis / np.linalg.norm(axis)))


@VEHICLES
def test_compiled_qp_matches_a_numpy_reference(vehicle):
    """At random states and targets (every option), the kernels' QP is the plain-NumPy one."""
    wbc = make_wbc(vehicle)
    wbc.w.base, wbc.w.joints = 3.0, 0.5  # weights are read each tick (the expert sets the base's)
    rm = wbc.robot.model
    problem = WbcQp(QpLayout(wbc.nv, tuple(wbc.robot.leg_v), tuple(wbc.robot.wheel_v)),
                    tuple(f.name for f in fields(WbcWeights)), wbc.torque_limit)
    rng = np.random.default_rng(0)
    for _ in range(40):
        q = pin.randomConfiguration(rm, -np.ones(rm.nq), np.ones(rm.nq))
        v = rng.normal(size=rm.nv)
        t, mu = random_target(rng, wbc.n_leg), float(rng.uniform(0.3, 1.0))
        problem.set_target(t)
        problem.assemble(wbc.robot.kinematics(q, v, with_com=True, with_centres=True), q, v, mu, wbc.r, wbc.w)
        expected = reference_qp(wbc, q, v, t, mu)
        for name, got, ref in zip("H g A b C lo up".split(), (problem.H, problem.g, problem.A, problem.b, problem.C,
                                                               problem.lo, problem.up), expected):
            assert got.shape == ref.shape, name
            np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-10 * max(1.0, np.abs(ref).max()), err_msg=name)


def _solved(n, H, g, A, b, C, lo, up):
    """proxsuite's solution to 1e-10, or None."""
    qp = proxsuite.proxqp.dense.QP(n, len(A), len(C))
    qp.settings.eps_abs = 1e-10
    qp.settings.max_iter = 2000
    qp.init(H, g, A, b, C, lo, up)
    qp.solve()
    return qp.results.x.copy() if qp.results.info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED else None


@VEHICLES
def test_condensed_qp_has_the_full_qps_minimiser(vehicle):
    """With the torques eliminated (the QP the WBC solves), each constraint row of a point
    ``y = [qdd, f]`` is the full QP's at ``z = [y, T y + t0]``, its cost differs by a constant,
    and the two QPs have the same minimiser, at random states and targets."""
    wbc = make_wbc(vehicle)
    L = QpLayout(wbc.nv, tuple(wbc.robot.leg_v), tuple(wbc.robot.wheel_v))
    problem = WbcQp(L, tuple(f.name for f in fields(WbcWeights)), wbc.torque_limit)
    rm = wbc.robot.model
    rng = np.random.default_rng(2)
    compared = 0
    for _ in range(30):
        q = pin.randomConfiguration(rm, -np.ones(rm.nq), np.ones(rm.nq))
        v = rng.normal(size=rm.nv)
        problem.set_target(random_target(rng, wbc.n_leg))
        problem.assemble(wbc.robot.kinematics(q, v, with_com=True, with_centres=True), q, v, 0.6, wbc.r, wbc.w)
        problem.condense()
        assert problem.Ar.shape == (problem.n_eq - L.n_act, L.torque0)
        full = lambda y: np.concatenate([y, problem.torques(y)])  # noqa: E731
        cost = lambda H, g, z: 0.5 * z @ H @ z + g @ z  # noqa: E731
        y1, y2 = rng.normal(size=(2, L.torque0))
        for y in (y1, y2):
            z = full(y)
            eq = problem.A @ z - problem.b
            np.testing.assert_allclose(problem.Ar @ y - problem.br, np.delete(eq, list(L.leg_v + L.wheel_v)),
                                       atol=1e-8 * max(1.0, np.abs(eq).max()))
            np.testing.assert_allclose(eq[list(L.leg_v + L.wheel_v)], 0.0, atol=1e-9 * max(1.0, np.abs(z).max()))
            np.testing.assert_allclose(problem.Cr @ y - np.minimum(problem.upr, 1e19),
                                       problem.C @ z - np.minimum(problem.up, 1e19), rtol=1e-9, atol=1e-6)
            np.testing.assert_allclose(problem.Cr @ y - problem.lor, problem.C @ z - problem.lo, rtol=1e-9, atol=1e-6)
        gap = [cost(problem.H, problem.g, full(y)) - cost(problem.Hr, problem.gr, y) for y in (y1, y2)]
        assert abs(gap[0] - gap[1]) < 1e-8 * max(1.0, abs(gap[0]))
        z = _solved(L.n, problem.H, problem.g, problem.A, problem.b, problem.C, problem.lo, problem.up)
        y = _solved(L.torque0, problem.Hr, problem.gr, problem.Ar, problem.br, problem.Cr, problem.lor, problem.upr)
        if z is None or y is None:
            continue  # random states often sit at the torque limits' edge: proxsuite calls either infeasible
        np.testing.assert_allclose(full(y), z, atol=1e-5 * max(1.0, np.abs(z).max()))
        compared += 1
    assert compared >= 10


def test_clipped_and_all_finite_match_numpy():
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = rng.normal(0, 40, size=12)
        x[rng.random(12) < 0.2] = np.nan
        np.testing.assert_array_equal(clipped(x, 33.5), np.clip(x, -33.5, 33.5))
        assert all_finite(x) == bool(np.isfinite(x).all())
        assert all_finite(np.nan_to_num(x))


def test_wrong_target_shapes_raise():
    env = make_env()
    env.reset(seed=0)
    wbc = WholeBodyController()
    q, v = wbc.robot.from_mujoco(env.model, env.data)
    target = standing_target(env, np.tile([[0.0], [0.0], [37.0]], (1, 4)))
    for name, bad in (("q", np.zeros(7)), ("base_pos", np.zeros((3, 1))), ("forces", np.zeros((4, 3))),
                      ("stance", [True] * 5), ("contact_normals", np.zeros((4, 2)))):
        wrong = WbcTarget(**{**vars(target), name: bad})
        with pytest.raises(ValueError, match=f"WbcTarget.{name} must have shape"):
            wbc.compute(q, v, wrong, mu=0.5)
    assert wbc.solves == 0
