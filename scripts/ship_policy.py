"""Ship a trained policy: copy a run's model, its card and its statistics into ``assets/policies``.

    python scripts/ship_policy.py runs/rl/flat_ppo_s0 flat_ppo [--model eval/best_model.zip] \\
        [--evaluation docs/results.json] [--description "..."]

The run is a ``train_rl.py`` or ``distill.py`` output folder with the ``policy.json`` card the
script wrote (``legowheel_learn.shipped.PolicyCard``). Writes ``assets/policies/<name>.zip``,
``<name>.json`` and, when the card names one, ``<name>_vecnormalize.pkl``. ``--evaluation``
copies the policy's and the expert's success from a ``compare.py`` results file into the card.
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import replace
from pathlib import Path

from legowheel_learn.shipped import MAX_MODEL_BYTES, POLICY_DIR, PolicyCard, statistics_beside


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
    if not (args.run / "policy.json").exists():
        raise SystemExit(f"{args.run} has no policy.json: train_rl.py and distill.py write one (not for a "
                         "student trained with observation wrappers, which cannot ship)")
    card = PolicyCard.read(args.run / "policy.json")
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
