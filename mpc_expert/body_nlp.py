"""Trajectory mode's body optimisation: the trunk path, the CoM and the leg joints over a whole plan.

The sequencer (:func:`mpc_expert.planner.plan_crossing`) fixes the contact schedule and the
wheel paths: stance wheels on their footholds, swing wheels on their lift-and-land paths. This
NLP chooses the rest: the trunk's position along the heading and up, and its pitch, at knots
every ``knot_stride`` plan nodes. The legs follow by inverse kinematics, so every wheel centre
is on its planned path by construction, and the whole-body CoM by the MPC's model
(:func:`~mpc_expert.models.kinematics.com_base`). Roll stays zero: without abduction joints the
wheels' lateral places are the trunk's, and a static NLP with roll, CoM and joints free (each
wheel pinned) found the best margin at zero roll on every swing of the default trench and
stairs.

* Inequalities: the joints ``joint_margin`` inside their limits, each leg within
  ``max_reach`` of its hip, and in every three-wheel phase (a knot within one knot spacing
  of a swing counts) the CoM's ground projection and its zero-moment point at least ``m_s``
  inside each edge of the stance triangle, one margin ``m_s`` per swing, at most
  ``target_support_margin_m``.
* Objective: each margin's squared shortfall from the target, smoothness (squared second
  differences of the CoM, the pitch and the joints), and a light pull towards the sequencer's
  poses, its initial guess, which keeps the drive posture where nothing else matters.

The margin is held by the CoM and by the zero-moment point of its planned motion (cart-table:
``c_xy - (c_z - ground) a_xy / g``), both, at the knots. ZMP rows at every 20 ms node made IPOPT
take more than 300 iterations and 40 s on the default trench (second differences at 20 ms are
stiff); with CoM rows alone the ZMP's margin fell to 1.9 cm on the trench's last swing.

IPOPT solves it through casadi, with exact Hessians. On the default trench it takes 19-20
iterations and 1.3-1.4 s; on the default stairs, 20-25 iterations and 4.0-4.6 s (one core).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from mpc_expert.models.kinematics import com_base, rotation_zyx, wheel_centres_world
from mpc_expert.params import VehicleParams

__all__ = ["BodyNlpOptions", "BodyPoses", "optimise_body", "support_edges", "support_margins", "swing_runs", "leg_ik", "body_frames"]

_POLYGON_ORDER = (0, 1, 3, 2)  # LF RF RH LH: around the support polygon


@dataclass(frozen=True)
class BodyNlpOptions:
    """Weights and limits of the body NLP (SI units).

    Attributes:
        target_support_margin_m: a swing's margin is not pushed beyond this.
        margin_weight: on each swing's squared shortfall from the target margin (per m^2).
        acceleration_weight: on the squared CoM acceleration (per (m/s^2)^2 s).
        attitude_weight, joint_weight: on the squared pitch and joint accelerations.
        guess_weight: pull towards the sequencer's trunk pose (base s, z in m, pitch in rad;
            per unit^2 s) and joints (per rad^2 s).
        reach_reserve_m: kept back from ``max_reach`` at the knots: between knots the
            interpolated trunk can stretch a leg a little further.
        knot_stride: the NLP places the trunk at every this many plan nodes (its knots) and
            is solved there; between knots the trunk pose is a cubic Hermite interpolation and
            the legs follow by IK, so the wheel paths hold at every node.
        max_iterations, tolerance: IPOPT's iteration limit and convergence tolerance.
    """

    target_support_margin_m: float = 0.04
    margin_weight: float = 2e5
    acceleration_weight: float = 1.0
    attitude_weight: float = 1.0
    joint_weight: float = 0.05
    guess_weight: float = 100.0
    knot_stride: int = 4
    reach_reserve_m: float = 0.002
    max_iterations: int = 300
    tolerance: float = 1e-5


@dataclass
class BodyPoses:
    """The NLP's solution per node: the trunk origin ``base_s, base_z`` (heading frame), ``pitch``,
    the joints ``q`` (T, 8), the CoM ``com`` (T, 3; heading frame s, l, z); each swing's margin
    (m) and the solver's report."""

    base_s: np.ndarray
    base_z: np.ndarray
    pitch: np.ndarray
    q: np.ndarray
    com: np.ndarray
    swing_margins: np.ndarray
    status: str
    iterations: int
    solve_time_s: float


def _polygon_edges(wheels_xy: np.ndarray, stance: np.ndarray):
    """The stance polygons' edges, vectorised over the nodes: ``wheels_xy`` (T, 2, 4), ``stance``
    (T, 4). Returns, in polygon order (LF RF RH LH), each wheel's ground point ``A`` and the
    inward unit normal ``n`` of the edge from it to the next stance wheel (T, 2, 4 each), which
    wheels are down (T, 4), and which of their edges are degenerate (no length, or through the
    polygon's centre: collinear wheels) (T, 4)."""
    order = list(_POLYGON_ORDER)
    A = np.asarray(wheels_xy, dtype=float)[:, :, order]
    down = np.asarray(stance)[:, order] > 0
    pos = np.arange(4)
    # each stance wheel's edge runs to the next stance wheel round the polygon (at most one is up)
    nxt = np.where(down[:, (pos + 1) % 4], (pos + 1) % 4, (pos + 2) % 4)
    e = np.take_along_axis(A, np.broadcast_to(nxt[:, None, :], A.shape), axis=2) - A
    length = np.linalg.norm(e, axis=1, keepdims=True)
    n = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.where(length > 0, length, 1.0)
    centre = np.where(down[:, None, :], A, 0.0).sum(axis=2) / np.maximum(down.sum(axis=1), 1)[:, None]
    flip = np.sign(np.einsum("tdk,tdk->tk", centre[:, :, None] - A, n))
    return A, n * flip[:, None, :], down, down & ((length[:, 0] == 0) | (flip == 0))


def support_edges(wheels_xy: np.ndarray, stance: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Edges of the stance wheels' polygon as (point, inward unit normal) pairs; ``wheels_xy``
    is 2 x 4 (the wheels' ground positions), ``stance`` 4 flags (at least three set)."""
    A, n, down, _ = _polygon_edges(np.asarray(wheels_xy)[None], np.asarray(stance)[None])
    return [(A[0, :, j], n[0, :, j]) for j in np.flatnonzero(down[0])]


def support_margins(wheels_xy: np.ndarray, stance: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Least distance of each of ``points`` (T, 2) inside its node's stance polygon (negative
    outside; ``-inf`` with fewer than three wheels down, a degenerate polygon or a non-finite
    point), vectorised over the nodes: ``wheels_xy`` is (T, 2, 4), ``stance`` (T, 4); the edges
    are those of :func:`support_edges`."""
    A, n, down, degenerate = _polygon_edges(wheels_xy, stance)
    d = np.einsum("tdk,tdk->tk", np.asarray(points, dtype=float)[:, :, None] - A, n)
    # a degenerate stance edge holds nothing
    d = np.where(degenerate, -np.inf, np.where(down, d, np.inf))
    margin = np.where(down.sum(axis=1) >= 3, d.min(axis=1), -np.inf)
    return np.where(np.isnan(margin), -np.inf, margin)


def swing_runs(stance: np.ndarray) -> list[np.ndarray]:
    """The node ranges with exactly three wheels in contact, one array per swing."""
    three = np.flatnonzero(stance.sum(axis=1) == 3)
    if not len(three):
        return []
    return np.split(three, np.flatnonzero(np.diff(three) > 1) + 1)


def leg_ik(dx, dz, l1: float, l2: float):
    """Planar two-link IK, hip-to-wheel vector (dx, dz) in the trunk frame -> (hfe, kfe, distance),
    knee bent backwards (kfe < 0) as in the standing posture: ``dx = -l1 sin(q1) - l2 sin(q1 + q2)``,
    ``dz = -l1 cos(q1) - l2 cos(q1 + q2)``. Works on numpy arrays and casadi expressions."""
    lib = ca if isinstance(dx, (ca.SX, ca.MX)) else np
    d = lib.sqrt(dx**2 + dz**2)
    c2 = (d**2 - l1**2 - l2**2) / (2 * l1 * l2)
    # clipped just inside +-1: arccos' slope is infinite at +-1, and the clip's zero slope times
    # it was NaN in the NLP's derivatives whenever an iterate stretched a leg straight
    c2 = ca.fmin(ca.fmax(c2, -1.0 + 1e-6), 1.0 - 1e-6) if lib is ca else np.clip(c2, -1.0, 1.0)
    q2 = -lib.arccos(c2)
    phi = lib.arctan2(-dx, -dz)  # the hip-wheel line's angle from straight down
    q1 = phi + lib.arctan2(l2 * lib.sin(-q2), l1 + l2 * lib.cos(q2))
    return q1, q2, d


def _legs_function(params: VehicleParams) -> ca.Function:
    """``(base s, base z, pitch, wheel s (4), wheel z (4)) -> (q (8), reach (4), CoM s, l, z)``:
    the legs by IK for a trunk pose in the heading frame (no roll: the wheels' lateral places
    are then those of the trunk frame), and the whole-body CoM by the MPC's model."""
    leg = params.legs[0]
    l1, l2 = float(np.linalg.norm(leg.knee)), float(np.linalg.norm(leg.wheel[[0, 2]]))
    bs, bz, pitch = ca.SX.sym("bs"), ca.SX.sym("bz"), ca.SX.sym("pitch")
    ws, wz = ca.SX.sym("ws", 4), ca.SX.sym("wz", 4)
    cp, sp = ca.cos(pitch), ca.sin(pitch)
    q, reach = [], []
    for i, leg in enumerate(params.legs):
        dx, dz = ws[i] - bs, wz[i] - bz
        tx, tz = cp * dx - sp * dz, sp * dx + cp * dz  # base -> wheel centre in the trunk frame
        q1, q2, d = leg_ik(tx - leg.hip[0], tz - leg.hip[2], l1, l2)
        q += [q1, q2]
        reach.append(d)
    q = ca.vertcat(*q)
    cb = com_base(params, q)
    com = ca.vertcat(bs + cp * cb[0] + sp * cb[2], cb[1], bz - sp * cb[0] + cp * cb[2])
    return ca.Function("legs", [bs, bz, pitch, ws, wz], [q, ca.vertcat(*reach), com])


def _zmp(com, ground: np.ndarray, dt: float, g: float):
    """The zero-moment point (cart-table) of the CoM path ``com`` (3 x K, heading frame) over
    ground heights ``ground`` (K): ``c_xy - (c_z - ground) a_xy / g``, 2 x K, the acceleration
    by second differences (the end knots take their neighbours')."""
    K = com.shape[1]
    a = (com[:2, 2:] - 2 * com[:2, 1:-1] + com[:2, :-2]) / dt**2
    a = ca.horzcat(a[:, 0], a, a[:, -1]) if K > 2 else ca.MX.zeros(2, K)
    return com[:2, :] - ca.repmat((com[2, :] - ca.DM(ground).T) / g, 2, 1) * a


def _support_rows(point, m, wheels_sl: np.ndarray, stance: np.ndarray, runs: list[np.ndarray]):
    """The support rows, vectorised over the three-wheel nodes: for each edge of the stance
    triangle, the distance of ``point`` (2 x K) inside it less the swing's margin (>= 0)."""
    if not runs:
        return ca.MX(0, 1)
    nodes = np.concatenate(runs)
    swing_of = np.concatenate([np.full(len(run), s) for s, run in enumerate(runs)])
    pick = np.zeros((len(runs), len(nodes)))
    pick[swing_of, np.arange(len(nodes))] = 1.0
    m_k = ca.mtimes(m.T, ca.DM(pick))  # 1 x K: each node's swing margin
    c = point[:, nodes.tolist()]
    A, n, down, _ = _polygon_edges(wheels_sl[nodes], stance[nodes])
    # the three stance wheels' edges of each node, in polygon order: (K, 3, 2)
    A, n = (v.transpose(0, 2, 1)[down].reshape(len(nodes), 3, 2) for v in (A, n))
    rows = [ca.sum1(ca.DM(n[:, e].T) * (c - ca.DM(A[:, e].T))) - m_k for e in range(3)]
    return ca.vec(ca.vertcat(*rows))


def optimise_body(params: VehicleParams, wheel_s: np.ndarray, wheel_z: np.ndarray, wheel_l: np.ndarray,
                  stance: np.ndarray, base_s0: np.ndarray, base_z0: np.ndarray, pitch0: np.ndarray, dt: float,
                  joint_margin: float, max_reach: float, options: BodyNlpOptions | None = None) -> BodyPoses:
    """Solve the body NLP in the plan's heading frame: wheel centres along the heading
    ``wheel_s`` and up ``wheel_z`` (T, 4), their lateral places ``wheel_l`` (4), contact flags
    ``stance`` (T, 4), the sequencer's trunk poses as the guess; see the module docstring.
    Raises ``RuntimeError`` when IPOPT finds no feasible point."""
    o = options or BodyNlpOptions()
    start = time.perf_counter()
    T = len(stance)
    stride = max(o.knot_stride, 1)
    knots = np.unique(np.append(np.arange(0, T, stride), T - 1))
    times = np.arange(T) * dt
    # a knot counts as in a swing if any node within a knot spacing is: the interpolated pose
    # between a four-wheel knot and a three-wheel one must already hold the margin
    near = np.array([stance[max(k - stride + 1, 0):k + stride].min(axis=0) for k in knots])
    if len(swing_runs(near)) != len(swing_runs(stance)):
        raise RuntimeError(f"two swings come within {stride} nodes of each other: the body NLP's knots "
                           f"cannot tell them apart (a smaller knot_stride can)")
    b, margins, stats = _solve_knots(params, wheel_s[knots], wheel_z[knots], wheel_l, near, base_s0[knots],
                                     base_z0[knots], pitch0[knots], dt * stride, joint_margin,
                                     max_reach, o, times[knots])
    b = np.column_stack([_hermite(times[knots], b[:, j], times) for j in range(3)])
    legs = _legs_function(params).map(T)
    q, _, com = (np.array(v).T for v in legs(*b.T, wheel_s.T, wheel_z.T))
    return BodyPoses(base_s=b[:, 0], base_z=b[:, 1], pitch=b[:, 2], q=q, com=com, swing_margins=margins,
                     status=str(stats["return_status"]), iterations=int(stats["iter_count"]),
                     solve_time_s=time.perf_counter() - start)


def _hermite(tk: np.ndarray, yk: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation through (tk, yk) with finite-difference slopes (C1)."""
    slope = np.gradient(yk, tk)
    j = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 2)
    h = tk[j + 1] - tk[j]
    u = (t - tk[j]) / h
    h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
    return h00 * yk[j] + h10 * h * slope[j] + h01 * yk[j + 1] + h11 * h * slope[j + 1]


def _solve_knots(params, wheel_s, wheel_z, wheel_l, stance, base_s0, base_z0, pitch0, dt, joint_margin, max_reach, o,
                 knot_times):
    """The NLP at the knots (``knot_times``, s): trunk poses (K, 3), each swing's margin, IPOPT's
    statistics."""
    T = len(stance)
    legs = _legs_function(params).map(T)
    B = ca.MX.sym("b", 3, T)  # base s, base z, pitch per node
    q, reach, com = legs(B[0, :], B[1, :], B[2, :], ca.DM(wheel_s.T), ca.DM(wheel_z.T))
    runs = swing_runs(stance)
    m = ca.MX.sym("m", len(runs))
    wheels_sl = np.stack([wheel_s, np.broadcast_to(wheel_l, wheel_s.shape)], axis=1)  # (T, 2, 4)
    lo = np.tile(params.joint_lower + joint_margin, (T, 1)).T
    hi = np.tile(params.joint_upper - joint_margin, (T, 1)).T
    ground = np.array([wheel_z[k, stance[k] > 0].mean() for k in range(T)]) - params.wheel_radius
    support = ca.vertcat(_support_rows(_zmp(com, ground, dt, -float(params.gravity[2])), m, wheels_sl, stance, runs),
                         _support_rows(com[:2, :], m, wheels_sl, stance, runs))
    g = ca.vertcat(ca.vec(q - ca.DM(lo)), ca.vec(ca.DM(hi) - q), ca.vec(max_reach - o.reach_reserve_m - reach), support)

    def acc(Z):  # second differences at the interior nodes
        return (Z[:, 2:] - 2 * Z[:, 1:-1] + Z[:, :-2]) / dt**2

    b0 = np.vstack([base_s0, base_z0, pitch0])
    q_guess = np.array(legs(*b0, wheel_s.T, wheel_z.T)[0])
    f = (dt * (o.acceleration_weight * ca.sumsqr(acc(com[[0, 2], :])) + o.attitude_weight * ca.sumsqr(acc(B[2, :]))
               + o.joint_weight * ca.sumsqr(acc(q))
               + o.guess_weight * (ca.sumsqr(B - ca.DM(b0)) + ca.sumsqr(q - ca.DM(q_guess))))
         + o.margin_weight * ca.sumsqr(o.target_support_margin_m - m))
    z = ca.vertcat(ca.vec(B), m)
    solver = ca.nlpsol("body", "ipopt", {"x": z, "f": f, "g": g},
                       {"ipopt.print_level": 0, "print_time": 0, "ipopt.max_iter": o.max_iterations,
                        "ipopt.tol": o.tolerance, "ipopt.constr_viol_tol": 1e-7, "ipopt.acceptable_tol": 1e-3,
                        "ipopt.acceptable_constr_viol_tol": 1e-6, "ipopt.acceptable_iter": 5})
    ng = g.shape[0]
    sol = solver(x0=np.concatenate([b0.T.ravel(), np.zeros(len(runs))]),
                 ubx=np.concatenate([np.full(3 * T, np.inf), np.full(len(runs), o.target_support_margin_m)]),
                 lbg=np.zeros(ng), ubg=np.full(ng, np.inf))
    stats = solver.stats()
    g_end = np.array(sol["g"]).ravel()
    violation = float(max(-g_end.min(initial=0.0), 0.0)) if np.all(np.isfinite(g_end)) else np.inf
    # an iteration limit reached at a feasible point keeps that point: its margins hold, only
    # the objective's last digits are not settled
    if not stats["success"] and violation > 1e-6:
        raise RuntimeError(f"the body NLP found no feasible pose sequence ({stats['return_status']}; "
                           f"{_worst_row(g_end, knot_times)})")
    zs = np.array(sol["x"]).ravel()
    return zs[:3 * T].reshape(T, 3), zs[3 * T:], stats


def _worst_row(g: np.ndarray, knot_times: np.ndarray) -> str:
    """Which constraint the NLP's last iterate violates most, in words: the rows of
    :func:`_solve_knots` are the joints' lower and upper limits and the legs' reach at each of
    the knots (at ``knot_times``), then the support rows (ZMP, then CoM)."""
    if not np.all(np.isfinite(g)):
        return "non-finite constraint values"
    K = len(knot_times)
    i = int(np.argmin(g))
    by = f"by {-g[i]:.2g}"
    if i < 16 * K:
        j, k = i % 8, (i % (8 * K)) // 8
        side = "lower" if i < 8 * K else "upper"
        return (f"joint {j} ({'HFE' if j % 2 == 0 else 'KFE'} of leg {j // 2}) past its {side} limit "
                f"{by} rad at t = {knot_times[k]:.2f} s")
    if i < 20 * K:
        leg, k = (i - 16 * K) % 4, (i - 16 * K) // 4
        return f"leg {leg} past its reach {by} m at t = {knot_times[k]:.2f} s"
    return f"a support row short {by} m"


def body_frames(params: VehicleParams, p: np.ndarray, theta: np.ndarray, q: np.ndarray):
    """Per node (T): the trunk origin (T, 3), its rotation (T, 3, 3) and the wheel centres (T, 3, 4)
    for CoM ``p``, Euler angles ``theta`` (T, 3) and joints ``q``."""
    p_s, th_s, q_s = ca.SX.sym("p", 3), ca.SX.sym("th", 3), ca.SX.sym("q", 8)
    R = rotation_zyx(th_s)
    base = p_s - R @ com_base(params, q_s)
    f = ca.Function("frames", [p_s, th_s, q_s],
                    [base, ca.reshape(R, 9, 1), ca.reshape(wheel_centres_world(params, p_s, th_s, q_s), 12, 1)])
    T = len(p)
    b, Rm, c = (np.array(v) for v in f.map(T)(p.T, theta.T, q.T))
    return b.T, Rm.T.reshape(T, 3, 3).transpose(0, 2, 1), c.T.reshape(T, 4, 3).transpose(0, 2, 1)
