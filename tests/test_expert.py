"""MPCExpert in closed loop with the simulator (short runs)."""

import gymnasium as gym
import numpy as np
import pytest

import legowheel_gym  # noqa: F401
from mpc_expert.expert import MPCExpert


def drive(env, expert, obs, steps):
    """Run the expert for ``steps``; every action in range, no termination. Returns vx and trunk z."""
    vx, z = [], []
    for _ in range(steps):
        action, _ = expert.predict(obs, deterministic=True)
        assert action.shape == env.action_space.shape and np.all(np.abs(action) <= 1.0)
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
        vx.append(info["vx"])
        z.append(env.unwrapped.data.qpos[2])
    return vx, z


def test_expert_velocity_step_settles_within_5_percent():
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    u = env.unwrapped
    obs, _ = env.reset(seed=3)
    u.set_command(1.0, 0.0)
    expert = MPCExpert(env)
    vx, z = drive(env, expert, obs, 1000)  # 2 s
    # settled: the last second within 5 % of the 1 m/s step; the trunk holds its height
    assert np.all(np.abs(np.array(vx[500:]) - 1.0) < 0.05)
    assert np.ptp(z) < 0.01
    stats = expert.stats()
    assert stats["wbc_failures"] == 0
    assert stats["mpc_calls"] == pytest.approx(200, abs=1)  # 100 Hz: every fifth step
    assert stats["wbc_calls"] == 1000


def test_expert_in_pd_mode_at_50_hz_tracks_speed():
    env = gym.make("LegoWheel-Flat-v0", control_mode="pd", control_freq=50, obs_noise=0.0)
    u = env.unwrapped
    obs, _ = env.reset(seed=1)
    u.set_command(1.0, 0.0)
    expert = MPCExpert(env)
    assert not expert.degraded
    vx, z = drive(env, expert, obs, 100)  # 2 s
    assert np.all(np.abs(np.array(vx[50:]) - 1.0) < 0.05)
    assert np.ptp(z) < 0.02


def test_expert_needs_a_legowheel_env():
    with pytest.raises(TypeError, match="LegoWheel"):
        MPCExpert(gym.make("Ant-v5"))
    with pytest.raises(ValueError, match="HAA"):
        MPCExpert(gym.make("LegoWheel-Flat-v0", vehicle="haa"))
