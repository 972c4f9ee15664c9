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

Each writes ``<name>.md`` (table, ours vs paper, with the command, and notes written from the
measured figures by ``scripts/paper_notes.py``) and ``<name>.png`` under ``--out``. MPC 100 Hz
+ WBC 500 Hz in torque mode, as in the paper; each file says which controller settings ran.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
from dataclasses import asdict
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))  # paper_notes, beside this script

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
from mpc_expert.problem import U  # noqa: E402

import paper_notes as notes  # noqa: E402  (scripts/paper_notes.py: the notes, written from the figures)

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
    out = {k: np.array(v) for k, v in log.items()}
    out["names"] = np.array(names)
    out["controller"] = describe_controller(controller, u)
    out["vehicle"] = vehicle_figures(u)
    env.close()
    return out


def describe_controller(controller, u) -> dict:
    """The settings a controller actually ran with (read off the object, not assumed), for the notes."""
    where = {"env_id": u.spec.id if u.spec is not None else type(u).__name__, "control_mode": u.control_mode,
             "control_freq": float(u.control_freq)}
    if isinstance(controller, ContactPointController):
        return {"kind": "contact_point", "gains": asdict(controller.gains), "wheel_speed": controller.wheel_speed,
                **where}
    R = np.unique(controller.mpc.ocp.R[U.uj])
    return {"kind": "expert", "drive": controller.drive, "wheel_contact": controller.wheel_contact,
            "balance": controller.balance is not None, "anti_slip": controller.anti_slip is not None,
            "balance_target": None if controller.balance is None else controller.balance.gains.target,
            "tire_model": controller.mpc.ocp.tire_model, "R_joint_velocity": float(R[0]) if len(R) == 1 else float("nan"),
            **where}


def vehicle_figures(u) -> dict:
    """The model's figures the notes use: mass, wheel radius, motor limit, the wheel joints' losses."""
    dofs = [int(u.model.joint(j).dofadr[0]) for j in robot.WHEEL_JOINTS]
    return {"mass_kg": u.info.total_mass_kg, "wheel_radius_m": u.info.wheel_radius_m,
            "torque_limit_Nm": u.info.torque_limit_Nm,
            "wheel_damping": float(np.max(u.model.dof_damping[dofs])),
            "wheel_frictionloss": float(np.max(u.model.dof_frictionloss[dofs]))}


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2)))


def write(out: Path, name: str, title: str, command: str, rows: list[tuple[str, float, float | None]], note: str):
    lines = [f"# {title}", "", f"Command: `{command}`", "", "| metric | ours (simulation) | paper |", "|---|---|---|"]
    for metric, ours, paper in rows:
        lines.append(f"| {metric} | {ours:.4g} | {'' if paper is None else f'{paper:.4g}'} |")
    lines += ["", note, ""]
    (out / f"{name}.md").write_text("\n".join(lines))
    print("\n".join(lines))


WHEEL_SHARE = "wheels' share of ∫Σ|τ·ω| dt (%)"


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
    power = np.abs(log["tau"] * log["omega"])
    ours["∫Σ|τ| dt (N·m·s)"] = float(np.abs(log["tau"]).sum() * dt)
    ours["∫Σ|τ·ω| dt (J)"] = float(power.sum() * dt)
    wheels = [i for i, n in enumerate(log["names"]) if str(n).endswith("WHEEL")]
    ours[WHEEL_SHARE] = float(100 * power[:, wheels].sum() / power.sum()) if power.sum() > 0 else 0.0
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


FRICTION_T23 = 0.6  # the paper's comparison simulations
SPOT_TURN_WZ = 2.5
CLAIM_T2, CLAIM_T3 = -52.33, -43.22  # the paper's energy change, LegoWheel against the HAA robot (%)


@functools.lru_cache(maxsize=None)
def straight_line_log() -> dict:
    """Seed 0 at 1 m/s on μ = 0.6, the 4 s window from 3 s (Table 2; Table 3 compares its hip with it)."""
    return drive(1.0, FRICTION_T23, settle_s=3.0, window_s=4.0)


@functools.lru_cache(maxsize=None)
def spot_turn_log() -> dict:
    """Seed 0 turning at 2.5 rad/s on μ = 0.6, the 4 s window from 3 s after the command (Table 3)."""
    return drive(0.0, FRICTION_T23, settle_s=3.0, window_s=4.0, yaw_rate=SPOT_TURN_WZ)


def table2(out: Path) -> None:
    log = straight_line_log()
    rows = torque_rows(log, PAPER_TABLE2)
    rows.insert(6, ("mean speed in the window (m/s)", float(log["vx"].mean()), None))
    note = notes.straight_line_note(torque_figures(log), PAPER_TABLE2, log["vehicle"], log["controller"], CLAIM_T2)
    write(out, "table2_straight_line", "Table 2 (LegoWheel column): straight line at 1 m/s, μ = 0.6",
          "python scripts/reproduce_paper.py --only table2", rows, note)
    torque_figure(log, out / "table2_straight_line.png",
                  "Straight line 1 m/s, μ = 0.6 (paper Fig. 10 / Table 2, LegoWheel)")


def spot_turn_figures(log: dict) -> dict[str, float]:
    """Table 3's torque figures plus the yaw rate and height in the window."""
    return {**torque_figures(log), "mean yaw rate in the window (rad/s)": float(log["wz"].mean()),
            "yaw rate range in the window (rad/s)": float(np.ptp(log["wz"])),
            "trunk height range in the window (m)": float(np.ptp(log["z"]))}


def table3(out: Path) -> None:
    log, straight = spot_turn_log(), straight_line_log()
    figures = spot_turn_figures(log)
    rows = torque_rows(log, PAPER_TABLE3)
    rows[6:6] = [(k, figures[k], SPOT_TURN_WZ if k.startswith("mean yaw") else None)
                 for k in ("mean yaw rate in the window (rad/s)", "yaw rate range in the window (rad/s)",
                           "trunk height range in the window (m)")]
    note = notes.spot_turn_note(figures, torque_figures(straight), PAPER_TABLE3, PAPER_TABLE2, log["vehicle"],
                                log["controller"], FRICTION_T23, SPOT_TURN_WZ, CLAIM_T3)
    write(out, "table3_spot_turn", "Table 3 (LegoWheel column): spot turn at 2.5 rad/s, μ = 0.6",
          "python scripts/reproduce_paper.py --only table3", rows,
          "The window starts 3 s after the command; Table 2's straight line (seed 0) is run for the hip "
          "comparison. " + note)
    torque_figure(log, out / "table3_spot_turn.png",
                  "Spot turn 2.5 rad/s, μ = 0.6 (paper Fig. 11 / Table 3, LegoWheel)", yaw_rate=True)


PAPER_TABLE1_SWING = {"roll variation (rad)": 0.0373, "pitch variation (rad)": 0.0405,
                      "RMS HFE torque (N·m)": 1.1432, "RMS KFE torque (N·m)": 6.5284}
TROT_START_S = 1.0  # scripts/run_expert.py's trot: 0.3 m/s from 0.5 s, trotting from 1 s
TROT_PERIOD_S, TROT_SWING_M = 1.0, 0.1  # the paper's Section 4.4: each pair swings half a period, 0.1 m high
TABLE1_SPEED, TABLE1_FRICTION, TABLE1_COMMAND_S = 0.3, 0.5, 0.5
TABLE1_SETTLE_S, TABLE1_WINDOW_S = 3.0, 8.0


TABLE1_RUNS = {
    "trot": ModeSchedule.trot(period=TROT_PERIOD_S, t0=TROT_START_S, swing_height=TROT_SWING_M),
    # all-stance driving with the trot's controller: the same trot scheduled to start after the window
    "same": ModeSchedule.trot(period=TROT_PERIOD_S, t0=100.0, t_end=200.0, swing_height=TROT_SWING_M),
    "default": None,  # MPCExpert(env) as it comes
}


def _table1_job(job: tuple[str, int]) -> dict[str, np.ndarray]:
    gait, seed = job
    return drive(TABLE1_SPEED, TABLE1_FRICTION, settle_s=TABLE1_SETTLE_S, window_s=TABLE1_WINDOW_S, seed=seed,
                 start_s=TABLE1_COMMAND_S, schedule=TABLE1_RUNS[gait])


def table1_figures(log: dict[str, np.ndarray]) -> dict[str, float]:
    tau = log["tau"]
    return {"roll variation (rad)": float(np.ptp(log["roll"])), "pitch variation (rad)": float(np.ptp(log["pitch"])),
            "RMS HFE torque (N·m)": rms(tau[:, 0:8:2]), "RMS KFE torque (N·m)": rms(tau[:, 1:8:2]),
            "mean speed in the window (m/s)": float(log["vx"].mean())}


def table1_header(seeds: int, controllers: dict[str, dict]) -> str:
    """How Table 1's runs are set up, from the constants and the controllers that ran."""
    return (f"Seeds 0-{seeds - 1}, mean (min-max). Every run starts standing and gets {TABLE1_SPEED:g} m/s at "
            f"{TABLE1_COMMAND_S:g} s; the trot (`ModeSchedule.trot(period={TROT_PERIOD_S:g}, t0={TROT_START_S:g})`: "
            f"each diagonal pair swings {TROT_PERIOD_S / 2:g} s, {TROT_SWING_M:g} m high) starts at {TROT_START_S:g} s; "
            f"the window is {TABLE1_SETTLE_S:g}-{TABLE1_SETTLE_S + TABLE1_WINDOW_S:g} s "
            f"({TABLE1_WINDOW_S / TROT_PERIOD_S:g} trot cycles). Variation: max - min over the window. HFE / KFE: all "
            f"four legs. Leg standing twice: with the trot's controller (the like-for-like comparison) and with "
            f"the default all-stance expert. " + notes.table1_runs_sentence(controllers))


def table1_lines(cells: dict[str, dict[str, str]]) -> list[str]:
    """The table: ours in three runs, the paper's two columns."""
    lines = ["| metric | ours, leg swing (trot) | paper, leg swing | ours, leg standing (trot's controller) "
             "| ours, leg standing (default expert) | paper, leg standing |",
             "|---|---|---|---|---|---|"]
    for metric in cells["trot"]:
        lines.append(f"| {metric} | {cells['trot'][metric]} | {PAPER_TABLE1_SWING.get(metric, '')} | "
                     f"{cells['same'][metric]} | {cells['default'][metric]} | {PAPER_TABLE1.get(metric, '')} |")
    return lines


def table1_ratios(means: dict[str, dict[str, float]]) -> str:
    """The trot's RMS torques over all-stance driving's, ours (both stance runs) and the paper's."""
    hfe, kfe = "RMS HFE torque (N·m)", "RMS KFE torque (N·m)"
    r = lambda a, b, m: means[a][m] / means[b][m]  # noqa: E731
    return ("Trot / standing with the same controller, RMS torque: HFE ×{:.2f}, KFE ×{:.2f} (against the default "
            "expert: ×{:.2f}, ×{:.2f}; paper ×{:.2f}, ×{:.2f}).").format(
        r("trot", "same", hfe), r("trot", "same", kfe), r("trot", "default", hfe), r("trot", "default", kfe),
        PAPER_TABLE1_SWING[hfe] / PAPER_TABLE1[hfe], PAPER_TABLE1_SWING[kfe] / PAPER_TABLE1[kfe])


def table1_plot(logs: dict, path: Path) -> None:
    """Roll, pitch and LF leg torques of seed 0, trot against stance with the trot's controller."""
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for gait, style in (("trot", "-"), ("same", ":")):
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
    fig.savefig(path, dpi=100)


def table1(out: Path, seeds: int = 5) -> None:
    from concurrent.futures import ProcessPoolExecutor

    jobs = [(gait, s) for gait in TABLE1_RUNS for s in range(seeds)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        logs = dict(zip(jobs, pool.map(_table1_job, jobs)))
    per_seed = {gait: [table1_figures(logs[(gait, s)]) for s in range(seeds)] for gait in TABLE1_RUNS}
    metrics = list(per_seed["trot"][0])
    cells = {g: {m: mean_range([f[m] for f in fs]) for m in metrics} for g, fs in per_seed.items()}
    means = {g: {m: float(np.mean([f[m] for f in fs])) for m in metrics} for g, fs in per_seed.items()}
    controllers = {gait: logs[(gait, 0)]["controller"] for gait in TABLE1_RUNS}
    note = notes.trot_note(means, PAPER_TABLE1_SWING, PAPER_TABLE1, logs[("trot", 0)]["vehicle"], controllers)
    lines = [f"# Table 1: trot (leg swing) against all-stance driving (leg standing) at {TABLE1_SPEED:g} m/s, "
             f"μ = {TABLE1_FRICTION:g}", "", "Command: `python scripts/reproduce_paper.py --only table1`", "",
             table1_header(seeds, controllers), "", *table1_lines(cells), "", table1_ratios(means), "", note, ""]
    (out / "table1_trot.md").write_text("\n".join(lines))
    print("\n".join(lines))
    table1_plot(logs, out / "table1_trot.png")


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
    controller = describe_controller(expert, u)
    env.close()
    return {"t": np.array(t), "roll": np.array(roll), "pitch": np.array(pitch), "crossed": done_at is not None,
            "time": done_at, "terminated": bool(terminated), "reached_top": bool(np.max(z) > top),
            "controller": controller}


def _slope_job(job: tuple[float, int]) -> dict:
    return slope_run(*job)


PAPER_ROLL_BOUND = 0.0533  # rad: the paper's Fig. 8, roll within ±0.0533
SLOPE_FRICTIONS = (0.5, 0.6)


def slope_rows(friction: float, runs: list[dict]) -> list[tuple[str, float, float | None]]:
    """One friction's rows of the Fig. 8 table."""
    seeds = len(runs)
    rolls = np.concatenate([r["roll"] for r in runs])
    ok = [r for r in runs if r["crossed"]]
    return [(f"μ = {friction}: reached the top (of {seeds} seeds)", float(sum(r["reached_top"] for r in runs)), None),
            (f"μ = {friction}: crossed, no tipping (of {seeds})", float(len(ok)), None),
            (f"μ = {friction}: mean time to cross (s)", float(np.mean([r["time"] for r in ok])) if ok else float("nan"),
             None),
            (f"μ = {friction}: min roll, all runs (rad)", float(rolls.min()), -PAPER_ROLL_BOUND),
            (f"μ = {friction}: max roll, all runs (rad)", float(rolls.max()), PAPER_ROLL_BOUND)]


def slope_summary(runs: list[dict]) -> dict:
    """What the Fig. 8 note needs of one friction's runs."""
    worst = [float(np.abs(r["roll"]).max()) for r in runs]
    return {"seeds": len(runs), "crossed": sum(r["crossed"] for r in runs), "max_abs_roll": max(worst),
            "beyond": sum(w > PAPER_ROLL_BOUND for w in worst)}


def slope_plot(curves: dict[float, dict], path: Path) -> None:
    """Roll and pitch of seed 0 at each friction, with the paper's roll bound."""
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for friction, r in curves.items():
        ax[0].plot(r["t"], r["roll"], label=f"roll, μ = {friction}, seed 0")
        ax[1].plot(r["t"], r["pitch"], label=f"pitch, μ = {friction}, seed 0")
    ax[0].axhline(PAPER_ROLL_BOUND, color="k", ls=":", lw=0.8)
    ax[0].axhline(-PAPER_ROLL_BOUND, color="k", ls=":", lw=0.8)
    ax[0].legend()
    ax[1].legend()
    ax[0].set_ylabel("rad")
    ax[1].set_ylabel("rad")
    ax[1].set_xlabel("time (s)")
    fig.suptitle("25° slope, perception-free velocity mode (paper Fig. 8)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def fig8(out: Path, seeds: int = 10) -> None:
    """The 25° slope in perception-free velocity mode (ground plane estimated from the wheels)."""
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_slope_job, [(f, s) for f in SLOPE_FRICTIONS for s in range(seeds)]))
    by_friction = {f: results[i * seeds:(i + 1) * seeds] for i, f in enumerate(SLOPE_FRICTIONS)}
    rows = [row for f, runs in by_friction.items() for row in slope_rows(f, runs)]
    note = notes.slope_note({f: slope_summary(runs) for f, runs in by_friction.items()}, PAPER_ROLL_BOUND,
                            results[0]["controller"])
    write(out, "fig8_slope", f"Fig. 8: the 25° slope (2.2 m up, 2 m level, 2.2 m down), velocity mode, 0.5 m/s, "
          f"seeds 0-{seeds - 1}", "python scripts/reproduce_paper.py --only fig8", rows,
          note + " Two episodes at a time on 2 cores.")
    slope_plot({f: runs[0] for f, runs in by_friction.items()}, out / "fig8_slope.png")


PAPER_TABLE2_HAA = {"RMS HAA torque (N·m)": 0.991, "max HAA torque (N·m)": 4.277, "RMS HFE torque (N·m)": 2.242,
                    "max HFE torque (N·m)": 10.686, "RMS KFE torque (N·m)": 6.184, "max KFE torque (N·m)": 30.336,
                    "RMS wheel torque (N·m)": 5.467, "max wheel torque (N·m)": 33.455}
PAPER_TABLE3_HAA = {"RMS HAA torque (N·m)": 5.836, "max HAA torque (N·m)": 33.5, "RMS HFE torque (N·m)": 4.492,
                    "max HFE torque (N·m)": 31.946, "RMS KFE torque (N·m)": 5.745, "max KFE torque (N·m)": 33.5,
                    "RMS wheel torque (N·m)": 5.769, "max wheel torque (N·m)": 33.5}
SUM_RMS = "Σ RMS torque over the joint kinds (N·m, the paper's energy proxy)"


def mean_range(values: list[float]) -> str:
    """A table cell over seeds: ``mean (min-max)``."""
    dash = " to " if min(values) < 0 else "-"
    return f"{np.mean(values):.4g} ({min(values):.3g}{dash}{max(values):.3g})"


def sum_rms(figures: dict[str, float]) -> float:
    """The paper's energy figure: the RMS torques of the joint kinds added up. (It reproduces both
    of the paper's percentages from its own tables: (0.831 + 3.176 + 3.088) / (0.991 + 2.242 +
    6.184 + 5.467) - 1 = -52.33 %, and -43.22 % from Table 3.)"""
    return sum(v for k, v in figures.items() if k.startswith("RMS"))


ENERGY_PROXIES = (SUM_RMS, "∫Σ|τ| dt (N·m·s)", "∫Σ|τ·ω| dt (J)")
HAA_MANOEUVRES = {  # name, file, the paper's columns (HAA robot, LegoWheel), the paper's energy change
    "straight": ("haa_table2_straight_line", PAPER_TABLE2_HAA, PAPER_TABLE2, CLAIM_T2),
    "turn": ("haa_table3_spot_turn", PAPER_TABLE3_HAA, PAPER_TABLE3, CLAIM_T3),
}


def _haa_job(job: tuple) -> dict[str, float]:
    vehicle, manoeuvre, seed = job
    speed, yaw_rate, kd_wheel = (1.0, 0.0, 1.0) if manoeuvre == "straight" else (0.0, SPOT_TURN_WZ, 3.0)
    log = drive(speed, FRICTION_T23, settle_s=3.0, window_s=4.0, seed=seed, yaw_rate=yaw_rate, vehicle=vehicle,
                kd_wheel=kd_wheel)
    figures = torque_figures(log)
    figures[SUM_RMS] = sum_rms(figures)
    figures["mean speed (m/s)" if manoeuvre == "straight" else "mean yaw rate (rad/s)"] = float(
        log["vx"].mean() if manoeuvre == "straight" else log["wz"].mean())
    figures["max |roll| (rad)"] = float(np.abs(log["roll"]).max())
    figures["trunk height range (m)"] = float(np.ptp(log["z"]))
    figures["_controller"], figures["_vehicle"] = log["controller"], log["vehicle"]
    if seed == 0:
        figures["_log"] = log
    return figures


def haa_table_lines(runs: dict[str, list[dict]], keys: list[str], paper_haa: dict, paper_lw: dict) -> list[str]:
    """Both robots' figures (mean; min-max over seeds) beside the paper's two columns."""
    lines = ["| metric | HAA robot, contact points (ours) | LegoWheel (ours) | HAA robot (paper) | LegoWheel (paper) |",
             "|---|---|---|---|---|"]
    for k in keys:
        cells = [mean_range([r.get(k, 0.0) for r in runs[v]]) for v in ("haa", "legowheel")]
        ph, pl = paper_haa.get(k), paper_lw.get(k, 0.0 if "HAA" in k else None)
        if k == SUM_RMS:
            ph, pl = sum_rms(paper_haa), sum_rms(paper_lw)
        lines.append(f"| {k} | {cells[0]} | {cells[1]} | {'' if ph is None else f'{ph:.4g}'} | "
                     f"{'' if pl is None else f'{pl:.4g}'} |")
    return lines


def energy_changes(mean: dict[str, dict[str, float]]) -> dict[str, float]:
    """The LegoWheel's energy change against the HAA robot (%) on each proxy."""
    return {k: 100.0 * (mean["legowheel"][k] / mean["haa"][k] - 1.0) for k in ENERGY_PROXIES}


def energy_lines(changes: dict[str, float], claim: float) -> list[str]:
    lines = ["Energy change, LegoWheel against the HAA robot (negative: the LegoWheel needs less):", "",
             "| proxy | ours | paper |", "|---|---|---|"]
    for k, change in changes.items():
        lines.append(f"| {k} | {change:+.2f} % | {f'{claim:+.2f} %' if k == SUM_RMS else ''} |")
    return lines


def haa_plot(runs: dict[str, list[dict]], manoeuvre: str, path: Path) -> None:
    """LF joint torques of seed 0 by joint kind, HAA robot against LegoWheel."""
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
    fig.savefig(path, dpi=100)


def haa_manoeuvre(out: Path, manoeuvre: str, runs: dict[str, list[dict]]) -> None:
    """One manoeuvre's file: both robots' table, the energy change and the note, and its plot."""
    name, paper_haa, paper_lw, claim = HAA_MANOEUVRES[manoeuvre]
    seeds = len(runs["haa"])
    keys = [k for k in runs["haa"][0] if not k.startswith("_")]
    mean = {v: {k: float(np.mean([r.get(k, 0.0) for r in rs])) for k in keys} for v, rs in runs.items()}
    changes = energy_changes(mean)
    controllers = {v: rs[0]["_controller"] for v, rs in runs.items()}
    note = notes.haa_note(manoeuvre, mean["haa"], mean["legowheel"], paper_haa, paper_lw, changes, claim,
                          runs["legowheel"][0]["_vehicle"], controllers, SUM_RMS)
    lines = [f"# Table {2 if manoeuvre == 'straight' else 3}, both robots: "
             + ("straight line at 1 m/s" if manoeuvre == "straight" else "spot turn at 2.5 rad/s")
             + f", μ = 0.6, seeds 0-{seeds - 1} (mean; min-max)", "",
             "Command: `python scripts/reproduce_paper.py --only haa`", "",
             *haa_table_lines(runs, keys, paper_haa, paper_lw), "", *energy_lines(changes, claim), "", note, ""]
    (out / f"{name}.md").write_text("\n".join(lines))
    print("\n".join(lines))
    haa_plot(runs, manoeuvre, out / f"{name}.png")


def haa(out: Path, seeds: int = 5) -> None:
    """Tables 2 and 3 with both columns: the LegoWheel expert and the HAA robot's contact-point
    controller, straight line at 1 m/s and spot turn at 2.5 rad/s on μ = 0.6, 4 s windows from 3 s."""
    from concurrent.futures import ProcessPoolExecutor

    jobs = [(v, m, s) for m in HAA_MANOEUVRES for v in ("haa", "legowheel") for s in range(seeds)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = dict(zip(jobs, pool.map(_haa_job, jobs)))
    for manoeuvre in HAA_MANOEUVRES:
        haa_manoeuvre(out, manoeuvre, {v: [results[(v, manoeuvre, s)] for s in range(seeds)]
                                       for v in ("haa", "legowheel")})


FIG9_RUNS = {  # key: (column title, short name in the notes)
    "legowheel": ("LegoWheel, MPC expert (wheel dynamics + tires)", "LegoWheel"),
    "haa": ("HAA robot, contact points, wheels track the reference contact-point speed",
            "contact points tracking the reference speed"),
    "haa_plan": ("HAA robot, contact points, wheels track the plan's rolling speed (40 ms ahead)",
                 "contact points tracking the plan's rolling speed"),
}
FIG9_SPEED, FIG9_STEP_S, FIG9_KD_WHEEL = 0.8, 1.0, 1.0


def _fig9_job(job: tuple) -> dict[str, np.ndarray]:
    controller, seed = job
    vehicle, wheel_speed = {"legowheel": ("legowheel", "reference"), "haa": ("haa", "reference"),
                            "haa_plan": ("haa", "plan")}[controller]
    return drive(FIG9_SPEED, 0.5, settle_s=0.0, window_s=6.0, seed=seed, vehicle=vehicle, kd_wheel=FIG9_KD_WHEEL,
                 start_s=FIG9_STEP_S, wheel_speed=wheel_speed)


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


def fig9_note(figures: dict[str, list[dict]], logs: dict) -> str:
    """The Fig. 9 note from the seed means, by the runs' short names."""
    short = {c: FIG9_RUNS[c][1] for c in figures}
    means = {short[c]: {k: float(np.mean([f[k] for f in fs])) for k in fs[0]} for c, fs in figures.items()}
    controllers = {short[c]: logs[(c, 0)]["controller"] for c in figures}
    return notes.fig9_note(means, short["legowheel"], FIG9_KD_WHEEL, controllers)


def fig9_plot(logs: dict, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(8, 4))
    for c, style in zip(FIG9_RUNS, ("g", "r", "m")):
        log = logs[(c, 0)]
        ax.plot(log["t"], log["vx"], style, label=FIG9_RUNS[c][0])
    ax.plot([0, FIG9_STEP_S, FIG9_STEP_S, 6], [0, 0, FIG9_SPEED, FIG9_SPEED], "b--", label="reference")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("forward speed (m/s)")
    ax.legend(fontsize=7)
    ax.set_title("0.8 m/s step, μ = 0.5, seed 0 (paper Fig. 9)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def fig9(out: Path, seeds: int = 5) -> None:
    """Fig. 9: a 0.8 m/s step (at 1 s) on μ = 0.5, the LegoWheel expert against the contact-point controller."""
    from concurrent.futures import ProcessPoolExecutor

    jobs = [(c, s) for c in FIG9_RUNS for s in range(seeds)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        logs = dict(zip(jobs, pool.map(_fig9_job, jobs)))
    lines = [f"# Fig. 9: 0.8 m/s step at t = 1 s on μ = 0.5, seeds 0-{seeds - 1} (mean; min-max)", "",
             "Command: `python scripts/reproduce_paper.py --only fig9`", "",
             "| metric | " + " | ".join(title for title, _ in FIG9_RUNS.values()) + " |",
             "|---" * (len(FIG9_RUNS) + 1) + "|"]
    figures = {c: [speed_figures(logs[(c, s)], FIG9_SPEED, FIG9_STEP_S) for s in range(seeds)] for c in FIG9_RUNS}
    for k in figures["legowheel"][0]:
        cells = [mean_range([f[k] for f in figures[c]]) for c in FIG9_RUNS]
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    lines += ["", fig9_note(figures, logs), ""]
    (out / "fig9_speed_tracking.md").write_text("\n".join(lines))
    print("\n".join(lines))
    fig9_plot(logs, out / "fig9_speed_tracking.png")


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
