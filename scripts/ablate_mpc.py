"""Does the MPC carry the motion? Each velocity-mode manoeuvre with the real MPC and with a frozen plan.

    python scripts/ablate_mpc.py [--drive wbc mpc] [--manoeuvres ...] [--seconds-fig4 12] [--workers 2] [--out docs]

The frozen plan (``MPCExpert(env, plan="frozen")``) holds the measured state at every node and
shares gravity equally among the wheels in contact; every other input is zero. If a manoeuvre
is as good with it as with the real MPC, the MPC did not drive it. Manoeuvres (torque mode,
500 Hz, seed 0, no observation noise):

* ``spot_turn``: in place at 2.5 rad/s from t = 1 s, mu = 0.6, 8 s; the mean yaw rate over the
  last 5 s. Degraded: below half the command, or tipped.
* ``fig4``: Fig. 4's random (vx, wz) commands (``scripts/run_expert.py --schedule fig4``);
  RMS errors. Degraded: either RMS error at least 2x.
* ``slope``: ``LegoWheel-Slope-v0``, the whole episode; crossed, max |roll|. Degraded: not
  crossed, or |roll| at least 3x.
* ``trot`` (listed under ``trot``): 0.3 m/s trotting for 8 s on rolling wheels (no drive), the
  MPC's plan balancing it (``BalanceGains(target="plan")``, the default); tipped, max |roll| and
  |pitch|, mean speed. Degraded: tipped, or |roll| or |pitch| at least 3x.
* ``fig9``: a 0.8 m/s step at t = 0.5 s, 3 s; rise time to 90 %. Degraded: no rise, or at least 2x.

* ``trench``, ``stairs`` (trajectory mode, listed under ``trajectory``): the default crossing of
  each task on seeds 0-4 under a correlated motor-torque disturbance (AR(1), 0.1 s; 1 N m on the
  legs, 0.25 N m on the wheels; ``motor_disturbance=`` of the environment); crossings, and on
  seed 0 without the disturbance the CoM's RMS error from the terrain plan. The frozen arm is
  ``plan="frozen_crossing"``: the MPC drives the approach and is frozen while the terrain plan
  is tracked (a plan frozen from the start never drives to the terrain). Degraded: at least 2
  fewer crossings of 5.
* ``trench_wbc_plan``, ``stairs_wbc_plan`` (listed under ``trajectory_wbc_plan``): the same with
  ``track_plan_in_wbc=True``, the WBC tracking the offline plan itself (PD mode's default): does
  the MPC carry the crossing there?

A frozen run that tips is degraded in every manoeuvre (its other figures cover less time).

``--drive``: ``wbc`` (the WBC tracks the velocity reference and pins the tires' current forces;
the MPC supplies the normal forces; the default in PD mode and below 500 Hz), ``mpc`` (the WBC
tracks the MPC's plan: its state, contact forces, wheel torques and feed-forward; the default on
flat ground and the slope at 500 Hz). Writes ``<out>/ablation.json``
(``{drive: {manoeuvre: {"mpc": metrics, "frozen": metrics, "degraded": bool}}}``) and
``<out>/ablation.md``.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import sys
import time
from multiprocessing import Pool
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import legowheel_gym  # noqa: E402
from mpc_expert.expert import MPCExpert  # noqa: E402
from mpc_expert.modes import ModeSchedule  # noqa: E402
from mpc_expert.problem import X  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import run_expert  # noqa: E402

MANOEUVRES = ("spot_turn", "fig4", "slope", "trot", "fig9", "trench", "stairs", "trench_wbc_plan", "stairs_wbc_plan")
CROSSINGS = ("trench", "stairs", "trench_wbc_plan", "stairs_wbc_plan")  # trajectory mode: no drive
WBC_TRACKS_PLAN = "_wbc_plan"  # a crossing with the WBC tracking the offline plan (track_plan_in_wbc=True)
DISTURBANCE = {"legs_Nm": 1.0, "wheels_Nm": 0.25, "time_constant_s": 0.1}
CROSSING_SEEDS = range(5)


def fig4_commands(seconds: float, seed: int) -> list[tuple[float, float, float]]:
    """Fig. 4's piecewise random commands: (start s, vx m/s, wz rad/s), as run_expert.py draws them."""
    return run_expert.schedule("fig4", seconds, seed)


def command_at(segments, t: float) -> tuple[float, float]:
    vx = wz = 0.0
    for t0, v, w in segments:
        if t >= t0:
            vx, wz = v, w
    return vx, wz


def drive_flat(drive: str, plan: str, segments, seconds: float, friction: float = 0.5,
               schedule: ModeSchedule | None = None) -> dict:
    """Run the expert on LegoWheel-Flat-v0 with piecewise commands; the logged time series."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0, friction=friction,
                   episode_duration_s=seconds + 1)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    kw = {} if schedule is not None else {"drive": drive}
    expert = MPCExpert(env, plan=plan, schedule=schedule, **kw)
    log = {k: [] for k in ("t", "vx_cmd", "wz_cmd", "vx", "wz", "roll", "pitch")}
    start, terminated = time.perf_counter(), False
    for k in range(int(seconds * 500)):
        t = k / 500
        u.set_command(*command_at(segments, t))
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        for key, value in (("t", t + u.dt), ("vx_cmd", info["command"][0]), ("wz_cmd", info["command"][1]),
                           ("vx", info["vx"]), ("wz", info["wz"]), ("roll", info["roll"]), ("pitch", info["pitch"])):
            log[key].append(float(value))
        if terminated:
            break
    env.close()
    out = {k: np.array(v) for k, v in log.items()}
    out["terminated"] = bool(terminated)
    out["wall_s"] = time.perf_counter() - start
    out["stats"] = expert.stats()
    return out


def _common(log: dict) -> dict:
    return {"terminated": log["terminated"], "simulated_s": float(log["t"][-1]),
            "max_abs_roll_rad": float(np.max(np.abs(log["roll"]))),
            "max_abs_pitch_rad": float(np.max(np.abs(log["pitch"]))),
            "mpc_median_ms": log["stats"]["mpc_median_ms"], "wbc_failures": log["stats"]["wbc_failures"]}


def spot_turn(drive: str, plan: str, seconds_fig4: float) -> dict:
    log = drive_flat(drive, plan, [(0.0, 0.0, 0.0), (1.0, 0.0, 2.5)], 8.0, friction=0.6)
    hold = log["t"] >= 3.0
    return {**_common(log), "command_rad_s": 2.5,
            "mean_yaw_rate_last_5s_rad_s": float(np.mean(log["wz"][hold])) if hold.any() else float("nan"),
            "yaw_rate_range_last_5s_rad_s": [float(np.min(log["wz"][hold])), float(np.max(log["wz"][hold]))]
            if hold.any() else None}


def fig4(drive: str, plan: str, seconds_fig4: float) -> dict:
    log = drive_flat(drive, plan, fig4_commands(seconds_fig4, 0), seconds_fig4)
    return {**_common(log), "rms_vx_error_m_s": float(np.sqrt(np.mean((log["vx"] - log["vx_cmd"]) ** 2))),
            "rms_wz_error_rad_s": float(np.sqrt(np.mean((log["wz"] - log["wz_cmd"]) ** 2)))}


def trot(drive: str, plan: str, seconds_fig4: float) -> dict:
    schedule = ModeSchedule.trot(period=1.0, t0=1.0, swing_height=0.1)
    log = drive_flat(drive, plan, [(0.0, 0.0, 0.0), (0.5, 0.3, 0.0)], 8.0, schedule=schedule)
    moving = log["t"] >= 3.0
    return {**_common(log), "mean_speed_after_3s_m_s": float(np.mean(log["vx"][moving])) if moving.any() else 0.0}


def fig9(drive: str, plan: str, seconds_fig4: float) -> dict:
    log = drive_flat(drive, plan, [(0.0, 0.0, 0.0), (0.5, 0.8, 0.0)], 3.0)
    after = np.flatnonzero((log["t"] >= 0.5) & (log["vx"] >= 0.9 * 0.8))
    rise = float(log["t"][after[0]] - 0.5) if len(after) else float("nan")
    tail = log["t"] >= 2.0
    return {**_common(log), "rise_time_90pct_s": rise, "mean_speed_last_1s_m_s": float(np.mean(log["vx"][tail]))}


def slope(drive: str, plan: str, seconds_fig4: float) -> dict:
    env = gym.make("LegoWheel-Slope-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    expert = MPCExpert(env, plan=plan, drive=drive)
    roll, terminated, truncated, info = [], False, False, {}
    while not (terminated or truncated):
        action, _ = expert.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        roll.append(float(info["roll"]))
    env.close()
    return {"terminated": bool(terminated), "crossed": bool(info.get("success", False)),
            "x_final_m": float(u.data.qpos[0]), "max_abs_roll_rad": float(np.max(np.abs(roll))),
            "mpc_median_ms": expert.stats()["mpc_median_ms"], "wbc_failures": expert.stats()["wbc_failures"]}


def crossing_episode(task: str, plan: str, seed: int, disturbance: dict | None,
                     wbc_tracks_plan: bool | None = None) -> tuple[bool, float]:
    """One crossing: success, and the CoM's RMS distance from the terrain plan while it is tracked (m)."""
    extra = {} if disturbance is None else {"motor_disturbance": disturbance}
    env = gym.make(legowheel_gym.TASK_IDS[task], control_mode="torque", control_freq=500, obs_noise=0.0, **extra)
    u = env.unwrapped
    obs, _ = env.reset(seed=seed)
    expert = MPCExpert(env, plan="frozen_crossing" if plan == "frozen" else plan, track_plan_in_wbc=wbc_tracks_plan)
    done, info, errors = False, {}, []
    while not done:
        action, _ = expert.predict(obs)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated or bool(info.get("success"))
        if expert.phase == "plan":
            planned = expert.plan_reference.state_at(u.time_s)[X.p]
            errors.append(float(np.linalg.norm(u.data.subtree_com[u.trunk_id] - planned)))
    env.close()
    return bool(info.get("success")), float(np.sqrt(np.mean(np.square(errors)))) if errors else math.nan


def crossing(name: str, plan: str) -> dict:
    """The crossing ``name`` (a task, or a task with :data:`WBC_TRACKS_PLAN`) on
    :data:`CROSSING_SEEDS` under :data:`DISTURBANCE` (how many succeed), and on the first seed
    without it (the CoM's RMS error from the plan, mm)."""
    task, wbc_tracks_plan = name.removesuffix(WBC_TRACKS_PLAN), (True if name.endswith(WBC_TRACKS_PLAN) else None)
    outcomes = [crossing_episode(task, plan, seed, DISTURBANCE, wbc_tracks_plan)[0] for seed in CROSSING_SEEDS]
    nominal_ok, nominal_rms = crossing_episode(task, plan, CROSSING_SEEDS[0], None, wbc_tracks_plan)
    return {"terminated": False, "crossings": int(sum(outcomes)), "episodes": len(outcomes),
            "seeds": list(CROSSING_SEEDS), "disturbance": DISTURBANCE,
            "nominal_crossed": nominal_ok, "nominal_com_rms_error_mm": 1000 * nominal_rms}


RUNNERS = {"spot_turn": spot_turn, "fig4": fig4, "slope": slope, "trot": trot, "fig9": fig9,
           **{name: functools.partial(lambda name, drive, plan, seconds_fig4: crossing(name, plan), name)
              for name in CROSSINGS}}


def degraded(name: str, mpc: dict, frozen: dict) -> bool:
    """Is the frozen plan measurably worse than the MPC? A frozen run that tipped (ended early)
    always is; otherwise the criteria of the module docstring."""
    if frozen["terminated"] and not mpc.get("terminated", False):
        return True
    if name == "spot_turn":
        return frozen["mean_yaw_rate_last_5s_rad_s"] < 0.5 * mpc["command_rad_s"]
    if name == "fig4":
        return (frozen["rms_vx_error_m_s"] >= 2 * mpc["rms_vx_error_m_s"]
                or frozen["rms_wz_error_rad_s"] >= 2 * mpc["rms_wz_error_rad_s"])
    if name == "slope":
        return not frozen["crossed"] or frozen["max_abs_roll_rad"] >= 3 * mpc["max_abs_roll_rad"]
    if name in CROSSINGS:
        return frozen["crossings"] <= mpc["crossings"] - 2
    if name == "trot":
        return (frozen["terminated"] or frozen["max_abs_roll_rad"] >= 3 * mpc["max_abs_roll_rad"]
                or frozen["max_abs_pitch_rad"] >= 3 * mpc["max_abs_pitch_rad"])
    rise_m, rise_f = mpc["rise_time_90pct_s"], frozen["rise_time_90pct_s"]
    return math.isnan(rise_f) or (not math.isnan(rise_m) and rise_f >= 2 * rise_m)


def _job(args):
    name, drive, plan, seconds_fig4 = args
    return name, drive, plan, RUNNERS[name](drive, plan, seconds_fig4)


def jobs(drives, manoeuvres, seconds_fig4):
    """(manoeuvre, drive, plan) runs; the trot rolls its wheels (listed as drive "trot"); the
    crossings are trajectory mode (listed as drive "trajectory", or "trajectory_wbc_plan" with the
    WBC tracking the offline plan)."""
    runs = [(m, d, p, seconds_fig4) for d in drives for m in manoeuvres for p in ("mpc", "frozen")
            if m != "trot" and m not in CROSSINGS]
    runs += [("trot", "trot", p, seconds_fig4) for p in ("mpc", "frozen") if "trot" in manoeuvres]
    return runs + [(m, "trajectory_wbc_plan" if m.endswith(WBC_TRACKS_PLAN) else "trajectory", p, seconds_fig4)
                   for m in manoeuvres if m in CROSSINGS for p in ("mpc", "frozen")]


HEADLINE = {"spot_turn": ("mean_yaw_rate_last_5s_rad_s", "mean yaw rate, last 5 s (rad/s; command 2.5)"),
            "fig4": (("rms_vx_error_m_s", "rms_wz_error_rad_s"), "RMS vx / wz error (m/s, rad/s)"),
            "slope": (("crossed", "max_abs_roll_rad"), "crossed / max abs roll (rad)"),
            "trot": (("max_abs_roll_rad", "max_abs_pitch_rad", "mean_speed_after_3s_m_s"),
                     "max abs roll / pitch (rad), mean speed after 3 s (m/s; command 0.3)"),
            "fig9": ("rise_time_90pct_s", "rise time to 90 % of 0.8 m/s (s)"),
            **{name: (("crossings", "nominal_com_rms_error_mm"), "crossings of 5 under a 1 N m motor disturbance / "
                      "CoM RMS error from the plan, seed 0 undisturbed (mm)") for name in CROSSINGS}}


DRIVES = {"wbc": "`MPCExpert(env, drive=\"wbc\")` (the default in PD mode and below 500 Hz): the WBC tracks the velocity "
                 "reference, pins the tires' current forces and adapts Eq. (8)'s slip online; the MPC (linear "
                 "tire) supplies normal forces.",
          "mpc": "`MPCExpert(env, drive=\"mpc\")` (the default on flat ground and the slope at 500 Hz): the MPC plans the slide (saturating "
                 "tire, steady-turn reference) and the WBC tracks the plan's state, forces, torques and feed-forward.",
          "trot": "The trot (`ModeSchedule.trot`, rolling wheels, no drive): the balance on each diagonal pair "
                  "tracks the MPC plan's lean and lands the swinging wheels where the plan puts them "
                  "(`BalanceGains(target=\"plan\")`, the default; mpc_expert/balance.py).",
          "trajectory": "Trajectory mode on the trench and stairs (`MPCExpert(env)`, the default): the MPC tracks "
                        "the offline plan (the dynamics NLP's solution) from the measured state, each wheel held on "
                        "its path; the WBC tracks the MPC: its predicted state, contact forces, wheel torques and "
                        "feed-forward. The frozen arm (`plan=\"frozen_crossing\"`) is frozen only while the "
                        "terrain plan is tracked; the MPC drives the approach. Seeds 0-4 under a motor-torque "
                        "disturbance, and seed 0 without it.",
          "trajectory_wbc_plan": "The same with `track_plan_in_wbc=True` (the default in PD mode and below 500 Hz): "
                                 "the WBC tracks the offline plan's pose, posture and wheel paths itself, the MPC "
                                 "supplies the forces and wheel torques."}


def _fmt(metrics: dict, keys) -> str:
    """The headline figures; a run that tipped says when (its figures cover only that time)."""
    if metrics.get("terminated") and "simulated_s" in metrics:
        return f"tipped at {metrics['simulated_s']:.2f} s"
    if metrics.get("terminated"):
        return "tipped"
    keys = (keys,) if isinstance(keys, str) else keys
    vals = [metrics[k] for k in keys]
    return " / ".join(str(v) if isinstance(v, (bool, int)) else f"{v:.3f}" for v in vals)


def markdown(results: dict, command: str) -> str:
    lines = ["# Does the MPC carry the motion?", "",
             "Each velocity-mode manoeuvre with the real MPC and with a frozen plan (every node the "
             "measured state, gravity shared by the wheels in contact, all else zero). Torque mode, "
             "500 Hz, seed 0 (the crossings: seeds 0-4).", "", f"Regenerate: `{command}`", ""]
    for drive, rows in results.items():
        lines += [f"## drive = `{drive}`", "", DRIVES[drive], "",
                  "| manoeuvre | metric | MPC | frozen plan | degraded |", "|---|---|---|---|---|"]
        for name, r in rows.items():
            keys, label = HEADLINE[name]
            lines.append(f"| {name} | {label} | {_fmt(r['mpc'], keys)} | {_fmt(r['frozen'], keys)} | "
                         f"{'yes' if r['degraded'] else '**no**'} |")
        lines.append("")
    return "\n".join(lines) + "\n"


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--drive", nargs="+", choices=("wbc", "mpc"), default=["wbc", "mpc"])
    ap.add_argument("--manoeuvres", nargs="+", choices=MANOEUVRES, default=list(MANOEUVRES))
    ap.add_argument("--seconds-fig4", type=float, default=12.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("docs"))
    args = ap.parse_args(argv)
    todo = jobs(args.drive, args.manoeuvres, args.seconds_fig4)
    start = time.perf_counter()
    with Pool(args.workers) as pool:
        done = pool.map(_job, todo, chunksize=1)
    results: dict = {}
    for name, drive, plan, metrics in done:
        results.setdefault(drive, {}).setdefault(name, {})[plan] = metrics
    for rows in results.values():
        for name, r in rows.items():
            r["degraded"] = bool(degraded(name, r["mpc"], r["frozen"]))
    args.out.mkdir(parents=True, exist_ok=True)
    command = ("python scripts/ablate_mpc.py --drive " + " ".join(args.drive) + " --manoeuvres "
               + " ".join(args.manoeuvres) + f" --seconds-fig4 {args.seconds_fig4:g} --out {args.out}")
    (args.out / "ablation.json").write_text(json.dumps(results, indent=2))
    (args.out / "ablation.md").write_text(markdown(results, command))
    print(markdown(results, command))
    print(f"wall time {time.perf_counter() - start:.0f} s")
    return results


if __name__ == "__main__":
    main()
