"""Ship a trained policy: copy a ``train_rl.py`` run's model and statistics into ``assets/policies``
with a JSON card (``legowheel_learn.shipped.PolicyCard``) rebuilt from the run's ``config.json``.

    python scripts/ship_policy.py runs/rl/flat_ppo_s0 flat_ppo [--model eval/best_model.zip] \\
        [--evaluation docs/results.json]

Writes ``assets/policies/<name>.zip``, ``<name>_vecnormalize.pkl`` and ``<name>.json``. The card's
``training_command`` is the ``train_rl.py`` command that reproduces the run; ``--evaluation``
copies the policy's and the expert's figures from a ``compare.py`` results file.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from legowheel_gym import TASK_IDS, standard_control_freq
from legowheel_learn.shipped import MAX_MODEL_BYTES, POLICY_DIR, PolicyCard


def training_command(config: dict) -> str:
    """The ``train_rl.py`` command line of a run's ``config.json``."""
    parts = ["python scripts/train_rl.py", f"--task {config['task']}", f"--algo {config['algo']}",
             f"--steps {config['steps']}", f"--seed {config['seed']}", f"--n-envs {config['n_envs']}",
             f"--control-mode {config['control_mode']}"]
    if config.get("control_freq"):
        parts.append(f"--control-freq {config['control_freq']}")
    return " ".join(parts)


def card_for(config: dict, stats_name: str, description: str) -> PolicyCard:
    """The card of a ``train_rl.py`` run (its environment is the task's default one)."""
    mode = config["control_mode"]
    freq = config.get("control_freq") or standard_control_freq(mode)
    return PolicyCard(env_id=TASK_IDS[config["task"]], env_kwargs={"control_mode": mode, "control_freq": freq},
                      algo=config["algo"].upper(), kind="rl", training_command=training_command(config),
                      vecnormalize=stats_name, description=description)


def statistics_beside(model: Path) -> Path:
    """The VecNormalize file saved with ``model`` by ``train_rl.py``."""
    for candidate in (model.parent / "vecnormalize.pkl", model.parent.parent / "vecnormalize.pkl"):
        if candidate.exists():
            return candidate
    raise SystemExit(f"no vecnormalize.pkl beside {model}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a train_rl.py output folder")
    parser.add_argument("name", help="the shipped policy's name")
    parser.add_argument("--model", default="model.zip", help="the model inside the run folder")
    parser.add_argument("--description", default="")
    parser.add_argument("--evaluation", type=Path, default=None,
                        help="a compare.py results.json whose figures for this policy go into the card")
    parser.add_argument("--out", type=Path, default=POLICY_DIR)
    args = parser.parse_args()
    config = json.loads((args.run / "config.json").read_text())
    model = args.run / args.model
    if model.stat().st_size > MAX_MODEL_BYTES:
        raise SystemExit(f"{model} is {model.stat().st_size} bytes, over the {MAX_MODEL_BYTES} a shipped model may have")
    args.out.mkdir(parents=True, exist_ok=True)
    stats_name = f"{args.name}_vecnormalize.pkl"
    card = card_for(config, stats_name, args.description)
    if args.evaluation is not None:
        card = with_evaluation(card, json.loads(args.evaluation.read_text()), args.name)
    shutil.copyfile(model, args.out / f"{args.name}.zip")
    shutil.copyfile(statistics_beside(model), args.out / stats_name)
    card.write(args.out / f"{args.name}.json")
    print(f"shipped {args.out / args.name}.zip, .json and {stats_name}")


def with_evaluation(card: PolicyCard, results: dict, name: str) -> PolicyCard:
    """``card`` with its policy's and the expert's success from a ``compare.py`` results file
    (``{run: {policy: [episode rows]}}``; the run whose policies include ``name``)."""
    for per_policy in results.values():
        mine = [rows for label, rows in per_policy.items() if label.split(" (")[0] == name]
        if mine:
            expert = per_policy.get("expert (MPC+WBC)")
            evaluation = {"success_rate": float(sum(r["success"] for r in mine[0]) / len(mine[0])),
                          "episodes": len(mine[0]), "seeds": [r["seed"] for r in mine[0]]}
            success = None if expert is None else float(sum(r["success"] for r in expert) / len(expert))
            return PolicyCard(**{**card.__dict__, "evaluation": evaluation, "expert_success": success})
    raise SystemExit(f"{name!r} is in none of the results' runs")


if __name__ == "__main__":
    main()
