"""The conventional baseline: the contact-point MPC and its controller on the HAA robot."""

import gymnasium as gym
import numpy as np
import pytest

import legowheel_gym  # noqa: F401
from legowheel_gym import robot
from mpc_expert.contact_point import (ContactPointController, ContactPointOCP, ContactPointReference, ContactPointU,
                                      ImpedanceGains, contact_point_state, haa_vehicle_params)
from mpc_expert.expert import MPCExpert
from mpc_expert.mpc import LegoWheelMPC
from mpc_expert.models.kinematics import com_base
from mpc_expert.params import vehicle_params
from mpc_expert.problem import X, LegoWheelOCP
from mpc_expert.wbc import PinocchioRobot, WbcTarget, WholeBodyController


def haa_env(**kw):
    kw = {"control_mode": "torque", "control_freq": 500, "obs_noise": 0.0, "friction": 0.6, **kw}
    return gym.make("LegoWheel-Flat-v0", vehicle="haa", **kw)


@pytest.fixture(scope="module")
def ocp():
    return ContactPointOCP()


def test_params_have_the_haa_joints():
    P = haa_vehicle_params()
    assert P.haa and P.q_stand.shape == (12,) and P.joint_lower.shape == (12,)
    np.testing.assert_allclose(P.q_stand[0::3], 0.0)
    np.testing.assert_allclose(P.joint_lower[0::3], -0.6)


@pytest.mark.parametrize("lateral_free", [False, True])
def test_plan_rolls_the_contact_points(ocp, lateral_free):
    """Offline plan from standing for a forward-and-turn command: equalities met, the rolling
    speeds are the wheel centres' heading speed over r; the sideways speed is zero with the
    lateral row (the plan then cannot turn) and not without it."""
    env = haa_env()
    env.reset(seed=0)
    u = env.unwrapped
    ocp.lateral_free = lateral_free
    try:
        mpc = LegoWheelMPC(ocp)
        mpc.reference = ContactPointReference(ocp.params, mpc.com_height, vx=0.5, wz=0.5)
        plan = mpc.solve_offline(contact_point_state(u.model, u.data), max_iterations=60)
    finally:
        ocp.lateral_free = False
    assert plan.max_equality_violation < 1e-6 and plan.max_dynamics_violation < 1e-6
    yaw = plan.x[-1, X.yaw]
    assert np.cos(yaw) * plan.x[-1, X.v_x] + np.sin(yaw) * plan.x[-1, X.v_y] == pytest.approx(0.5, abs=0.1)  # it drives
    # it turns (at 0.5 rad/s) only if the wheels may slide sideways; held sideways, only by
    # splaying the HAA joints (0.06 rad/s)
    mean_wz = float(np.mean(plan.x[1:-1, X.yaw_rate]))
    assert mean_wz > 0.4 if lateral_free else mean_wz < 0.15
    r = ocp.params.wheel_radius
    for k in (5, 15):
        xk, uk = plan.x[k], plan.u[k]
        eps = 1e-6
        c0 = np.asarray(ocp.wheel_centres(xk))
        c1 = np.asarray(ocp.wheel_centres(xk + eps * np.asarray(ocp.xdot(xk, uk)).ravel()))
        vel = (c1 - c0) / eps  # wheel-centre velocities along the model's own motion
        yaw = xk[X.yaw]
        ex, ey = np.array([np.cos(yaw), np.sin(yaw), 0]), np.array([-np.sin(yaw), np.cos(yaw), 0])
        np.testing.assert_allclose(ex @ vel, r * uk[ContactPointU.w], atol=1e-3)
        lateral = np.abs(ey @ vel).max()
        if lateral_free:
            assert lateral > 0.01  # a turn slides the contact points sideways
        else:
            assert lateral < 1e-3


def test_controller_drives_straight_and_spot_turns():
    """Closed loop on the HAA robot (MPC 100 Hz, WBC 500 Hz, the paper's impedance gains)."""
    for command, kd_wheel, check in (((1.0, 0.0), 1.0, lambda i: abs(i["vx"] - 1.0) < 0.05),
                                     ((0.0, 2.5), 3.0, lambda i: abs(i["wz"] - 2.5) < 0.25)):
        env = haa_env()
        obs, _ = env.reset(seed=1)
        env.unwrapped.set_command(*command)
        ctl = ContactPointController(env, gains=ImpedanceGains(kd_wheel=kd_wheel))
        last = []
        for k in range(int(3.0 * 500)):
            action, _ = ctl.predict(obs)
            assert action.shape == (16,) and np.all(np.abs(action) <= 1.0)
            obs, _, terminated, _, info = env.step(action)
            assert not terminated
            if k >= 2 * 500:
                last.append(info)
        mean = {k: float(np.mean([i[k] for i in last])) for k in ("vx", "wz")}
        assert check(mean), mean
        assert max(abs(i["roll"]) for i in last) < 0.03 and max(abs(i["pitch"]) for i in last) < 0.03
        stats = ctl.stats()
        assert stats["wbc_failures"] == 0 and stats["mpc_calls"] == 300


def test_wheels_get_no_feed_forward_torque():
    """The wheel torque is only the damping ``kd (w* - w)`` towards the contact points' speed
    (here 0.5 m/s straight: ``w* = 0.5 / r``), whatever the WBC computes for the wheels."""
    env = haa_env()
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    u.set_command(0.5, 0.0)
    ctl = ContactPointController(env, gains=ImpedanceGains(kd_wheel=3.0))
    lim, r = u.info.torque_limit_Nm, u.info.wheel_radius_m
    differs = 0.0
    for _ in range(250):
        w = u.data.qvel[u.wheel_dadr].copy()
        action, _ = ctl.predict(obs)
        expected = np.clip(3.0 * (0.5 / r - w), -lim, lim)
        np.testing.assert_allclose(action[12:] * lim, expected, atol=1e-4)
        differs = max(differs, float(np.abs(ctl.wbc.last_tau[12:] - expected).max()))
        obs, *_ = env.step(action)
    assert differs > 0.5  # the WBC's own wheel torques (N m) are something else: not applied


def test_bad_setups_name_the_problem():
    with pytest.raises(ValueError, match="vehicle='haa'"):
        ContactPointController(gym.make("LegoWheel-Flat-v0", control_mode="torque"))
    with pytest.raises(ValueError, match="control_mode='torque'"):
        ContactPointController(haa_env(control_mode="pd"))
    with pytest.raises(ValueError, match="flat ground"):
        ContactPointController(gym.make("LegoWheel-Slope-v0", vehicle="haa", control_mode="torque"))
    with pytest.raises(ValueError, match="wheel_speed"):
        ContactPointController(haa_env(), wheel_speed="measured")
    with pytest.raises(ValueError, match="ContactPointController"):
        MPCExpert(haa_env())
    with pytest.raises(ValueError, match="HAA variant"):
        ContactPointOCP(params=vehicle_params())
    with pytest.raises(ValueError, match="ContactPointOCP"):
        LegoWheelOCP(params=haa_vehicle_params())
    with pytest.raises(ValueError, match="12 leg angles"):
        com_base(haa_vehicle_params(), np.zeros(8))
    env = haa_env()
    env.reset(seed=0)
    u = env.unwrapped
    with pytest.raises(ValueError, match="HAA_ASSET_PATH"):
        PinocchioRobot().from_mujoco(u.model, u.data)  # the LegoWheel's model for the HAA simulation
    wbc = WholeBodyController(PinocchioRobot(robot.HAA_ASSET_PATH))
    q, v = wbc.robot.from_mujoco(u.model, u.data)
    target = WbcTarget(base_pos=np.zeros(3), base_vel=np.zeros(3), base_acc=np.zeros(3), base_rpy=np.zeros(3),
                       base_omega=np.zeros(3), base_omega_dot=np.zeros(3), q=np.zeros(8), qd=np.zeros(8),
                       wheel_speed=np.zeros(4), wheel_acc=np.zeros(4), forces=np.zeros((3, 4)),
                       wheel_torque=np.zeros(4), stance=np.ones(4, bool), swing_z=np.zeros(4), swing_vz=np.zeros(4))
    with pytest.raises(ValueError, match=r"WbcTarget.q must have shape \(12,\)"):
        wbc.compute(q, v, target, mu=0.6)
