"""Do the offline optimisations carry their weight? Trajectory mode with the optimised plan and without each stage.

    python scripts/ablate_plan.py [--tasks trench stairs] [--variants ...] [--workers 2] [--out docs]

Plans (``PlanOptions``), everything else the same (the wheel paths, the schedule, the MPC, the WBC):

* ``optimised`` (the default): the dynamics NLP's certified solution, over the body NLP's trunk
  (:mod:`mpc_expert.body_nlp`: the trunk path, the CoM and the joints chosen for support margin
  and smoothness).
* ``body_nlp`` (``plan_from_nlp=False``): the body NLP's kinematic plan with static loads, as the
  dynamics NLP's initial guess; does the NLP's solution carry weight?
* ``sequencer`` (``optimise_body=False``): the trunk placed by rules (lowered before each swing,
  the CoM moved a fixed fraction towards the three wheels that stay); does the body NLP?

Per task (torque mode, 500 Hz, no observation noise, seed 0):

* ``margin``: the plan's least support margin in a three-wheel phase, of the CoM and of the
  zero-moment point of its planned motion (cm).
* ``push``: the strongest horizontal push on the trunk (0.1 s) survived during the swing that is
  thinnest in the sequencer's plan, at its middle, outward across the support triangle's edge
  nearest the CoM; bisection over 0-200 N, 6 episodes, a run survives when it neither tips nor
  touches the terrain with the trunk within 2 s. Degraded: the variant survives at least 10 N
  less than ``optimised``, or crosses at least 2 fewer of 5.
* ``crossings``: crossings of 5 (seeds 0-4) under the correlated motor-torque disturbance of
  ``scripts/ablate_mpc.py`` (1 N m on the legs, 0.25 N m on the wheels).

Writes ``<out>/ablation_plan.json`` (``{task: {variant: metrics, "degraded": {variant: bool}}}``)
and ``<out>/ablation_plan.md``; the tasks and variants run replace theirs in an existing
``ablation_plan.json`` in ``--out``, the others are kept.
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

import legowheel_gym  # noqa: E402
from mpc_expert.body_nlp import support_edges, swing_runs  # noqa: E402
from mpc_expert.expert import MPCExpert  # noqa: E402
from mpc_expert.params import vehicle_params  # noqa: E402
from mpc_expert.planner import PlanOptions, plan_crossing  # noqa: E402
from mpc_expert.problem import X  # noqa: E402

VARIANTS = {"optimised": {}, "body_nlp": {"plan_from_nlp": False}, "sequencer": {"optimise_body": False}}
# name -> PlanOptions fields
PUSH_S, WATCH_S, MAX_PUSH_N, BISECTIONS = 0.1, 2.0, 200.0, 6
DISTURBANCE = {"legs_Nm": 1.0, "wheels_Nm": 0.25, "time_constant_s": 0.1}
CROSSING_SEEDS = range(5)


def _make(task: str, **kwargs):
    return gym.make(legowheel_gym.TASK_IDS[task], control_mode="torque", control_freq=500, obs_noise=0.0, **kwargs)


def thinnest_swing(task: str) -> int:
    """Index of the swing whose CoM margin is least in the sequencer's plan of the task's terrain."""
    env = _make(task)
    terrain = env.unwrapped.terrain
    env.close()
    plan = plan_crossing(terrain, options=PlanOptions.for_terrain(terrain, optimise=False, optimise_body=False))
    margin = plan.support_margin()
    return int(np.argmin([margin[run].min() for run in swing_runs(plan.stance)]))


def plan_margins(plan) -> dict:
    three = plan.stance.sum(axis=1) == 3
    com, zmp = plan.support_margin(), plan.zmp_support_margin(vehicle_params())
    return {"min_com_margin_cm": 100 * float(com[three].min()), "min_zmp_margin_cm": 100 * float(zmp[three].min())}


def survives(task: str, plan_options: dict, swing: int, force: float) -> tuple[bool, dict]:
    """One run with a push of ``force`` N in the middle of swing ``swing``; survived, and the plan's margins."""
    env = _make(task)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expert = MPCExpert(env, plan_options=plan_options)
    window, direction, margins, info = None, None, {}, {}
    while True:
        action, _ = expert.predict(obs)
        ref = expert.plan_reference
        if window is None and ref is not None:
            run = swing_runs(ref.plan.stance)[swing]
            k = int(run[len(run) // 2])
            edges = support_edges(ref.plan.wheels[k, :2], ref.plan.stance[k])
            c = ref.plan.x_ref[k, X.p_xy]
            point, normal = min(edges, key=lambda e: e[1] @ (c - e[0]))
            direction = -normal  # outward, across the nearest edge
            window = (ref.t0 + ref.plan.times[k], ref.t0 + ref.plan.times[k] + PUSH_S)
            margins = plan_margins(ref.plan)
        t = u.data.time
        pushing = window is not None and window[0] <= t < window[1]
        u.data.xfrc_applied[u.trunk_id, :2] = force * direction if pushing else 0.0
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated or (window is not None and t > window[1] + WATCH_S):
            break
    env.close()
    return not (info.get("tipped") or info.get("body_contact")), margins


def push_threshold(task: str, plan_options: dict) -> dict:
    """Bisection for the strongest push survived (N), and the plan's margins."""
    swing = thinnest_swing(task)
    lo, hi = 0.0, MAX_PUSH_N
    ok, margins = survives(task, plan_options, swing, hi)
    if ok:
        return {"push_survived_N": hi, "swing": swing, **margins}
    for _ in range(BISECTIONS - 1):
        mid = 0.5 * (lo + hi)
        ok, _ = survives(task, plan_options, swing, mid)
        lo, hi = (mid, hi) if ok else (lo, mid)
    return {"push_survived_N": lo, "swing": swing, **margins}


def crossings(task: str, plan_options: dict) -> dict:
    done = 0
    for seed in CROSSING_SEEDS:
        env = _make(task, motor_disturbance=DISTURBANCE)
        obs, _ = env.reset(seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            expert = MPCExpert(env, plan_options=plan_options)
        info, over = {}, False
        while not over:
            action, _ = expert.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            over = terminated or truncated or bool(info.get("success"))
        done += bool(info.get("success"))
        env.close()
    return {"crossings": done, "episodes": len(CROSSING_SEEDS)}


def _job(args):
    kind, task, variant = args
    run = push_threshold if kind == "push" else crossings
    return kind, task, variant, run(task, VARIANTS[variant])


def degraded(optimised: dict, variant: dict) -> bool:
    """The variant survives at least 10 N less, or crosses at least 2 fewer of 5."""
    return bool(variant["push_survived_N"] <= optimised["push_survived_N"] - 10.0
                or variant["crossings"] <= optimised["crossings"] - 2)


def markdown(results: dict, command: str) -> str:
    lines = ["# Do the offline optimisations carry their weight?", "",
             "Trajectory mode with the optimised plan (the dynamics NLP's solution over the body NLP's trunk), "
             "with the body NLP's kinematic plan (`PlanOptions(plan_from_nlp=False)`) and with the sequencer's "
             "rule-placed body (`PlanOptions(optimise_body=False)`); the same wheel paths, schedule, MPC and "
             "WBC. Torque mode, 500 Hz, no observation noise.", "", f"Regenerate: `{command}`", "",
             "| task | plan | least margin, CoM / ZMP (cm) | strongest push survived (N, 0.1 s) | "
             "crossings of 5, 1 N m disturbance | degraded |", "|---|---|---|---|---|---|"]
    for task, r in results.items():
        for variant in VARIANTS:
            if variant not in r:
                continue
            m = r[variant]
            verdict = r["degraded"].get(variant)
            flag = "" if verdict is None else ("yes" if verdict else "**no**")
            lines.append(f"| {task} | {variant} | {m['min_com_margin_cm']:.1f} / {m['min_zmp_margin_cm']:.1f} | "
                         f"{m['push_survived_N']:.0f} | {m['crossings']} | {flag} |")
    lines += ["", "Degraded: the variant survives a push at least 10 N weaker than the optimised plan's, or "
              "crosses at least 2 fewer of 5.", ""]
    return "\n".join(lines)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", nargs="+", choices=("trench", "stairs"), default=["trench", "stairs"])
    ap.add_argument("--variants", nargs="+", choices=tuple(VARIANTS), default=list(VARIANTS))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("docs"))
    args = ap.parse_args(argv)
    todo = [(kind, task, variant) for kind in ("push", "crossings") for task in args.tasks for variant in args.variants]
    start = time.perf_counter()
    with Pool(args.workers) as pool:
        done = pool.map(_job, todo, chunksize=1)
    results = _previous(args.out / "ablation_plan.json", {(task, v) for _, task, v in todo})
    for _, task, variant, metrics in done:
        results.setdefault(task, {}).setdefault(variant, {}).update(metrics)
    for r in results.values():
        r["degraded"] = ({v: degraded(r["optimised"], r[v]) for v in VARIANTS if v != "optimised" and v in r}
                         if "optimised" in r else {})
    args.out.mkdir(parents=True, exist_ok=True)
    command = "python scripts/ablate_plan.py --tasks " + " ".join(args.tasks) + f" --out {args.out}"
    (args.out / "ablation_plan.json").write_text(json.dumps(results, indent=2))
    (args.out / "ablation_plan.md").write_text(markdown(results, command))
    print(markdown(results, command))
    print(f"wall time {time.perf_counter() - start:.0f} s")
    return results


def _previous(path: Path, rerun: set[tuple[str, str]]) -> dict:
    """The results already written, less the (task, variant) pairs run again and the verdicts
    (recomputed over the merged results)."""
    if not path.exists():
        return {}
    return {task: {v: m for v, m in r.items() if v in VARIANTS and (task, v) not in rerun}
            for task, r in json.loads(path.read_text()).items()}


if __name__ == "__main__":
    main()
