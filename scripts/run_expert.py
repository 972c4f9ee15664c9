"""Roll out the MPC expert (MPC 100 Hz + WBC 500 Hz, torque mode) and record it.

Writes under ``--out``: ``metrics.json`` (tracking errors, settling, energy, timing, solver
statuses), ``tracking.png`` and, with ``--video``, ``rollout.mp4``.

    python scripts/run_expert.py --task flat [--schedule steps|spot|fig4|trot|trot_turn] [--seconds 12] [--seed 0] [--video]
    python scripts/run_expert.py --seeds 10 --out docs/expert_flat_steps   # seeds 0..9, summary.md
    python scripts/run_expert.py --task trench --seeds 20 --workers 2 --out docs/expert_trench

``flat``: the schedules ``steps`` (0 -> 1 -> 0.5 -> 0 m/s, straight), ``spot`` (spot turn at
2.5 rad/s from t = 1 s), ``fig4`` (random piecewise (vx, wz) commands from the ranges of
``LegoWheel-Flat-v0``, as in the paper's Fig. 4) and ``trot`` (0.3 m/s from t = 0.5 s, trotting
from t = 1 s: ``ModeSchedule.trot(period=1.0)``, swing 0.5 s and 0.1 m high, the paper's
Section 4.4; the MPC's plan balances it) and ``trot_turn`` (the same, turning at +0.5 rad/s from
4 s and -0.5 rad/s from 8 s, balanced by the support-line law: ``BalanceGains(target="law")``),
on ``--friction`` (default 0.5). ``slope``, ``trench``, ``stairs``:
one episode of the registered task (its time limit, default start jitter) with the expert in the
mode it picks (trajectory mode on trench and stairs); the metrics add success, entrapment,
tipping and, in trajectory mode, the CoM and wheel-centre errors against the plan, and
``side_view.png`` shows planned against tracked CoM and wheel paths (the paper's Figs. 5 and 7).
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
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

from tqdm import tqdm  # noqa: E402

import legowheel_gym  # noqa: E402,F401
from legowheel_gym import TASK_IDS  # noqa: E402
from mpc_expert.balance import BalanceGains  # noqa: E402
from mpc_expert.expert import MPCExpert  # noqa: E402
from mpc_expert.modes import ModeSchedule  # noqa: E402
from mpc_expert.problem import X  # noqa: E402


def schedule(kind: str, seconds: float, seed: int) -> list[tuple[float, float, float]]:
    """(start time s, vx m/s, wz rad/s) segments."""
    if kind == "steps":
        return [(0.0, 0.0, 0.0), (1.0, 1.0, 0.0), (5.0, 0.5, 0.0), (9.0, 0.0, 0.0)]
    if kind == "spot":  # spot turn at 2.5 rad/s from t = 1 s (Table 3's manoeuvre)
        return [(0.0, 0.0, 0.0), (1.0, 0.0, 2.5)]
    if kind == "trot":  # 0.3 m/s, trotting from t = 1 s (TROT)
        return [(0.0, 0.0, 0.0), (0.5, TROT_SPEED, 0.0)]
    if kind == "trot_turn":  # the same, turning left at 0.5 rad/s from 4 s and right from 8 s
        return [(0.0, 0.0, 0.0), (0.5, TROT_SPEED, 0.0), (4.0, TROT_SPEED, 0.5), (8.0, TROT_SPEED, -0.5)]
    rng = np.random.default_rng(seed)
    out, t = [(0.0, 0.0, 0.0)], 1.0
    while t < seconds:  # fig4: random piecewise (vx, wz), the ranges of LegoWheel-Flat-v0
        out.append((t, float(rng.uniform(-1.0, 1.0)), float(rng.uniform(-2.5, 2.5))))
        t += float(rng.uniform(1.5, 3.0))
    return out


TROT_SPEED = 0.3  # m/s (Table 1)
TROT_START_S = 1.0


def trot_schedule() -> ModeSchedule:
    """The paper's trot (Section 4.4): each diagonal pair swings 0.5 s, 0.1 m high."""
    return ModeSchedule.trot(period=1.0, t0=TROT_START_S, swing_height=0.1)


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
                   friction=args.friction, episode_duration_s=args.seconds + 1,
                   render_mode="rgb_array" if video else None, width=480, height=360)
    u = env.unwrapped
    obs, _ = env.reset(seed=seed)
    segments = schedule(args.schedule, args.seconds, seed)
    # the plan-carried trot (the default) does not turn: the turning trot is the support-line law's
    extra = {"balance_gains": BalanceGains(target="law")} if args.schedule == "trot_turn" else {}
    expert = MPCExpert(env, wheel_contact=args.wheel_contact, drive=args.drive,
                       schedule=trot_schedule() if args.schedule.startswith("trot") else None, **extra)
    log = {k: [] for k in ("t", "vx_cmd", "wz_cmd", "vx", "wz", "z", "roll", "pitch", "lift")}
    frames, start = [], time.perf_counter()
    terminated = False
    for k in tqdm(range(int(args.seconds * 500)), desc=f"expert seed {seed}", unit="step", mininterval=1.0):
        t = k / 500
        u.set_command(*command_at(segments, t))
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        log["t"].append(t + u.dt)
        for key, value in (("vx_cmd", info["command"][0]), ("wz_cmd", info["command"][1]), ("vx", info["vx"]),
                           ("wz", info["wz"]), ("z", float(u.data.qpos[2])), ("roll", info["roll"]),
                           ("pitch", info["pitch"]),
                           ("lift", float(u.wheel_positions()[:, 2].max()) - u.info.wheel_radius_m)):
            log[key].append(value)
        if video and k % 20 == 0:
            frames.append(env.render())
        if terminated:
            break
    wall = time.perf_counter() - start
    t = np.array(log["t"])
    vx, vc = np.array(log["vx"]), np.array(log["vx_cmd"])
    wz, wc = np.array(log["wz"]), np.array(log["wz_cmd"])
    ends = [seg[0] for seg in segments[2:]] + [float(t[-1]) + 1e-9]
    settle = {f"{v:+.2f} m/s, {w:+.2f} rad/s at {t0:.1f} s": [settling_time(t, vx, v, t0, t1),
                                                               settling_time(t, wz, w, t0, t1)]
              for (t0, v, w), t1 in zip(segments[1:], ends)}
    hold = t >= segments[-1][0] + 2.0  # the last segment, after two seconds to get there
    metrics = {
        "task": "LegoWheel-Flat-v0", "schedule": args.schedule, "seed": seed, "friction": args.friction,
        "wheel_contact": expert.wheel_contact, "drive": expert.drive,
        "simulated_s": float(t[-1]), "wall_s": wall, "real_time_factor": float(t[-1] / wall),
        "rms_vx_error_m_s": float(np.sqrt(np.mean((vx - vc) ** 2))),
        "rms_wz_error_rad_s": float(np.sqrt(np.mean((wz - wc) ** 2))),
        "settling_time_5pct_s": {k: v[0] for k, v in settle.items()},
        "yaw_rate_settling_time_5pct_s": {k: v[1] for k, v in settle.items()},
        "last_segment_after_2s": {"vx_range_m_s": [float(vx[hold].min()), float(vx[hold].max())] if hold.any() else None,
                                  "wz_range_rad_s": [float(wz[hold].min()), float(wz[hold].max())] if hold.any() else None,
                                  "seconds": float(hold.sum() * u.dt)},
        "trunk_height_range_m": [float(np.min(log["z"])), float(np.max(log["z"]))],
        "max_abs_roll_rad": float(np.max(np.abs(log["roll"]))),
        "max_abs_pitch_rad": float(np.max(np.abs(log["pitch"]))),
        "max_wheel_lift_m": float(np.max(log["lift"])),
        "energy_J": float(info["energy_J"]), "terminated": bool(terminated), **expert.stats(),
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    fig, ax = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    ax[0].plot(t, vc, "k", label="command")
    ax[0].plot(t, vx, "r", label="measured")
    ax[0].set_ylabel("vx (m/s)")
    ax[0].legend(loc="upper right")
    ax[1].plot(t, wc, "k")
    ax[1].plot(t, wz, "r")
    ax[1].set_ylabel("wz (rad/s)")
    ax[2].plot(t, log["z"])
    ax[2].set_ylabel("trunk z (m)")
    plot_attitude(ax[3], t, log)
    fig.suptitle(f"MPC expert (MPC 100 Hz + WBC 500 Hz), LegoWheel-Flat-v0, schedule {args.schedule}, "
                 f"mu = {args.friction:g}, seed {seed}")
    save_outputs(out, fig, "tracking.png", frames)
    env.close()
    return metrics




def flat_summary(args, rows: list[dict]) -> list[str]:
    keys = list(rows[0]["settling_time_5pct_s"]) if args.schedule != "fig4" else []
    lines = [f"# MPC expert, LegoWheel-Flat-v0, schedule `{args.schedule}`, mu = {args.friction:g}, {args.seeds} seeds",
             "", f"Command: `python scripts/run_expert.py --schedule {args.schedule} --seeds {args.seeds} "
             f"--seconds {args.seconds:g} --friction {args.friction:g} --workers {args.workers} --out {args.out}"
             + (f" --wheel-contact {args.wheel_contact}" if args.wheel_contact != "auto" else "")
             + (f" --drive {args.drive}" if args.drive != "auto" else "") + "`", "",
             "Settling: time after the command change until the measured value stays within 5 % of the "
             "command (at least 0.05 m/s or rad/s) up to the next change, vx / wz. Last segment: its "
             "range after two seconds.", "",
             "| seed | terminated | " + "".join(f"settle {k} (s) | " for k in keys)
             + "RMS vx / wz error | last segment vx range (m/s) | last segment wz range (rad/s) "
             "| trunk z range (m) | max abs roll / pitch (rad) | max wheel lift (m) | real-time factor "
             "| WBC failures |",
             "|---" * (10 + len(keys)) + "|"]
    fmt = lambda a, b: f"{a:.2f} / {b:.2f}"  # noqa: E731
    for r in rows:
        st = "".join(f"{fmt(r['settling_time_5pct_s'][k], r['yaw_rate_settling_time_5pct_s'][k])} | " for k in keys)
        last = r["last_segment_after_2s"]
        vr = "-" if last["vx_range_m_s"] is None else f"{last['vx_range_m_s'][0]:.3f}-{last['vx_range_m_s'][1]:.3f}"
        wr = "-" if last["wz_range_rad_s"] is None else f"{last['wz_range_rad_s'][0]:.3f}-{last['wz_range_rad_s'][1]:.3f}"
        z0, z1 = r["trunk_height_range_m"]
        lines.append(f"| {r['seed']} | {r['terminated']} | {st}{r['rms_vx_error_m_s']:.3f} / {r['rms_wz_error_rad_s']:.3f} | "
                     f"{vr} | {wr} | {z0:.3f}-{z1:.3f} | {r['max_abs_roll_rad']:.3f} / {r['max_abs_pitch_rad']:.3f} | "
                     f"{r['max_wheel_lift_m']:.3f} | {r['real_time_factor']:.2f} | "
                     f"{r['wbc_failures']} |")
    return lines


def save_outputs(out: Path, fig, figure_name: str, frames: list) -> None:
    """Write the figure and, when frames were rendered, the MP4 (25 fps)."""
    fig.tight_layout()
    fig.savefig(out / figure_name, dpi=100)
    plt.close(fig)
    if frames:
        import imageio.v2 as imageio

        imageio.mimsave(out / "rollout.mp4", frames, fps=25, macro_block_size=8)


def rollout_goal(args, seed: int, out: Path, video: bool) -> dict:
    """One episode of an obstacle task with the expert; metrics, side view, optional video."""
    out.mkdir(parents=True, exist_ok=True)
    extra = dict(args.env_kwargs)
    if args.episode_seconds:
        extra["episode_duration_s"] = args.episode_seconds
    env = gym.make(TASK_IDS[args.task], control_mode="torque", control_freq=500,
                   render_mode="rgb_array" if video else None, width=480, height=360, **extra)
    u = env.unwrapped
    obs, _ = env.reset(seed=seed)
    expert = MPCExpert(env, wheel_contact=args.wheel_contact, drive=args.drive)
    log = {k: [] for k in ("t", "com", "wheels", "phase", "roll", "pitch", "com_ref", "wheels_ref")}
    frames, start = [], time.perf_counter()
    n = env.spec.max_episode_steps or 10**6
    terminated = truncated = False
    t_success = None
    for k in tqdm(range(n), desc=f"expert {args.task} seed {seed}", unit="step", mininterval=2.0):
        action, _ = expert.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        t = (k + 1) * u.dt
        if info["success"] and t_success is None:
            t_success = t
        log["t"].append(t)
        log["com"].append(u.data.subtree_com[u.trunk_id].copy())
        log["wheels"].append(u.wheel_positions().T.copy())
        log["phase"].append(expert.phase)
        log["roll"].append(info["roll"])
        log["pitch"].append(info["pitch"])
        if expert.phase == "plan":
            ref = expert.plan_reference
            log["com_ref"].append(ref(np.array([t]), None, None)[0][0, X.p])
            log["wheels_ref"].append(ref.wheels_at(t)[0])
        else:
            log["com_ref"].append(np.full(3, np.nan))
            log["wheels_ref"].append(np.full((3, 4), np.nan))
        if video and k % 20 == 0:
            frames.append(env.render())
        if terminated or truncated:
            break
    wall = time.perf_counter() - start
    t = np.array(log["t"])
    com, com_ref = np.array(log["com"]), np.array(log["com_ref"])
    wheels, wheels_ref = np.array(log["wheels"]), np.array(log["wheels_ref"])
    in_plan = np.array([p == "plan" for p in log["phase"]])
    metrics = {
        "task": TASK_IDS[args.task], "seed": seed, "mode": expert.mode, "wheel_contact": expert.wheel_contact,
        "drive": expert.drive,
        "plan_error": expert.plan_error,
        "success": bool(info["success"]), "time_to_success_s": t_success,
        "terminated": bool(terminated), "diverged": bool(info.get("diverged", False)),
        "entrapped": bool(info.get("entrapped", False)), "max_abs_roll_rad": float(np.max(np.abs(log["roll"]))),
        "simulated_s": float(t[-1]), "wall_s": wall, "real_time_factor": float(t[-1] / wall),
        "energy_J": float(info["energy_J"]), **expert.stats(),
    }
    if expert.plan is not None:
        metrics["plan_duration_s"] = expert.plan.duration
        metrics["planning_time_s"] = expert.plan.planning_time_s
        metrics["plan_checks"] = expert.plan.checks
    if in_plan.any():
        e_com = np.linalg.norm(com[in_plan] - com_ref[in_plan], axis=1)
        e_w = np.linalg.norm(wheels[in_plan] - wheels_ref[in_plan], axis=1)  # (T, 4)
        metrics.update({"com_rms_error_m": float(np.sqrt(np.mean(e_com**2))), "com_max_error_m": float(e_com.max()),
                        "wheel_rms_error_m": float(np.sqrt(np.mean(e_w**2))), "wheel_max_error_m": float(e_w.max())})
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    fig, ax = plt.subplots(2, 1, figsize=(11, 7), gridspec_kw={"height_ratios": [3, 2]})
    x_lo = float(getattr(u.terrain, "start_x_m", 0.0)) - 0.7
    x_hi = float(u.terrain.feature_end_x) + 0.9
    xs = np.linspace(x_lo, x_hi, 2000)
    ax[0].fill_between(xs, np.asarray(u.terrain.height(xs, 0 * xs)), -0.5, color="0.85", step="mid", label="terrain")
    colors = ["tab:blue", "tab:orange", "tab:green", "tab:red"]
    for i, leg in enumerate(("LF", "RF", "LH", "RH")):
        ax[0].plot(wheels[:, 0, i], wheels[:, 2, i], color=colors[i], lw=1.2, label=f"{leg} wheel")
        ax[0].plot(wheels_ref[:, 0, i], wheels_ref[:, 2, i], "--", color=colors[i], lw=0.8)
    ax[0].plot(com[:, 0], com[:, 2], "k", lw=1.5, label="CoM")
    ax[0].plot(com_ref[:, 0], com_ref[:, 2], "k--", lw=0.8, label="plan (dashed)")
    ax[0].set_xlabel("x (m)")
    ax[0].set_ylabel("z (m)")
    ax[0].set_xlim(x_lo, x_hi)
    ground = np.asarray(u.terrain.height(xs, 0 * xs))
    ax[0].set_ylim(float(ground.min()) - 0.03, float(np.nanmax(com[:, 2])) + 0.08)
    ax[0].set_aspect("equal")
    ax[0].legend(loc="upper left", fontsize=7, ncol=3)
    plot_attitude(ax[1], t, log)
    fig.suptitle(f"MPC expert ({expert.mode} mode), {TASK_IDS[args.task]}, seed {seed}: "
                 f"{'success' if metrics['success'] else 'failure'}")
    save_outputs(out, fig, "side_view.png", frames)
    env.close()
    return metrics


def _job(job):
    """One episode in a worker process: ``(rollout function, args, seed, out)``, no video."""
    fn, args, seed, out = job
    return fn(args, seed, out, video=False)


def plot_attitude(ax, t, log) -> None:
    """Roll and pitch over time on ``ax``."""
    ax.plot(t, log["roll"], label="roll")
    ax.plot(t, log["pitch"], label="pitch")
    ax.set_ylabel("rad")
    ax.set_xlabel("time (s)")
    ax.legend(loc="upper right")


def goal_summary(args, rows: list[dict]) -> list[str]:
    ok = sum(r["success"] for r in rows)
    lines = [f"# MPC expert, {TASK_IDS[args.task]}, {len(rows)} seeds: {ok}/{len(rows)} successes", "",
             f"Command: `python scripts/run_expert.py --task {args.task} --seeds {args.seeds} "
             f"--workers {args.workers} --out {args.out}"
             + (f" --wheel-contact {args.wheel_contact}" if args.wheel_contact != "auto" else "")
             + (f" --drive {args.drive}" if args.drive != "auto" else "")
             + (f" --env-kwargs '{json.dumps(args.env_kwargs)}'" if args.env_kwargs else "") + "`", "",
             "| seed | mode | success | terminated | entrapped | max abs roll (rad) | CoM RMS / max err (m) "
             "| wheel RMS / max err (m) | real-time factor | WBC failures |", "|---" * 10 + "|"]
    for r in rows:
        ce = f"{r['com_rms_error_m']:.3f} / {r['com_max_error_m']:.3f}" if "com_rms_error_m" in r else "-"
        we = f"{r['wheel_rms_error_m']:.3f} / {r['wheel_max_error_m']:.3f}" if "wheel_rms_error_m" in r else "-"
        lines.append(f"| {r['seed']} | {r['mode']} | {r['success']} | {r['terminated']} | {r['entrapped']} | "
                     f"{r['max_abs_roll_rad']:.3f} | {ce} | {we} | {r['real_time_factor']:.2f} | {r['wbc_failures']} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", choices=sorted(TASK_IDS), default="flat")
    parser.add_argument("--schedule", choices=["steps", "spot", "fig4", "trot", "trot_turn"], default="steps",
                        help="flat: speed steps, spot turn at 2.5 rad/s, random (vx, wz) commands, "
                             "the trot at 0.3 m/s, or the trot turning left then right at 0.5 rad/s")
    parser.add_argument("--friction", type=float, default=0.5, help="flat: ground friction")
    parser.add_argument("--wheel-contact", choices=["auto", "rolling", "slip"], default="auto",
                        help="the expert's wheel contact model (see mpc_expert/expert.py)")
    parser.add_argument("--drive", choices=["auto", "wbc", "mpc"], default="auto",
                        help="MPCExpert(drive=...): with sliding wheels, the MPC's plan (mpc) or the WBC's references (wbc)")
    parser.add_argument("--seconds", type=float, default=12.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, default=0, help="run seeds 0..N-1 and write summary.md")
    parser.add_argument("--video", action="store_true")
    parser.add_argument("--out", type=Path, default=Path("runs/expert"))
    parser.add_argument("--workers", type=int, default=1, help="parallel episodes")
    parser.add_argument("--episode-seconds", type=float, default=None,
                        help="obstacle tasks: episode length (default: the task's time limit)")
    parser.add_argument("--env-kwargs", type=json.loads, default={},
                        help='obstacle tasks: environment keywords as JSON, e.g. \'{"length_m": 0.12}\'')
    args = parser.parse_args()
    run, summary = (rollout, flat_summary) if args.task == "flat" else (rollout_goal, goal_summary)
    if not args.seeds:
        print(json.dumps(run(args, args.seed, args.out, args.video), indent=2))
        return
    jobs = [(run, args, s, args.out / f"seed_{s}") for s in range(args.seeds)]
    with ProcessPoolExecutor(max_workers=max(args.workers, 1)) as pool:
        rows = list(pool.map(_job, jobs))
    lines = summary(args, rows)
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
