"""ExpertConfig: validated, JSON-round-trippable, and the expert's only source of settings."""

import json

import gymnasium as gym
import pytest

import legowheel_gym  # noqa: F401
from mpc_expert import BalanceGains, ExpertConfig, MPCExpert


def test_the_config_round_trips_through_json():
    config = ExpertConfig(drive="mpc", mpc_rate=50.0, balance=True, balance_gains=BalanceGains(kp=30.0),
                          plan_options={"speed": 0.25, "swing_x_window": [0.2, 0.9]})
    text = config.to_json()
    assert json.loads(text)["plan_options"]["swing_x_window"] == [0.2, 0.9]
    again = ExpertConfig.from_json(text)
    assert again == config and again.balance_gains.kp == 30.0
    assert again.plan_options["swing_x_window"] == (0.2, 0.9)
    assert ExpertConfig.from_dict({}) == ExpertConfig()


@pytest.mark.parametrize("values, match", [
    ({"drvie": "mpc"}, r"unknown ExpertConfig field\(s\) \['drvie'\]"),
    ({"drive": "autopilot"}, "drive must be one of"),
    ({"mpc_rate": 0.0}, "mpc_rate must be > 0"),
    ({"heading_gain": float("nan")}, "heading_gain must be a finite number"),
    ({"balance": "yes"}, "balance must be a bool"),
    ({"balance_gains": {"kq": 1.0}}, r"unknown balance_gains field\(s\) \['kq'\]"),
    ({"plan_options": {"com_shift": 0.9}}, r"unknown plan option\(s\) \['com_shift'\]"),
])
def test_bad_settings_are_refused_by_name(values, match):
    with pytest.raises(ValueError, match=match):
        ExpertConfig.from_dict(values)


def test_the_expert_takes_a_config_and_keyword_overrides():
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500)
    expert = MPCExpert(env, ExpertConfig(drive="wbc", mpc_rate=50.0), plan="frozen")
    assert expert.config.drive == "wbc" and expert.config.plan == "frozen" and expert.drive == "wbc"
    assert expert.mpc_period == pytest.approx(0.02)
    assert MPCExpert(env).config == ExpertConfig()
    with pytest.raises(TypeError, match=r"unknown expert setting\(s\) \['speed'\]"):
        MPCExpert(env, speed=1.0)
    with pytest.raises(TypeError, match="config must be an ExpertConfig"):
        MPCExpert(env, {"drive": "mpc"})


def test_anti_slip_settings_round_trip_and_can_be_turned_off():
    from mpc_expert import AntiSlipGains

    config = ExpertConfig(anti_slip=AntiSlipGains(kp=2.0))
    assert ExpertConfig.from_json(config.to_json()) == config
    off = ExpertConfig.from_dict({"anti_slip": None})
    assert off.anti_slip is None and ExpertConfig.from_json(off.to_json()) == off
    with pytest.raises(ValueError, match=r"unknown anti_slip field\(s\) \['kd'\]"):
        ExpertConfig.from_dict({"anti_slip": {"kd": 1.0}})
