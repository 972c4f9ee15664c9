"""Time per MPC call in closed loop, flat driving and trot, single thread.

Runs the MPC at 100 Hz (one real-time SQP iteration per call, warm-started from the shifted
previous plan) in closed loop with the MPC's own model as the plant (Algorithm 1's
"PredictState": the first planned input applied for 10 ms), and reports per call: median and
p95 wall time, the ratio to the 10 ms budget of the paper's 100 Hz, iterations, cost and the
max constraint violation (dynamics defects and active equalities), and the speed and yaw
rate reached at the end of the run (the plant is the MPC's model: this is what the plan can
do, not what the simulator does). The baseline measured in
the same run is one mapped casadi evaluation of all derivatives, the floor of an iteration.

    python scripts/bench_mpc.py [--seconds 3] [--horizon 1.0] [--nodes 25]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from mpc_expert.modes import ModeSchedule  # noqa: E402
from mpc_expert.mpc import LegoWheelMPC, standing_state  # noqa: E402
from mpc_expert.problem import LegoWheelOCP  # noqa: E402


def closed_loop(mpc: LegoWheelMPC, x0: np.ndarray, seconds: float, rate_hz: float = 100.0) -> dict:
    dt = 1.0 / rate_hz
    x = x0.copy()
    times, iters, costs, viols = [], [], [], []
    for k in range(int(seconds * rate_hz)):
        t = k * dt
        t0 = time.perf_counter()
        plan = mpc.solve(x, t)
        times.append(time.perf_counter() - t0)
        iters.append(plan.iterations)
        costs.append(plan.cost)
        viols.append(plan.max_constraint_violation)
        x = x + dt * np.asarray(mpc.ocp.xdot(x, plan.u[0])).ravel()
    ms = np.array(times[5:]) * 1e3  # skip the first calls (cold start)
    return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
            "iterations": float(np.mean(iters)), "cost": float(np.median(costs)),
            "max_violation": float(np.max(viols[5:])), "final_vx": float(x[0]), "final_wz": float(x[5]),
            "status": dict(mpc.status_counts)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--horizon", type=float, default=1.0)
    parser.add_argument("--nodes", type=int, default=25)
    args = parser.parse_args()
    ocp = LegoWheelOCP(horizon_s=args.horizon, num_nodes=args.nodes)
    x0 = standing_state(ocp)
    print(f"horizon {args.horizon} s, {args.nodes} nodes ({ocp.dt * 1e3:.0f} ms), 1 SQP iteration per call, 100 Hz")

    flat = LegoWheelMPC(ocp)
    flat.set_command(0.5, 0.3)
    solver = flat.solver
    x_guess, u_guess = solver.x.copy(), solver.u.copy()
    wheel_ref = np.zeros((ocp.num_nodes, 11))
    wheel_ref[:, 10] = 1.0  # ground normal z
    evals = []
    for _ in range(50):
        t0 = time.perf_counter()
        solver._evaluate(np.tile(x0, (ocp.num_nodes + 1, 1)), np.zeros((ocp.num_nodes, 28)), wheel_ref, True)
        evals.append(time.perf_counter() - t0)
    solver.x, solver.u = x_guess, u_guess
    base = float(np.median(evals) * 1e3)
    print(f"baseline: one mapped casadi evaluation of all derivatives: {base:.2f} ms")

    rows = [("flat  vx 0.5 m/s, wz 0.3 rad/s", flat)]
    trot = LegoWheelMPC(ocp, schedule=ModeSchedule.trot(period=0.8, t0=0.2, swing_height=0.1))
    trot.set_command(0.3, 0.0)
    rows.append(("trot  vx 0.3 m/s, 0.8 s period", trot))
    print(f"{'problem':34s} {'median ms':>9s} {'p95 ms':>7s} {'/10 ms':>6s} {'x base':>6s} {'iters':>5s} "
          f"{'cost':>10s} {'max viol':>9s} {'end vx':>6s} {'end wz':>6s}")
    for name, mpc in rows:
        r = closed_loop(mpc, x0, args.seconds)
        print(f"{name:34s} {r['median_ms']:9.2f} {r['p95_ms']:7.2f} {r['median_ms'] / 10:6.2f} "
              f"{r['median_ms'] / base:6.1f} {r['iterations']:5.1f} {r['cost']:10.1f} {r['max_violation']:9.1e} "
              f"{r['final_vx']:6.2f} {r['final_wz']:6.2f}  {r['status']}")


if __name__ == "__main__":
    main()
