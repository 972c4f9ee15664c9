"""scripts/train_rl.py: a short real PPO run trains, checkpoints, saves, reloads and resumes."""

import importlib.util
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import legowheel_gym  # noqa: F401

ROOT = Path(__file__).resolve().parent.parent


def load_script():
    spec = importlib.util.spec_from_file_location("train_rl", ROOT / "scripts" / "train_rl.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["train_rl"] = module
    spec.loader.exec_module(module)
    return module


def test_ppo_trains_saves_reloads_and_resumes(tmp_path):
    tr = load_script()
    args = tr.Args(task="flat", algo="ppo", steps=300, n_envs=1, out=str(tmp_path / "run"),
                   checkpoint_freq=1000, eval_freq=1000, eval_episodes=1, progress=False)
    out = tr.main(args)
    assert (out / "model.zip").exists() and (out / "vecnormalize.pkl").exists()
    assert list((out / "tb").iterdir())  # TensorBoard events
    ckpts = sorted((out / "checkpoints").glob("model_*_steps.zip"))
    assert ckpts and list((out / "checkpoints").glob("model_vecnormalize_*_steps.pkl"))

    model = PPO.load(out / "model.zip", device="cpu")
    env = gym.make("LegoWheel-Flat-v0")
    venv = VecNormalize.load(str(out / "vecnormalize.pkl"), DummyVecEnv([lambda: env]))
    venv.training = False
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1, 12) and np.all(np.abs(action) <= 1.0)
    first = model.num_timesteps

    resumed = tr.main(tr.Args(task="flat", algo="ppo", steps=300, n_envs=1, out=str(tmp_path / "resumed"),
                              checkpoint_freq=1000, eval_freq=1000, eval_episodes=1, progress=False,
                              resume=str(ckpts[-1])))
    assert PPO.load(resumed / "model.zip", device="cpu").num_timesteps > first

    # the run ships: its card runs the model from the environment's own observations
    import subprocess

    from legowheel_learn.shipped import load_policy

    shipped = tmp_path / "policies"
    subprocess.run([sys.executable, str(ROOT / "scripts" / "ship_policy.py"), str(out), "tiny_flat", "--out",
                    str(shipped)], check=True, capture_output=True, timeout=120)
    policy = load_policy("tiny_flat", directory=shipped)
    assert policy.card.kind == "rl" and policy.card.vecnormalize == "tiny_flat_vecnormalize.pkl"
    assert policy.card.training_command == ("python scripts/train_rl.py --task flat --steps 300 --n-envs 1 "
                                            "--checkpoint-freq 1000 --eval-freq 1000 --eval-episodes 1 --no-progress")
    obs, _ = policy.make_env().reset(seed=0)
    want, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    assert np.array_equal(policy.predict(obs), want)


def test_resume_from_an_unreadable_checkpoint_names_it(tmp_path):
    tr = load_script()
    bad = tmp_path / "model_100_steps.zip"
    bad.write_bytes(b"not a zip")
    (tmp_path / "model_vecnormalize_100_steps.pkl").write_bytes(b"nope")
    with pytest.raises(ValueError, match="model_100_steps.zip"):
        tr.main(tr.Args(task="flat", steps=10, n_envs=1, out=str(tmp_path / "r"), progress=False,
                        resume=str(bad)))


def test_fine_tuning_starts_from_the_student_and_the_bc_term_holds_it_near(tmp_path):
    from legowheel_learn import behaviour_cloning, rollout_episodes

    tr = load_script()
    data = rollout_episodes("LegoWheel-Flat-v0", {"control_mode": "pd"}, seeds=[0])
    student = behaviour_cloning(data, epochs=5)
    student.save(tmp_path / "student.zip")
    obs = data.obs[::10]
    want, _ = student.predict(obs, deterministic=True)

    def drift(bc_coef: float) -> float:
        out = tr.main(tr.Args(task="flat", algo="ppo", steps=2048, n_envs=1, out=str(tmp_path / f"ft_{bc_coef}"),
                              checkpoint_freq=10_000, eval_freq=10_000, eval_episodes=1, progress=False,
                              tensorboard=False, init_policy=str(tmp_path / "student.zip"), bc_coef=bc_coef))
        tuned = PPO.load(out / "model.zip", device="cpu")
        got, _ = tuned.predict(obs, deterministic=True)  # raw observations, as the student's
        return float(np.abs(got - want).mean())

    free, held = drift(0.0), drift(5.0)
    assert held < 0.5 * free  # the BC term keeps the fine-tuned policy near the student
    with pytest.raises(ValueError, match="cannot fine-tune"):
        tr.main(tr.Args(task="trench", algo="ppo", steps=64, n_envs=1, out=str(tmp_path / "bad"), progress=False,
                        tensorboard=False, init_policy=str(tmp_path / "student.zip")))
