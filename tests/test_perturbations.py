"""Pushes, motor disturbances and domain randomisation: off by default, seeded, and acting."""

import pickle

import gymnasium as gym
import numpy as np
import pytest

import legowheel_gym  # noqa: F401
from legowheel_gym.perturbations import MotorDisturbance, Pushes, Randomization

PUSH = {"magnitude_N": (60.0, 60.0), "duration_s": (0.1, 0.1), "interval_s": (0.5, 0.5), "lateral": True}


def _run(steps=100, seed=3, **kwargs):
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=100, obs_noise=0.0, **kwargs)
    obs, info = env.reset(seed=seed)
    out = [obs]
    infos = []
    for _ in range(steps):
        obs, _, _, _, info = env.step(np.zeros(12))
        out.append(obs)
        infos.append(info)
    return env, np.array(out), infos


def test_off_by_default_and_bit_identical_when_off():
    env, a, infos = _run()
    _, b, _ = _run(pushes=None, motor_disturbance=None, randomization=None)
    np.testing.assert_array_equal(a, b)
    assert "push_force_N" not in infos[-1] and not env.unwrapped.perturbations.active


def test_a_lateral_push_moves_the_trunk_sideways_at_its_time():
    env, pushed, infos = _run(pushes=PUSH)
    _, calm, _ = _run()
    forces = np.array([i["push_force_N"] for i in infos])
    on = np.linalg.norm(forces, axis=1) > 0
    assert on.sum() == pytest.approx(10, abs=1) and np.allclose(np.linalg.norm(forces[on], axis=1), 60.0)
    assert np.flatnonzero(on)[0] in (49, 50)  # the first push one interval (0.5 s) after the reset
    assert abs(forces[on][0][0]) < 60 * np.sin(0.06)  # across the heading (the start yaw is within 0.05 rad)
    lateral = pushed[:, 6:9] - calm[:, 6:9]  # linvel in the trunk frame
    assert np.all(lateral[:49] == 0) and np.max(np.abs(lateral[:, 1])) > 0.02  # the tires resist: 0.04 m/s


def test_motor_disturbance_is_an_ar1_process_of_the_given_size():
    env, _, infos = _run(steps=2000, motor_disturbance=MotorDisturbance(legs_Nm=2.0, wheels_Nm=0.5, time_constant_s=0.1))
    torque = np.array([i["motor_disturbance_Nm"] for i in infos])
    assert np.std(torque[:, :8]) == pytest.approx(2.0, rel=0.25) and np.std(torque[:, 8:]) == pytest.approx(0.5, rel=0.25)
    lag = np.corrcoef(torque[:-10, 0], torque[10:, 0])[0, 1]  # 10 steps = 0.1 s: about 1/e
    assert 0.15 < lag < 0.6
    np.testing.assert_array_equal(env.unwrapped.data.qfrc_applied[env.unwrapped.leg_dadr], torque[-1, :8])


def test_randomization_scales_the_model_per_episode_and_restores_it():
    env = gym.make("LegoWheel-Flat-v0", randomization=Randomization(tire_stiffness=(0.5, 0.5), trunk_mass=(1.5, 1.5),
                                                                     motor_strength=(0.8, 0.8)))
    u = env.unwrapped
    nominal = gym.make("LegoWheel-Flat-v0").unwrapped
    mass, gain = float(nominal.model.body_mass[u.trunk_id]), nominal.model.actuator_gainprm[:, 0].copy()
    for seed in (0, 1):
        _, info = env.reset(seed=seed)
        assert u.model.body_mass[u.trunk_id] == pytest.approx(1.5 * mass)
        np.testing.assert_allclose(u.model.actuator_gainprm[:, 0], 0.8 * gain)
        np.testing.assert_array_equal(u.model.actuator_gear, nominal.model.actuator_gear)
        assert u.tires.params.cx_N == pytest.approx(0.5 * u.tire_params.cx_N)
    assert u.model.body_subtreemass[0] == pytest.approx(nominal.model.body_subtreemass[0] + 0.5 * mass)


def test_draws_follow_the_seed_and_survive_a_pickle():
    kw = dict(pushes=Pushes(interval_s=(0.2, 0.4)), motor_disturbance={"legs_Nm": 1.0},
              randomization={"trunk_mass": (0.8, 1.2)})
    _, a, _ = _run(seed=5, **kw)
    _, b, _ = _run(seed=5, **kw)
    _, c, _ = _run(seed=6, **kw)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    env, _, _ = _run(steps=30, seed=5, **kw)
    twin = pickle.loads(pickle.dumps(env))
    # the restored model is the randomised one before anything is derived from it
    np.testing.assert_array_equal(twin.unwrapped.data.subtree_com, env.unwrapped.data.subtree_com)
    for _ in range(30):
        o1 = env.step(np.zeros(12))[0]
        o2 = twin.step(np.zeros(12))[0]
        np.testing.assert_array_equal(o1, o2)


@pytest.mark.parametrize("kwargs, match", [
    ({"pushes": {"magnitude_N": (60, 20)}}, "low > high"),
    ({"pushes": {"interval_s": (0.0, 1.0)}}, "interval_s must be > 0"),
    ({"motor_disturbance": {"legs_Nm": -1}}, "legs_Nm must be a finite number >= 0"),
    ({"randomization": {"trunk_mass": (0.0, 1.0)}}, "trunk_mass must be > 0"),
    ({"randomization": {"mass": (0.9, 1.1)}}, r"unknown randomization field\(s\) \['mass'\]"),
    ({"pushes": 60}, "pushes must be a Pushes"),
])
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("LegoWheel-Flat-v0", **kwargs)


def test_perturbations_do_not_change_the_tasks_draws_in_later_episodes():
    def starts(**kw):
        env = gym.make("LegoWheel-Flat-v0", **kw)
        out = []
        for k in range(3):
            env.reset(seed=0 if k == 0 else None)
            u = env.unwrapped
            out.append(np.concatenate([u.data.qpos[:3], u.command_vector()]))
        return np.array(out)

    np.testing.assert_array_equal(starts(), starts(pushes={}, randomization={}))


def test_motor_strength_scales_the_pd_gains_not_the_setpoints():
    speeds = {}
    for k in (1.0, 1.2):
        env = gym.make("LegoWheel-Flat-v0", control_mode="pd", control_freq=50, obs_noise=0.0,
                       randomization={"motor_strength": (k, k), "trunk_mass": (1.0, 1.0), "tire_stiffness": (1.0, 1.0)})
        env.reset(seed=0)
        u = env.unwrapped
        action = np.zeros(12)
        action[8:] = 0.5  # 15 rad/s on every wheel
        for _ in range(100):
            env.step(action)
        speeds[k] = u.data.qvel[u.wheel_dadr].copy()
        knee_error = np.abs(u.data.qpos[u.leg_qadr] - u.info.default_leg_qpos).max()
        assert knee_error < 0.1
    np.testing.assert_allclose(speeds[1.2], speeds[1.0], rtol=0.05)
    assert np.all(np.abs(speeds[1.2] - 15.0) < 1.5)
