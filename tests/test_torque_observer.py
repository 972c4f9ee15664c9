"""The motor-torque disturbance observer: it measures a torque the motors did not command, in the
real MuJoCo loop, and it is what carries a crossing through motor-torque disturbances."""

import gymnasium as gym
import numpy as np
import pytest

import legowheel_gym  # noqa: F401
from mpc_expert import MPCExpert
from mpc_expert.config import ExpertConfig
from mpc_expert.torque_observer import ObserverGains

# a steady torque on every motor (action order: 8 legs, then 4 wheels), N m
STEADY = np.array([1.5, -1.0, -1.5, 1.0, 0.5, -0.5, 1.2, -1.2, 0.3, -0.3, 0.2, -0.2])


def _stand(disturbed: bool, observer: bool = True) -> tuple[np.ndarray | None, float]:
    """Standing on rolling wheels, ``STEADY`` on the motors from t = 0.5 s (``qfrc_applied``,
    which the environment writes only with its own disturbance on); the observer's estimate at
    t = 1.5 s (None without one) and the legs' largest angle change after t = 0.5 s (rad)."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    u.set_command(0.0, 0.0)
    expert = MPCExpert(env, wheel_contact="rolling", drive="wbc", torque_observer=observer)
    motors = np.array(expert.wbc.robot.act_v)
    legs, deviation = None, 0.0
    for k in range(750):
        if k == 250:
            legs = u.data.qpos[u.leg_qadr].copy()
            if disturbed:
                u.data.qfrc_applied[motors] = STEADY
        action, _ = expert.predict(obs)
        obs, _, terminated, _, _ = env.step(action)
        assert not terminated
        if legs is not None:
            deviation = max(deviation, float(np.abs(u.data.qpos[u.leg_qadr] - legs).max()))
    return (None if expert.torque_observer is None else expert.torque_observer.torque.copy()), deviation


def test_the_observer_measures_a_steady_motor_torque():
    """Undisturbed the estimate stays at zero (the WBC's rigid-body model is the simulator's);
    under a steady torque on every motor it is that torque, and compensating it keeps the legs
    within a third of the change they make without the observer."""
    quiet, _ = _stand(False)
    assert np.abs(quiet).max() < 0.01
    measured, deviation = _stand(True)
    np.testing.assert_allclose(measured, STEADY, atol=0.01)
    _, without = _stand(True, observer=False)
    assert deviation < without / 3


def test_undisturbed_the_observer_sees_nothing_while_driving_and_turning():
    """Driving at 0.8 m/s while turning at 1 rad/s on sliding wheels, undisturbed, with the raw
    one-step estimate (no filter) observed but not compensated: every motor's stays near zero.
    The tangential tire forces, their frame and their moment about the wheel centre must be
    right for this (standing still they are about zero)."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    obs, _ = env.reset(seed=0)
    env.unwrapped.set_command(0.8, 1.0)
    expert = MPCExpert(env, torque_observer=True,
                       observer_gains=ObserverGains(time_constant_s=0.0, compensation=0.0))
    largest = 0.0
    for k in range(1000):
        action, _ = expert.predict(obs)
        obs, _, terminated, _, _ = env.step(action)
        assert not terminated
        if k >= 250:
            largest = max(largest, float(np.abs(expert.torque_observer.torque).max()))
    assert expert.torque_observer.updates > 900
    assert np.abs(env.unwrapped.tires.fy).max() > 1.0  # the wheels slide sideways: lateral forces act
    assert largest < 0.1


def test_the_observer_is_on_in_trajectory_mode_under_500_hz_torque_control_only():
    env = gym.make("LegoWheel-Trench-v0", control_mode="torque", control_freq=500)
    env.reset(seed=0)
    assert MPCExpert(env).torque_observer is not None
    assert MPCExpert(env, torque_observer=False).torque_observer is None
    for kwargs in ({"control_mode": "torque", "control_freq": 100}, {"control_mode": "pd", "control_freq": 500}):
        slow = gym.make("LegoWheel-Trench-v0", **kwargs)
        slow.reset(seed=0)
        assert MPCExpert(slow).torque_observer is None
    flat = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500)
    flat.reset(seed=0)
    assert MPCExpert(flat).torque_observer is None


def test_bad_observer_settings_are_refused():
    with pytest.raises(ValueError, match="compensation"):
        ObserverGains(compensation=1.5)
    with pytest.raises(ValueError, match="time_constant_s"):
        ObserverGains(time_constant_s=-0.1)
    with pytest.raises(ValueError, match="torque_observer"):
        ExpertConfig(torque_observer="on")
    with pytest.raises(ValueError, match="max_torque_Nm"):
        ObserverGains(max_torque_Nm=float("nan"))
    assert ExpertConfig.from_dict({"observer_gains": {"time_constant_s": 0.02}}).observer_gains.time_constant_s == 0.02


def _cross_the_trench_disturbed(observer: bool) -> dict:
    """Trench, seed 3, torque mode at 500 Hz, 2 N m on the legs and 0.5 N m on the wheels
    (AR(1), 0.1 s): the episode's last ``info``."""
    env = gym.make("LegoWheel-Trench-v0", control_mode="torque", control_freq=500,
                   motor_disturbance={"legs_Nm": 2.0, "wheels_Nm": 0.5, "time_constant_s": 0.1})
    obs, _ = env.reset(seed=3)
    expert = MPCExpert(env, torque_observer=observer)
    done, info = False, {}
    while not done:
        action, _ = expert.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated or bool(info.get("success"))
    return info


def test_the_observer_carries_the_crossing_through_motor_disturbances():
    """The observer's ablation: at 2 N m the crossing with it succeeds; without it the trunk
    touches the ground (seed 3: within 5 s)."""
    assert _cross_the_trench_disturbed(True).get("success")
    without = _cross_the_trench_disturbed(False)
    assert not without.get("success") and (without.get("body_contact") or without.get("tipped"))
