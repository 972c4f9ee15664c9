"""Time per MPC call in closed loop, flat driving, turns and trot, single thread.

Runs the MPC at 100 Hz (one real-time SQP iteration per call, warm-started from the shifted
previous plan) in closed loop with the MPC's own model as the plant (Algorithm 1's
"PredictState": the first planned input applied for 10 ms), and reports per call: median and
p95 wall time (and the median of the thread's CPU time, which other processes on a shared core
inflate less), the ratio to the 10 ms budget of the paper's 100 Hz, iterations, cost and the
max constraint violation (dynamics defects and active equalities), and the speed and yaw
rate reached at the end of the run (the plant is the MPC's model: this is what the plan can
do, not what the simulator does). The baseline measured in the same run is one mapped casadi
evaluation of all derivatives, the floor of an iteration.

``--against REV`` loads the solver of git revision REV (``mpc_expert/solver.py`` at REV, from a
temporary copy; the rest of the code is this tree's) and runs it in the same process, call by
call alternating with this tree's solver on the same inputs: the same state (the plant follows
REV's plan) and the same warm start (REV's previous solution), so that the plans differ only by
what one call of each solver does. It reports both timings and the largest differences between
their plans (states and inputs relative to the plan's largest entry, cost relative, status and
iteration mismatches). With ``--independent`` each solver keeps its own warm start instead: the
trot's closed loop then amplifies rounding differences (1e-14 grew to 1e-4 within 2.5 s with
REV's solver against itself). ``--json PATH`` writes the figures, ``--plans PATH`` the states
fed and every plan (npz).

    python scripts/bench_mpc.py [--seconds 3] [--horizon 1.0] [--nodes 25] [--against REV [--independent]]
                                [--json PATH] [--plans PATH]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from mpc_expert.modes import ModeSchedule  # noqa: E402
from mpc_expert.mpc import LegoWheelMPC, standing_state  # noqa: E402
from mpc_expert.problem import X, LegoWheelOCP  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SKIP = 5  # the first calls are the cold start: not timed


@dataclass
class Problem:
    """A closed-loop run: the schedule and the velocity commands ``(t_from_s, vx, wz)``."""

    key: str  # the run's name in the JSON and npz files
    name: str
    schedule: ModeSchedule | None
    commands: tuple[tuple[float, float, float], ...]

    def command_at(self, t: float) -> tuple[float, float]:
        vx, wz = self.commands[0][1:]
        for t_from, cvx, cwz in self.commands:
            if t >= t_from:
                vx, wz = cvx, cwz
        return vx, wz


PROBLEMS = (
    Problem("flat", "flat  vx 0.5 m/s, wz 0.3 rad/s", None, ((0.0, 0.5, 0.3),)),
    # the reversal re-seeds the plan from the reference (LegoWheelMPC's command-change rule)
    Problem("turns", "turns wz +0.3, -0.3, 0 rad/s, 1 s each", None,
            ((0.0, 0.5, 0.3), (1.0, 0.5, -0.3), (2.0, 0.3, 0.0))),
    Problem("trot", "trot  vx 0.3 m/s, 0.8 s period", ModeSchedule.trot(period=0.8, t0=0.2, swing_height=0.1),
            ((0.0, 0.3, 0.0),)),
)


def solver_at_revision(rev: str):
    """The ``SqpSolver`` class of ``mpc_expert/solver.py`` at git revision ``rev``."""
    source = subprocess.run(["git", "show", f"{rev}:mpc_expert/solver.py"], cwd=REPO, check=True,
                            capture_output=True, text=True).stdout
    folder = Path(tempfile.mkdtemp(prefix="bench_mpc_"))
    path = folder / f"solver_{rev.replace('/', '_')}.py"
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module.SqpSolver


def derivative_baseline_ms(ocp: LegoWheelOCP, x0: np.ndarray) -> float:
    """Median time of one mapped casadi evaluation of all derivatives."""
    solver = LegoWheelMPC(ocp).solver
    wheel_ref = np.zeros((ocp.num_nodes, ocp.n_wheel_ref))
    wheel_ref[:, 10] = 1.0  # ground normal z
    x, u = np.tile(x0, (ocp.num_nodes + 1, 1)), np.zeros((ocp.num_nodes, 28))
    evals = []
    for _ in range(50):
        t0 = time.perf_counter()
        solver.evaluate(x, u, wheel_ref, True)
        evals.append(time.perf_counter() - t0)
    return float(np.median(evals) * 1e3)


class Run:
    """One MPC in the lockstep loop, with its call times and plans."""

    def __init__(self, ocp: LegoWheelOCP, problem: Problem, solver_class=None) -> None:
        self.mpc = LegoWheelMPC(ocp, schedule=problem.schedule)
        if solver_class is not None:
            self.mpc.solver = solver_class(ocp)
        self.times, self.cpu_times, self.plans = [], [], []

    def adopt_warm_start(self, other: "Run") -> None:
        """Start the next call from ``other``'s solution instead of this run's own."""
        mine, theirs = self.mpc.solver, other.mpc.solver
        mine.x, mine.u, mine.has_solution = theirs.x.copy(), theirs.u.copy(), theirs.has_solution

    def call(self, x: np.ndarray, t: float, command: tuple[float, float]):
        self.mpc.set_command(*command)
        start, cpu_start = time.perf_counter(), time.thread_time()
        plan = self.mpc.solve(x, t)
        self.times.append(time.perf_counter() - start)
        self.cpu_times.append(time.thread_time() - cpu_start)
        self.plans.append(plan)
        return plan

    def figures(self, x_end: np.ndarray) -> dict:
        ms = np.array(self.times[SKIP:]) * 1e3
        cpu_ms = np.array(self.cpu_times[SKIP:]) * 1e3
        return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
                "cpu_median_ms": float(np.median(cpu_ms)), "cpu_p95_ms": float(np.percentile(cpu_ms, 95)),
                "iterations": float(np.mean([p.iterations for p in self.plans])),
                "cost": float(np.median([p.cost for p in self.plans])),
                "max_violation": float(np.max([p.max_constraint_violation for p in self.plans[SKIP:]])),
                "final_vx": float(x_end[X.v_x]), "final_wz": float(x_end[X.yaw_rate]),
                "status": dict(self.mpc.status_counts)}


def closed_loop(runs: list[Run], problem: Problem, x0: np.ndarray, seconds: float, shared_warm_start: bool,
                rate_hz: float = 100.0):
    """Every run called on the same states, in alternating order; the plant follows ``runs[0]``,
    and with ``shared_warm_start`` every run starts each call from ``runs[0]``'s solution.
    Returns the states fed, one per call, and the final state."""
    dt = 1.0 / rate_hz
    x = x0.copy()
    states = []
    for k in range(int(seconds * rate_hz)):
        t = k * dt
        states.append(x.copy())
        for r in runs[1:] if shared_warm_start else []:
            r.adopt_warm_start(runs[0])
        order = runs if k % 2 == 0 else runs[::-1]
        plans = {id(r): r.call(x, t, problem.command_at(t)) for r in order}
        x = x + dt * np.asarray(runs[0].mpc.ocp.xdot(x, plans[id(runs[0])].u[0])).ravel()
    return np.array(states), x


def plan_difference(plans: list, reference: list) -> dict:
    """Largest differences of ``plans`` from ``reference`` (same calls): over all calls, and over
    the real-time calls alone (the first call is a cold start of up to 20 iterations)."""
    def rel(a, b):
        return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))
    pairs = list(zip(plans, reference))
    return {"x": max(rel(p.x, q.x) for p, q in pairs), "u": max(rel(p.u, q.u) for p, q in pairs),
            "x_real_time": max(rel(p.x, q.x) for p, q in pairs[1:]),
            "u_real_time": max(rel(p.u, q.u) for p, q in pairs[1:]),
            "cost": max(abs(p.cost - q.cost) / max(abs(q.cost), 1e-300) for p, q in pairs),
            "status_mismatches": sum(p.status != q.status for p, q in pairs),
            "iteration_mismatches": sum(p.iterations != q.iterations for p, q in pairs)}


def plan_arrays(prefix: str, states: np.ndarray, plans: list) -> dict:
    """One run's states and plans as arrays for ``np.savez``."""
    return {f"{prefix}/states": states, f"{prefix}/x": np.array([p.x for p in plans]),
            f"{prefix}/u": np.array([p.u for p in plans]), f"{prefix}/cost": np.array([p.cost for p in plans]),
            f"{prefix}/iterations": np.array([p.iterations for p in plans]),
            f"{prefix}/status": np.array([p.status for p in plans])}


def print_row(name: str, r: dict, base: float) -> None:
    print(f"{name:40s} {r['median_ms']:9.2f} {r['p95_ms']:7.2f} {r['cpu_median_ms']:7.2f} {r['median_ms'] / 10:6.2f} "
          f"{r['median_ms'] / base:6.1f} {r['iterations']:5.1f} {r['cost']:10.1f} {r['max_violation']:9.1e} "
          f"{r['final_vx']:6.2f} {r['final_wz']:6.2f}  {r['status']}")


def run_problem(problem: Problem, ocp: LegoWheelOCP, x0: np.ndarray, args, old_solver, base: float):
    """One problem's closed loop: its figures (with ``--against``, REV's and the plan
    differences too) and its states and plans as arrays."""
    runs = ([Run(ocp, problem, old_solver)] if old_solver else []) + [Run(ocp, problem)]
    states, x_end = closed_loop(runs, problem, x0, args.seconds, shared_warm_start=not args.independent)
    new = runs[-1]
    entry = {"name": problem.name, "this tree": new.figures(x_end)}
    arrays = plan_arrays(f"{problem.key}/this tree", states, new.plans)
    print_row(problem.name, entry["this tree"], base)
    if old_solver:
        entry[args.against] = runs[0].figures(x_end)
        entry["plan_difference"] = plan_difference(new.plans, runs[0].plans)
        arrays.update(plan_arrays(f"{problem.key}/{args.against}", states, runs[0].plans))
        print_row(f"  at {args.against}", entry[args.against], base)
        print(f"  plans, this tree vs {args.against}: {entry['plan_difference']}")
    return entry, arrays


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--horizon", type=float, default=1.0)
    parser.add_argument("--nodes", type=int, default=25)
    parser.add_argument("--against", help="git revision whose solver runs alongside, on the same states")
    parser.add_argument("--independent", action="store_true",
                        help="with --against: each solver keeps its own warm start")
    parser.add_argument("--json", help="write the figures to this JSON file")
    parser.add_argument("--plans", help="write the states fed and every plan to this npz file")
    args = parser.parse_args()
    ocp = LegoWheelOCP(horizon_s=args.horizon, num_nodes=args.nodes)
    x0 = standing_state(ocp)
    old_solver = solver_at_revision(args.against) if args.against else None
    print(f"horizon {args.horizon} s, {args.nodes} nodes ({ocp.dt * 1e3:.0f} ms), 1 SQP iteration per call, 100 Hz")
    base = derivative_baseline_ms(ocp, x0)
    print(f"baseline: one mapped casadi evaluation of all derivatives: {base:.2f} ms")
    print(f"{'problem':40s} {'median ms':>9s} {'p95 ms':>7s} {'cpu ms':>7s} {'/10 ms':>6s} {'x base':>6s} "
          f"{'iters':>5s} {'cost':>10s} {'max viol':>9s} {'end vx':>6s} {'end wz':>6s}")
    report = {"baseline_ms": base, "against": args.against, "shared_warm_start": not args.independent, "problems": {}}
    arrays = {}
    for problem in PROBLEMS:
        report["problems"][problem.key], problem_arrays = run_problem(problem, ocp, x0, args, old_solver, base)
        arrays.update(problem_arrays)
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2))
    if args.plans:
        np.savez_compressed(args.plans, **arrays)


if __name__ == "__main__":
    main()
