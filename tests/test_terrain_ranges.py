"""Randomised terrain per episode: terrain dimensions and friction as ``(low, high)`` ranges drawn
at reset (legowheel_gym.terrain_ranges), the model changed in place, and the expert re-planning."""

import math
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import legowheel_gym  # noqa: F401  (registers the environments)

RANGED = {
    "LegoWheel-Trench-v0": {"length_m": (0.10, 0.18), "depth_m": (0.20, 0.40), "friction": (0.4, 0.8)},
    "LegoWheel-Stairs-v0": {"rise_m": (0.04, 0.06), "run_m": (0.35, 0.60), "friction": (0.4, 0.8)},
    "LegoWheel-Slope-v0": {"angle_deg": (10.0, 25.0), "friction": (0.5, 0.8)},
    "LegoWheel-Flat-v0": {"friction": (0.3, 0.9)},
}


def drawn(info):
    """The ranged keywords' values of a reset's info."""
    return {**{k: v for k, v in info["terrain"].items() if k != "type"}, "friction": info["friction"]}


def model_arrays(model):
    out = {}
    for name in dir(model):
        if name.startswith("_"):
            continue
        value = getattr(model, name)
        if isinstance(value, np.ndarray):
            out[name] = value
    return out


@pytest.mark.parametrize("env_id", list(RANGED))
def test_ranges_are_drawn_at_reset_from_the_seed(env_id):
    ranges = RANGED[env_id]
    env = gym.make(env_id, **ranges)
    u = env.unwrapped
    for name, (low, high) in ranges.items():  # before the first reset: the midpoints
        value = u.friction if name == "friction" else getattr(u.terrain, name)
        assert value == pytest.approx(0.5 * (low + high))
    draws = []
    for seed in range(4):
        _, info = env.reset(seed=seed)
        values = drawn(info)
        draws.append(values)
        assert info["terrain"] == u.terrain.as_dict()
        for name, (low, high) in ranges.items():
            assert low <= values[name] <= high
        # the episode's friction everywhere it acts: the geoms, the tires, and what an expert reads
        mu = values["friction"]
        assert u.friction == u.tire_params.mu == u.tires.params.mu == mu
        assert np.all(u.model.geom_friction[sorted(u.terrain_geoms), 0] == mu)
    for name in ranges:
        assert len({d[name] for d in draws}) == 4  # every seed its own
    _, again = env.reset(seed=2)
    assert drawn(again) == draws[2]
    _, unseeded = env.reset()  # continues the generator: a new draw
    assert drawn(unseeded) != draws[2]


@pytest.mark.parametrize("env_id", list(RANGED))
def test_a_ranged_episode_is_the_environment_of_its_draw(env_id):
    """After the reset the model equals a fresh compile of the episode's terrain, array for array
    (positions, sizes, bounding volumes, meshes, friction), the start is the same seed's start,
    and the two simulate alike step for step (contacts with the new geometry included)."""
    ranged = gym.make(env_id, obs_noise=0.0, **RANGED[env_id])
    _, info = ranged.reset(seed=7)
    fixed = gym.make(env_id, obs_noise=0.0, **drawn(info))
    fixed.reset(seed=7)
    a, b = model_arrays(ranged.unwrapped.model), model_arrays(fixed.unwrapped.model)
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert ranged.unwrapped.model.stat.extent == fixed.unwrapped.model.stat.extent
    np.testing.assert_array_equal(ranged.unwrapped.model.stat.center, fixed.unwrapped.model.stat.center)
    np.testing.assert_array_equal(ranged.unwrapped.data.qpos, fixed.unwrapped.data.qpos)
    actions = np.random.default_rng(0).uniform(-1, 1, (30, 12))
    for action in actions:
        first, second = ranged.step(action), fixed.step(action)
        np.testing.assert_array_equal(first[0], second[0])
        assert first[1] == second[1]


def test_a_new_slope_renders_as_a_fresh_environment_of_it():
    """The slope's mesh changes with the angle: the renderer's copy on the GPU follows it."""
    kwargs = dict(render_mode="rgb_array", width=160, height=120, camera_name=None, obs_noise=0.0)
    env = gym.make("LegoWheel-Slope-v0", angle_deg=(5.0, 25.0), **kwargs)
    env.reset(seed=0)
    before = env.render()  # the renderer starts on the first episode's hill
    _, info = env.reset(seed=1)
    fresh = gym.make("LegoWheel-Slope-v0", **{k: v for k, v in drawn(info).items() if k != "friction"}, **kwargs)
    fresh.reset(seed=1)
    after = env.render()
    assert np.abs(after.astype(int) - before).mean() > 1.0
    np.testing.assert_array_equal(after, fresh.render())


def _front_wheel_offset(u):
    """x of the front wheel centres ahead of the trunk, standing (m)."""
    u.place_robot(0.0, 0.0, 0.0)
    return float(u.wheel_positions()[0, 0] - u.data.qpos[0])


def _ray_down(u, x, y=0.0):
    """Height of the first terrain surface MuJoCo's geometry meets straight down from (x, y, 1 m)."""
    geomid = np.zeros(1, dtype=np.int32)
    dist = mujoco.mj_ray(u.model, u.data, np.array([x, y, 1.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
    assert geomid[0] in u.terrain_geoms
    return 1.0 - dist


def test_the_trench_geometry_follows_the_draw():
    env = gym.make("LegoWheel-Trench-v0", control_mode="torque", control_freq=500, length_m=(0.10, 0.18),
                   depth_m=(0.20, 0.40))
    u = env.unwrapped
    lengths = set()
    for seed in (0, 1):
        env.reset(seed=seed)
        t = u.terrain
        lengths.add(t.length_m)
        x0, x1 = t.start_x_m, t.start_x_m + t.length_m
        for x in (x0 - 1e-3, x0 + 1e-3, x1 - 1e-3, x1 + 1e-3):  # both edges, each side
            assert _ray_down(u, x) == pytest.approx(float(t.height(x, 0.0)), abs=1e-9)
        assert float(t.height(x0 + 1e-3, 0.0)) == -t.depth_m
        assert u.goal_xy[0] == pytest.approx(x1 + u.goal_margin_m)
        # a front wheel lowered onto the trench floor rests on it: MuJoCo's contact at the floor
        m, d = u.model, u.data
        u.place_robot(x0 + 0.5 * t.length_m - _front_wheel_offset(u), 0.0, 0.0)  # front wheels over its middle
        wheel = m.geom("LF_wheel").id
        floor = m.geom("trench_floor").id
        gap = mujoco.mj_geomDistance(m, d, wheel, floor, 1.0, None)
        centre_z = float(u.wheel_positions()[0, 2])
        assert centre_z - gap - u.info.wheel_radius_m == pytest.approx(-t.depth_m, abs=1e-6)
    assert len(lengths) == 2


def test_the_stairs_geometry_follows_the_draw():
    env = gym.make("LegoWheel-Stairs-v0", rise_m=(0.04, 0.06), run_m=(0.35, 0.60), reset_noise_scale=0.0)
    u = env.unwrapped
    env.reset(seed=3)
    t = u.terrain
    for k in range(t.num_steps):  # the middle of each tread, and just before each riser
        for x in (t.start_x_m + (k + 0.5) * t.run_m, t.start_x_m + k * t.run_m - 1e-3):
            assert _ray_down(u, x) == pytest.approx(float(t.height(x, 0.0)), abs=1e-9)
    # the front wheels placed on the middle of the second tread rest there: a radius above it
    u.place_robot(t.start_x_m + 1.5 * t.run_m - _front_wheel_offset(u), 0.0, 0.0)
    front_z = u.wheel_positions()[:2, 2]
    np.testing.assert_allclose(front_z, 2 * t.rise_m + u.info.wheel_radius_m, atol=1e-6)


@pytest.mark.parametrize("env_id, kwargs, name", [
    ("LegoWheel-Trench-v0", {"length_m": (0.18, 0.10)}, "length_m"),             # low > high
    ("LegoWheel-Trench-v0", {"length_m": (0.10, math.inf)}, "length_m"),         # not finite
    ("LegoWheel-Trench-v0", {"depth_m": (0.2, math.nan)}, "depth_m"),
    ("LegoWheel-Trench-v0", {"length_m": (0.10, 0.14, 0.18)}, "length_m"),       # wrong length
    ("LegoWheel-Trench-v0", {"length_m": "0.1-0.2"}, "length_m"),
    ("LegoWheel-Trench-v0", {"length_m": (0.10, 0.25)}, "length_m"),             # beyond the legs' reach
    ("LegoWheel-Trench-v0", {"depth_m": (0.1, 0.3)}, "depth_m"),
    ("LegoWheel-Trench-v0", {"friction": (0.2, 0.8)}, "friction"),
    ("LegoWheel-Trench-v0", {"start_x_m": (0.5, 1.0)}, "start_x_m"),           # not a ranged keyword
    ("LegoWheel-Stairs-v0", {"rise_m": (0.04, 0.12)}, "rise_m"),                # beyond what was crossed
    ("LegoWheel-Stairs-v0", {"rise_m": (0.02, 0.08)}, "rise_m"),
    ("LegoWheel-Stairs-v0", {"rise_m": 0.05, "run_m": (0.30, 0.50)}, "run_m"),
    ("LegoWheel-Stairs-v0", {"num_steps": (3, 5)}, "num_steps"),
    ("LegoWheel-Slope-v0", {"angle_deg": (20.0, 30.0)}, "angle_deg"),
    ("LegoWheel-Slope-v0", {"angle_deg": (0.0, 20.0)}, "angle_deg"),            # a 0-degree slope
    ("LegoWheel-Slope-v0", {"friction": (0.3, 0.6)}, "friction"),               # 25 deg needs mu >= 0.47
    ("LegoWheel-Flat-v0", {"friction": (-0.1, 0.5)}, "friction"),
    ("LegoWheel-Flat-v0", {"friction": (True, 0.5)}, "friction"),
])
def test_bad_ranges_raise_naming_the_argument(env_id, kwargs, name):
    with pytest.raises(ValueError, match=name):
        gym.make(env_id, **kwargs)


def test_a_range_of_one_value_is_that_value_and_the_task_draws_are_the_seeds():
    ranged = gym.make("LegoWheel-Trench-v0", length_m=(0.12, 0.12), friction=[0.7, 0.7], obs_noise=0.0)
    fixed = gym.make("LegoWheel-Trench-v0", length_m=0.12, friction=0.7, obs_noise=0.0)
    _, info = ranged.reset(seed=5)
    fixed_obs, fixed_info = fixed.reset(seed=5)
    assert info["terrain"] == fixed.unwrapped.terrain.as_dict() and info["friction"] == 0.7
    assert "terrain" not in fixed_info and "friction" not in fixed_info  # numbers: info as without ranges
    np.testing.assert_array_equal(ranged.unwrapped.data.qpos, fixed.unwrapped.data.qpos)  # the same start
    np.testing.assert_array_equal(ranged.unwrapped._get_obs(), fixed_obs)
    step_info = ranged.step(np.zeros(12))[-1]
    assert step_info["terrain"] == info["terrain"] and step_info["friction"] == 0.7


def test_a_ranged_environment_passes_gymnasiums_checker():
    env = gym.make("LegoWheel-Stairs-v0", rise_m=(0.04, 0.06), friction=(0.4, 0.8))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gym_check_env(env.unwrapped, skip_render_check=True)


def test_the_expert_plans_each_episodes_terrain():
    """MPCExpert re-plans when a reset draws a new trench (cold plans: 3-4 s each on 2 shared cores), and its
    plan is the episode's."""
    from mpc_expert import MPCExpert

    env = gym.make("LegoWheel-Trench-v0", control_mode="torque", control_freq=500, length_m=(0.10, 0.18),
                   heading_jitter_rad=0.0)  # heading 0: the straight-ahead plan is the episode's
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    expert = MPCExpert(env)
    first = u.terrain
    assert expert.planned_terrain == first and expert.plan.terrain == first.as_dict()
    obs, _ = env.reset(seed=1)
    assert u.terrain.length_m != first.length_m
    expert.reset()
    assert expert.planned_terrain == u.terrain and expert.plan.terrain == u.terrain.as_dict()
    action, _ = expert.predict(obs)
    assert np.all(np.isfinite(action)) and expert.phase == "approach"
    # a reset the expert did not see: the first predict notices it and plans the new terrain
    obs, _ = env.reset(seed=0)
    expert.predict(obs)
    assert expert.planned_terrain == first and expert.plan.terrain == first.as_dict()
    # the same terrain drawn again (an equal one): planned once, and predict does not reset again
    obs, _ = env.reset(seed=0)
    expert.reset()
    solves = expert.reset_solves
    for _ in range(3):
        obs, *_ = env.step(expert.predict(obs)[0])
    assert expert.reset_solves == solves and expert.planned_terrain is u.terrain


def test_the_students_plan_features_follow_each_episodes_terrain():
    """PlanFeatures (the offline plan as observations) plans each drawn trench as the expert does."""
    from legowheel_learn import PlanFeatures

    env = PlanFeatures(gym.make("LegoWheel-Trench-v0", length_m=(0.10, 0.18), heading_jitter_rad=0.0))
    u = env.unwrapped
    for seed in (0, 1):
        obs, _ = env.reset(seed=seed)
        assert env.base_plan.terrain == env.plan.terrain == u.terrain.as_dict()
        np.testing.assert_array_equal(obs[-PlanFeatures.N_FEATURES:], env.features())
