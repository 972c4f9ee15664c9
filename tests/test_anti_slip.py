"""Eq. (35)'s anti-slip control: the law, and wheels spun up on mu = 0.2 brought back."""

import gymnasium as gym
import numpy as np
import pytest

import legowheel_gym  # noqa: F401
from legowheel_gym.tire import TireParams
from mpc_expert import AntiSlipGains, ExpertConfig, MPCExpert
from mpc_expert.anti_slip import AntiSlip, unplanned_slip


def test_unplanned_slip_is_zero_for_a_wheel_turning_as_meant_and_bounded():
    r = 0.1
    s = unplanned_slip(np.array([10.0, 10.0, 30.0, -30.0]), np.array([10.0, 5.0, 10.0, -10.0]),
                       np.array([0.5, 0.5, 0.0, 0.0]), r, min_speed=0.1)
    assert s == pytest.approx([0.0, 0.5, 2.0 / 3.0, -2.0 / 3.0])
    at_rest = unplanned_slip(np.array([0.5, -0.5]), np.zeros(2), np.zeros(2), r, min_speed=0.1)
    assert at_rest == pytest.approx([0.5, -0.5])  # at standstill the min_speed floor is the scale
    assert np.all(np.abs(unplanned_slip(np.array([1e3, -1e3]), np.array([-1e3, 1e3]), np.zeros(2), r, 0.1)) <= 2.0)


def test_the_law_acts_above_s_safe_in_the_direction_that_reduces_slip_and_unwinds():
    law = AntiSlip(AntiSlipGains(kp=1.0, ki=10.0, s_safe=0.3))
    tau = np.full(4, 2.0)
    assert law.apply(tau, np.array([0.2, -0.2, 0.1, 0.0]), 0.002, 33.5) == pytest.approx(tau)
    for _ in range(50):  # wheel 0 spins ahead (less torque), wheel 1 lags behind (more torque)
        out = law.apply(tau, np.array([0.8, -0.8, 0.0, 0.0]), 0.002, 33.5)
    assert out[0] < tau[0] - 0.5 and out[1] > tau[1] + 0.5 and out[2:] == pytest.approx(tau[2:])
    for k in range(100):  # small slips of either sign below s_safe: untouched while it unwinds
        out = law.apply(tau, np.full(4, 0.01 * (-1) ** k), 0.002, 33.5)
        assert out == pytest.approx(tau)
    assert np.all(law.integral == 0.0)
    assert np.all(np.abs(law.apply(tau, np.full(4, 50.0), 0.002, 33.5)) <= 33.5)
    with pytest.raises(ValueError, match="s_safe"):
        AntiSlipGains(s_safe=1.5)
    with pytest.raises(ValueError, match="kp"):
        AntiSlipGains(kp=float("nan"))


def _spin_up_on_ice(anti_slip):
    """A 1.5 m/s step on mu = 0.2 with the MPC planning for mu = 0.5: the wheels spin up."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0, friction=0.2)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    ocp = MPCExpert.default_ocp(False, "mpc", TireParams(mu=0.5))
    expert = MPCExpert(env, ocp=ocp, drive="mpc", anti_slip=anti_slip)
    rim, vx = [], []
    for k in range(1500):  # 3 s
        u.set_command(1.5 if k >= 250 else 0.0, 0.0)
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
        rim.append(np.max(np.abs(u.data.qvel[u.wheel_dadr])) * u.info.wheel_radius_m)
        vx.append(info["vx"])
    return np.array(rim), np.array(vx), expert.stats()["anti_slip_ticks"]


def test_wheels_spun_up_on_ice_are_brought_back():
    """The ablation: without the law the wheels spin at up to 5 m/s of rim speed and the speed
    overshoots to 2.0 m/s; with it (the default) the rims stay under 3 m/s, the slip returns
    below s_safe and the speed settles at the command."""
    assert ExpertConfig().anti_slip == AntiSlipGains()
    off_rim, off_vx, off_ticks = _spin_up_on_ice(None)
    on_rim, on_vx, on_ticks = _spin_up_on_ice(AntiSlipGains())
    assert off_ticks == 0 and on_ticks > 0
    assert off_rim.max() > 4.0 and on_rim.max() < 3.0
    assert off_vx.max() > 1.9 and on_vx.max() < 1.6
    assert abs(np.mean(on_vx[-250:]) - 1.5) < 0.05 < abs(np.mean(off_vx[-250:]) - 1.5)
    assert np.all(on_rim[-250:] < 1.3 * 1.5)  # back near the rolling speed of 1.5 m/s



def _rise_time(anti_slip):
    """Fig. 9's 0.8 m/s step at 0.2 s, where model and floor agree: the time to 90 % of it."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    expert = MPCExpert(env, drive="mpc", anti_slip=anti_slip)
    for k in range(300):
        u.set_command(0.8 if k >= 100 else 0.0, 0.0)
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
        if info["vx"] >= 0.72:
            return (k + 1 - 100) * u.dt
    return float("inf")


def test_a_wheel_rolling_through_a_planned_speed_step_is_left_alone():
    """While the vehicle speeds up its wheels lag the command's steady speeds (the anchor), but
    under a driving torque that is not slip: the law leaves them alone and the step rises as fast
    with it as without it. Acting on either sign it pushed them by up to 2.1 N m each, and the
    step rose in 0.184 s with it against 0.216 s without (0.216 and 0.220 s with the rule)."""
    with_law, without = _rise_time(AntiSlipGains()), _rise_time(None)
    assert with_law < 0.25
    assert abs(with_law - without) <= 0.01
