"""The registered environments: API conformance, determinism, bad input, physics cross-checks."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import legowheel_gym
from legowheel_gym import ENV_IDS

MODES = ("pd", "torque")


def make(env_id="LegoWheel-Flat-v0", **kw):
    return gym.make(env_id, **kw)


@pytest.mark.parametrize("env_id", ENV_IDS)
@pytest.mark.parametrize("mode", MODES)
def test_gymnasium_and_sb3_checkers_pass(env_id, mode):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checkers warn about wrappers; errors still raise
        env = make(env_id, control_mode=mode)
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(make(env_id, control_mode=mode), warn=False)


def rollout(env, seed, steps=40, action_seed=123):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    traj = [obs]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 12).astype(np.float32))
        traj.append(np.append(obs, r))
        if term or trunc:
            break
    return traj


@pytest.mark.parametrize("env_id", ["LegoWheel-Flat-v0", "LegoWheel-Trench-v0"])
def test_same_seed_same_trajectory(env_id):
    a = rollout(make(env_id), seed=7)
    b = rollout(make(env_id), seed=7)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_different_seeds_give_different_commands_and_starts():
    env = make("LegoWheel-Flat-v0").unwrapped
    commands = set()
    for seed in range(5):
        env.reset(seed=seed)
        commands.add(tuple(env.command_vector().round(6)))
    assert len(commands) == 5
    env = make("LegoWheel-Trench-v0").unwrapped
    starts = set()
    for seed in range(5):
        env.reset(seed=seed)
        starts.add(tuple(env.data.qpos[0:2].round(6)))
    assert len(starts) == 5


def test_bad_actions_raise_clear_errors():
    env = make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(11,\)"):
        env.step(np.zeros(11))
    bad = np.zeros(12)
    bad[3] = np.nan
    with pytest.raises(ValueError, match=r"NaN at indices \[3\]"):
        env.step(bad)
    bad[3] = np.inf
    with pytest.raises(ValueError, match="inf"):
        env.step(bad)


@pytest.mark.parametrize("mode", MODES)
def test_out_of_range_actions_are_clipped(mode):
    env = make(control_mode=mode, obs_noise=0.0).unwrapped
    env.reset(seed=0)
    state = env.get_full_state()
    big = np.array([5.0, -7.0] * 6)
    obs_big, *_ = env.step(big)
    env.set_full_state(state)
    obs_clip, *_ = env.step(np.clip(big, -1, 1))
    np.testing.assert_array_equal(obs_big, obs_clip)


def test_diverging_simulation_ends_episode_with_flag():
    env = make()
    env.reset(seed=0)
    env.unwrapped.data.qvel[:] = 1e12
    obs, reward, terminated, truncated, info = env.step(np.zeros(12))
    assert info["diverged"] is True and terminated and not truncated
    assert np.all(np.isfinite(obs)) and reward == 0.0
    obs, _ = env.reset(seed=1)  # and the environment is usable again
    obs, _, terminated, _, info = env.step(np.zeros(12))
    assert not info["diverged"] and not terminated


def test_render_rgb_array_headless():
    env = make(render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    env.step(np.zeros(12))
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert frame.std() > 1.0  # not a blank image
    env.close()


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_reward_is_the_sum_of_its_terms(env_id):
    env = make(env_id)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        _, reward, term, trunc, info = env.step(rng.uniform(-0.3, 0.3, 12))
        terms = [v for k, v in info.items() if k.startswith("reward_")]
        assert len(terms) == len(env.unwrapped.reward_scales)
        assert reward == pytest.approx(sum(terms), abs=1e-12)


def test_observation_layout_and_height_scan():
    flat = make("LegoWheel-Flat-v0").unwrapped
    trench = make("LegoWheel-Trench-v0").unwrapped
    assert "height_scan" not in flat.obs_layout
    assert trench.obs_layout["height_scan"].stop == trench.observation_space.shape[0]
    trench.reset(seed=0)
    # the scan reaches 1 m ahead: from x = -0.5 the trench at x = 1.0..1.15 is not visible
    # yet, and standing on flat ground the scan is ~0
    trench.place_robot(-0.5, 0.0, 0.0)
    assert np.abs(trench.height_scan()).max() < 0.02
    trench.place_robot(0.3, 0.0, 0.0)
    scan = trench.height_scan()
    assert scan.max() == pytest.approx(trench.terrain.depth_m, abs=0.02)


def test_time_limit_is_a_duration_from_registration():
    for freq, steps in ((50, 5), (100, 10)):
        env = make(control_freq=freq, episode_duration_s=0.1)
        env.reset(seed=0)
        for k in range(1, steps + 1):
            _, _, term, trunc, _ = env.step(np.zeros(12))
            assert not term
            assert trunc == (k == steps)


def test_unknown_or_bad_options_are_rejected():
    with pytest.raises(TypeError, match="no_such_option"):
        make(no_such_option=1)
    with pytest.raises(ValueError, match="control_mode"):
        make(control_mode="velocity")
    with pytest.raises(ValueError, match="control_freq"):
        make(control_freq=60)
    with pytest.raises(ValueError, match="unknown reward term"):
        make(reward_scales={"speed": 1.0})
    with pytest.raises(ValueError, match="length_m"):
        make("LegoWheel-Trench-v0", length_m=-0.1)
    with pytest.raises(ValueError, match="friction"):
        make(friction=float("nan"))
    with pytest.raises(ValueError, match="episode_duration_s"):
        make(episode_duration_s=0)
    with pytest.raises(ValueError, match="tire_cx"):
        make(tire_cx=-1.0)
    with pytest.raises(ValueError, match="tracking_sigma"):
        make(tracking_sigma=0.0)


def test_tipping_and_body_contact_terminate():
    env = make(obs_noise=0.0)
    env.reset(seed=0)
    u = env.unwrapped
    u.data.qpos[3:7] = [math.cos(0.75), math.sin(0.75), 0, 0]  # roll 1.5 rad
    _, _, terminated, _, info = env.step(np.zeros(12))
    assert terminated and info["tipped"]
    env = make(obs_noise=0.0, max_tilt_rad=math.pi)  # tipping never triggers: only contact
    env.reset(seed=0)
    u = env.unwrapped
    u.data.qpos[3:7] = [0, 1, 0, 0]  # on its back, the legs in the air
    u.data.qpos[2] = 0.049
    _, _, terminated, _, info = env.step(np.zeros(12))
    assert terminated and info["body_contact"] and not info["tipped"]


def settle(env, seconds, action=None):
    action = np.zeros(12) if action is None else action
    infos = []
    for _ in range(int(seconds * env.unwrapped.control_freq)):
        _, _, term, _, info = env.step(action)
        assert not term
        infos.append(info)
    return infos


def test_total_normal_force_at_rest_equals_weight():
    env = make(obs_noise=0.0)
    env.reset(seed=0)
    infos = settle(env, 1.5)
    fz = np.mean([i["wheel_normal_force_N"].sum() for i in infos[-25:]])
    weight = env.unwrapped.info.total_mass_kg * 9.81
    assert fz == pytest.approx(weight, rel=0.01)


def test_driving_straight_speed_matches_wheel_speed():
    env = make(obs_noise=0.0)
    u = env.unwrapped
    env.reset(seed=0)
    u.set_command(0.0, 0.0)
    wheel_target = 10.0  # rad/s -> 0.75 m/s
    action = np.zeros(12)
    action[8:] = wheel_target / u.max_wheel_speed
    settle(env, 3.0, action)
    infos = settle(env, 1.0, action)
    v = np.mean([i["vx"] for i in infos])
    w = np.mean(u.data.qvel[u.wheel_dadr])
    r = u.info.wheel_radius_m
    assert w == pytest.approx(wheel_target, rel=0.05)
    # steady rolling on flat ground: only the slip needed against the motors' drag remains
    assert v == pytest.approx(w * r, rel=0.02)
    assert np.abs(u.tires.slip_ratio).max() < 0.02


def test_full_state_restores_exactly():
    env = make("LegoWheel-Stairs-v0", obs_noise=0.0).unwrapped
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(10):
        env.step(rng.uniform(-1, 1, 12))
    state = env.get_full_state()
    actions = rng.uniform(-1, 1, (10, 12))
    first = [env.step(a)[0] for a in actions]
    env.reset(seed=4)  # go somewhere else entirely, then come back
    env.set_full_state(state)
    second = [env.step(a)[0] for a in actions]
    np.testing.assert_array_equal(np.array(first), np.array(second))


def test_full_state_restores_random_streams_too():
    # with observation noise on, and across a command resample (Flat redraws every 4 s)
    env = make("LegoWheel-Flat-v0", command_period_s=0.2).unwrapped
    env.reset(seed=5)
    state = env.get_full_state()
    first = [env.step(np.zeros(12))[0] for _ in range(30)]
    env.reset(seed=6)
    env.set_full_state(state)
    second = [env.step(np.zeros(12))[0] for _ in range(30)]
    np.testing.assert_array_equal(np.array(first), np.array(second))


def test_commands_do_not_depend_on_observation_noise():
    def commands(noise):
        env = make("LegoWheel-Flat-v0", obs_noise=noise, command_period_s=0.1).unwrapped
        env.reset(seed=5)
        out = []
        for _ in range(20):
            env.step(np.zeros(12))
            out.append(env.command_vector())
        return np.array(out)

    np.testing.assert_array_equal(commands(0.0), commands(1.0))


def test_diverged_step_reports_every_info_key():
    for env_id in ("LegoWheel-Flat-v0", "LegoWheel-Trench-v0"):
        env = make(env_id)
        _, info_reset = env.reset(seed=0)
        env.unwrapped.data.qvel[:] = 1e12
        _, _, terminated, _, info = env.step(np.zeros(12))
        assert terminated and info["diverged"]
        assert set(info) == set(info_reset)


def test_privileged_state_has_the_simulator_truth():
    env = make("LegoWheel-Slope-v0").unwrapped
    env.reset(seed=0)
    env.step(np.zeros(12))
    p = env.privileged_state()
    np.testing.assert_array_equal(p["qpos"], env.data.qpos)
    assert p["wheel_pos"].shape == (4, 3)
    assert p["terrain"]["type"] == "slope" and p["tire_params"]["mu"] == 0.5
    assert legowheel_gym.__version__


def test_observation_is_the_state_the_step_ends_in():
    env = make("LegoWheel-Trench-v0", obs_noise=0.0).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(15):
        obs, *_ = env.step(rng.uniform(-1, 1, 12))
    d, L = env.data, env.obs_layout
    R = np.zeros(9)
    mujoco_quat2mat = __import__("mujoco").mju_quat2Mat
    mujoco_quat2mat(R, d.qpos[3:7])
    R = R.reshape(3, 3)
    np.testing.assert_allclose(obs[L["gravity"]], -R[2], atol=1e-6)
    np.testing.assert_allclose(obs[L["gyro"]], d.qvel[3:6], atol=1e-5)
    np.testing.assert_allclose(obs[L["linvel"]], R.T @ d.qvel[0:3], atol=1e-5)


def test_privileged_kinematics_are_fresh_after_a_step():
    import mujoco

    env = make("LegoWheel-Flat-v0").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    for _ in range(10):
        env.step(rng.uniform(-1, 1, 12))
    fresh = mujoco.MjData(env.model)
    fresh.qpos[:], fresh.qvel[:] = env.data.qpos, env.data.qvel
    mujoco.mj_forward(env.model, fresh)
    np.testing.assert_allclose(env.data.subtree_com, fresh.subtree_com, atol=1e-12)
    np.testing.assert_allclose(env.data.xmat, fresh.xmat, atol=1e-12)
    np.testing.assert_allclose(env.data.site_xpos, fresh.site_xpos, atol=1e-12)
