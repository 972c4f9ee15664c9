"""Distil the MPC expert into an SB3 PPO policy: expert rollouts, behaviour cloning, DAgger.

    python scripts/distill.py --task flat --episodes 16 --dagger-iters 3 --workers 2 --out runs/distill/flat
    python scripts/distill.py --task flat --episodes 256 --backend ray ...   # Ray (in the dev extras);
                                                                            # RAY_ADDRESS=... for a cluster

Writes under ``--out``: ``dataset_expert.npz`` (the initial expert rollouts), ``dataset_dagger.npz``
(aggregated, when DAgger ran), ``model.zip`` (a PPO model: ``PPO.load`` opens it; observations are
not normalised), ``config.json`` and, for a trained student without observation wrappers, ``policy.json`` (its card:
``scripts/ship_policy.py`` ships it). The student acts in the same action mode as the data
(``--control-mode pd`` by default, the expert's PD targets at 50 Hz).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import torch  # noqa: E402

from legowheel_gym import TASK_IDS, standard_control_freq  # noqa: E402
from legowheel_learn import ExpertDataset, behaviour_cloning, collect, dagger, ensemble_students, wrapper_names  # noqa: E402
from legowheel_learn.shipped import PolicyCard  # noqa: E402



def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=sorted(TASK_IDS), default="flat")
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--dagger-iters", type=int, default=3)
    parser.add_argument("--dagger-episodes", type=int, default=4)
    parser.add_argument("--beta0", type=float, default=0.5)
    parser.add_argument("--bc-epochs", type=int, default=30)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--backend", choices=["process", "ray"], default="process")
    parser.add_argument("--control-mode", choices=["pd", "torque"], default="pd")
    parser.add_argument("--episode-seconds", type=float, default=None)
    parser.add_argument("--env-kwargs", type=json.loads, default={},
                        help='extra environment keywords as JSON, e.g. \'{"wz_range": [0, 0]}\'')
    parser.add_argument("--expert-kwargs", type=json.loads, default={},
                        help='JSON keyword arguments of MPCExpert, e.g. \'{"plan_options": {"com_shift_fraction": [0.9, 0.95]}}\'')
    parser.add_argument("--plan-features", action="store_true",
                        help="trench/stairs: append the offline plan at the plan's clock to the student's "
                             "observations (legowheel_learn.PlanFeatures)")
    parser.add_argument("--action-noise", type=float, nargs="+", default=[0.0],
                        help="DART: standard deviation (action units) of correlated noise on the expert's executed "
                             "actions, one value or one per action dimension; the labels stay clean")
    parser.add_argument("--noise-time", type=float, default=0.1, help="correlation time of --action-noise, s")
    parser.add_argument("--no-last-action", action="store_true",
                        help="drop the previous action from the student's observations "
                             "(legowheel_learn.DropLastAction)")
    parser.add_argument("--normalize", action="store_true",
                        help="standardise observations by the expert data's statistics (stored in the model)")
    parser.add_argument("--net-arch", type=int, nargs="+", default=None, help="hidden layers, e.g. 256 256")
    parser.add_argument("--init-dataset", type=Path, default=None,
                        help="start from a saved expert dataset instead of collecting --episodes")
    parser.add_argument("--ensemble", type=Path, nargs="+", default=None,
                        help="no training: merge these student model.zip files into one PPO model whose action is "
                             "their mean (legowheel_learn.ensemble_students); give the task, --env-kwargs and "
                             "wrapper flags they were trained with")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    out = args.out or Path(f"runs/distill/{args.task}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps({k: str(v) for k, v in vars(args).items()}, indent=2))
    torch.set_num_threads(1)
    env_kwargs = {"control_mode": args.control_mode, "control_freq": standard_control_freq(args.control_mode)}
    if args.episode_seconds:
        env_kwargs["episode_duration_s"] = args.episode_seconds
    env_kwargs.update(args.env_kwargs)

    wrappers = wrapper_names(args.plan_features, args.no_last_action)
    noise = dict(action_noise=args.action_noise[0] if len(args.action_noise) == 1 else args.action_noise,
                 noise_time_s=args.noise_time)
    start = time.perf_counter()
    if args.ensemble:
        from stable_baselines3 import PPO

        try:
            students = [PPO.load(p, device="cpu") for p in args.ensemble]
        except Exception as err:
            raise SystemExit(f"cannot load a student of --ensemble: {err}") from err
        model = ensemble_students(students, TASK_IDS[args.task], env_kwargs, wrappers, seed=args.seed)
        model.save(out / "model.zip")
        print(f"saved {out / 'model.zip'}: the mean of {len(students)} students")
        return
    if args.init_dataset is not None:
        data = ExpertDataset.load(args.init_dataset)
        if data.env_id != TASK_IDS[args.task]:
            raise SystemExit(f"{args.init_dataset} is for {data.env_id}, not {TASK_IDS[args.task]}")
        print(f"loaded {args.init_dataset}: {data.num_episodes} episodes, {len(data)} transitions")
        # DAgger relabels with the dataset's expert and wrappers: a flag that disagrees is an error
        if wrappers and data.wrappers != wrappers:
            raise SystemExit(f"{args.init_dataset} was recorded with the observation wrappers {data.wrappers}, "
                             f"the flags ask for {wrappers}")
        if args.dagger_iters == 0 and (args.action_noise != [0.0] or args.noise_time != 0.1):
            raise SystemExit("--action-noise/--noise-time act on new rollouts: with --init-dataset they need "
                             "--dagger-iters > 0")
        if args.expert_kwargs and args.expert_kwargs != data.meta.get("expert_kwargs", {}):
            raise SystemExit(f"{args.init_dataset} was recorded with expert_kwargs "
                             f"{data.meta.get('expert_kwargs', {})}, not {args.expert_kwargs}")
    else:
        seeds = list(range(args.seed, args.seed + args.episodes))
        data = collect(TASK_IDS[args.task], env_kwargs, seeds, workers=args.workers, backend=args.backend,
                       expert_kwargs=args.expert_kwargs, wrappers=wrappers, **noise)
        data.save(out / "dataset_expert.npz")
        print(f"expert: {data.num_episodes} episodes, {len(data)} transitions in {time.perf_counter() - start:.0f} s")
    if args.dagger_iters > 0:
        model, data = dagger(data, iterations=args.dagger_iters, episodes_per_iteration=args.dagger_episodes,
                             beta0=args.beta0, workers=args.workers, seed=args.seed, bc_epochs=args.bc_epochs,
                             backend=args.backend, normalize=args.normalize, net_arch=args.net_arch, **noise)
        data.save(out / "dataset_dagger.npz")
    else:
        model = behaviour_cloning(data, epochs=args.bc_epochs, seed=args.seed, normalize=args.normalize,
                                  net_arch=args.net_arch)
    model.save(out / "model.zip")
    if not data.wrappers:  # a card describes a policy that needs nothing but the environment's observations
        PolicyCard(env_id=data.env_id, env_kwargs=data.env_kwargs, algo="PPO", kind="distilled",
                   training_command=shlex.join(["python", "scripts/distill.py", *sys.argv[1:]])).write(out / "policy.json")
    print(f"saved {out / 'model.zip'} ({len(data)} transitions, {time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
