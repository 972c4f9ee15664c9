"""Ship a trained policy: copy a run's model, its card and its statistics into ``assets/policies``.

    python scripts/ship_policy.py runs/rl/flat_ppo_s0 flat_ppo [--model eval/best_model.zip] \\
        [--evaluation docs/results.json] [--description "..."]

The run is a ``train_rl.py`` or ``distill.py`` output folder with its ``policy.json`` card
(``legowheel_learn.shipped.PolicyCard``; the card of a ``train_rl.py`` run from before the
scripts wrote one is rebuilt from its ``config.json``). Writes ``assets/policies/<name>.zip``,
``<name>.json`` and, when the card names one, ``<name>_vecnormalize.pkl``. ``--evaluation``
copies the policy's and the expert's success from a ``compare.py`` results file into the card.
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import replace
from pathlib import Path

from legowheel_gym import TASK_IDS, standard_control_freq
from legowheel_learn.shipped import MAX_MODEL_BYTES, POLICY_DIR, PolicyCard, statistics_beside


def rebuilt_card(config: dict) -> PolicyCard:
    """The card of a ``train_rl.py`` run from its ``config.json``."""
    mode = config["control_mode"]
    freq = config.get("control_freq") or standard_control_freq(mode)
    command = " ".join(["python scripts/train_rl.py", f"--task {config['task']}", f"--algo {config['algo']}",
                        f"--steps {config['steps']}", f"--seed {config['seed']}", f"--n-envs {config['n_envs']}",
                        f"--control-mode {mode}"] + ([f"--control-freq {config['control_freq']}"]
                                                      if config.get("control_freq") else []))
    return PolicyCard(env_id=TASK_IDS[config["task"]], env_kwargs={"control_mode": mode, "control_freq": freq},
                      algo=config["algo"].upper(), kind="rl", vecnormalize="vecnormalize.pkl", training_command=command)


def run_card(run: Path) -> PolicyCard:
    """The card a training script wrote in ``run``, or one rebuilt from a ``train_rl.py`` config."""
    if (run / "policy.json").exists():
        return PolicyCard.read(run / "policy.json")
    config = json.loads((run / "config.json").read_text())
    if "algo" not in config:
        raise SystemExit(f"{run} has no policy.json (a student trained with observation wrappers cannot ship)")
    return rebuilt_card(config)


def with_evaluation(card: PolicyCard, results: dict, name: str) -> PolicyCard:
    """``card`` with its policy's and the expert's success from a ``compare.py`` results file
    (``{run: {policy: [episode rows]}}``; the run whose policies include ``name``)."""
    for per_policy in results.values():
        mine = [rows for label, rows in per_policy.items() if label == f"{name} ({card.kind})"]
        if mine:
            expert = per_policy.get("expert (MPC+WBC)")
            evaluation = {"success_rate": float(sum(r["success"] for r in mine[0]) / len(mine[0])),
                          "episodes": len(mine[0]), "seeds": [r["seed"] for r in mine[0]]}
            success = None if expert is None else float(sum(r["success"] for r in expert) / len(expert))
            return replace(card, evaluation=evaluation, expert_success=success)
    raise SystemExit(f"{name!r} is in none of the results' runs")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a train_rl.py or distill.py output folder")
    parser.add_argument("name", help="the shipped policy's name")
    parser.add_argument("--model", default="model.zip", help="the model inside the run folder")
    parser.add_argument("--description", default=None)
    parser.add_argument("--evaluation", type=Path, default=None,
                        help="a compare.py results.json whose figures for this policy go into the card")
    parser.add_argument("--out", type=Path, default=POLICY_DIR)
    args = parser.parse_args()
    model = args.run / args.model
    if model.stat().st_size > MAX_MODEL_BYTES:
        raise SystemExit(f"{model} is {model.stat().st_size} bytes, over the {MAX_MODEL_BYTES} a shipped model may have")
    card = run_card(args.run)
    args.out.mkdir(parents=True, exist_ok=True)
    if card.vecnormalize is not None:
        stats_name = f"{args.name}_vecnormalize.pkl"
        stats = statistics_beside(model, card.vecnormalize)
        if stats is None:  # a checkpoint needs its own statistics, not the end of training's
            raise SystemExit(f"no observation statistics saved with {model} ({card.vecnormalize} or, for a "
                             "checkpoint, model_vecnormalize_<N>_steps.pkl)")
        shutil.copyfile(stats, args.out / stats_name)
        card = replace(card, vecnormalize=stats_name)
    if args.description is not None:
        card = replace(card, description=args.description)
    if args.evaluation is not None:
        card = with_evaluation(card, json.loads(args.evaluation.read_text()), args.name)
    shutil.copyfile(model, args.out / f"{args.name}.zip")
    card.write(args.out / f"{args.name}.json")
    print(f"shipped {args.out / args.name}.zip and .json")


if __name__ == "__main__":
    main()
