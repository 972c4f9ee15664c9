"""The WBC's QP solve: the condensed QP (the torques eliminated, what the WBC solves) against the
full one (42 variables, the torques kept), on the same recorded ticks, in one run.

Records the QPs of ``--seconds`` of each manoeuvre (``MPCExpert`` on ``LegoWheel-Flat-v0``,
torque mode, 500 Hz, after a second of warm-up: straight at 1 m/s and the spot turn at 2.5 rad/s
with ``drive="mpc"``, the trot at 0.3 m/s), then solves each recorded sequence with proxsuite,
warm-started tick to tick as the WBC does (:func:`mpc_expert.wbc.new_qp`), in both forms, the
rounds alternating. Reports the median over rounds of the mean µs per tick (proxsuite's update
and solve; the condensation itself, about 7 us a tick, is not in it), the mean iterations, and
the largest difference of the two forms' torques. A tick that proxsuite declares infeasible is
solved again with a fresh object, as the WBC does (counted, "retries"); one it still does not
solve raises.

    python scripts/bench_wbc.py [--seconds 2] [--rounds 5] [--json PATH]
    taskset -c 0 python scripts/bench_wbc.py   # on one core
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import proxsuite  # noqa: E402

import legowheel_gym  # noqa: E402,F401
from mpc_expert.expert import MPCExpert  # noqa: E402
from mpc_expert.modes import ModeSchedule  # noqa: E402
from mpc_expert.wbc import new_qp  # noqa: E402

MANOEUVRES = {"straight 1 m/s": (1.0, 0.0), "spot turn 2.5 rad/s": (0.0, 2.5), "trot 0.3 m/s": (0.3, 0.0)}
FULL = ("H", "g", "A", "b", "C", "lo", "up")
CONDENSED = ("Hr", "gr", "Ar", "br", "Cr", "lor", "upr")


def record(name: str, seconds: float, warmup_s: float = 1.0) -> list[dict[str, np.ndarray]]:
    """The WBC's QP (full, condensed and the torque map ``T, t0``) at each tick of a manoeuvre."""
    command = MANOEUVRES[name]
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0,
                   episode_duration_s=warmup_s + seconds + 1)
    obs, _ = env.reset(seed=0)
    env.unwrapped.set_command(*command)
    if name.startswith("trot"):
        expert = MPCExpert(env, schedule=ModeSchedule.trot(period=1.0, t0=warmup_s, swing_height=0.1))
    else:
        expert = MPCExpert(env, drive="mpc")
    ticks = []
    for k in range(int((warmup_s + seconds) * 500)):
        action, _ = expert.predict(obs)
        obs, *_ = env.step(action)
        if k >= warmup_s * 500:
            p = expert.wbc.problem
            ticks.append({key: np.array(getattr(p, key)) for key in FULL + CONDENSED + ("T", "t0")})
    env.close()
    return ticks


def solve_all(ticks: list[dict[str, np.ndarray]], keys: tuple[str, ...]) -> tuple[float, float, np.ndarray, int]:
    """Mean s per tick of proxsuite's update and solve over ``ticks`` in the form ``keys``, warm
    started (one QP object per number of equality rows), the mean iterations, the torques and
    how many ticks were solved again with a fresh object."""
    qps: dict[int, object] = {}
    spent, iterations, torques, retries = 0.0, 0, [], 0
    for tick in ticks:
        H, g, A, b, C, lo, up = (tick[k] for k in keys)
        start = time.perf_counter()
        qp = qps.get(len(A))
        if qp is None:
            qp = qps[len(A)] = new_qp(H.shape[0], len(A), len(C))
            qp.init(H, g, A, b, C, lo, up)
        else:
            qp.update(H, g, A, b, C, lo, up)
        qp.solve()
        results = qp.results
        if results.info.status != proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED:
            # as the WBC does: once more with a fresh object (a warm start from the other contact
            # mode's solution can make proxsuite declare a feasible QP primal infeasible)
            retries += 1
            qp = qps[len(A)] = new_qp(H.shape[0], len(A), len(C))
            qp.init(H, g, A, b, C, lo, up)
            qp.solve()
            results = qp.results
        x = results.x
        spent += time.perf_counter() - start
        if results.info.status != proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED:
            raise RuntimeError(f"proxsuite did not solve a recorded tick ({results.info.status}) in the form {keys[0]}")
        iterations += results.info.iter
        nt = tick["T"].shape[1]
        torques.append(tick["T"] @ x + tick["t0"] if len(x) == nt else x[nt:].copy())
    return spent / len(ticks), iterations / len(ticks), np.array(torques), retries


def compare(ticks, rounds: int) -> dict[str, float]:
    """Both forms over ``ticks``, ``rounds`` times alternating: median µs per tick, the last
    round's mean iterations, and the largest difference of the two forms' torques."""
    times, last = {"full": [], "condensed": []}, {}
    for _ in range(rounds):
        for form, keys in (("full", FULL), ("condensed", CONDENSED)):
            mean_s, iters, tau, retries = solve_all(ticks, keys)
            times[form].append(mean_s)
            last[form] = (iters, tau, retries)
    full_us, condensed_us = (1e6 * float(np.median(times[f])) for f in ("full", "condensed"))
    return {"full_us": full_us, "condensed_us": condensed_us, "ratio": condensed_us / full_us,
            "full_iterations": last["full"][0], "condensed_iterations": last["condensed"][0],
            "max_torque_difference_Nm": float(np.abs(last["full"][1] - last["condensed"][1]).max()),
            "full_retries": last["full"][2], "condensed_retries": last["condensed"][2], "ticks": len(ticks)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="recorded seconds per manoeuvre")
    parser.add_argument("--rounds", type=int, default=5, help="alternating rounds of the two forms")
    parser.add_argument("--json", type=Path, default=None, help="also write {manoeuvre: figures} here")
    args = parser.parse_args()
    if args.seconds <= 0 or args.rounds < 1:
        parser.error("--seconds must be > 0 and --rounds >= 1")
    out = {name: compare(record(name, args.seconds), args.rounds) for name in MANOEUVRES}
    print(f"WBC QP, proxsuite update + solve per tick, {args.rounds} alternating rounds, medians; "
          f"CPU affinity: {len(os.sched_getaffinity(0))} core(s)\n")
    print("| manoeuvre | full QP µs (42 variables) | condensed µs (30) | ratio | iterations full / condensed "
          "| max torque difference N·m | retries full / condensed |")
    print("|---|---|---|---|---|---|---|")
    for name, r in out.items():
        print(f"| {name} | {r['full_us']:.0f} | {r['condensed_us']:.0f} | {r['ratio']:.2f} | "
              f"{r['full_iterations']:.2f} / {r['condensed_iterations']:.2f} | {r['max_torque_difference_Nm']:.1e} | {r['full_retries']} / {r['condensed_retries']} |")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"manoeuvres": out}, indent=2))


if __name__ == "__main__":
    main()
