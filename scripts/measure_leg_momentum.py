"""How large is the term the MPC's single rigid body leaves out? Eq. (17)'s ``B J_com u``.

    python scripts/measure_leg_momentum.py [--seconds 4]

The MPC's rotational dynamics (Eq. 2) treat the whole vehicle as one body turning at the
trunk's angular velocity: ``h = I_W(q) omega``. The legs' own motion adds ``A(q) q_dot`` to the
angular momentum about the CoM; Eq. (17) writes it as ``B J_com^omega u``, and the model drops
it. This script runs the expert in MuJoCo (torque mode, 500 Hz, mu = 0.6, seed 0) and reports
the rate of that part, ``d/dt (h - I_W omega)`` with ``h`` MuJoCo's angular momentum about the
CoM (``mj_subtreeVel``), beside the rate of the kept part ``d/dt (I_W omega)``: the trot at
0.3 m/s and the 2.5 rad/s spot turn, after the first half second.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import legowheel_gym  # noqa: E402,F401
from legowheel_gym import robot  # noqa: E402
from mpc_expert.expert import MPCExpert  # noqa: E402
from mpc_expert.modes import ModeSchedule  # noqa: E402


def measure(schedule: ModeSchedule | None, command: tuple[float, float], seconds: float) -> dict:
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0, friction=0.6)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    expert = MPCExpert(env, schedule=schedule)
    legs, rigid = [], []
    for _ in range(int(seconds * 500)):
        u.set_command(*command)
        action, _ = expert.predict(obs)
        obs, _, _, _, _ = env.step(action)
        mujoco.mj_comVel(u.model, u.data)  # cvel of the new state (the step leaves the previous one)
        mujoco.mj_subtreeVel(u.model, u.data)
        I = robot.composite_inertia_world(u.model, u.data, u.trunk_id)
        omega = u.data.xmat[u.trunk_id].reshape(3, 3) @ u.data.qvel[3:6]
        rigid.append(I @ omega)
        legs.append(u.data.subtree_angmom[u.trunk_id] - rigid[-1])
    skip = 250
    rate_legs = np.gradient(np.array(legs), u.dt, axis=0)[skip:]
    rate_rigid = np.gradient(np.array(rigid), u.dt, axis=0)[skip:]
    rms = lambda a: np.sqrt(np.mean(a**2, axis=0)).round(3).tolist()  # noqa: E731
    return {"legs_rms_Nm": rms(rate_legs), "legs_max_Nm": np.abs(rate_legs).max(axis=0).round(3).tolist(),
            "rigid_rms_Nm": rms(rate_rigid)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=4.0)
    args = ap.parse_args()
    cases = {"trot 0.3 m/s": (ModeSchedule.trot(period=1.0, t0=1.0, swing_height=0.1), (0.3, 0.0)),
             "spot turn 2.5 rad/s": (None, (0.0, 2.5))}
    print("| manoeuvre | d/dt(A q_dot), RMS x/y/z (N m) | max | d/dt(I_W omega), RMS |\n|---|---|---|---|")
    for name, (schedule, command) in cases.items():
        r = measure(schedule, command, args.seconds)
        print(f"| {name} | {r['legs_rms_Nm']} | {r['legs_max_Nm']} | {r['rigid_rms_Nm']} |")


if __name__ == "__main__":
    main()
