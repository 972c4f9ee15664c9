"""Multiple-shooting SQP for the switched-system OCP, OCS2's shape (paper Algorithm 1).

Per iteration: linearise dynamics, equalities and inequalities at every node (one mapped
casadi call); eliminate the active state-input equalities by projection onto the null space
of their input Jacobian (``u = Kc dx + kc + N dv``, exact for the linearisation); add the
relaxed-barrier penalties of the inequalities to the cost (Gauss-Newton Hessians); solve the
remaining unconstrained LQ problem with one Riccati recursion; roll the linear feedback
forward; accept a step length by a backtracking line search on
``cost + rho * (|defects|_1 + |equalities|_1)``, ``rho`` at least twice the largest costate. No QP solver in the loop.

In closed loop (:meth:`SqpSolver.solve` with ``max_iterations=1``) this is a real-time
iteration warm-started from the previous, shifted solution; offline, iterate to convergence.
A solve never raises on numerical trouble: it returns the best plan seen with a status.

The LQ step (stage expansion, projection, Riccati recursion, rollout), the line search's
cost and the barriers are compiled (:mod:`mpc_expert.solver_kernels`), node by node, on the node
derivatives as casadi writes them; what stays in numpy here is per solve, not per node.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np

from mpc_expert.modes import ModeSchedule
from mpc_expert.problem import NU, NX, WHEEL_REF_HEIGHTS, LegoWheelOCP
from mpc_expert.solver_kernels import interpolate_rows, lq_step, tracking_cost_and_violations

__all__ = ["SolveStatus", "Plan", "SqpSolver", "interp_rows"]

_FLAG_BITS = np.array([1.0, 2.0, 4.0, 8.0])  # contact flags (4) -> a number naming the pattern


def interp_rows(t_new: np.ndarray, t: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Row-wise linear interpolation of ``rows`` (len(t) x n) at ``t_new``, clamped at the ends
    (compiled: numpy's dozen small-array calls took 40 us for one row)."""
    return interpolate_rows(np.asarray(t_new, dtype=float), np.asarray(t, dtype=float), np.asarray(rows, dtype=float))


class SolveStatus:
    """Outcome of a solve."""

    CONVERGED = "converged"
    MAX_ITERATIONS = "max_iterations"
    LINE_SEARCH_FAILED = "line_search_failed"
    NUMERICAL_ERROR = "numerical_error"


@dataclass
class Plan:
    """A solution: node times (N+1), states (N+1 x 24), inputs (N x 28), contact flags (N x 4),
    and solver figures."""

    times: np.ndarray
    x: np.ndarray
    u: np.ndarray
    stance: np.ndarray
    status: str = SolveStatus.MAX_ITERATIONS
    iterations: int = 0
    cost: float = float("nan")
    max_dynamics_violation: float = float("nan")
    max_equality_violation: float = float("nan")
    min_inequality: float = float("nan")
    history: list = field(default_factory=list)

    @property
    def max_constraint_violation(self) -> float:
        """Largest dynamics defect or active-equality residual."""
        return max(self.max_dynamics_violation, self.max_equality_violation)

    def interval_at(self, t: float) -> int:
        """The node interval ``k`` (``times[k] <= t < times[k + 1]``) holding time ``t``, the first
        or last one outside the horizon."""
        return min(max(bisect.bisect_right(self.times, t) - 1, 0), len(self.times) - 2)

    def input_at(self, t: float) -> np.ndarray:
        """Zero-order-hold input at time ``t``."""
        return self.u[self.interval_at(t)]

    def state_at(self, t: float) -> np.ndarray:
        """Linearly interpolated state at time ``t`` (held at the ends)."""
        return interpolate_rows(np.array([t]), self.times, self.x)[0]


class _Evaluator:
    """Zero-copy evaluation of a mapped casadi function into preallocated numpy arrays.

    casadi stores matrices column-major: an ``n x (m N)`` output lands in a C-order
    ``(N m, n)`` array whose block ``k`` is node ``k``'s matrix transposed.
    """

    def __init__(self, fun, N: int, out_rows: list[int], out_cols: list[int], in_sizes=(NX, NU, WHEEL_REF_HEIGHTS)) -> None:
        self.buf, self.run = fun.buffer()
        self.N = N
        self.inputs = [np.zeros((N, n)) for n in in_sizes]
        self.outputs = [np.zeros((N * c, r)) for r, c in zip(out_rows, out_cols)]
        for i, a in enumerate(self.inputs):
            self.buf.set_arg(i, memoryview(a))
        for j, a in enumerate(self.outputs):
            self.buf.set_res(j, memoryview(a))
        # node-major views of the outputs: vectors (N, n), matrices (N, cols, rows), transposed
        self.blocks = [a if c == 1 else a.reshape(N, c, r) for a, r, c in zip(self.outputs, out_rows, out_cols)]

    def evaluate(self, *args: np.ndarray) -> list[np.ndarray]:
        """Evaluate and return :attr:`blocks`, views that the next evaluation overwrites."""
        for buffer, a in zip(self.inputs, args):
            buffer[:] = a
        self.run()
        return self.blocks

    def __call__(self, x: np.ndarray, u: np.ndarray, vz: np.ndarray) -> list[np.ndarray]:
        """Evaluate and return copies: vectors as (n, N), node ``k`` in column ``k``; matrices as
        (N, rows, cols)."""
        return [b.T.copy() if b.ndim == 2 else b.transpose(0, 2, 1).copy() for b in self.evaluate(x, u, vz)]


@dataclass
class _ActiveSet:
    """The constraints active at each node: the equality rows ``rows[k, :n_rows[k]]`` and the
    masks (1 = active) of the equalities ``eq_mask`` (N x n_g) and inequalities ``ineq_mask``
    (N x n_h)."""

    rows: np.ndarray
    n_rows: np.ndarray
    eq_mask: np.ndarray
    ineq_mask: np.ndarray


class SqpSolver:
    """SQP with projection, relaxed barriers and a Riccati LQ step; see the module docstring.

    Args:
        ocp: the problem description.
        merit_weight: least weight of the constraint violation in the line-search merit (it
            grows with the costates).
        tolerance: convergence when the step's max |du| and |dx| and the constraint violation
            are all below it.
    """

    def __init__(self, ocp: LegoWheelOCP, merit_weight: float = 1000.0, tolerance: float = 1e-4) -> None:
        self.ocp = ocp
        self.merit_weight = merit_weight
        self.tolerance = tolerance
        N = ocp.num_nodes
        self.N = N
        self._node_offsets = np.arange(N + 1) * ocp.dt  # node times from the horizon's start
        self._Qdt = ocp.Q * ocp.dt
        self._Rdt = ocp.R * ocp.dt
        self._Qf = ocp.Q * ocp.terminal_scale
        self._Qf_matrix = np.diag(self._Qf)  # the terminal cost's Hessian, the LQ step's S_N
        self.x = np.zeros((N + 1, NX))
        self.u = np.zeros((N, NU))
        self.has_solution = False
        ng, nh = ocp.n_g, ocp.n_h
        sizes = (NX, NU, ocp.n_wheel_ref)
        self._eval_derivatives = _Evaluator(ocp.node_derivatives, N, [NX, NX, NX, ng, ng, ng, nh, nh, nh],
                                            [1, NX, NU, 1, NX, NU, 1, NX, NU], in_sizes=sizes)
        self._eval_values = _Evaluator(ocp.node_values, N, [NX, ng, nh], [1, 1, 1], in_sizes=sizes)
        # through a buffer: a casadi call from Python converts its arguments (~30 us)
        self._eval_wheel_centres = _Evaluator(ocp.wheel_centres, 1, [3], [4], in_sizes=(NX,))
        # the barriers' values (n_h x N, the problem's layout) and derivatives (N x n_h, the LQ
        # step's), overwritten by each evaluation
        self._barrier = (np.empty((nh, N)), np.empty((N, nh)), np.empty((N, nh)))
        self._active_sets: dict[tuple, _ActiveSet] = {}

    # -- setup -------------------------------------------------------------------------------
    def initialize(self, x0: np.ndarray, u_guess: np.ndarray) -> None:
        """Cold start: every node at ``x0`` with input ``u_guess``."""
        self.x[:] = x0
        self.u[:] = u_guess
        self.has_solution = True

    def shift(self, dt: float) -> None:
        """Warm start for a solve ``dt`` seconds later: interpolate the previous solution."""
        if not self.has_solution or dt <= 0:
            return
        t_old = self._node_offsets
        self.x = interpolate_rows(t_old + dt, t_old, self.x)
        self.u = interpolate_rows(t_old[:-1] + dt, t_old[:-1], self.u)

    # -- evaluation --------------------------------------------------------------------------
    def evaluate(self, x: np.ndarray, u: np.ndarray, vz_ref: np.ndarray, derivatives: bool):
        """The problem's node functions at nodes 0..N-1 of states ``x`` (N+1) and inputs ``u`` (N),
        with the per-node wheel references ``vz_ref`` (N, ``ocp.n_wheel_ref``): with ``derivatives`` the derivative
        evaluation, else the values (next states, equalities, inequalities); copies, vectors as
        (n, N), matrices as (N, rows, cols)."""
        f = self._eval_derivatives if derivatives else self._eval_values
        return f(x[:-1], u, vz_ref)

    def _cost_and_violations(self, x, u, xr, ur, xn, g, h, active: _ActiveSet, barrier=None):
        """Cost, per-node dynamics defects and per-node equality violations (L1), from the node
        values ``xn, g, h`` (node-major); ``barrier``: the barrier values of ``h`` when already
        computed."""
        cost, defect, eqv = tracking_cost_and_violations(x, u, xr, ur, self._Qdt, self._Rdt, self._Qf, xn, g,
                                                         active.eq_mask)
        if barrier is None:
            barrier = self._barrier_terms(h, active)[0]
        return cost + float(barrier.sum()), defect, eqv

    def _barrier_terms(self, h: np.ndarray, active: _ActiveSet):
        """The problem's barrier values (n_h x N) and derivatives (N x n_h) of ``h`` (node-major),
        in buffers that the next call overwrites."""
        value_t, d1, d2 = self._barrier
        self.ocp.barrier_terms_into(h, active.ineq_mask, value_t, d1, d2)
        return value_t, d1, d2

    def _active_set(self, stance: np.ndarray, positions: bool = False) -> _ActiveSet:
        """The active constraints of every node (``positions``: with the wheel-position rows),
        kept per horizon contact pattern, up to 64 patterns, then all forgotten (a set is never
        written to): the rows depend only on the flags and on the problem's build (its tire
        model, whether it has the position rows), and rebuilding them took about 0.1 ms a call."""
        key = (stance.tobytes(), positions, self.ocp.tire_model)
        active = self._active_sets.get(key)
        if active is None:
            if len(self._active_sets) >= 64:  # bounded: a trot's horizons cycle through a few dozen
                self._active_sets.clear()
            active = self._active_sets[key] = self._build_active_set(stance, positions)
        return active

    def _build_active_set(self, stance: np.ndarray, positions: bool) -> _ActiveSet:
        """The active constraints of every node, asked of the problem once per distinct contact
        pattern (and the first node apart)."""
        ocp = self.ocp
        codes = (stance @ _FLAG_BITS).tolist()
        codes[0] = -1.0  # the first node has its own rows
        pattern_of: dict[float, int] = {}
        pattern = [pattern_of.setdefault(c, len(pattern_of)) for c in codes]
        first_nodes = [pattern.index(i) for i in range(len(pattern_of))]
        inverse = np.array(pattern)
        rows = np.zeros((len(first_nodes), ocp.n_g), dtype=np.int64)
        n_rows = np.empty(len(first_nodes), dtype=np.int64)
        eq_mask = np.zeros((len(first_nodes), ocp.n_g))
        ineq_mask = np.empty((len(first_nodes), ocp.n_h))
        for i, k in enumerate(first_nodes):
            r = ocp.active_rows(stance[k], first_node=(k == 0), positions=positions)
            rows[i, :len(r)] = r
            n_rows[i] = len(r)
            eq_mask[i, r] = 1.0
            ineq_mask[i] = ocp.ineq_mask(stance[k])
        return _ActiveSet(rows[inverse], n_rows[inverse], eq_mask[inverse], ineq_mask[inverse])

    # -- solve -------------------------------------------------------------------------------
    def wheel_height_reference(self, times: np.ndarray, x0: np.ndarray, schedule: ModeSchedule,
                               ground_height: float | None, ground_normal: np.ndarray | None = None) -> np.ndarray:
        """Per node ``[v_ref (4), d_ref (4), n (3)]`` for the normal-velocity rows.

        The ground is a plane with unit normal ``n`` (default vertical). ``d_ref`` keeps a wheel in
        contact one radius off it and a swinging one on the cubic profile above it (Eq. 40).
        Without ``ground_height`` the plane passes a wheel radius below the wheels in contact at
        ``times[0]`` (perception-free velocity mode).
        """
        r = self.ocp.params.wheel_radius
        n = np.array([0.0, 0.0, 1.0]) if ground_normal is None else np.asarray(ground_normal, dtype=float)
        n = n / np.linalg.norm(n)
        if ground_height is None:
            c = self._eval_wheel_centres.evaluate(x0)[0][0].T  # (3, 4): wheel i in column i
            stance0 = np.array(schedule.flags_array(times[:1])[0], dtype=bool)
            offsets = n @ (c[:, stance0] if stance0.any() else c)
            plane = float(np.mean(offsets)) - r  # n . p = plane for points p on the ground
        else:
            plane = float(n[2] * ground_height)
        dt = self.ocp.dt
        out = np.zeros((len(times), self.ocp.n_wheel_ref))  # any position part stays unused (zeros)
        out[:, 8:11] = n
        no_more_events = not schedule.event_times or schedule.event_times[-1] < times[0]
        if no_more_events and schedule.modes[-1] == 15:
            out[:, 4:8] = plane + r  # all stance over the horizon: no swing
            return out
        times = np.asarray(times, dtype=float)
        z0, z1 = np.split(schedule.swing_heights(np.concatenate([times, times + dt])), 2)
        # the mean velocity over the node interval: Euler then lands on the profile
        out[:, 0:4] = (z1 - z0) / dt
        out[:, 4:8] = plane + r + z0
        return out

    def padded(self, wheel_heights: np.ndarray) -> np.ndarray:
        """Per-node wheel heights ``[v_ref (4), d_ref (4), n (3)]`` as the problem's wheel reference
        (zeros in any position part)."""
        if self.ocp.n_wheel_ref == wheel_heights.shape[1]:
            return wheel_heights
        out = np.zeros((len(wheel_heights), self.ocp.n_wheel_ref))
        out[:, :WHEEL_REF_HEIGHTS] = wheel_heights
        return out

    def solve(self, x0: np.ndarray, t0: float, reference, schedule: ModeSchedule,
              max_iterations: int = 1, max_line_search: int = 8, ground_height: float | None = None,
              ground_normal: np.ndarray | None = None) -> Plan:
        """Improve the current solution for initial state ``x0`` at time ``t0``.

        ``reference(times, x0, schedule)`` returns ``(x_ref (N+1 x 24), u_ref (N+1 x 28))``;
        ``ground_height`` (m) is the terrain under the wheels (default: estimated, flat).
        """
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (NX,):
            raise ValueError(f"state must have shape ({NX},), got {x0.shape}")
        if not np.all(np.isfinite(x0)):
            raise ValueError(f"state contains NaN or inf at indices {np.flatnonzero(~np.isfinite(x0)).tolist()}")
        N, ocp = self.N, self.ocp
        times = t0 + np.arange(N + 1) * ocp.dt
        xr, ur_full = reference(times, x0, schedule)
        ur = ur_full[:N]
        stance = schedule.flags_array(times[:N])
        positions = ocp.n_wheel_ref > WHEEL_REF_HEIGHTS and hasattr(reference, "wheel_positions")
        if hasattr(reference, "wheel_heights"):  # trajectory mode: the plan's wheel heights (and paths)
            vz_ref = self.padded(reference.wheel_heights(times[:N], ocp.dt))
            if positions:
                vz_ref[:, WHEEL_REF_HEIGHTS:] = reference.wheel_positions(times[:N])
        else:
            vz_ref = self.wheel_height_reference(times[:N], x0, schedule, ground_height, ground_normal)
        active = self._active_set(stance, positions)
        if not self.has_solution:
            self.initialize(x0, ur[0])
        self.x[0] = x0  # the initial-state constraint (Eq. 11), met exactly; defects do the rest
        plan = Plan(times, self.x.copy(), self.u.copy(), stance)
        last = None
        try:
            for it in range(max_iterations):
                step, last = self._iteration(xr, ur, vz_ref, active, max_line_search)
                plan.iterations = it + 1
                plan.history.append(step)
                if step["status"] != "ok":
                    plan.status = SolveStatus.LINE_SEARCH_FAILED
                    break
                stalled = len(plan.history) > 1 and abs(plan.history[-2]["merit"] - step["merit"]) <= 1e-10 * abs(step["merit"])
                if step["violation"] < self.tolerance and (step["step_norm"] < self.tolerance or stalled):
                    # converged: a small step, or a merit that no longer moves (the Gauss-Newton
                    # steps of a feasible plan then circle within rounding of the optimum)
                    plan.status = SolveStatus.CONVERGED
                    break
            else:
                plan.status = SolveStatus.MAX_ITERATIONS
        except (np.linalg.LinAlgError, FloatingPointError, ValueError) as err:
            plan.status = SolveStatus.NUMERICAL_ERROR
            plan.history.append({"status": "error", "error": repr(err)})
            last = None
        if last is None or not np.all(np.isfinite(self.x)) or not np.all(np.isfinite(self.u)):
            if not (np.all(np.isfinite(self.x)) and np.all(np.isfinite(self.u))):
                self.x, self.u = plan.x.copy(), plan.u.copy()  # back to the warm start
            xn, g, h = self._eval_values.evaluate(self.x[:-1], self.u, vz_ref)
            last = (xn, g, h, self._cost_and_violations(self.x, self.u, xr, ur, xn, g, h, active)[0])
        xn, g, h, cost = last
        plan.x, plan.u = self.x.copy(), self.u.copy()
        plan.cost = float(cost)
        plan.max_dynamics_violation = float(np.abs(xn - self.x[1:]).max())
        plan.max_equality_violation = float((np.abs(g) * active.eq_mask).max())
        plan.min_inequality = float(np.where(active.ineq_mask > 0, h, np.inf).min())
        return plan

    def _iteration(self, xr, ur, vz_ref, active: _ActiveSet, max_line_search: int):
        """One SQP iteration: the LQ step, then the line search; returns the step's figures and
        ``(xn, g, h, cost)`` at the accepted point (None when none was accepted)."""
        x, u = self.x, self.u
        xn, At, Bt, g, Ct, Dt, h, Hxt, Hut = self._eval_derivatives.evaluate(x[:-1], u, vz_ref)
        B0, D1, D2 = self._barrier_terms(h, active)
        cost0, defect0, eqv0 = self._cost_and_violations(x, u, xr, ur, xn, g, h, active, barrier=B0)
        defects = xn - x[1:]
        dx, du, max_costate = lq_step(x, u, xr, ur, self._Qdt, self._Rdt, At, Bt, Ct, Dt, Hxt, Hut, g, defects, D1, D2,
                                      active.rows, active.n_rows, self._Qf_matrix, self._Qf * (x[-1] - xr[-1]))
        # the l1 merit ``cost + rho |violation|_1``; rho exceeds twice the largest costate (the
        # dynamics multipliers), which makes the SQP step a descent direction of the merit
        rho = max(self.merit_weight, 2.0 * max_costate)
        merit0 = cost0 + rho * (defect0.sum() + eqv0.sum())
        accepted = self._line_search(dx, du, rho, merit0, xr, ur, vz_ref, active, max_line_search)
        if accepted is None:
            return ({"status": "line_search_failed", "alpha": 0.0, "merit": float(merit0), "cost": float(cost0),
                     "violation": float(max(defect0.max(), eqv0.max())), "step_norm": float(np.abs(du).max())}, None)
        alpha, merit, cost, viol, last = accepted
        step = {"status": "ok", "alpha": alpha, "merit": float(merit), "cost": float(cost),
                "violation": float(viol), "step_norm": float(alpha * max(np.abs(du).max(), np.abs(dx).max()))}
        return step, last

    def _line_search(self, dx, du, rho, merit0, xr, ur, vz_ref, active: _ActiveSet, max_line_search: int):
        """Backtracking from the full step: the first step length whose merit is finite and at
        most ``merit0`` moves the solution there. Returns ``(alpha, merit, cost, max violation,
        (xn, g, h, cost))``, or None when none of ``max_line_search`` halvings is accepted."""
        x, u = self.x, self.u
        alpha = 1.0
        for _ in range(max_line_search):
            xt, ut = x + alpha * dx, u + alpha * du
            xn, g, h = self._eval_values.evaluate(xt[:-1], ut, vz_ref)
            cost, defect, eqv = self._cost_and_violations(xt, ut, xr, ur, xn, g, h, active)
            merit = cost + rho * (defect.sum() + eqv.sum())
            if np.isfinite(merit) and merit <= merit0:
                self.x, self.u = xt, ut
                return alpha, merit, cost, max(defect.max(), eqv.max()), (xn, g, h, cost)
            alpha *= 0.5
        return None
