"""Gymnasium conventions: import-string entry points, the time limit in the spec, make from a
spec, pickling, vector environments and video recording."""

import pickle

import cloudpickle
import gymnasium as gym
import imageio.v3 as iio
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec, load_env_creator
from gymnasium.wrappers import RecordVideo

from legowheel_gym import ENV_IDS


RESET = "reset"


def step_many(env, actions):
    """Per step: the observation, reward, flags and every numeric info value, for exact comparison."""
    out = []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        numeric = {k: np.asarray(v) for k, v in info.items() if not isinstance(v, str)}
        out.append((obs, reward, terminated, truncated, numeric))
        if terminated or truncated:
            out.append((RESET, env.reset()[0]))  # unseeded: continues the env's own streams
    return out


def resets(steps):
    return sum(1 for step in steps if step[0] is RESET)


def assert_same_steps(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert len(x) == len(y)
        for u, v in zip(x, y):
            if isinstance(u, dict):
                assert u.keys() == v.keys()
                for k in u:
                    np.testing.assert_array_equal(u[k], v[k], err_msg=k)
            else:
                np.testing.assert_array_equal(u, v)


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_entry_points_are_import_strings(env_id):
    spec = gym.spec(env_id)
    assert isinstance(spec.entry_point, str)
    assert callable(load_env_creator(spec.entry_point))
    env = gym.make(env_id)
    assert env.spec.entry_point == spec.entry_point
    assert EnvSpec.from_json(env.spec.to_json()) == env.spec  # a spec with a callable would not serialise


@pytest.mark.parametrize("freq", [50, 500])
def test_spec_max_episode_steps_is_the_duration_and_truncation_follows_it(freq):
    env = gym.make("LegoWheel-Flat-v0", control_freq=freq, episode_duration_s=0.06)
    u = env.unwrapped
    steps = env.spec.max_episode_steps
    assert steps == round(u.episode_duration_s * u.control_freq)
    env.reset(seed=0)
    for k in range(1, steps + 1):
        _, _, terminated, truncated, _ = env.step(np.zeros(12))
        assert not terminated
        assert truncated == (k == steps)
    default = gym.make("LegoWheel-Stairs-v0", control_freq=freq)
    assert default.spec.max_episode_steps == round(type(default.unwrapped).default_episode_duration_s * freq)


def test_make_from_spec_rebuilds_the_same_environment():
    env = gym.make("LegoWheel-Trench-v0", control_freq=100, episode_duration_s=0.1, friction=0.7,
                   reward_scales={"progress": 2.0})
    for rebuilt in (gym.make(env.spec), gym.make(EnvSpec.from_json(env.spec.to_json()))):
        assert rebuilt.spec == env.spec
        assert rebuilt.unwrapped.friction == 0.7 and rebuilt.unwrapped.reward_scales["progress"] == 2.0
        actions = np.random.default_rng(0).uniform(-1, 1, (12, 12))
        env.reset(seed=3)
        rebuilt.reset(seed=3)
        first, second = step_many(env, actions), step_many(rebuilt, actions)
        assert resets(first) == 1  # the 10-step limit was reached
        assert_same_steps(first, second)


@pytest.mark.parametrize("dumps, loads", [(pickle.dumps, pickle.loads), (cloudpickle.dumps, cloudpickle.loads)],
                         ids=["pickle", "cloudpickle"])
@pytest.mark.parametrize("env_id, kwargs", [
    ("LegoWheel-Flat-v0", {"command_period_s": 0.1, "episode_duration_s": 0.3}),
    ("LegoWheel-Trench-v0", {"control_mode": "torque", "control_freq": 100, "episode_duration_s": 0.15}),
    ("LegoWheel-Trench-v0", {"control_freq": 100, "episode_duration_s": 0.15, "length_m": (0.10, 0.18),
                             "depth_m": [0.2, 0.4], "friction": (0.4, 0.8)}),  # the terrain drawn per episode
    ("LegoWheel-Slope-v0", {"control_freq": 100, "episode_duration_s": 0.15, "angle_deg": (10.0, 25.0)}),
], ids=["flat", "trench", "trench-ranges", "slope-ranges"])
def test_unpickled_environment_continues_bit_for_bit(dumps, loads, env_id, kwargs):
    env = gym.make(env_id, **kwargs)
    env.reset(seed=11)
    rng = np.random.default_rng(1)
    step_many(env, rng.uniform(-1, 1, (7, 12)))
    copy = loads(dumps(env))
    assert copy.spec == env.spec
    assert copy.unwrapped.model is not env.unwrapped.model
    assert copy.unwrapped.terrain == env.unwrapped.terrain and copy.unwrapped.friction == env.unwrapped.friction
    # across a command resample, the time limit and an unseeded reset
    actions = rng.uniform(-1, 1, (25, 12))
    first = step_many(env, actions)
    assert resets(first) >= 1
    assert_same_steps(first, step_many(copy, actions))


def test_make_from_spec_rebuilds_an_environment_of_terrain_ranges():
    env = gym.make("LegoWheel-Stairs-v0", control_freq=100, episode_duration_s=0.1, rise_m=[0.04, 0.06],
                   run_m=[0.35, 0.6], friction=[0.4, 0.8])  # lists: what a JSON spec gives back
    for rebuilt in (gym.make(env.spec), gym.make(EnvSpec.from_json(env.spec.to_json()))):
        assert rebuilt.spec == env.spec
        assert rebuilt.unwrapped.terrain_ranges == {"rise_m": (0.04, 0.06), "run_m": (0.35, 0.6)}
        actions = np.random.default_rng(0).uniform(-1, 1, (12, 12))
        _, info = env.reset(seed=3)
        _, rebuilt_info = rebuilt.reset(seed=3)
        assert rebuilt_info["terrain"] == info["terrain"] and rebuilt_info["friction"] == info["friction"]
        first, second = step_many(env, actions), step_many(rebuilt, actions)
        assert resets(first) == 1  # the time limit, then a new terrain drawn alike
        assert_same_steps(first, second)
        assert rebuilt.unwrapped.terrain == env.unwrapped.terrain


def test_environment_pickles_before_its_first_reset():
    env = gym.make("LegoWheel-Flat-v0", friction=0.8)
    copy = pickle.loads(pickle.dumps(env))
    assert copy.unwrapped.friction == 0.8
    np.testing.assert_array_equal(copy.reset(seed=2)[0], env.reset(seed=2)[0])


@pytest.mark.parametrize("mode, vector_kwargs", [("sync", {}), ("async", {"context": "spawn"})])
def test_make_vec_matches_single_environments(mode, vector_kwargs):
    kwargs = {"control_freq": 100, "episode_duration_s": 0.05}
    vec = gym.make_vec("LegoWheel-Flat-v0", num_envs=2, vectorization_mode=mode,
                       vector_kwargs=vector_kwargs, **kwargs)
    try:
        obs, _ = vec.reset(seed=[4, 5])
        actions = np.random.default_rng(2).uniform(-1, 1, (5, 2, 12))
        steps = [vec.step(a) for a in actions]
    finally:
        vec.close()
    for i, seed in enumerate((4, 5)):
        single = gym.make("LegoWheel-Flat-v0", **kwargs)
        np.testing.assert_array_equal(obs[i], single.reset(seed=seed)[0])
        for a, (v_obs, v_reward, _, v_truncated, _) in zip(actions, steps):
            s_obs, s_reward, _, s_truncated, _ = single.step(a[i])
            np.testing.assert_array_equal(v_obs[i], s_obs)
            assert v_reward[i] == s_reward and v_truncated[i] == s_truncated
        assert v_truncated[i]  # the last of the 5 steps hit the limit


def test_record_video_writes_an_mp4(tmp_path):
    env = gym.make("LegoWheel-Flat-v0", render_mode="rgb_array", width=160, height=120, episode_duration_s=0.2)
    env = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda episode: True, name_prefix="flat")
    env.reset(seed=0)
    steps = 0
    truncated = False
    while not truncated:
        _, _, terminated, truncated, _ = env.step(np.zeros(12))
        assert not terminated
        steps += 1
    env.close()
    videos = list((tmp_path / "videos").glob("flat-episode-0.mp4"))
    assert len(videos) == 1
    frames = iio.imread(videos[0])
    assert iio.immeta(videos[0])["fps"] == env.metadata["render_fps"] == 50
    # RecordVideo keeps the reset frame and one per step; moviepy may drop the last one
    assert steps <= len(frames) <= steps + 1
    assert frames.shape[1:] == (120, 160, 3)
    assert frames.std() > 1.0  # not a blank image
