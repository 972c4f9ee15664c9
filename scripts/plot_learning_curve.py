"""Learning curves of ``train_rl.py`` runs: evaluation return over environment steps and over wall time.

    python scripts/plot_learning_curve.py runs/rl/flat_ppo_s0 [runs/rl/flat_ppo_s1 ...] --out docs/learning_flat_ppo/curve.png

Reads each run's TensorBoard events (``eval/mean_reward``, the deterministic evaluation return
``EvalCallback`` logs, and ``rollout/ep_rew_mean``, the training episodes' return) and draws one
line per run on two panels: against environment steps and against hours since the run began.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: E402

TAGS = {"eval/mean_reward": "evaluation return", "rollout/ep_rew_mean": "training episodes' return"}


def curves(run: Path) -> dict[str, tuple[list[int], list[float], list[float]]]:
    """Per tag of :data:`TAGS`: environment steps, hours since the first event, values."""
    logs = sorted((run / "tb").glob("*"), key=lambda p: p.stat().st_mtime)  # the latest run's folder
    if not logs:
        raise SystemExit(f"{run} has no TensorBoard logs under tb/")
    events = EventAccumulator(str(logs[-1]))
    events.Reload()
    times = [e.wall_time for tag in events.Tags()["scalars"] for e in events.Scalars(tag)]
    if not times:
        raise SystemExit(f"{logs[-1]} holds no scalars yet")
    start = min(times)
    out = {}
    for tag in TAGS:
        if tag in events.Tags()["scalars"]:
            scalars = events.Scalars(tag)
            out[tag] = ([e.step for e in scalars], [(e.wall_time - start) / 3600 for e in scalars],
                        [e.value for e in scalars])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for run in args.runs:
        for tag, (steps, hours, values) in curves(run).items():
            style = "-" if tag == "eval/mean_reward" else ":"
            label = f"{run.name}: {TAGS[tag]}"
            axes[0].plot(steps, values, style, label=label)
            axes[1].plot(hours, values, style, label=label)
    axes[0].set_xlabel("environment steps")
    axes[1].set_xlabel("wall time (h)")
    axes[0].set_ylabel("episode return")
    axes[0].legend(fontsize=7)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
