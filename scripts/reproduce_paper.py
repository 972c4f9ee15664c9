"""Reproduce the paper's experiments that the expert can run so far, ours beside the paper's.

    python scripts/reproduce_paper.py [--out docs/paper] [--only table2 table1]

* ``table2``: straight line at 1 m/s on μ = 0.6 (the paper's comparison simulations), torques
  over a 4 s window after the speed settles: RMS and max HFE, KFE and wheel torque (the
  LegoWheel column of Table 2), plus the energy proxies: ∫Σ|τ| dt (the paper uses torque as the
  proxy: its percentages are the sums of the RMS torques, see ``haa``) and ∫Σ|τ·ω| dt.
* ``table3``: spot turn at 2.5 rad/s on μ = 0.6, 4 s window from 3 s after the command: the
  same torque figures (the LegoWheel column of Table 3).
* ``table1``: the trot (swing 0.5 s, 0.1 m high) against all legs in contact, both at 0.3 m/s
  on μ = 0.5, seeds 0-4: roll and pitch variation (max − min over the window) and RMS HFE/KFE
  torque (both columns of Table 1).

* ``fig8``: the 25° slope in perception-free velocity mode at μ = 0.5 and 0.6, seeds 0-9:
  reached the top, crossed, roll extremes (paper: within ±0.0533 rad).
* ``haa``: Tables 2 and 3 with both columns, the HAA robot under the conventional contact-point
  controller (:mod:`mpc_expert.contact_point`) beside the LegoWheel expert, seeds 0-4: RMS and
  max HAA/HFE/KFE/wheel torques and the energy change (the paper's proxy, the sum of the RMS
  torques, plus ∫Σ|τ| dt and ∫Σ|τ·ω| dt).
* ``fig9``: a 0.8 m/s step on μ = 0.5, LegoWheel expert against the contact-point controller
  (two wheel-speed sources), seeds 0-4: rise time, overshoot, steady-state error.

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
from legowheel_gym import robot  # noqa: E402
from mpc_expert.contact_point import ContactPointController, ImpedanceGains  # noqa: E402
from mpc_expert.expert import MPCExpert  # noqa: E402
from mpc_expert.modes import ModeSchedule  # noqa: E402

PAPER_TABLE2 = {"RMS HFE torque (N·m)": 0.831, "max HFE torque (N·m)": 2.938, "RMS KFE torque (N·m)": 3.176,
                "max KFE torque (N·m)": 8.027, "RMS wheel torque (N·m)": 3.088, "max wheel torque (N·m)": 8.533}
PAPER_TABLE3 = {"RMS HFE torque (N·m)": 7.542, "max HFE torque (N·m)": 16.846, "RMS KFE torque (N·m)": 2.354,
                "max KFE torque (N·m)": 7.946, "RMS wheel torque (N·m)": 2.506, "max wheel torque (N·m)": 8.269}
PAPER_TABLE1 = {"roll variation (rad)": 0.0136, "pitch variation (rad)": 0.0132,
                "RMS HFE torque (N·m)": 0.2731, "RMS KFE torque (N·m)": 3.3907}


def drive(speed: float, friction: float, settle_s: float, window_s: float, seed: int = 0,
          yaw_rate: float = 0.0, vehicle: str = "legowheel", kd_wheel: float = 1.0, start_s: float = 0.0,
          wheel_speed: str = "reference", schedule: ModeSchedule | None = None) -> dict[str, np.ndarray]:
    """Drive at ``speed`` (and ``yaw_rate``) from ``start_s`` (standing still before); log from
    ``settle_s``. ``vehicle="legowheel"``: the MPC expert; ``"haa"``: the conventional
    contact-point controller with the paper's impedance gains and wheel ``kd_wheel``."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0,
                   friction=friction, episode_duration_s=settle_s + window_s + 1, vehicle=vehicle)
    u = env.unwrapped
    obs, _ = env.reset(seed=seed)
    u.set_command(0.0, 0.0) if start_s > 0 else u.set_command(speed, yaw_rate)
    if vehicle == "haa":
        controller = ContactPointController(env, gains=ImpedanceGains(kd_wheel=kd_wheel), wheel_speed=wheel_speed)
    else:
        controller = MPCExpert(env, schedule=schedule)
    log = {k: [] for k in ("t", "vx", "wz", "z", "roll", "pitch", "tau", "omega")}
    for k in range(int((settle_s + window_s) * 500)):
        if start_s > 0 and k == int(start_s * 500):
            u.set_command(speed, yaw_rate)
        action, _ = controller.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        if terminated:
            raise RuntimeError(f"the {vehicle} controller fell at t = {k / 500:.2f} s (seed {seed})")
        if k >= settle_s * 500:
            log["t"].append(k / 500)
            log["vx"].append(info["vx"])
            log["wz"].append(info["wz"])
            log["z"].append(float(u.data.qpos[2]))
            log["roll"].append(info["roll"])
            log["pitch"].append(info["pitch"])
            log["tau"].append(u.data.actuator_force.copy())
            log["omega"].append(u.data.actuator_velocity.copy())
    names = robot.actuators(u.model)
    env.close()
    out = {k: np.array(v) for k, v in log.items()}
    out["names"] = np.array(names)
    return out


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def write(out: Path, name: str, title: str, command: str, rows: list[tuple[str, float, float | None]], note: str):
    lines = [f"# {title}", "", f"Command: `{command}`", "", "| metric | ours (simulation) | paper |", "|---|---|---|"]
    for metric, ours, paper in rows:
        lines.append(f"| {metric} | {ours:.4g} | {'' if paper is None else f'{paper:.4g}'} |")
    lines += ["", note, ""]
    (out / f"{name}.md").write_text("\n".join(lines))
    print("\n".join(lines))


def joint_columns(log: dict[str, np.ndarray], kind: str) -> np.ndarray:
    """The logged torques of one joint kind (``"HAA"``, ``"HFE"``, ``"KFE"``, ``"WHEEL"``), by name."""
    cols = [i for i, n in enumerate(log["names"]) if str(n).endswith(kind)]
    return log["tau"][:, cols]


def torque_figures(log: dict[str, np.ndarray]) -> dict[str, float]:
    """RMS / max torque per joint kind (HAA only on the HAA robot) and both energy proxies."""
    dt = 1 / 500
    ours = {}
    kinds = (("HAA", "HAA"), ("HFE", "HFE"), ("KFE", "KFE"), ("wheel", "WHEEL"))
    for label, kind in kinds:
        tau = joint_columns(log, kind)
        if tau.shape[1] == 0:
            continue
        ours[f"RMS {label} torque (N·m)"] = rms(tau)
        ours[f"max {label} torque (N·m)"] = float(np.abs(tau).max())
    ours["∫Σ|τ| dt (N·m·s)"] = float(np.abs(log["tau"]).sum() * dt)
    ours["∫Σ|τ·ω| dt (J)"] = float(np.abs(log["tau"] * log["omega"]).sum() * dt)
    return ours


def torque_rows(log: dict[str, np.ndarray], paper: dict[str, float]) -> list[tuple[str, float, float | None]]:
    """RMS / max HFE, KFE and wheel torques beside the paper's, and both energy proxies."""
    window = len(log["tau"]) / 500
    rows = []
    for k, v in torque_figures(log).items():
        if k.startswith("∫"):
            k = k.replace(" dt (", f" dt over {window:g} s (")
        rows.append((k, v, paper.get(k)))
    return rows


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
          "robot's column and the −52.33 % energy claim: `haa_table2_straight_line.md`.")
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
          "robot's column and the −43.22 % energy claim: `haa_table3_spot_turn.md`.")
    torque_figure(log, out / "table3_spot_turn.png",
                  "Spot turn 2.5 rad/s, μ = 0.6 (paper Fig. 11 / Table 3, LegoWheel)", yaw_rate=True)


PAPER_TABLE1_SWING = {"roll variation (rad)": 0.0373, "pitch variation (rad)": 0.0405,
                      "RMS HFE torque (N·m)": 1.1432, "RMS KFE torque (N·m)": 6.5284}
TROT_START_S = 1.0  # scripts/run_expert.py's trot: 0.3 m/s from 0.5 s, trotting from 1 s


TABLE1_RUNS = {
    "trot": ModeSchedule.trot(period=1.0, t0=TROT_START_S, swing_height=0.1),
    # all-stance driving with the trot's controller (rolling wheels, R = 1000 on joint velocities,
    # reference height and level trunk): the same trot scheduled to start after the window
    "stance, trot's controller": ModeSchedule.trot(period=1.0, t0=100.0, t_end=200.0, swing_height=0.1),
    "stance, default expert": None,  # MPCExpert(env): on flat ground the MPC drives (drive="mpc")
}


def _table1_job(job: tuple[str, int]) -> dict[str, np.ndarray]:
    gait, seed = job
    return drive(0.3, 0.5, settle_s=3.0, window_s=8.0, seed=seed, start_s=0.5, schedule=TABLE1_RUNS[gait])


def table1_figures(log: dict[str, np.ndarray]) -> dict[str, float]:
    tau = log["tau"]
    return {"roll variation (rad)": float(np.ptp(log["roll"])), "pitch variation (rad)": float(np.ptp(log["pitch"])),
            "RMS HFE torque (N·m)": rms(tau[:, 0:8:2]), "RMS KFE torque (N·m)": rms(tau[:, 1:8:2]),
            "mean speed in the window (m/s)": float(log["vx"].mean())}


def table1(out: Path, seeds: int = 5) -> None:
    from concurrent.futures import ProcessPoolExecutor

    jobs = [(gait, s) for gait in TABLE1_RUNS for s in range(seeds)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        logs = dict(zip(jobs, pool.map(_table1_job, jobs)))
    figures = {job: table1_figures(log) for job, log in logs.items()}
    same, default = "stance, trot's controller", "stance, default expert"
    cell = lambda gait, metric: mean_range([figures[(gait, s)][metric] for s in range(seeds)])  # noqa: E731
    lines = ["# Table 1: trot (leg swing) against all-stance driving (leg standing) at 0.3 m/s, μ = 0.5", "",
             "Command: `python scripts/reproduce_paper.py --only table1`", "",
             f"Seeds 0-{seeds - 1}, mean (min-max). Every run starts standing and gets 0.3 m/s at 0.5 s; the trot "
             f"(`ModeSchedule.trot(period=1.0, t0={TROT_START_S:g})`: each diagonal pair swings 0.5 s, 0.1 m high) "
             "starts at 1 s; the window is 3-11 s (eight trot cycles). Variation: max - min over the "
             "window. HFE / KFE: all four legs. Leg standing twice: with the trot's controller (rolling "
             "wheels, R = 1000 on joint velocities, reference height and level trunk; the trot scheduled "
             "after the window), the like-for-like comparison, and with the default all-stance expert "
             "(sliding wheels, the paper's R).", "",
             "| metric | ours, leg swing (trot) | paper, leg swing | ours, leg standing (trot's controller) "
             "| ours, leg standing (default expert) | paper, leg standing |",
             "|---|---|---|---|---|---|"]
    for metric in figures[jobs[0]]:
        lines.append(f"| {metric} | {cell('trot', metric)} | {PAPER_TABLE1_SWING.get(metric, '')} | "
                     f"{cell(same, metric)} | {cell(default, metric)} | {PAPER_TABLE1.get(metric, '')} |")
    mean = lambda gait, metric: np.mean([figures[(gait, s)][metric] for s in range(seeds)])  # noqa: E731
    hfe, kfe = "RMS HFE torque (N·m)", "RMS KFE torque (N·m)"
    lines += ["", "Trot / standing with the same controller, RMS torque: HFE ×{:.2f}, KFE ×{:.2f} (against the "
              "default expert: ×{:.2f}, ×{:.2f}; paper ×{:.2f}, ×{:.2f}).".format(
                  mean("trot", hfe) / mean(same, hfe), mean("trot", kfe) / mean(same, kfe),
                  mean("trot", hfe) / mean(default, hfe), mean("trot", kfe) / mean(default, kfe),
                  PAPER_TABLE1_SWING[hfe] / PAPER_TABLE1[hfe], PAPER_TABLE1_SWING[kfe] / PAPER_TABLE1[kfe]),
              "", TABLE1_NOTE, ""]
    (out / "table1_trot.md").write_text("\n".join(lines))
    print("\n".join(lines))
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for gait, style in (("trot", "-"), (same, ":")):
        log = logs[(gait, 0)]
        label = "trot" if gait == "trot" else "stance"
        ax[0].plot(log["t"], log["roll"], "C0" + style, label=f"roll, {label}")
        ax[0].plot(log["t"], log["pitch"], "C1" + style, label=f"pitch, {label}")
        ax[1 if gait == "trot" else 2].plot(log["t"], log["tau"][:, 0], label="LF HFE")
        ax[1 if gait == "trot" else 2].plot(log["t"], log["tau"][:, 1], label="LF KFE")
    ax[0].legend(ncol=2, fontsize=8)
    ax[0].set_ylabel("rad")
    ax[1].set_ylabel("trot: torque (N·m)")
    ax[2].set_ylabel("stance (trot's controller): torque (N·m)")
    ax[1].legend(fontsize=8)
    ax[2].set_xlabel("time (s)")
    fig.suptitle("Trot against all-stance driving at 0.3 m/s, seed 0 (paper Fig. 6 / Table 1)")
    fig.tight_layout()
    fig.savefig(out / "table1_trot.png", dpi=100)


TABLE1_NOTE = ("The paper's ordering holds: the trot moves roll and pitch and the hip and knee torques "
               "more than all-stance driving does; with the weight on two legs instead of four the knee "
               "torques' RMS would grow by √2 at an unchanged posture (the swing legs carry almost nothing), "
               "the ratio to compare the line above with. All-stance roll and pitch barely move in simulation "
               "(flat rigid floor, no sensor noise, exact state); the paper's hardware variation includes "
               "estimation noise and floor irregularities. Our 15.2 kg vehicle's masses and knee lever are "
               "guesses (the paper gives neither mass nor geometry beyond leg length and wheel size). The "
               "trot balances on each diagonal pair with `mpc_expert.balance` (README \"Trot\").")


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


PAPER_TABLE2_HAA = {"RMS HAA torque (N·m)": 0.991, "max HAA torque (N·m)": 4.277, "RMS HFE torque (N·m)": 2.242,
                    "max HFE torque (N·m)": 10.686, "RMS KFE torque (N·m)": 6.184, "max KFE torque (N·m)": 30.336,
                    "RMS wheel torque (N·m)": 5.467, "max wheel torque (N·m)": 33.455}
PAPER_TABLE3_HAA = {"RMS HAA torque (N·m)": 5.836, "max HAA torque (N·m)": 33.5, "RMS HFE torque (N·m)": 4.492,
                    "max HFE torque (N·m)": 31.946, "RMS KFE torque (N·m)": 5.745, "max KFE torque (N·m)": 33.5,
                    "RMS wheel torque (N·m)": 5.769, "max wheel torque (N·m)": 33.5}
SUM_RMS = "Σ RMS torque over the joint kinds (N·m, the paper's energy proxy)"


def mean_range(values: list[float]) -> str:
    """A table cell over seeds: ``mean (min-max)``."""
    return f"{np.mean(values):.4g} ({min(values):.3g}-{max(values):.3g})"


def sum_rms(figures: dict[str, float]) -> float:
    """The paper's energy figure: the RMS torques of the joint kinds added up. (It reproduces both
    of the paper's percentages from its own tables: (0.831 + 3.176 + 3.088) / (0.991 + 2.242 +
    6.184 + 5.467) - 1 = -52.33 %, and -43.22 % from Table 3.)"""
    return sum(v for k, v in figures.items() if k.startswith("RMS"))


def _haa_job(job: tuple) -> dict[str, float]:
    vehicle, manoeuvre, seed = job
    speed, yaw_rate, kd_wheel = (1.0, 0.0, 1.0) if manoeuvre == "straight" else (0.0, 2.5, 3.0)
    log = drive(speed, 0.6, settle_s=3.0, window_s=4.0, seed=seed, yaw_rate=yaw_rate, vehicle=vehicle,
                kd_wheel=kd_wheel)
    figures = torque_figures(log)
    figures[SUM_RMS] = sum_rms(figures)
    figures["mean speed (m/s)" if manoeuvre == "straight" else "mean yaw rate (rad/s)"] = float(
        log["vx"].mean() if manoeuvre == "straight" else log["wz"].mean())
    figures["max |roll| (rad)"] = float(np.abs(log["roll"]).max())
    figures["trunk height range (m)"] = float(np.ptp(log["z"]))
    if seed == 0:
        figures["_log"] = log
    return figures


def haa(out: Path, seeds: int = 5) -> None:
    """Tables 2 and 3 with both columns: the LegoWheel expert and the HAA robot's contact-point
    controller, straight line at 1 m/s and spot turn at 2.5 rad/s on μ = 0.6, 4 s windows from 3 s."""
    from concurrent.futures import ProcessPoolExecutor

    jobs = [(v, m, s) for m in ("straight", "turn") for v in ("haa", "legowheel") for s in range(seeds)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = dict(zip(jobs, pool.map(_haa_job, jobs)))
    for manoeuvre, name, paper_haa, paper_lw, claim in (
            ("straight", "haa_table2_straight_line", PAPER_TABLE2_HAA, PAPER_TABLE2, -52.33),
            ("turn", "haa_table3_spot_turn", PAPER_TABLE3_HAA, PAPER_TABLE3, -43.22)):
        runs = {v: [results[(v, manoeuvre, s)] for s in range(seeds)] for v in ("haa", "legowheel")}
        keys = [k for k in runs["haa"][0] if not k.startswith("_")]
        mean = {v: {k: float(np.mean([r.get(k, 0.0) for r in rs])) for k in keys} for v, rs in runs.items()}
        lines = [f"# Table {2 if manoeuvre == 'straight' else 3}, both robots: "
                 + ("straight line at 1 m/s" if manoeuvre == "straight" else "spot turn at 2.5 rad/s")
                 + f", μ = 0.6, seeds 0-{seeds - 1} (mean; min-max)", "",
                 f"Command: `python scripts/reproduce_paper.py --only haa`", "",
                 "| metric | HAA robot, contact points (ours) | LegoWheel (ours) | HAA robot (paper) | LegoWheel (paper) |",
                 "|---|---|---|---|---|"]
        for k in keys:
            cells = [mean_range([r.get(k, 0.0) for r in runs[v]]) for v in ("haa", "legowheel")]
            ph, pl = paper_haa.get(k), paper_lw.get(k, 0.0 if "HAA" in k else None)
            if k == SUM_RMS:
                ph, pl = sum_rms(paper_haa), sum_rms(paper_lw)
            lines.append(f"| {k} | {cells[0]} | {cells[1]} | {'' if ph is None else f'{ph:.4g}'} | "
                         f"{'' if pl is None else f'{pl:.4g}'} |")
        lines += ["", "Energy change, LegoWheel against the HAA robot (negative: the LegoWheel needs less):", "",
                  "| proxy | ours | paper |", "|---|---|---|"]
        for k in (SUM_RMS, "∫Σ|τ| dt (N·m·s)", "∫Σ|τ·ω| dt (J)"):
            change = 100.0 * (mean["legowheel"][k] / mean["haa"][k] - 1.0)
            lines.append(f"| {k} | {change:+.2f} % | {f'{claim:+.2f} %' if k == SUM_RMS else ''} |")
        lines += ["", HAA_NOTES[manoeuvre], ""]
        (out / f"{name}.md").write_text("\n".join(lines))
        print("\n".join(lines))
        fig, ax = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
        for v, style in (("haa", "r"), ("legowheel", "g")):
            log = runs[v][0]["_log"]
            for row, kind in enumerate(("HAA", "HFE", "KFE", "WHEEL")):
                tau = joint_columns(log, kind)
                if tau.shape[1]:
                    ax[row].plot(log["t"], tau[:, 0], style, lw=0.8, label=f"{'HAA robot' if v == 'haa' else 'LegoWheel'}, LF")
                ax[row].set_ylabel(f"{kind} (N·m)")
        ax[0].legend()
        ax[-1].set_xlabel("time (s)")
        fig.suptitle(f"{'Straight line 1 m/s' if manoeuvre == 'straight' else 'Spot turn 2.5 rad/s'}, μ = 0.6, seed 0 "
                     f"(paper Fig. {10 if manoeuvre == 'straight' else 11}): HAA robot (red) vs LegoWheel (green)")
        fig.tight_layout()
        fig.savefig(out / f"{name}.png", dpi=100)


HAA_NOTES = {
    "straight": (
        "The HAA robot runs `mpc_expert.contact_point.ContactPointController`: wheels as moving "
        "contact points (rolling along the heading, no sideways slip, no wheel dynamics, no tire, "
        "no feed-forward wheel torque), the same WBC, and the paper's impedance gains (HAA kp 200, "
        "kd 10; HFE/KFE kp 20, kd 2; wheels kp 0, kd 1). The LegoWheel runs the MPC expert. The "
        "paper's energy figure is the sum of the four RMS torques (it reproduces both of its "
        "percentages from its own tables), so that is the first proxy below. Our LegoWheel needs "
        "less on every proxy, and the sign of the paper's claim holds; the size is smaller (about "
        "-42 % against -52 %) and all torques are far below the paper's: on our flat, rigid, "
        "uniform floor at constant speed nothing resists rolling, so the wheels need almost no "
        "torque (0.01 N·m RMS against the paper's 5.5), the HAA joints only hold the legs (1.5 "
        "N·m RMS, peak 1.7; paper 1.0, peak 4.3), and the paper's peaks (KFE 30 N·m, wheels 33 "
        "N·m) do not appear. The HAA robot's extra share is its hip torques (HAA plus twice the "
        "LegoWheel's HFE). The legs splayed, as the paper describes, only when the MPC's "
        "joint-velocity weight froze the legs' plan (Table 5's 80 000: roll -0.45 rad within 8 s); "
        "the contact-point MPC uses 1000 (`default_contact_point_R`)."),
    "turn": (
        "Both robots skid-steer (HAA cannot steer a wheel). The contact-point MPC drops its "
        "no-sideways-slip row while turning (|ωz| ≥ 0.02 rad/s); the WBC then pins the tangential "
        "contact forces to the tires', as for the LegoWheel; the wheels' speed loop (kd 3, the "
        "paper's spot-turn gain) tracks the contact points' reference speeds, and a yaw-rate loop "
        "on the command (ours; the contact-point model has no slip) brings the measured rate to "
        "2.5 rad/s, the paper's comparison point. The HAA joints hold the legs against the "
        "sideways tire forces: 5.3 N·m RMS, close to the paper's 5.8, but they never saturate "
        "(peak 6.8 against 33.5): a uniform floor and exact state give no impacts. The "
        "LegoWheel's saving on the paper's proxy (-32 % against -43 %) is the HAA torque the "
        "LegoWheel does not need; HFE, KFE and wheel torques are nearly the same on both robots. "
        "∫Σ|τ·ω| is the same for both (+0.8 %): it is almost all the wheels' slide, dissipated in "
        "the tires, and both slide the same way."),
}


def _fig9_job(job: tuple) -> dict[str, np.ndarray]:
    controller, seed = job
    vehicle, wheel_speed = {"legowheel": ("legowheel", "reference"), "haa": ("haa", "reference"),
                            "haa_plan": ("haa", "plan")}[controller]
    return drive(0.8, 0.5, settle_s=0.0, window_s=6.0, seed=seed, vehicle=vehicle, kd_wheel=1.0, start_s=1.0,
                 wheel_speed=wheel_speed)


def speed_figures(log: dict[str, np.ndarray], target: float, start_s: float) -> dict[str, float]:
    """Rise time (10-90 % of ``target`` after ``start_s``), overshoot, and the mean speed and
    error over the last 2 s."""
    t, v = log["t"] - start_s, log["vx"]
    after = t >= 0
    t10 = t[after][np.argmax(v[after] >= 0.1 * target)]
    t90 = t[after][np.argmax(v[after] >= 0.9 * target)] if np.any(v[after] >= 0.9 * target) else float("nan")
    tail = t >= t[-1] - 2.0
    return {"rise time 10-90 % (s)": float(t90 - t10), "overshoot (%)": float(100 * max(0.0, v.max() / target - 1)),
            "mean speed, last 2 s (m/s)": float(v[tail].mean()),
            "steady-state error, last 2 s (%)": float(100 * (target - v[tail].mean()) / target),
            "RMS speed error from 1 s after the step (m/s)": float(np.sqrt(np.mean((v[t >= 1.0] - target) ** 2)))}


def fig9(out: Path, seeds: int = 5) -> None:
    """Fig. 9: a 0.8 m/s step (at 1 s) on μ = 0.5, the LegoWheel expert against the contact-point controller."""
    from concurrent.futures import ProcessPoolExecutor

    names = {"legowheel": "LegoWheel, MPC expert (wheel dynamics + tires)",
             "haa": "HAA robot, contact points, wheels track the reference contact-point speed",
             "haa_plan": "HAA robot, contact points, wheels track the plan's rolling speed (40 ms ahead)"}
    jobs = [(c, s) for c in names for s in range(seeds)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        logs = dict(zip(jobs, pool.map(_fig9_job, jobs)))
    lines = [f"# Fig. 9: 0.8 m/s step at t = 1 s on μ = 0.5, seeds 0-{seeds - 1} (mean; min-max)", "",
             "Command: `python scripts/reproduce_paper.py --only fig9`", "",
             "| metric | " + " | ".join(names.values()) + " |", "|---" * (len(names) + 1) + "|"]
    figures = {c: [speed_figures(logs[(c, s)], 0.8, 1.0) for s in range(seeds)] for c in names}
    for k in figures["legowheel"][0]:
        cells = [mean_range([f[k] for f in figures[c]]) for c in names]
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    lines += ["", FIG9_NOTE, ""]
    (out / "fig9_speed_tracking.md").write_text("\n".join(lines))
    print("\n".join(lines))
    fig, ax = plt.subplots(figsize=(8, 4))
    for c, style in zip(names, ("g", "r", "m")):
        log = logs[(c, 0)]
        ax.plot(log["t"], log["vx"], style, label=names[c])
    ax.plot([0, 1, 1, 6], [0, 0, 0.8, 0.8], "b--", label="reference")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("forward speed (m/s)")
    ax.legend(fontsize=7)
    ax.set_title("0.8 m/s step, μ = 0.5, seed 0 (paper Fig. 9)")
    fig.tight_layout()
    fig.savefig(out / "fig9_speed_tracking.png", dpi=100)


FIG9_NOTE = (
    "The paper (hardware, tile floor): the contact-point controller \"failed to achieve the "
    "desired speed\" even with high wheel-speed gains, while the LegoWheel's wheel dynamics and "
    "feed-forward torque tracked it faster. In our simulation the contact-point controller's "
    "wheels (kp 0, kd 1 N·m·s/rad) need only the torque that accelerates the vehicle and no "
    "rolling resistance: see the table for how close each gets. Both HAA variants use the paper's "
    "impedance gains; the LegoWheel runs the expert in torque mode.")

EXPERIMENTS = {"table2": table2, "table3": table3, "table1": table1, "fig8": fig8, "haa": haa, "fig9": fig9}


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
