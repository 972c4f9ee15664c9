"""The whole-body controller: Pinocchio's model against MuJoCo, statics, limits, fallback."""

import gymnasium as gym
import mujoco
import numpy as np
import pinocchio as pin
import pytest

import legowheel_gym  # noqa: F401
from legowheel_gym import robot
from mpc_expert.wbc import PinocchioRobot, WbcTarget, WholeBodyController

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
        qdd = next(iter(wbc._qps.values())).results.x[:wbc.nv]  # one QP object: one contact mode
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
