"""Reproduce the paper's experiments that the expert can run so far, ours beside the paper's.

    python scripts/reproduce_paper.py [--out docs/paper] [--only table2 table1]

* ``table2``: straight line at 1 m/s on μ = 0.6 (the paper's comparison simulations), torques
  over a 4 s window after the speed settles: RMS and max HFE, KFE and wheel torque (the
  LegoWheel column of Table 2), plus the energy proxies: ∫Σ|τ| dt (the paper uses torque as the
  proxy) and ∫Σ|τ·ω| dt.
* ``table3``: spot turn at 2.5 rad/s on μ = 0.6, 4 s window from 3 s after the command: the
  same torque figures (the LegoWheel column of Table 3).
* ``table1``: all legs in contact ("leg standing") at 0.3 m/s on μ = 0.5: roll and pitch
  variation (max − min over the window) and RMS HFE/KFE torque (the standing column of Table 1;
  the trot column needs the trot gait in closed loop, not yet working).

* ``fig8``: the 25° slope in perception-free velocity mode at μ = 0.5 and 0.6, seeds 0-9:
  reached the top, crossed, roll extremes (paper: within ±0.0533 rad).

Each writes ``<name>.md`` (table, ours vs paper, with the command) and ``<name>.png`` under
``--out``. MPC 100 Hz + WBC 500 Hz in torque mode, as in the paper.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import legowheel_gym  # noqa: E402,F401
from mpc_expert.expert import MPCExpert  # noqa: E402

PAPER_TABLE2 = {"RMS HFE torque (N·m)": 0.831, "max HFE torque (N·m)": 2.938, "RMS KFE torque (N·m)": 3.176,
                "max KFE torque (N·m)": 8.027, "RMS wheel torque (N·m)": 3.088, "max wheel torque (N·m)": 8.533}
PAPER_TABLE3 = {"RMS HFE torque (N·m)": 7.542, "max HFE torque (N·m)": 16.846, "RMS KFE torque (N·m)": 2.354,
                "max KFE torque (N·m)": 7.946, "RMS wheel torque (N·m)": 2.506, "max wheel torque (N·m)": 8.269}
PAPER_TABLE1 = {"roll variation (rad)": 0.0136, "pitch variation (rad)": 0.0132,
                "RMS HFE torque (N·m)": 0.2731, "RMS KFE torque (N·m)": 3.3907}


def drive(speed: float, friction: float, settle_s: float, window_s: float, seed: int = 0,
          yaw_rate: float = 0.0) -> dict[str, np.ndarray]:
    """Drive at ``speed`` (and ``yaw_rate``) with the expert; log the window after ``settle_s``."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0,
                   friction=friction, episode_duration_s=settle_s + window_s + 1)
    u = env.unwrapped
    obs, _ = env.reset(seed=seed)
    u.set_command(speed, yaw_rate)
    expert = MPCExpert(env)
    log = {k: [] for k in ("t", "vx", "wz", "z", "roll", "pitch", "tau", "omega")}
    for k in range(int((settle_s + window_s) * 500)):
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        if terminated:
            raise RuntimeError(f"the expert fell at t = {k / 500:.2f} s")
        if k >= settle_s * 500:
            log["t"].append(k / 500)
            log["vx"].append(info["vx"])
            log["wz"].append(info["wz"])
            log["z"].append(float(u.data.qpos[2]))
            log["roll"].append(info["roll"])
            log["pitch"].append(info["pitch"])
            log["tau"].append(u.data.actuator_force.copy())
            log["omega"].append(u.data.actuator_velocity.copy())
    env.close()
    return {k: np.array(v) for k, v in log.items()}


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def write(out: Path, name: str, title: str, command: str, rows: list[tuple[str, float, float | None]], note: str):
    lines = [f"# {title}", "", f"Command: `{command}`", "", "| metric | ours (simulation) | paper |", "|---|---|---|"]
    for metric, ours, paper in rows:
        lines.append(f"| {metric} | {ours:.4g} | {'' if paper is None else f'{paper:.4g}'} |")
    lines += ["", note, ""]
    (out / f"{name}.md").write_text("\n".join(lines))
    print("\n".join(lines))


def torque_rows(log: dict[str, np.ndarray], paper: dict[str, float]) -> list[tuple[str, float, float | None]]:
    """RMS / max HFE, KFE and wheel torques beside the paper's, and both energy proxies."""
    tau, omega = log["tau"], log["omega"]
    hfe, kfe, wheel = tau[:, 0:8:2], tau[:, 1:8:2], tau[:, 8:12]
    dt = 1 / 500
    ours = {"RMS HFE torque (N·m)": rms(hfe), "max HFE torque (N·m)": float(np.abs(hfe).max()),
            "RMS KFE torque (N·m)": rms(kfe), "max KFE torque (N·m)": float(np.abs(kfe).max()),
            "RMS wheel torque (N·m)": rms(wheel), "max wheel torque (N·m)": float(np.abs(wheel).max())}
    rows = [(k, v, paper[k]) for k, v in ours.items()]
    window = len(tau) * dt
    return rows + [(f"∫Σ|τ| dt over {window:g} s (N·m·s, the paper's proxy)", float(np.abs(tau).sum() * dt), None),
                   (f"∫Σ|τ·ω| dt over {window:g} s (J)", float(np.abs(tau * omega).sum() * dt), None)]


def torque_figure(log: dict[str, np.ndarray], path: Path, title: str, yaw_rate: bool = False) -> None:
    """LF leg and all wheel torques over the window (and the yaw rate above them)."""
    tau = log["tau"]
    fig, ax = plt.subplots(2 + yaw_rate, 1, figsize=(8, 5 + 2 * yaw_rate), sharex=True)
    if yaw_rate:
        ax[0].plot(log["t"], log["wz"])
        ax[0].set_ylabel("yaw rate (rad/s)")
    ax[-2].plot(log["t"], tau[:, 0], label="LF HFE")
    ax[-2].plot(log["t"], tau[:, 1], label="LF KFE")
    ax[-2].legend()
    ax[-2].set_ylabel("torque (N·m)")
    ax[-1].plot(log["t"], tau[:, 8:12])
    ax[-1].set_ylabel("wheel torque (N·m)")
    ax[-1].set_xlabel("time (s)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def table2(out: Path) -> None:
    log = drive(1.0, 0.6, settle_s=3.0, window_s=4.0)
    rows = torque_rows(log, PAPER_TABLE2)
    rows.insert(6, ("mean speed in the window (m/s)", float(log["vx"].mean()), None))
    write(out, "table2_straight_line", "Table 2 (LegoWheel column): straight line at 1 m/s, μ = 0.6",
          "python scripts/reproduce_paper.py --only table2", rows,
          "Ours are well below the paper's: at constant speed on flat, rigid ground nothing in the "
          "simulation resists rolling (no rolling resistance, no drivetrain friction, no floor "
          "irregularity), so the wheels need almost no torque and the legs only carry the weight; "
          "the paper's figures are hardware measurements that include all of these. The HAA "
          "robot's column (and the −52.33 % energy claim) needs the conventional controller (issue #7).")
    torque_figure(log, out / "table2_straight_line.png",
                  "Straight line 1 m/s, μ = 0.6 (paper Fig. 10 / Table 2, LegoWheel)")


def table3(out: Path) -> None:
    log = drive(0.0, 0.6, settle_s=3.0, window_s=4.0, yaw_rate=2.5)
    rows = torque_rows(log, PAPER_TABLE3)
    rows[6:6] = [("mean yaw rate in the window (rad/s)", float(log["wz"].mean()), 2.5),
                 ("yaw rate range in the window (rad/s)", float(np.ptp(log["wz"])), None),
                 ("trunk height range in the window (m)", float(np.ptp(log["z"])), None)]
    write(out, "table3_spot_turn", "Table 3 (LegoWheel column): spot turn at 2.5 rad/s, μ = 0.6",
          "python scripts/reproduce_paper.py --only table3", rows,
          "The expert in `wheel_contact=\"slip\"` (the default on the flat task): the WBC pins the "
          "tangential contact forces to the tires' and drives Eq. (22)'s wheel speeds over the "
          "adapted (1 - s) of Eq. (8) (see `mpc_expert/expert.py`); the window starts 3 s after the "
          "command. As on the hardware, the hip carries the turn: HFE 5.4 N·m RMS against 0.33 "
          "driving straight (Table 2; paper 7.5 against 0.83), because each wheel's longitudinal "
          "tire force (the heading share of a saturated slide, ≈ 0.7 μ F_z ≈ 15 N) acts 0.32 m "
          "below its hip; the wheels need about r times that force (1.2 N·m RMS, paper 2.5). Our "
          "KFE is higher than the paper's (3.9 against 2.4 N·m): the knee lever and masses are our "
          "guesses. The peaks are lower than the paper's: a uniform floor, exact state and no "
          "contact-patch scrub in the point-contact tire. Nearly all of ∫|τ·ω| is the wheels' "
          "slide, dissipated in the tires. The HAA "
          "robot's column (−43.22 % energy claim) needs the conventional controller (issue #7).")
    torque_figure(log, out / "table3_spot_turn.png",
                  "Spot turn 2.5 rad/s, μ = 0.6 (paper Fig. 11 / Table 3, LegoWheel)", yaw_rate=True)


def table1(out: Path) -> None:
    log = drive(0.3, 0.5, settle_s=2.0, window_s=4.0)
    tau = log["tau"]
    ours = {"roll variation (rad)": float(np.ptp(log["roll"])), "pitch variation (rad)": float(np.ptp(log["pitch"])),
            "RMS HFE torque (N·m)": rms(tau[:, 0:8:2]), "RMS KFE torque (N·m)": rms(tau[:, 1:8:2])}
    rows = [(k, v, PAPER_TABLE1[k]) for k, v in ours.items()]
    rows.append(("mean speed in the window (m/s)", float(log["vx"].mean()), None))
    write(out, "table1_leg_standing", "Table 1 (leg standing column): all-stance driving at 0.3 m/s, μ = 0.5",
          "python scripts/reproduce_paper.py --only table1", rows,
          "Roll and pitch barely move in simulation (flat rigid floor, no sensor noise, exact "
          "state); the paper's hardware variation includes estimation noise and floor "
          "irregularities. The HFE torque is close to the paper's; the KFE torque is 40 % lower, "
          "plausibly because our 15.2 kg vehicle and its knee lever are guesses (the paper gives "
          "neither mass nor geometry beyond leg length and wheel size). The leg-swing column needs "
          "the trot gait in closed loop (not yet working).")
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    ax[0].plot(log["t"], log["roll"], label="roll")
    ax[0].plot(log["t"], log["pitch"], label="pitch")
    ax[0].legend()
    ax[0].set_ylabel("rad")
    ax[1].plot(log["t"], tau[:, 0], label="LF HFE")
    ax[1].plot(log["t"], tau[:, 1], label="LF KFE")
    ax[1].legend()
    ax[1].set_ylabel("torque (N·m)")
    ax[1].set_xlabel("time (s)")
    fig.suptitle("All-stance driving at 0.3 m/s (paper Fig. 6 / Table 1, leg standing)")
    fig.tight_layout()
    fig.savefig(out / "table1_leg_standing.png", dpi=100)


def slope_run(friction: float, seed: int) -> dict:
    """One run over the hill; returns what was reached and the roll/pitch traces."""
    env = gym.make("LegoWheel-Slope-v0", control_mode="torque", control_freq=500, obs_noise=0.0,
                   friction=friction)
    u = env.unwrapped
    obs, _ = env.reset(seed=seed)
    expert = MPCExpert(env)
    t, x, z, roll, pitch, done_at, terminated = [], [], [], [], [], None, False
    for k in range(int(u.episode_duration_s * 500)):
        action, _ = expert.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        t.append(k / 500)
        x.append(info["x_position"])
        z.append(float(u.data.qpos[2]))
        roll.append(info["roll"])
        pitch.append(info["pitch"])
        if info["success"] and done_at is None:
            done_at = k / 500
        if terminated or truncated or done_at is not None:
            break
    top = u.terrain.rise_m + 0.25  # trunk well above the top's level: on the plateau
    env.close()
    return {"t": np.array(t), "roll": np.array(roll), "pitch": np.array(pitch), "crossed": done_at is not None,
            "time": done_at, "terminated": bool(terminated), "reached_top": bool(np.max(z) > top)}


def _slope_job(job: tuple[float, int]) -> dict:
    return slope_run(*job)


def fig8(out: Path, seeds: int = 10) -> None:
    """The 25° slope in perception-free velocity mode (ground plane estimated from the wheels)."""
    from concurrent.futures import ProcessPoolExecutor

    rows, curves = [], {}
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_slope_job, [(f, s) for f in (0.5, 0.6) for s in range(seeds)]))
    for i, friction in enumerate((0.5, 0.6)):
        runs = results[i * seeds:(i + 1) * seeds]
        curves[friction] = runs[0]
        rolls = np.concatenate([r["roll"] for r in runs])
        ok = [r for r in runs if r["crossed"]]
        rows += [(f"μ = {friction}: reached the top (of {seeds} seeds)", float(sum(r["reached_top"] for r in runs)), None),
                 (f"μ = {friction}: crossed, no tipping (of {seeds})", float(len(ok)), None),
                 (f"μ = {friction}: mean time to cross (s)", float(np.mean([r["time"] for r in ok])) if ok else float("nan"), None),
                 (f"μ = {friction}: min roll, all runs (rad)", float(rolls.min()), -0.0533),
                 (f"μ = {friction}: max roll, all runs (rad)", float(rolls.max()), 0.0533)]
    write(out, "fig8_slope", f"Fig. 8: the 25° slope (2.2 m up, 2 m level, 2.2 m down), velocity mode, 0.5 m/s, seeds 0-{seeds - 1}",
          "python scripts/reproduce_paper.py --only fig8", rows,
          "Perception-free: the MPC fits a ground plane through the four wheel centres at every "
          "call; its normal-velocity rows, tire frame and friction cones use that plane, and the "
          "WBC uses the measured contact normals. The expert runs with `wheel_contact=\"slip\"` "
          "(its default off the trench and stairs): the WBC pins the tangential contact forces to "
          "the tires' and tracks the plane-parallel reference attitude, height and standing "
          "posture itself. With the rolling contact model and the MPC's predicted attitude "
          "(before 2026-12-12) the roll drifted to 0.19-0.25 rad over the same runs: the plan "
          "levelled the trunk only slowly under the paper's R on joint velocities. Two episodes "
          "at a time on 2 cores.")

    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for friction, r in curves.items():
        ax[0].plot(r["t"], r["roll"], label=f"roll, μ = {friction}, seed 0")
        ax[1].plot(r["t"], r["pitch"], label=f"pitch, μ = {friction}, seed 0")
    ax[0].axhline(0.0533, color="k", ls=":", lw=0.8)
    ax[0].axhline(-0.0533, color="k", ls=":", lw=0.8)
    ax[0].legend()
    ax[1].legend()
    ax[0].set_ylabel("rad")
    ax[1].set_ylabel("rad")
    ax[1].set_xlabel("time (s)")
    fig.suptitle("25° slope, perception-free velocity mode (paper Fig. 8)")
    fig.tight_layout()
    fig.savefig(out / "fig8_slope.png", dpi=100)


EXPERIMENTS = {"table2": table2, "table3": table3, "table1": table1, "fig8": fig8}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/paper"))
    parser.add_argument("--only", nargs="+", choices=sorted(EXPERIMENTS), default=sorted(EXPERIMENTS))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.only:
        EXPERIMENTS[name](args.out)


if __name__ == "__main__":
    main()
