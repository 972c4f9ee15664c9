"""Roll out the MPC expert (MPC 100 Hz + WBC 500 Hz, torque mode) and record it.

Writes under ``--out``: ``metrics.json`` (tracking errors, settling, energy, timing, solver
statuses), ``tracking.png`` and, with ``--video``, ``rollout.mp4``.

    python scripts/run_expert.py --task flat [--schedule steps|fig4] [--seconds 12] [--seed 0] [--video]
    python scripts/run_expert.py --seeds 10 --out docs/expert_flat_steps   # seeds 0..9, summary.md

Only ``flat`` is supported so far (the expert does not turn yet, see the README); the
schedules: ``steps`` (0 -> 1 -> 0.5 -> 0 m/s, straight) and ``fig4`` (random piecewise forward
speeds, as in the paper's Fig. 4, straight).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

import legowheel_gym  # noqa: E402,F401
from mpc_expert.expert import MPCExpert  # noqa: E402


def schedule(kind: str, seconds: float, seed: int) -> list[tuple[float, float, float]]:
    """(start time s, vx m/s, wz rad/s) segments."""
    if kind == "steps":
        return [(0.0, 0.0, 0.0), (1.0, 1.0, 0.0), (5.0, 0.5, 0.0), (9.0, 0.0, 0.0)]
    rng = np.random.default_rng(seed)
    out, t = [(0.0, 0.0, 0.0)], 1.0
    while t < seconds:
        out.append((t, float(rng.uniform(-1.0, 1.0)), 0.0))
        t += float(rng.uniform(1.5, 3.0))
    return out


def command_at(segments, t):
    vx = wz = 0.0
    for t0, v, w in segments:
        if t >= t0:
            vx, wz = v, w
    return vx, wz


def settling_time(t, v, v_cmd, t_step, t_next, tol=0.05):
    """Time after ``t_step`` until ``v`` stays within the band of ``v_cmd`` (5 % of the
    command, at least 0.05 m/s) up to ``t_next``: the first time after which every sample is
    inside. NaN if the window is empty or the last sample in it is still outside."""
    band = max(tol * abs(v_cmd), 0.05)
    window = np.flatnonzero((t >= t_step) & (t < t_next))
    if len(window) == 0:
        return float("nan")
    outside = np.abs(v[window] - v_cmd) > band
    if outside[-1]:
        return float("nan")
    if not outside.any():
        return float(t[window[0]] - t_step)
    first_inside = window[np.flatnonzero(outside)[-1] + 1]
    return float(t[first_inside] - t_step)


def rollout(args, seed: int, out: Path, video: bool) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0,
                   episode_duration_s=args.seconds + 1, render_mode="rgb_array" if video else None,
                   width=480, height=360)
    u = env.unwrapped
    obs, _ = env.reset(seed=seed)
    segments = schedule(args.schedule, args.seconds, seed)
    expert = MPCExpert(env)
    log = {k: [] for k in ("t", "vx_cmd", "vx", "wz", "z", "pitch")}
    frames, start = [], time.perf_counter()
    terminated = False
    for k in tqdm(range(int(args.seconds * 500)), desc=f"expert seed {seed}", unit="step", mininterval=1.0):
        t = k / 500
        u.set_command(*command_at(segments, t))
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        log["t"].append(t + u.dt)
        log["vx_cmd"].append(info["command"][0])
        log["vx"].append(info["vx"])
        log["wz"].append(info["wz"])
        log["z"].append(float(u.data.qpos[2]))
        log["pitch"].append(info["pitch"])
        if video and k % 20 == 0:
            frames.append(env.render())
        if terminated:
            break
    wall = time.perf_counter() - start
    t = np.array(log["t"])
    vx, vc = np.array(log["vx"]), np.array(log["vx_cmd"])
    ends = [seg[0] for seg in segments[2:]] + [float(t[-1]) + 1e-9]
    settle = {f"{v:+.2f} m/s at {t0:.1f} s": settling_time(t, vx, v, t0, t1)
              for (t0, v, _), t1 in zip(segments[1:], ends)}
    metrics = {
        "task": "LegoWheel-Flat-v0", "schedule": args.schedule, "seed": seed,
        "simulated_s": float(t[-1]), "wall_s": wall, "real_time_factor": float(t[-1] / wall),
        "rms_vx_error_m_s": float(np.sqrt(np.mean((vx - vc) ** 2))),
        "settling_time_5pct_s": settle,
        "trunk_height_range_m": [float(np.min(log["z"])), float(np.max(log["z"]))],
        "max_abs_pitch_rad": float(np.max(np.abs(log["pitch"]))),
        "energy_J": float(info["energy_J"]), "terminated": bool(terminated), **expert.stats(),
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax[0].plot(t, vc, "k", label="command")
    ax[0].plot(t, vx, "r", label="measured")
    ax[0].set_ylabel("vx (m/s)")
    ax[0].legend(loc="upper right")
    ax[1].plot(t, log["z"])
    ax[1].set_ylabel("trunk z (m)")
    ax[2].plot(t, log["pitch"])
    ax[2].set_ylabel("pitch (rad)")
    ax[2].set_xlabel("time (s)")
    fig.suptitle("MPC expert (MPC 100 Hz + WBC 500 Hz), LegoWheel-Flat-v0, mu = 0.5")
    fig.tight_layout()
    fig.savefig(out / "tracking.png", dpi=100)
    plt.close(fig)
    if frames:
        import imageio.v2 as imageio

        imageio.mimsave(out / "rollout.mp4", frames, fps=25, macro_block_size=8)
    env.close()
    return metrics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=["flat"], default="flat")
    parser.add_argument("--schedule", choices=["steps", "fig4"], default="steps")
    parser.add_argument("--seconds", type=float, default=12.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, default=0, help="run seeds 0..N-1 and write summary.md")
    parser.add_argument("--video", action="store_true")
    parser.add_argument("--out", type=Path, default=Path("runs/expert"))
    args = parser.parse_args()
    if not args.seeds:
        print(json.dumps(rollout(args, args.seed, args.out, args.video), indent=2))
        return
    rows = [rollout(args, s, args.out / f"seed_{s}", video=False) for s in range(args.seeds)]
    keys = list(rows[0]["settling_time_5pct_s"])
    lines = [f"# MPC expert, LegoWheel-Flat-v0, schedule `{args.schedule}`, {args.seeds} seeds",
             "", f"Command: `python scripts/run_expert.py --schedule {args.schedule} --seeds {args.seeds} "
             f"--seconds {args.seconds:g} --out {args.out}`", "",
             "| seed | terminated | " + " | ".join(f"settle {k} (s)" for k in keys)
             + " | RMS vx error (m/s) | trunk z range (m) | real-time factor | WBC failures |",
             "|---" * (6 + len(keys)) + "|"]
    for r in rows:
        st = " | ".join(f"{r['settling_time_5pct_s'][k]:.2f}" for k in keys)
        z0, z1 = r["trunk_height_range_m"]
        lines.append(f"| {r['seed']} | {r['terminated']} | {st} | {r['rms_vx_error_m_s']:.3f} | "
                     f"{z0:.3f}-{z1:.3f} | {r['real_time_factor']:.2f} | {r['wbc_failures']} |")
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
