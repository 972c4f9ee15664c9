"""The conventional baseline: the contact-point MPC and its controller on the HAA robot."""

import gymnasium as gym
import numpy as np
import pytest

import legowheel_gym  # noqa: F401
from mpc_expert.contact_point import (ContactPointController, ContactPointOCP, ContactPointReference,
                                      ImpedanceGains, contact_point_state, haa_vehicle_params)
from mpc_expert.expert import MPCExpert
from mpc_expert.mpc import LegoWheelMPC
from mpc_expert.params import vehicle_params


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
    speeds are the wheel centres' heading speed over r; sideways speed zero with the lateral row."""
    env = haa_env()
    env.reset(seed=0)
    u = env.unwrapped
    ocp.lateral_free = lateral_free
    mpc = LegoWheelMPC(ocp)
    mpc.reference = ContactPointReference(ocp.params, mpc.com_height, vx=0.5, wz=0.5 if lateral_free else 0.0)
    plan = mpc.solve_offline(contact_point_state(u.model, u.data), max_iterations=60)
    assert plan.max_equality_violation < 1e-6 and plan.max_dynamics_violation < 1e-6
    assert plan.x[-1, 0] == pytest.approx(0.5, abs=0.1)  # it drives
    r = ocp.params.wheel_radius
    for k in (5, 15):
        xk, uk = plan.x[k], plan.u[k]
        eps = 1e-6
        c0 = np.asarray(ocp.wheel_centres(xk))
        c1 = np.asarray(ocp.wheel_centres(xk + eps * np.asarray(ocp.xdot(xk, uk)).ravel()))
        vel = (c1 - c0) / eps  # wheel-centre velocities along the model's own motion
        yaw = xk[11]
        ex, ey = np.array([np.cos(yaw), np.sin(yaw), 0]), np.array([-np.sin(yaw), np.cos(yaw), 0])
        np.testing.assert_allclose(ex @ vel, r * uk[24:28], atol=1e-3)
        lateral = np.abs(ey @ vel).max()
        if lateral_free:
            assert lateral > 0.01  # a turn slides the contact points sideways
        else:
            assert lateral < 1e-3
    ocp.lateral_free = False


def test_controller_drives_straight_and_spot_turns():
    """Closed loop on the HAA robot (MPC 100 Hz, WBC 500 Hz, the paper's impedance gains)."""
    for command, kd_wheel, check in (((1.0, 0.0), 1.0, lambda i: abs(i["vx"] - 1.0) < 0.05),
                                     ((0.0, 2.5), 3.0, lambda i: abs(i["wz"] - 2.5) < 0.25)):
        env = haa_env()
        obs, _ = env.reset(seed=1)
        env.unwrapped.set_command(*command)
        ctl = ContactPointController(env, gains=ImpedanceGains(kd_wheel=kd_wheel))
        for _ in range(int(3.0 * 500)):
            action, _ = ctl.predict(obs)
            assert action.shape == (16,) and np.all(np.abs(action) <= 1.0)
            obs, _, terminated, _, info = env.step(action)
            assert not terminated
        assert check(info), info
        assert abs(info["roll"]) < 0.03 and abs(info["pitch"]) < 0.03
        stats = ctl.stats()
        assert stats["wbc_failures"] == 0 and stats["mpc_calls"] == 300


def test_wheels_get_no_feed_forward_torque():
    """The wheel torque is only the damping ``kd (w* - w)`` towards the contact points' speed
    (standing: ``w* = 0``), whatever the WBC computes for the wheels."""
    env = haa_env()
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    u.set_command(0.0, 0.0)
    ctl = ContactPointController(env, gains=ImpedanceGains(kd_wheel=3.0))
    for _ in range(50):
        w = u.data.qvel[u.wheel_dadr].copy()
        action, _ = ctl.predict(obs)
        np.testing.assert_allclose(action[12:] * 33.5, -3.0 * w, atol=1e-4)
        obs, *_ = env.step(action)
    assert np.abs(ctl.wbc.last_tau[12:]).max() > 0.0  # the WBC's own wheel torques, not used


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
