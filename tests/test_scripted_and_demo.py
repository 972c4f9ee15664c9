"""The scripted skid-steer driver and the demo script, end to end on small sizes."""

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import legowheel_gym  # noqa: F401
from legowheel_gym.scripted import SkidSteerDriver

ROOT = Path(__file__).resolve().parent.parent


def test_driver_follows_eq22_and_needs_pd_mode():
    env = gym.make("LegoWheel-Flat-v0")
    d = SkidSteerDriver(env)
    B, r = env.unwrapped.info.track_width_m, env.unwrapped.info.wheel_radius_m
    w = d.wheel_speeds(1.0, 2.0)
    assert w[0] == pytest.approx((2 - 2 * B) / (2 * r)) and w[1] == pytest.approx((2 + 2 * B) / (2 * r))
    with pytest.raises(ValueError, match="pd"):
        SkidSteerDriver(gym.make("LegoWheel-Flat-v0", control_mode="torque"))


def test_driver_turns_the_right_way_but_under_turns():
    env = gym.make("LegoWheel-Flat-v0", obs_noise=0.0)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    u.set_command(0.3, 1.0)
    driver = SkidSteerDriver(env)
    wz = []
    for _ in range(150):
        obs, _, term, _, info = env.step(driver.predict(obs)[0])
        assert not term
        wz.append(info["wz"])
    achieved = np.mean(wz[-50:])
    # skid steering needs lateral tire slip: the yaw rate has the commanded sign but falls short
    assert 0.05 < achieved < 1.0


def test_scripted_drive_writes_video_plot_and_metrics(tmp_path):
    out = tmp_path / "scripted"
    subprocess.run([sys.executable, str(ROOT / "scripts" / "scripted_drive.py"), "--out", str(out), "--seconds", "1.5"],
                   check=True, capture_output=True, timeout=300)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["simulated_s"] == pytest.approx(1.5) and not metrics["tipped"]
    assert (out / "tracking.png").stat().st_size > 10_000
    assert (out / "demo.mp4").stat().st_size > 10_000


def test_make_demo_script_runs_the_expert_and_writes_its_outputs(tmp_path):
    out = tmp_path / "demo"
    subprocess.run([sys.executable, str(ROOT / "scripts" / "run_expert.py"), "--out", str(out), "--seconds", "1.2",
                    "--video"], check=True, capture_output=True, timeout=300)
    metrics = json.loads((out / "metrics.json").read_text())
    assert not metrics["terminated"] and metrics["wbc_failures"] == 0
    assert (out / "tracking.png").stat().st_size > 10_000
    assert (out / "rollout.mp4").stat().st_size > 5_000


def test_run_expert_on_the_trench_writes_metrics_against_the_plan(tmp_path):
    out = tmp_path / "trench"
    # 2.5 s: the approach and the first second of the plan (hand-over at about 1.5 s)
    subprocess.run([sys.executable, str(ROOT / "scripts" / "run_expert.py"), "--task", "trench", "--out", str(out),
                    "--episode-seconds", "2.5"], check=True, capture_output=True, timeout=300)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["mode"] == "trajectory" and not metrics["terminated"]
    assert metrics["plan_checks"]["min_support_margin_m"] > 0
    assert metrics["com_rms_error_m"] < 0.02  # tracking the plan from the hand-over on
    assert (out / "side_view.png").stat().st_size > 10_000
