"""Real-time factor of the closed loop: simulation + MPC at 100 Hz + WBC at 500 Hz, one thread.

Runs ``MPCExpert`` on ``LegoWheel-Flat-v0`` in torque mode at 500 Hz for each manoeuvre
(straight at 1 m/s, spot turn at 2.5 rad/s, a combined 0.5 m/s / 1 rad/s turn, and the trot at
0.3 m/s with the balance of :mod:`mpc_expert.balance`) and reports
simulated seconds per wall second (the real-time factor), the median MPC and WBC call times,
and, as the baseline measured in the same run, the environment alone stepping at 500 Hz with
the expert's last torques (the simulation's share of the loop). Beside the real-time factor on
the wall clock, the one per CPU second of the process: on a shared machine it leaves out the
time the process waited for the core. Where a control tick's time goes
(µs per 500 Hz tick, means over the timed ticks): ``predict`` split into the expert's MPC ticks
(of which the solver's call, ``LegoWheelMPC.solve``), the WBC's ``compute`` (QP assembly,
Pinocchio, proxsuite) and the rest (targets, balance, anti-slip, plan look-ups), and ``env.step``. Rounds alternate between the
manoeuvres; the figures are medians over rounds (this machine is noisy, ±5 % between runs).
BLAS threads are pinned to one: on one core OpenBLAS's worker threads cost ~5 % here.

    python scripts/bench_expert.py [--seconds 4] [--rounds 3] [--vehicle legowheel|haa]
                                   [--episodes trench stairs] [--json PATH]
    taskset -c 0 python scripts/bench_expert.py   # on one core

Also, for the LegoWheel expert: whole episodes of the trench and stairs (torque mode, 500 Hz,
seed 0, from ``reset`` to success or the time limit), with the expert's construction and reset
(planning, cached on disk after the first run) timed apart and included in a second
real-time factor; and the throughput for data: expert labels per second (``predict`` alone, the
distillation setting: PD mode at 50 Hz on the trench) and student environment steps per second
(``env.step`` plus an SB3 ``MlpPolicy`` forward pass, same environment).

``--vehicle haa``: the HAA robot under the conventional contact-point controller
(:class:`~mpc_expert.contact_point.ContactPointController`, wheel kd 1 straight, 3 turning).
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

import legowheel_gym  # noqa: E402,F401
from mpc_expert.contact_point import ContactPointController, ImpedanceGains  # noqa: E402
from mpc_expert.timing import CallTimes  # noqa: E402
from mpc_expert.expert import MPCExpert  # noqa: E402
from mpc_expert.modes import ModeSchedule  # noqa: E402

MANOEUVRES = {"straight 1 m/s": (1.0, 0.0), "spot turn 2.5 rad/s": (0.0, 2.5), "0.5 m/s, 1 rad/s": (0.5, 1.0),
              "trot 0.3 m/s": (0.3, 0.0)}
TROT = "trot 0.3 m/s"  # the LegoWheel expert only: ModeSchedule.trot(period=1.0) from the end of the warm-up


PARTS = ("predict_us", "mpc_tick_us", "mpc_solve_us", "wbc_compute_us", "predict_rest_us", "env_step_us")


def timed(obj: object, name: str) -> CallTimes:
    """Time every call of ``obj``'s method ``name``, by a timing wrapper set on the instance."""
    times, method = CallTimes(), getattr(obj, name)

    def call(*args, **kwargs):
        start = time.perf_counter()
        try:
            return method(*args, **kwargs)
        finally:
            times.add(time.perf_counter() - start)

    setattr(obj, name, call)
    return times


class TimedLoop:
    """The closed loop ``predict`` -> ``env.step``, timed as a whole and by part (see the module docstring)."""

    def __init__(self, env: gym.Env, expert: MPCExpert | ContactPointController) -> None:
        self.env, self.expert = env, expert
        self.wbc = timed(expert.wbc, "compute")
        expert.timing.reset()
        expert.mpc.solve_times.reset()
        self.predict, self.step = CallTimes(), CallTimes()
        self.steps, self.wall_s, self.cpu_s, self.longest_s, self.action = 0, 0.0, 0.0, 0.0, None

    def run(self, obs, steps: int | None = None, until_done: bool = False) -> tuple[object, dict]:
        """``steps`` ticks, or with ``until_done`` until the episode ends or succeeds; returns the
        last observation and ``info``."""
        info, start, cpu_start = {}, time.perf_counter(), time.process_time()
        while steps is None or self.steps < steps:
            tick = time.perf_counter()
            self.action, _ = self.expert.predict(obs)
            stepped = time.perf_counter()
            obs, _, terminated, truncated, info = self.env.step(self.action)
            self.step.add(time.perf_counter() - stepped)
            self.predict.add(stepped - tick)
            self.steps += 1
            if until_done and (terminated or truncated or info.get("success")):
                break
        self.wall_s = time.perf_counter() - start
        self.cpu_s = time.process_time() - cpu_start
        self.longest_s = self.predict.max_s
        return obs, info

    def parts_us(self) -> dict[str, float]:
        """Mean µs per tick of each of :data:`PARTS`."""
        n = 1e-6 * self.steps
        mpc, wbc = self.expert.timing.mpc.total_s, self.wbc.total_s
        values = (self.predict.total_s, mpc, self.expert.mpc.solve_times.total_s, wbc,
                  self.predict.total_s - mpc - wbc, self.step.total_s)
        return {name: value / n for name, value in zip(PARTS, values)}


def run(command: tuple[float, float], seconds: float, warmup_s: float = 1.0,
        vehicle: str = "legowheel", trot: bool = False, drive: str = "wbc") -> dict[str, float]:
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0,
                   episode_duration_s=warmup_s + seconds + 1, vehicle=vehicle)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    u.set_command(*command)
    if vehicle == "haa":
        expert = ContactPointController(env, gains=ImpedanceGains(kd_wheel=3.0 if command[1] else 1.0))
    else:
        trot_schedule = ModeSchedule.trot(period=1.0, t0=warmup_s, swing_height=0.1)
        expert = MPCExpert(env, schedule=trot_schedule) if trot else MPCExpert(env, drive=drive)
    for _ in range(int(warmup_s * 500)):  # the cold start and the spin-up are not timed
        action, _ = expert.predict(obs)
        obs, *_ = env.step(action)
    steps = int(seconds * 500)
    loop = TimedLoop(env, expert)
    obs, _ = loop.run(obs, steps)
    action = loop.action
    start = time.perf_counter()
    for _ in range(steps):  # baseline: the environment alone, holding the last torques
        env.step(action)
    sim = time.perf_counter() - start
    stats = expert.stats()
    env.close()
    return {"rtf": seconds / loop.wall_s, "rtf_cpu": seconds / loop.cpu_s, "sim_rtf": seconds / sim,
            "mpc_ms": stats["mpc_median_ms"], "wbc_ms": stats["wbc_median_ms"], "sim_share": sim / loop.wall_s,
            "max_predict_ms": 1e3 * loop.longest_s, **loop.parts_us()}


def run_episode(env_id: str, seed: int = 0) -> dict[str, float]:
    """One whole episode of the expert: setup (construction + reset: planning) and the loop."""
    env = gym.make(env_id, control_mode="torque", control_freq=500, obs_noise=0.0)
    obs, _ = env.reset(seed=seed)
    start = time.perf_counter()
    expert = MPCExpert(env)
    setup = time.perf_counter() - start
    loop = TimedLoop(env, expert)
    _, info = loop.run(obs, until_done=True)
    simulated = loop.steps * env.unwrapped.dt
    stats = expert.stats()
    env.close()
    return {"rtf": simulated / loop.wall_s, "rtf_cpu": simulated / loop.cpu_s,
            "rtf_with_setup": simulated / (loop.wall_s + setup), "setup_s": setup, "simulated_s": simulated,
            "success": bool(info.get("success")), "mpc_ms": stats["mpc_median_ms"], "wbc_ms": stats["wbc_median_ms"],
            "max_predict_ms": 1e3 * loop.longest_s, **loop.parts_us()}


def throughput(seconds: float, env_id: str = "LegoWheel-Trench-v0") -> dict[str, float]:
    """Expert labels per second and student environment steps per second (PD mode, 50 Hz)."""
    from stable_baselines3 import PPO

    env = gym.make(env_id, control_mode="pd", control_freq=50)
    obs, _ = env.reset(seed=0)
    expert = MPCExpert(env)
    labels, spent, resets = 0, 0.0, 0.0
    while spent < seconds:
        start = time.perf_counter()
        action, _ = expert.predict(obs)
        spent += time.perf_counter() - start
        labels += 1
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
            start = time.perf_counter()
            expert.reset()  # planning for a new heading and the first MPC solve
            resets += time.perf_counter() - start
    student = PPO("MlpPolicy", env, device="cpu", seed=0)
    obs, _ = env.reset(seed=0)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        action, _ = student.predict(obs, deterministic=True)
        obs, _, terminated, truncated, _ = env.step(action)
        steps += 1
        if terminated or truncated:
            obs, _ = env.reset()
    student_rate = steps / (time.perf_counter() - start)
    env.close()
    return {"expert_labels_per_s": labels / spent, "expert_labels_per_s_with_resets": labels / (spent + resets),
            "student_env_steps_per_s": student_rate}


def print_parts(results: dict[str, list[dict[str, float]]]) -> None:
    """The table of where a tick's time goes, µs per tick (medians over the rows' rounds)."""
    print("\n| µs per 500 Hz tick | predict | MPC ticks | of which the solve | WBC compute | rest of predict | env.step |")
    print("|---|---|---|---|---|---|---|")
    for name, rows in results.items():
        med = [float(np.median([r[k] for r in rows])) for k in PARTS]
        print(f"| {name} | " + " | ".join(f"{v:.0f}" for v in med) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=4.0, help="timed simulated seconds per run")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--vehicle", choices=["legowheel", "haa"], default="legowheel",
                        help="legowheel: the MPC expert; haa: the HAA robot's contact-point controller")
    parser.add_argument("--drive", nargs="+", choices=["wbc", "mpc"], default=["wbc", "mpc"],
                        help="the LegoWheel expert's drive (MPCExpert(drive=...)) for the manoeuvres on sliding wheels")
    parser.add_argument("--episodes", nargs="*", choices=["trench", "stairs"], default=["trench", "stairs"],
                        help="whole episodes of these tasks (LegoWheel expert only; none: skip)")
    parser.add_argument("--throughput-seconds", type=float, default=5.0,
                        help="seconds of expert labelling and of student stepping timed (0: skip)")
    parser.add_argument("--json", type=Path, default=None,
                        help='also write {"manoeuvres": {name: {"rtf", "mpc_ms", "wbc_ms", "max_predict_ms", ...}}, '
                             '"throughput": {...}} here')
    args = parser.parse_args()
    jobs = {}  # row label -> (manoeuvre, drive)
    for name in MANOEUVRES:
        if name == TROT:
            if args.vehicle == "legowheel":
                jobs[name] = (name, "wbc")
            continue
        for drive in (args.drive if args.vehicle == "legowheel" else ["wbc"]):
            jobs[name if args.vehicle == "haa" else f"{name}, drive={drive}"] = (name, drive)
    results: dict[str, list[dict[str, float]]] = {label: [] for label in jobs}
    for _ in range(args.rounds):
        for label, (name, drive) in jobs.items():
            results[label].append(run(MANOEUVRES[name], args.seconds, vehicle=args.vehicle, trot=name == TROT,
                                      drive=drive))
    print(f"{args.vehicle}: closed loop (simulation + MPC 100 Hz + WBC 500 Hz), {args.rounds} rounds of {args.seconds:g} s, "
          f"medians; CPU affinity: {len(os.sched_getaffinity(0))} core(s)\n")
    print("| manoeuvre | real-time factor (min-max) | per CPU second | MPC ms | WBC ms | longest predict() ms "
          "| environment alone, × real time | simulation's share of the loop |")
    print("|---|---|---|---|---|---|---|---|")
    summary = {}
    for name, rows in results.items():
        med = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
        lo, hi = min(r["rtf"] for r in rows), max(r["rtf"] for r in rows)
        longest = max(r["max_predict_ms"] for r in rows)
        print(f"| {name} | {med['rtf']:.2f} ({lo:.2f}-{hi:.2f}) | {med['rtf_cpu']:.2f} | {med['mpc_ms']:.2f} | "
              f"{med['wbc_ms']:.3f} | {longest:.1f} | {med['sim_rtf']:.1f} | {100 * med['sim_share']:.1f} % |")
        summary[name] = {"rtf": med["rtf"], "rtf_cpu": med["rtf_cpu"], "mpc_ms": med["mpc_ms"], "wbc_ms": med["wbc_ms"],
                         "max_predict_ms": longest, **{k: med[k] for k in PARTS}}
    out = {"manoeuvres": summary}
    print_parts(results)
    if args.vehicle == "legowheel" and args.episodes:
        print("\n| episode | real-time factor | per CPU second | with setup | setup s | simulated s | success | MPC ms "
              "| WBC ms | longest predict() ms |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for task in args.episodes:
            r = run_episode(legowheel_gym.TASK_IDS[task])
            print(f"| {task} | {r['rtf']:.2f} | {r['rtf_cpu']:.2f} | {r['rtf_with_setup']:.2f} | {r['setup_s']:.1f} | "
                  f"{r['simulated_s']:.1f} | {r['success']} | {r['mpc_ms']:.2f} | {r['wbc_ms']:.3f} | {r['max_predict_ms']:.1f} |")
            summary[task] = r
        print_parts({task: [summary[task]] for task in args.episodes})
    if args.vehicle == "legowheel" and args.throughput_seconds > 0:
        out["throughput"] = tp = throughput(args.throughput_seconds)
        print(f"\nthroughput (trench, PD mode, 50 Hz): {tp['expert_labels_per_s']:.0f} expert labels/s "
              f"({tp['expert_labels_per_s_with_resets']:.0f} with the resets), "
              f"{tp['student_env_steps_per_s']:.0f} student env steps/s (env.step + SB3 MlpPolicy)")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
