"""Drive the LegoWheel with the scripted skid-steer policy through a command sequence on flat ground.

The driver is :class:`legowheel_gym.scripted.SkidSteerDriver` (open-loop Eq. 22); the
schedule includes turns, which the MPC expert cannot do yet. Writes under ``--out``:

* ``demo.mp4``       the drive, rendered headless (``MUJOCO_GL=egl``)
* ``tracking.png``   commanded vs measured forward speed and yaw rate, and wheel slip
* ``metrics.json``   RMS tracking errors, energy, distance, wall time

    python scripts/scripted_drive.py --out runs/scripted [--seconds 12] [--no-video]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import imageio.v2 as imageio  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

import legowheel_gym  # noqa: E402,F401
from legowheel_gym.scripted import SkidSteerDriver  # noqa: E402

# (start time s, vx m/s, wz rad/s): accelerate, cruise, skid-steer turn, reverse, stop
SCHEDULE = [(0.0, 0.0, 0.0), (1.0, 0.8, 0.0), (4.0, 0.5, 1.0), (7.0, 0.0, 1.5), (9.0, -0.4, 0.0), (11.0, 0.0, 0.0)]


def command_at(t: float) -> tuple[float, float]:
    vx = wz = 0.0
    for t0, v, w in SCHEDULE:
        if t >= t0:
            vx, wz = v, w
    return vx, wz


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/scripted"))
    parser.add_argument("--seconds", type=float, default=12.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-video", action="store_true")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    fps = 25
    env = gym.make("LegoWheel-Flat-v0", control_mode="pd", control_freq=50, obs_noise=0.0,
                   episode_duration_s=args.seconds, render_mode=None if args.no_video else "rgb_array",
                   width=480, height=360)
    u = env.unwrapped
    driver = SkidSteerDriver(env)
    obs, info = env.reset(seed=args.seed)
    log = {k: [] for k in ("t", "vx_cmd", "wz_cmd", "vx", "wz", "slip", "energy")}
    frames = []
    wall = time.perf_counter()
    steps = int(args.seconds * u.control_freq)
    for k in tqdm(range(steps), desc="driving", unit="step"):
        t = k / u.control_freq
        u.set_command(*command_at(t))
        obs[u.obs_layout["command"]] = u.command_vector()  # the command just set
        action, _ = driver.predict(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        log["t"].append(t + u.dt)
        log["vx_cmd"].append(info["command"][0])
        log["wz_cmd"].append(info["command"][1])
        log["vx"].append(info["vx"])
        log["wz"].append(info["wz"])
        log["slip"].append(u.tires.slip_ratio.tolist())
        log["energy"].append(info["energy_J"])
        if not args.no_video and k % int(u.control_freq / fps) == 0:
            frames.append(env.render())
        if terminated or truncated:
            break
    wall = time.perf_counter() - wall
    env.close()

    t = np.array(log["t"])
    err_v = np.array(log["vx"]) - np.array(log["vx_cmd"])
    err_w = np.array(log["wz"]) - np.array(log["wz_cmd"])
    metrics = {
        "task": "LegoWheel-Flat-v0",
        "policy": "SkidSteerDriver (scripted, Eq. 22)",
        "simulated_s": float(t[-1]),
        "wall_s": wall,
        "real_time_factor": float(t[-1] / wall),
        "rms_vx_error_m_s": float(np.sqrt(np.mean(err_v**2))),
        "rms_wz_error_rad_s": float(np.sqrt(np.mean(err_w**2))),
        "energy_J": float(log["energy"][-1]),
        "distance_m": float(info["distance_m"]),
        "terminated": bool(terminated),
        "tipped": bool(info["tipped"]),
    }
    (args.out / "metrics.json").write_text(json.dumps(metrics, indent=2))

    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax[0].plot(t, log["vx_cmd"], "k", label="command")
    ax[0].plot(t, log["vx"], "r", label="measured")
    ax[0].set_ylabel("vx (m/s)")
    ax[0].legend(loc="upper right")
    ax[1].plot(t, log["wz_cmd"], "k")
    ax[1].plot(t, log["wz"], "r")
    ax[1].set_ylabel("wz (rad/s)")
    ax[2].plot(t, np.array(log["slip"]), label=["LF", "RF", "LH", "RH"])
    ax[2].set_ylabel("slip ratio s")
    ax[2].set_xlabel("time (s)")
    ax[2].legend(loc="upper right", ncol=4)
    fig.suptitle("LegoWheel-Flat-v0, scripted skid steering (Eq. 22), mu = 0.5")
    fig.tight_layout()
    fig.savefig(args.out / "tracking.png", dpi=100)

    if frames:
        imageio.mimsave(args.out / "demo.mp4", frames, fps=fps, macro_block_size=8)
    print(json.dumps(metrics, indent=2))
    print(f"wrote {args.out}/metrics.json, tracking.png" + ("" if args.no_video else ", demo.mp4"))


if __name__ == "__main__":
    main()
