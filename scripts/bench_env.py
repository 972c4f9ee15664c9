"""Throughput of every LegoWheel environment against raw MuJoCo stepping of the same model.

For each environment (50 Hz control, 500 Hz simulation, pd mode, zero-mean random actions),
it reports env steps/s, the simulated substeps/s they amount to, raw ``mj_step`` of the very
same compiled model (no tire loop, no Python per substep) measured in the same run, in
alternating rounds (medians), the ratio of the two, and Gymnasium's ``Ant-v5`` for reference.
Single thread.

    python scripts/bench_env.py [--seconds 3] [--json PATH]
    taskset -c 1 python scripts/bench_env.py   # on one core

``--json PATH`` also writes ``{"envs": {env_id: {"ratio", "env_steps_per_s", "substeps_per_s",
"raw_steps_per_s"}}, "ant_v5_steps_per_s": s}``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import legowheel_gym  # noqa: E402,F401
from legowheel_gym import ENV_IDS  # noqa: E402


def rate(fn, n: int) -> float:
    """Calls per second of ``fn`` over ``n`` calls."""
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t0)


def interleaved(fns: dict, seconds: float, rounds: int = 15) -> dict[str, float]:
    """Median rate of each function, measured in alternating short rounds.

    Alternating keeps a load change on this shared machine from landing on one side of a
    ratio only.
    """
    for fn in fns.values():  # warm-up, and size each round to ~seconds / rounds / len(fns)
        for _ in range(20):
            fn()
    sizes = {k: max(20, int(rate(fn, 200) * seconds / rounds / len(fns))) for k, fn in fns.items()}
    rates = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            rates[k].append(rate(fn, sizes[k]))
    return {k: float(np.median(v)) for k, v in rates.items()}


def bench_env(env_id: str, seconds: float) -> dict[str, float]:
    env = gym.make(env_id, control_mode="pd", control_freq=50)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.normal(0.0, 0.1, (256, 12)).clip(-1, 1)
    k = [0]

    def env_step():
        k[0] += 1
        _, _, term, trunc, _ = env.step(actions[k[0] % 256])
        if term or trunc:
            env.reset()

    u = env.unwrapped
    model, data = u.model, mujoco.MjData(u.model)
    mujoco.mj_resetDataKeyframe(model, data, u.stand_key)
    data.qpos[:] = u.data.qpos
    data.ctrl[:] = u.action_to_ctrl(np.zeros(12))

    def raw_step():
        mujoco.mj_step(model, data)

    r = interleaved({"env": env_step, "raw": raw_step}, seconds)
    sub = u.frame_skip
    return {"env_steps_per_s": r["env"], "substeps_per_s": r["env"] * sub, "raw_steps_per_s": r["raw"],
            "ratio": r["env"] * sub / r["raw"]}


def bench_ant(seconds: float) -> float:
    env = gym.make("Ant-v5")
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def step():
        _, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 8))
        if term or trunc:
            env.reset()

    return interleaved({"ant": step}, seconds)["ant"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="measuring time per figure")
    parser.add_argument("--json", type=Path, default=None,
                        help='also write {"envs": {env_id: {"ratio", "env_steps_per_s", ...}}, ...} here')
    args = parser.parse_args()
    print(f"mujoco {mujoco.__version__}, gymnasium {gym.__version__}; 50 Hz control, 500 Hz simulation")
    print(f"{'environment':24s} {'env steps/s':>12s} {'substeps/s':>11s} {'raw mj_step/s':>14s} {'ratio':>6s}")
    envs = {}
    for env_id in ENV_IDS:
        envs[env_id] = r = bench_env(env_id, args.seconds)
        print(f"{env_id:24s} {r['env_steps_per_s']:12.0f} {r['substeps_per_s']:11.0f} {r['raw_steps_per_s']:14.0f} "
              f"{r['ratio']:6.2f}")
    ant = bench_ant(args.seconds)
    print(f"{'Ant-v5 (reference)':24s} {ant:12.0f} {ant * 5:11.0f} {'':14s} {'':6s}  (frame_skip 5)")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"envs": envs, "ant_v5_steps_per_s": ant}, indent=2))


if __name__ == "__main__":
    main()
