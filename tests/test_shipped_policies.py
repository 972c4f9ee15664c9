"""Shipped policies: every card in assets/policies loads and acts from its JSON alone; the loader's
standardisation is the training's; bad cards and files are refused by name."""

import json

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import legowheel_gym  # noqa: F401
from legowheel_learn.shipped import MAX_MODEL_BYTES, POLICY_DIR, PolicyCard, load_policy, shipped_policies

SHIPPED = shipped_policies()


@pytest.mark.parametrize("name", SHIPPED)
def test_a_shipped_policy_runs_from_its_card_alone(name):
    policy = load_policy(name)
    assert (POLICY_DIR / f"{name}.zip").stat().st_size <= MAX_MODEL_BYTES
    assert policy.card.training_command.startswith("python scripts/")
    env = policy.make_env()
    obs, _ = env.reset(seed=12345)
    for _ in range(20):
        action = policy.predict(obs)
        assert env.action_space.contains(action)
        obs, _, terminated, truncated, _ = env.step(action)
        assert not (terminated or truncated)
    env.close()


def _tiny_run(tmp_path, normalize: bool):
    """A PPO model trained for a few steps on Flat, saved with a card as a shipped policy would be."""
    env_kwargs = {"episode_duration_s": 1.0}
    venv = DummyVecEnv([lambda: gym.make("LegoWheel-Flat-v0", **env_kwargs)])
    if normalize:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True)
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(128)
    model.save(tmp_path / "tiny.zip")
    if normalize:
        venv.save(str(tmp_path / "tiny_vecnormalize.pkl"))
    PolicyCard(env_id="LegoWheel-Flat-v0", env_kwargs=env_kwargs, algo="PPO", kind="rl",
               training_command="python scripts/train_rl.py --task flat --steps 128",
               vecnormalize="tiny_vecnormalize.pkl" if normalize else None).write(tmp_path / "tiny.json")
    return model, venv


def test_the_loader_standardises_observations_as_the_training_did(tmp_path):
    model, venv = _tiny_run(tmp_path, normalize=True)
    venv.training = False
    policy = load_policy(tmp_path / "tiny.json")
    env = policy.make_env()
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        want, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
        assert np.array_equal(policy.predict(obs), want)
        obs, *_ = env.step(want)
    assert shipped_policies(tmp_path) == ["tiny"]


def test_bad_cards_and_files_are_refused_by_name(tmp_path):
    _tiny_run(tmp_path, normalize=False)
    card = json.loads((tmp_path / "tiny.json").read_text())
    for field, value, words in (("algo", "DQN", "algo"), ("kind", "scripted", "kind"),
                                ("env_id", "LegoWheel-Moon-v0", "env_id"), ("colour", "red", "colour")):
        (tmp_path / "bad.json").write_text(json.dumps({**card, field: value}))
        with pytest.raises(ValueError, match=words):
            load_policy(tmp_path / "bad.json")
    (tmp_path / "broken.json").write_text(json.dumps(card))
    (tmp_path / "broken.zip").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="cannot load PPO model"):
        load_policy(tmp_path / "broken.json")
    (tmp_path / "nostats.json").write_text(json.dumps({**card, "vecnormalize": "missing.pkl"}))
    (tmp_path / "nostats.zip").write_bytes((tmp_path / "tiny.zip").read_bytes())
    with pytest.raises(ValueError, match="observation statistics"):
        load_policy(tmp_path / "nostats.json")
    with pytest.raises(ValueError, match="no shipped policy 'nothing'"):
        load_policy("nothing", directory=tmp_path)
    policy = load_policy(tmp_path / "tiny.json")
    with pytest.raises(ValueError, match="does not fit"):
        policy.predict(np.zeros(3))
    (tmp_path / "short.json").write_text(json.dumps({k: v for k, v in card.items() if k != "training_command"}))
    with pytest.raises(ValueError, match="lacks the field.*training_command"):
        load_policy(tmp_path / "short.json")
    import pickle

    (tmp_path / "foreign.pkl").write_bytes(pickle.dumps({"mean": 0.0}))
    (tmp_path / "foreign.json").write_text(json.dumps({**card, "vecnormalize": "foreign.pkl"}))
    (tmp_path / "foreign.zip").write_bytes((tmp_path / "tiny.zip").read_bytes())
    with pytest.raises(ValueError, match="not a VecNormalize"):
        load_policy(tmp_path / "foreign.json")


def test_the_statistics_of_a_checkpoint_are_its_own(tmp_path):
    from legowheel_learn.shipped import statistics_beside

    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "vecnormalize.pkl").write_bytes(b"end of training")
    checkpoint = tmp_path / "checkpoints" / "model_500_steps.zip"
    assert statistics_beside(checkpoint) is None  # never the end of training's statistics
    (tmp_path / "checkpoints" / "model_vecnormalize_500_steps.pkl").write_bytes(b"at 500 steps")
    assert statistics_beside(checkpoint).name == "model_vecnormalize_500_steps.pkl"
    assert statistics_beside(tmp_path / "model.zip") == tmp_path / "vecnormalize.pkl"
    assert statistics_beside(tmp_path / "eval" / "best_model.zip") == tmp_path / "vecnormalize.pkl"


def test_compare_refuses_flag_mode_options_without_a_policy_flag():
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    done = subprocess.run([sys.executable, str(root / "scripts" / "compare.py"), "--tasks", "trench"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "--tasks need --expert, --rl or --distilled" in done.stderr


def test_compare_with_no_policy_flags_runs_the_shipped_policies_beside_the_expert(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    _tiny_run(tmp_path, normalize=True)
    root = Path(__file__).resolve().parent.parent
    out = tmp_path / "cmp"
    subprocess.run([sys.executable, str(root / "scripts" / "compare.py"), "--policies", str(tmp_path),
                    "--seeds", "1", "--episode-seconds", "0.3", "--out", str(out)],
                   check=True, capture_output=True, timeout=300)
    results = json.loads((out / "results.json").read_text())
    nominal, perturbed = results  # the card's environment, then with pushes and randomisation
    assert perturbed.startswith(nominal) and "pushes" in perturbed
    for run in results.values():
        assert set(run) == {"expert (MPC+WBC)", "scripted (Eq. 22)", "tiny (rl)"}
        assert all(rows[0]["steps"] == 15 for rows in run.values())
    assert "tiny (rl)" in (out / "results.md").read_text() and (out / "results.png").exists()
