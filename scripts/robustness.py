"""How robust is the expert on the trench and the stairs? Success rate against four factors.

    python scripts/robustness.py [--seeds 10] [--workers 2] [--out docs/robustness]

Each point runs ``MPCExpert`` (torque mode, 500 Hz, default settings) over ``--seeds`` held-out
seeds (100, 101, ...), one factor changed from the default task at a time:

* friction 0.3-0.9 (``friction=``), trench and stairs;
* trench length 0.10-0.18 m (``length_m=``);
* stair rise 0.04-0.10 m (``rise_m=``);
* motor-torque disturbance 0-3 N m on the legs, a quarter of it on the wheels (AR(1), 0.1 s;
  ``motor_disturbance=``), trench and stairs;
* a lateral push of 60 N for 0.1 s at a random moment (``pushes=``), trench and stairs;
* the motor-torque disturbance again with the torque observer off (``torque_observer=False``):
  the observer's ablation.

An episode succeeds when the task reports success before the time limit. A terrain the planner
cannot handle is reported with the planner's reason and counts as a failure. Writes
``<out>/robustness.json`` (every episode), ``robustness.md`` (the tables) and ``robustness.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from multiprocessing import Pool
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import legowheel_gym  # noqa: E402,F401
from legowheel_gym import TASK_IDS  # noqa: E402
from mpc_expert import MPCExpert, PlanInfeasible  # noqa: E402

FIRST_SEED = 100

# factor -> (tasks, values, how a value becomes the environment's keyword arguments)
FACTORS = {
    "friction": (("trench", "stairs"), [0.3, 0.4, 0.6, 0.9], lambda v: {"friction": v}),
    "trench_length_m": (("trench",), [0.10, 0.12, 0.15, 0.18], lambda v: {"length_m": v}),
    "stair_rise_m": (("stairs",), [0.04, 0.07, 0.08, 0.10], lambda v: {"rise_m": v}),
    "motor_disturbance_Nm": (("trench", "stairs"), [0.0, 1.0, 2.0, 3.0],
                             lambda v: {"motor_disturbance": {"legs_Nm": v, "wheels_Nm": v / 4, "time_constant_s": 0.1}}),
    "lateral_push_N": (("trench", "stairs"), [0.0, 60.0],
                       lambda v: {"pushes": {"magnitude_N": (v, v), "duration_s": (0.1, 0.1), "interval_s": (2.0, 8.0),
                                             "lateral": True}} if v else {}),
}
FACTORS["motor_disturbance_Nm_no_observer"] = FACTORS["motor_disturbance_Nm"]
# expert settings of a factor (the default expert elsewhere)
EXPERT_SETTINGS = {"motor_disturbance_Nm_no_observer": {"torque_observer": False}}


def episode(job: tuple[str, str, float, int]) -> dict:
    """One episode; the outcome and why."""
    factor, task, value, seed = job
    kwargs = FACTORS[factor][2](value)
    env = gym.make(TASK_IDS[task], control_mode="torque", control_freq=500, **kwargs)
    obs, _ = env.reset(seed=seed)
    start = time.perf_counter()
    out = {"factor": factor, "task": task, "value": value, "seed": seed, "success": False, "reason": ""}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            expert = MPCExpert(env, mode="trajectory", **EXPERT_SETTINGS.get(factor, {}))
    except PlanInfeasible as err:
        out["reason"] = f"no plan: {err}"
        env.close()
        return out
    done, info = False, {}
    while not done:
        action, _ = expert.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated or bool(info.get("success"))
    out["success"] = bool(info.get("success"))
    if not out["success"]:
        out["reason"] = next((k for k in ("tipped", "body_contact", "entrapped", "diverged") if info.get(k)), "time limit")
    out["wall_s"] = time.perf_counter() - start
    env.close()
    return out


def jobs(seeds: int) -> list[tuple[str, str, float, int]]:
    return [(factor, task, value, FIRST_SEED + k) for factor, (tasks, values, _) in FACTORS.items()
            for task in tasks for value in values for k in range(seeds)]


def tables(results: list[dict]) -> str:
    lines = []
    for factor, (tasks, values, _) in FACTORS.items():
        lines += [f"### {factor}", "", "| task | " + " | ".join(f"{v:g}" for v in values) + " |",
                  "|---|" + "---|" * len(values)]
        for task in tasks:
            cells = []
            for v in values:
                rows = [r for r in results if r["factor"] == factor and r["task"] == task and r["value"] == v]
                cells.append(f"{sum(r['success'] for r in rows)}/{len(rows)}")
            lines.append(f"| {task} | " + " | ".join(cells) + " |")
        reasons = sorted({r["reason"] for r in results if r["factor"] == factor and r["reason"]})
        if reasons:
            lines += ["", "Failures: " + "; ".join(reasons)]
        lines.append("")
    return "\n".join(lines)


def plot(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(FACTORS), figsize=(4 * len(FACTORS), 3.2))
    for ax, (factor, (tasks, values, _)) in zip(axes, FACTORS.items()):
        for task in tasks:
            rate = [np.mean([r["success"] for r in results if r["factor"] == factor and r["task"] == task
                             and r["value"] == v] or [np.nan]) for v in values]
            ax.plot(values, rate, "o-", label=task)
        ax.set(xlabel=factor, ylim=(-0.05, 1.05), title=factor)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("docs/robustness"))
    args = parser.parse_args()
    start = time.perf_counter()
    todo = jobs(args.seeds)
    with Pool(args.workers) as pool:
        results = pool.map(episode, todo, chunksize=1)
    wall = time.perf_counter() - start
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "robustness.json").write_text(json.dumps({"episodes": results, "wall_s": wall}, indent=1))
    cmd = f"python scripts/robustness.py --seeds {args.seeds} --workers {args.workers} --out {args.out}"
    text = (f"# Robustness of the MPC expert: success rate, {args.seeds} seeds a point\n\nCommand: `{cmd}` "
            f"({len(todo)} episodes, {wall / 60:.0f} min on {args.workers} workers)\n\nTorque mode, 500 Hz, default "
            f"expert (`motor_disturbance_Nm_no_observer`: with `torque_observer=False`, the observer's ablation); "
            f"seeds {FIRST_SEED}-{FIRST_SEED + args.seeds - 1}; one factor changed at a time.\n\n"
            + tables(results) + "\n![success rates](robustness.png)\n")
    (args.out / "robustness.md").write_text(text)
    plot(results, args.out / "robustness.png")
    print(text)


if __name__ == "__main__":
    main()
