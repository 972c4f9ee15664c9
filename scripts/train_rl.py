"""Train an SB3 policy on a LegoWheel task (PPO or SAC) from scratch, or fine-tune a distilled student.

Reads top to bottom: arguments, environments, model, callbacks, training, saving.

    python scripts/train_rl.py --task trench --algo ppo --steps 2000000 --seed 0 [--n-envs 2]
    python scripts/train_rl.py --task trench --algo ppo --steps 500000 --resume runs/rl/trench_ppo_s0/checkpoints/model_500000_steps.zip
    # on resume --steps counts the *additional* steps (here to 1 M in all)
    python scripts/train_rl.py --task trench --control-freq 100 --init-policy runs/distill/trench/model.zip --bc-coef 1.0
    # PPO from the student, a behaviour-cloning term holding it near the student (legowheel_learn.finetune)
    tensorboard --logdir runs/rl

Writes under ``--out`` (default ``runs/rl/<task>_<algo>_s<seed>``): ``model.zip`` (opens with
``PPO.load`` / ``SAC.load``), ``vecnormalize.pkl`` (observation/reward statistics, needed to run
the policy), ``checkpoints/`` (model and statistics every ``--checkpoint-freq`` steps),
``eval/`` (evaluations every ``--eval-freq`` steps, best model), TensorBoard logs in ``tb/``,
``config.json`` and ``policy.json`` (the model's card: ``scripts/ship_policy.py`` ships it). Environments run in ``SubprocVecEnv`` workers when ``--n-envs > 1``.

Defaults per task: the environment's own reward terms and scales (see each task's docstring),
``"pd"`` control at 50 Hz (``--control-mode torque`` trains at 500 Hz), observations normalised by
``VecNormalize`` (rewards too, for PPO). On ``--resume``, ``--steps`` counts additional steps;
SAC's replay buffer is checkpointed and reloaded. Ctrl-C saves the model learnt so far. With
``--init-policy`` the student's own observation standardisation stays (VecNormalize standardises
rewards only) and the control mode and rate must be the student's.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
from dataclasses import asdict, dataclass, fields
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import torch  # noqa: E402
from stable_baselines3 import PPO, SAC  # noqa: E402
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize  # noqa: E402

from legowheel_gym import TASK_IDS, standard_control_freq  # noqa: E402
from legowheel_learn.finetune import StudentRegularizedPPO  # noqa: E402
from legowheel_learn.shipped import PolicyCard  # noqa: E402

ALGOS = {"ppo": PPO, "sac": SAC}


@dataclass
class Args:
    task: str = "trench"
    algo: str = "ppo"
    steps: int = 1_000_000
    seed: int = 0
    n_envs: int = 2
    control_mode: str = "pd"
    control_freq: float = 0.0  # Hz; 0: the standard rate of the control mode
    out: str = ""
    checkpoint_freq: int = 100_000
    eval_freq: int = 50_000
    eval_episodes: int = 5
    resume: str = ""
    init_policy: str = ""  # a distilled student's model.zip to fine-tune (PPO)
    bc_coef: float = 0.0  # weight of the behaviour-cloning term towards that student
    bc_decay_steps: int = 0  # steps over which bc_coef decays linearly to 0; 0: constant
    progress: bool = True
    tensorboard: bool = True


def parse_args() -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in fields(Args):
        flag = "--" + f.name.replace("_", "-")
        if f.type in (bool, "bool"):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default)
        else:
            parser.add_argument(flag, type=type(f.default), default=f.default)
    args = Args(**vars(parser.parse_args()))
    if args.task not in TASK_IDS:
        parser.error(f"--task must be one of {sorted(TASK_IDS)}")
    if args.algo not in ALGOS:
        parser.error(f"--algo must be one of {sorted(ALGOS)}")
    if args.init_policy and (args.algo != "ppo" or args.resume):
        parser.error("--init-policy fine-tunes a PPO student: it needs --algo ppo and no --resume")
    if args.bc_coef and not args.init_policy:
        parser.error("--bc-coef holds the policy near the --init-policy student: give one")
    args.out = args.out or f"runs/rl/{args.task}_{args.algo}_s{args.seed}"
    return args


class SaveStatistics(BaseCallback):
    """Save the training VecNormalize statistics next to each new best model."""

    def __init__(self, path: Path) -> None:
        super().__init__()
        self.path = path

    def _on_step(self) -> bool:
        env = self.model.get_vec_normalize_env()
        if env is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            env.save(str(self.path))
        return True


def make_env(env_id: str, control_mode: str, seed: int, control_freq: float = 0.0):
    freq = control_freq or standard_control_freq(control_mode)

    def thunk():
        env = Monitor(gym.make(env_id, control_mode=control_mode, control_freq=freq))
        env.reset(seed=seed)
        return env

    return thunk


def run_card(args: Args) -> PolicyCard:
    """The card of the run's ``model.zip`` (``scripts/ship_policy.py`` ships it)."""
    freq = args.control_freq or standard_control_freq(args.control_mode)
    return PolicyCard(env_id=TASK_IDS[args.task], env_kwargs={"control_mode": args.control_mode, "control_freq": freq},
                      algo=args.algo.upper(), kind="rl", vecnormalize=None if args.init_policy else "vecnormalize.pkl",
                      training_command=command_line(args))


def command_line(args: Args) -> str:
    """The ``train_rl.py`` command that repeats ``args`` (the settings that differ from the defaults)."""
    parts = ["python", "scripts/train_rl.py"]
    for f in fields(Args):
        value = getattr(args, f.name)
        if value == f.default or f.name == "out":
            continue
        flag = "--" + f.name.replace("_", "-")
        parts += [flag] if value is True else [flag.replace("--", "--no-", 1)] if value is False else [flag, str(value)]
    return shlex.join(parts)


def student_model(args: Args, venv: VecNormalize, tensorboard_log: str | None) -> StudentRegularizedPPO:
    """The distilled student ``args.init_policy`` as the PPO model to fine-tune in ``venv``, held
    near the student with ``args.bc_coef``."""
    try:
        model = StudentRegularizedPPO.load(args.init_policy, env=venv, device="cpu", tensorboard_log=tensorboard_log)
    except Exception as err:  # a missing file, a foreign zip, or spaces that do not match the task
        raise ValueError(f"cannot fine-tune {args.init_policy} on this task: {err}") from err
    model.set_random_seed(args.seed)
    if args.bc_coef > 0:  # the frozen copy it keeps is the student, before any PPO step
        model.regularize_towards(model, args.bc_coef, decay_steps=args.bc_decay_steps or None)
    return model


def vec_env(args: Args, n: int, seed: int):
    thunks = [make_env(TASK_IDS[args.task], args.control_mode, seed + i, args.control_freq) for i in range(n)]
    return SubprocVecEnv(thunks) if n > 1 else DummyVecEnv(thunks)


def main(args: Args) -> Path:
    out = Path(args.out)
    (out / "checkpoints").mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(asdict(args), indent=2))
    torch.set_num_threads(1)

    # environments: training (normalised) and evaluation (statistics synced from training)
    venv = vec_env(args, args.n_envs, args.seed)
    eval_venv = vec_env(args, 1, args.seed + 10_000)
    norm_reward = args.algo == "ppo"
    algo = ALGOS[args.algo]
    if args.resume:
        ckpt = Path(args.resume)
        stats = ckpt.with_name(ckpt.name.replace("model_", "model_vecnormalize_").replace(".zip", ".pkl"))
        if not stats.exists():
            stats = ckpt.parent / "vecnormalize.pkl"
        try:
            venv = VecNormalize.load(str(stats), venv)
            model = algo.load(str(ckpt), env=venv, device="cpu")
        except Exception as err:  # SB3 raises many kinds on a bad file; name the file
            raise ValueError(f"cannot resume from {ckpt} (statistics {stats}): {err}") from err
        buffer = ckpt.with_name(ckpt.name.replace("model_", "model_replay_buffer_").replace(".zip", ".pkl"))
        if args.algo == "sac" and buffer.exists():
            model.load_replay_buffer(str(buffer))
        reset = False
    else:
        # a student standardises its observations inside its policy: the raw ones go to it
        venv = VecNormalize(venv, norm_obs=not args.init_policy, norm_reward=norm_reward)
        tb = str(out / "tb") if args.tensorboard else None
        model = (student_model(args, venv, tb) if args.init_policy else
                 algo("MlpPolicy", venv, seed=args.seed, verbose=0, tensorboard_log=tb, device="cpu"))
        reset = True
    eval_venv = VecNormalize(eval_venv, norm_obs=not args.init_policy, norm_reward=False, training=False)

    callbacks = CallbackList([
        CheckpointCallback(max(args.checkpoint_freq // args.n_envs, 1), str(out / "checkpoints"),
                           name_prefix="model", save_vecnormalize=True,
                           save_replay_buffer=args.algo == "sac"),
        EvalCallback(eval_venv, n_eval_episodes=args.eval_episodes,
                     eval_freq=max(args.eval_freq // args.n_envs, 1), log_path=str(out / "eval"),
                     best_model_save_path=str(out / "eval"), deterministic=True, verbose=0,
                     callback_on_new_best=SaveStatistics(out / "eval" / "vecnormalize.pkl")),
    ])
    try:
        model.learn(total_timesteps=args.steps, callback=callbacks, progress_bar=args.progress,
                    reset_num_timesteps=reset, tb_log_name=f"{args.task}_{args.algo}")
    except KeyboardInterrupt:
        print("interrupted: saving what was learnt so far")
    model.save(out / "model.zip")
    venv.save(str(out / "vecnormalize.pkl"))
    run_card(args).write(out / "policy.json")
    venv.close()
    eval_venv.close()
    print(f"saved {out / 'model.zip'} and {out / 'vecnormalize.pkl'} after {model.num_timesteps} steps")
    return out


if __name__ == "__main__":
    main(parse_args())
