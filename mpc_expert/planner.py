"""Trajectory mode: offline plans over trench and stairs (paper Sections 3.3-3.4, Figs. 5 and 7).

The planner reads the terrain through the same exact height function the environment uses
(``terrain.height(x, y)``), along the driving direction (+x). It works in three stages:

1. **Contact schedule and wheel paths (heuristic, kinematic).** The height profile is cut into
   flat segments at its jumps. A wheel can stand on a segment between margins (``edge_margin_m``
   from a drop, a wheel radius more from a rise); a segment too short for that (the trench
   floor) is no foothold. The vehicle drives in stance (trapezoidal speed profile, every wheel
   rolling) until some wheel reaches the end of its foothold; there it stops and lifts the
   blocked wheels one at a time (front before hind, left before right) to the start of their
   next foothold: a swing of ``swing_time_s`` (apex ``clearance_m`` above the higher side), after
   a preparation in which the body is lowered to ``step_hip_height_m`` (a lower hip gives a
   longer reach: the paper's "lowered its CoM during the step-preparation phase") and shifted
   ``com_shift_m`` away from the lifting leg, so the CoM sits inside the three-wheel support.
   After each block the body rises back while driving on.
2. **Body (an NLP).** The trunk's path along the heading and up, and its pitch, at knots every
   80 ms; the legs by inverse kinematics onto the wheel paths; the CoM by the MPC's model.
   IPOPT minimises smoothness and each swing's shortfall of support margin from
   ``target_support_margin_m`` (the CoM and the zero-moment point of its planned motion inside
   the three-wheel support triangle), within the joint limits and the legs' reach
   (:mod:`mpc_expert.body_nlp`). The sequencer's heuristic body (lowered before each swing, CoM
   moved towards the three wheels that stay, base shifted off joint limits) is its initial
   guess; with ``optimise_body=False`` it is the plan. The full state at every 20 ms node
   follows: wheel centres by the MPC's kinematics, velocities and rates by differences, the
   static loads that carry the weight with no moment about the CoM. This is the full-state
   reference ``x_ref(t)``, ``u_ref(t)`` with the mode schedule and each wheel's planned centre
   height: stage 3's initial guess and reference (Eqs. 19-21 replaced by the plan).
3. **Dynamics (the NLP whose solution is the plan).** The whole plan as one multiple-shooting
   NLP over the MPC's own models and constraints, at the plan's 20 ms nodes: the single rigid
   body, the wheel dynamics, the tire equalities, friction cones, torque and joint limits, the
   contact schedule and wheel heights of stage 1, and each wheel held on its path along the
   heading (``nlp_wheel_position_time_constant``). The CoM, attitude, joints, wheel speeds, the
   contact forces (tangential ones from the tires' slip) and the wheel torques are free; the
   cost is the MPC's Q/R about stage 2's body and its static loads (the least-norm loads: an
   effort term), so the NLP keeps stage 2's margins where the dynamics allow and chooses the
   forces that make the motion consistent. It is solved offline by the project's SQP; its
   result is a certificate (``plan.checks["nlp_*"]``) and, when it certifies, the plan itself
   (``plan_from_nlp``): ``x_ref`` and ``u_ref`` are the NLP's, checked again as a plan (stage 2's
   are kept as ``kinematic_x_ref`` / ``kinematic_u_ref``). The MPC tracks it online from the
   measured state, with the same models.

**Feasibility.** :meth:`TerrainPlan.check` (run by :func:`plan_for_terrain`) checks every node:
leg reach and joint limits, stance wheels on their footholds, swing wheels clear of the
terrain (sphere against the height profile), the trunk box clear of the terrain, the CoM inside
the support polygon of the stance wheels. A terrain the plan cannot handle raises
:class:`PlanInfeasible` with the first violated check, the leg and the time.

Plans are cached by terrain parameters, options and heading, in memory and on disk
(:func:`plan_for_terrain`), so repeated episodes and later processes on the same terrain do not
re-plan; :func:`prepare_start_plans` plans ahead for a heading, so that the hand-over at the
start line (:func:`plan_at_start_line` with ``compute=False``) never plans inside a control call.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import pickle
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import mujoco
import numpy as np

from mpc_expert.body_nlp import BodyNlpOptions, body_frames, leg_ik, optimise_body, support_margins
from mpc_expert.models.kinematics import com_base
from mpc_expert.modes import ModeSchedule, SwingProfile, mode_number
from mpc_expert.params import VehicleParams, vehicle_params
from mpc_expert.problem import NX, WHEEL_REF_HEIGHTS, U, X
from mpc_expert.reference import input_reference
from mpc_expert.solver_kernels import interpolate_rows

__all__ = ["resolve_plan_options", "plan_at_start_line", "prepare_start_plans", "cached_plan", "clear_plan_cache", "START_LINE_HEADINGS", "PlanOptions", "PlanInfeasible", "Foothold", "TerrainPlan", "PlanReference", "footholds",
           "plan_crossing", "plan_for_terrain"]

_FRONT = (0, 1)


class PlanInfeasible(ValueError):
    """The planner cannot produce a feasible plan for this terrain; the message says why."""


@dataclass(frozen=True)
class PlanOptions:
    """Settings of the trench/stairs planner (SI units).

    Attributes:
        speed: driving speed between stops (the task's target speed).
        accel: acceleration and deceleration of the drive phases.
        lead_in_m: the plan starts at ``speed`` with the front wheels this far before the first stop.
        edge_margin_m: closest a stance wheel centre comes to an edge it must not roll over.
        landing_extra_m: a swing lands this far past the start of the next foothold.
        swing_time_s, prep_time_s, settle_time_s: per swing: its duration, the body preparation
            before it and the pause after touch-down.
        clearance_m: swing apex above the higher side of the edge.
        nominal_hip_height_m: hip above wheel centre while driving (standing posture 0.2476).
        step_hip_height_m: hip above wheel centre while stepping (lowered for reach).
        crouch_m: while a pair steps, the other pair stands this much nearer to it than nominal
            (the CoM then lies further inside the three-wheel support).
        swing_x_window: the part of the swing (phase 0..1) in which the wheel moves forward
            (it rises over 0..0.35 and comes down over 0.65..1).
        both_pairs_order: the swing order when both pairs stop at edges at once (stairs).
        swing_back_fraction: a stepping wheel starts this fraction of its step behind its hip
            (front pair, rear pair: the CoM shift moves the hips back for a front step, ahead for a rear one).
        max_wheelbase_change_m: how far the other pair's stop may move to fit its foothold.
        com_shift_fraction: before a swing the CoM moves this fraction of the way from the
            wheels' mean x to the mean x of the three that stay (front pair, rear pair).
        pitch_fraction: trunk pitch as a fraction of the front/rear foothold slope.
        dt: node spacing of the plan (s).
        max_reach_fraction: longest hip-wheel distance allowed, as a fraction of thigh + shank.
        min_support_margin_m: least distance of the CoM inside the support polygon.
        min_clearance_m: least swing and trunk clearance above the terrain.
        optimise, nlp_dt, nlp_iterations, nlp_tolerance, nlp_inequality_tolerance: stage 3,
            the dynamics NLP over the whole plan (see :func:`_optimise`): node spacing, SQP
            iterations, the largest equality/dynamics violation accepted, and how far below zero
            an inequality may end (they are relaxed barriers, soft as in the MPC; units of the
            constraint: N, N m, rad). ``require_dynamics_certificate``: raise when the NLP does
            not certify the plan, or its solution cannot be the plan (default: record it in
            ``plan.checks["nlp_certified"]``, ``["nlp_problem"]``, ``["nlp_adopted"]`` and
            ``["nlp_adoption_problem"]``, and track stage 2's plan). ``nlp_joint_barrier``: the joint
            limits' relaxed barrier (mu, delta) in the NLP (mu 1 let the stairs' NLP take a hind
            HFE 0.016 rad past its limit); ``nlp_friction_barrier`` the friction cones' (20, 1
            left the trench of 0.16 m 3.9 N short of a cone, against 1.4 N with the default).
            ``nlp_wheel_position_time_constant``: the NLP's
            wheel-position rows (None: off; the stairs' stance wheels then slid 2.8 cm along
            the treads). ``plan_from_nlp``: a certified NLP solution replaces stage 2's states and
            inputs as the plan, once it passes the feasibility checks on its own wheel centres,
            reach and trunk (off: the NLP only certifies). ``nlp_wheel_path_tolerance_m``: the
            farthest the NLP's wheel centres may be from the sequencer's paths for it to be the
            plan.
        joint_margin_rad, max_body_shift_m: body placement: where a joint comes within this
            margin of its limit, the base is shifted (up to this far) to restore it.
        optimise_body: choose the CoM, attitude and joints by the body NLP
            (:mod:`mpc_expert.body_nlp`, the sequencer's poses its initial guess), which
            maximises each swing's support margin up to ``target_support_margin_m``; off, the
            sequencer's poses are the plan.
    """

    speed: float = 0.3
    accel: float = 0.4
    lead_in_m: float = 0.3
    edge_margin_m: float = 0.02
    landing_extra_m: float = 0.005
    swing_time_s: float = 0.8
    prep_time_s: float = 0.5
    settle_time_s: float = 0.4
    clearance_m: float = 0.04
    nominal_hip_height_m: float = 0.2476
    step_hip_height_m: float = 0.19
    crouch_m: float = 0.08
    swing_back_fraction: tuple = (0.3, 0.0)
    swing_x_window: tuple = (0.15, 0.8)
    both_pairs_order: tuple = (2, 3, 0, 1)
    max_wheelbase_change_m: float = 0.1
    com_shift_fraction: tuple = (0.6, 0.8)
    pitch_fraction: float = 1.0
    dt: float = 0.02
    max_reach_fraction: float = 0.97
    min_support_margin_m: float = 0.005
    min_clearance_m: float = 0.01
    joint_margin_rad: float = 0.05
    max_body_shift_m: float = 0.08
    optimise: bool = True
    nlp_dt: float = 0.02
    nlp_iterations: int = 80
    nlp_tolerance: float = 1e-2
    nlp_inequality_tolerance: float = 0.1
    nlp_joint_barrier: tuple = (10.0, 0.05)
    nlp_friction_barrier: tuple = (5.0, 0.5)
    require_dynamics_certificate: bool = False
    nlp_wheel_position_time_constant: float | None = 0.1
    nlp_wheel_path_tolerance_m: float = 0.01
    plan_from_nlp: bool = True
    optimise_body: bool = True
    target_support_margin_m: float = 0.04

    @classmethod
    def for_terrain(cls, terrain, **overrides) -> "PlanOptions":
        """Defaults per kind of terrain: a gap (the trench) as above; a climb (``terrain.climbs``:
        stairs) with shorter pauses (16 swings), a higher stepping hip (the upper tread is closer),
        a level trunk (pitching nose-up sweeps the knee-back legs towards their HFE limit), the
        rear pair first when both pairs stop at their risers, and the wheel rising higher and
        earlier before it moves over the riser nose (with 0.6 s swings and forward motion from
        15 % of the swing, the tracked wheel lagged 4 cm below the plan and struck the nose)."""
        if getattr(terrain, "climbs", False):
            base = dict(prep_time_s=0.3, settle_time_s=0.2, step_hip_height_m=0.21, pitch_fraction=0.0,
                        both_pairs_order=(2, 3, 0, 1), clearance_m=0.05, swing_x_window=(0.3, 0.85))
            base.update(overrides)
            overrides = base
        return cls(**overrides)

    def __post_init__(self) -> None:
        for name in ("speed", "accel", "swing_time_s", "dt", "nominal_hip_height_m", "step_hip_height_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PlanOptions.{name} must be > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class Foothold:
    """A flat stretch ``[x0, x1]`` of the profile at ``height`` where a wheel centre may stand."""

    x0: float
    x1: float
    height: float


def footholds(terrain, params: VehicleParams, options: PlanOptions, x_start: float, x_end: float,
              resolution: float = 0.001, jump: float = 0.005) -> list[Foothold]:
    """The footholds along the centre line between ``x_start`` and ``x_end`` (see the module
    docstring); segments too short to stand on are left out."""
    xs = np.arange(x_start, x_end + resolution, resolution)
    h = np.asarray(terrain.height(xs, np.zeros_like(xs)), dtype=float)
    cuts = np.flatnonzero(np.abs(np.diff(h)) > jump) + 1
    bounds = [0, *cuts.tolist(), len(xs)]
    segs = [(xs[a], xs[b - 1], float(np.median(h[a:b]))) for a, b in zip(bounds, bounds[1:])]
    r, m = params.wheel_radius, options.edge_margin_m
    out = []
    for k, (a, b, z) in enumerate(segs):
        # a drop behind or ahead: the contact point (under the centre) must stay on the segment;
        # a rise: the sphere must also stay clear of the riser face
        lo = a if k == 0 else a + (m if segs[k - 1][2] < z else r + m)
        hi = b if k == len(segs) - 1 else b - (m if segs[k + 1][2] < z else r + m)
        if hi - lo > 1e-3:
            out.append(Foothold(float(lo), float(hi), z))
    return out


def _smooth(s):
    s = np.clip(s, 0.0, 1.0)
    return s * s * (3 - 2 * s)


@dataclass
class TerrainPlan:
    """A full-state plan over a terrain feature; see the module docstring.

    Attributes:
        times: node times (T,), from 0.
        x_ref, u_ref: states (T, 24) and inputs (T, 28) in the MPC's layout (Eqs. 15-16).
        stance: contact flags (T, 4).
        wheels: the wheel-centre targets (T, 3, 4), world: stage 2's states' by the MPC's
            kinematics, on the sequencer's paths (``wheel_paths``); ``wheel_vel`` their
            velocities. The MPC's wheel rows and the WBC's swing tasks track them; the dynamics
            NLP's own wheel centres stay within ``nlp_wheel_path_tolerance_m`` of them.
        schedule: the mode schedule (times from 0).
        support_heights: terrain height under each wheel's foothold (T, 4).
        terrain: the terrain's parameters; ``options``: the planner's; ``planning_time_s``.
        checks: name -> worst value of each feasibility check (filled by :meth:`check`, and
            by the dynamics NLP: ``nlp_*``).
        nlp: the dynamics NLP's solution (:class:`~mpc_expert.solver.Plan`) or None.
    """

    times: np.ndarray
    x_ref: np.ndarray
    u_ref: np.ndarray
    stance: np.ndarray
    wheels: np.ndarray
    wheel_vel: np.ndarray
    schedule: ModeSchedule
    support_heights: np.ndarray
    terrain: dict
    options: PlanOptions
    planning_time_s: float = 0.0
    checks: dict = field(default_factory=dict)
    nlp: object = None  # the dynamics NLP's solution (a solver Plan), when optimised
    wheel_paths: np.ndarray | None = None  # the sequencer's wheel paths (T, 3, 4), world
    kinematic_x_ref: np.ndarray | None = None  # stage 2's states and inputs, when the NLP's replaced them
    kinematic_u_ref: np.ndarray | None = None
    _state_wheels: np.ndarray | None = field(default=None, repr=False)  # the states' wheel centres (T, 3, 4)
    _reach: np.ndarray | None = field(default=None, repr=False)  # hip-wheel distances (T, 4)
    _trunk_corners: np.ndarray | None = field(default=None, repr=False)  # trunk bottom corners (T, 4, 3)

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    @property
    def start_front_x(self) -> float:
        """Mean x of the front wheel centres at the plan start (the hand-over point)."""
        return float(self.wheels[0, 0, list(_FRONT)].mean())

    def wheels_at(self, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Planned wheel centres and velocities at time(s) ``t`` (plan time), (…, 3, 4)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        n = len(self.times)
        pos = interpolate_rows(t, self.times, self.wheels.reshape(n, -1)).reshape(-1, 3, 4)
        vel = interpolate_rows(t, self.times, self.wheel_vel.reshape(n, -1)).reshape(-1, 3, 4)
        return pos, vel

    # -- feasibility -------------------------------------------------------------------------
    def check(self, terrain, params: VehicleParams) -> dict:
        """Run the feasibility checks; raise :class:`PlanInfeasible` on the first failure."""
        o = self.options
        r = params.wheel_radius
        l1 = float(np.linalg.norm(params.legs[0].knee))
        l2 = float(np.linalg.norm(params.legs[0].wheel[[0, 2]]))
        q = self.x_ref[:, X.q]
        lo, hi = params.joint_lower, params.joint_upper
        checks = {}
        # joint limits (IK clipped to reach shows up here and in the reach check)
        margin = np.minimum(q - lo, hi - q)
        k, j = np.unravel_index(np.argmin(margin), margin.shape)
        checks["joint_limit_margin_rad"] = float(margin[k, j])
        if margin[k, j] < 0:
            raise PlanInfeasible(f"joint {j} ({'HFE' if j % 2 == 0 else 'KFE'} of leg {j // 2}) leaves its "
                                 f"limits by {-margin[k, j]:.3f} rad at t = {self.times[k]:.2f} s")
        reach = self._reach
        kk, i = np.unravel_index(np.argmax(reach), reach.shape)
        checks["max_reach_m"] = float(reach[kk, i])
        if reach[kk, i] > o.max_reach_fraction * (l1 + l2):
            raise PlanInfeasible(
                f"leg {i} would have to reach {reach[kk, i]:.3f} m from its hip at t = {self.times[kk]:.2f} s; "
                f"the leg reaches {o.max_reach_fraction * (l1 + l2):.3f} m ({o.max_reach_fraction:.0%} of "
                f"thigh + shank): the terrain feature is beyond what the kinematics allow")
        wheels = self.state_wheels
        # the legs put each wheel on its path (after the reach check: a leg clipped at full reach
        # would not); stage 2's by construction, the dynamics NLP's within its tolerance
        if self.wheel_paths is not None:
            tolerance = 1e-3 if self.kinematic_x_ref is None else o.nlp_wheel_path_tolerance_m
            off = np.abs(wheels - self.wheel_paths).max(axis=1)
            checks["wheels_off_paths_m"] = float(off.max())
            if off.max() > tolerance:
                kk, i = np.unravel_index(np.argmax(off), off.shape)
                raise PlanInfeasible(f"wheel {i} is {off[kk, i]:.3f} m off its path at t = {self.times[kk]:.2f} s")
        # stance wheels on their footholds, at foothold height
        zs = wheels[:, 2, :]
        hs = np.asarray(terrain.height(wheels[:, 0, :], wheels[:, 1, :]))
        off = np.where(self.stance > 0, np.abs(hs - self.support_heights), 0.0)
        checks["stance_off_foothold_m"] = float(off.max())
        if off.max() > 1e-3:
            kk, i = np.unravel_index(np.argmax(off), off.shape)
            raise PlanInfeasible(f"stance wheel {i} is off its foothold at t = {self.times[kk]:.2f} s "
                                 f"(terrain {hs[kk, i]:.3f} m, planned {self.support_heights[kk, i]:.3f} m)")
        # swing wheels clear of the terrain (sphere vs the height profile with its risers): no
        # penetration anywhere, and ``min_clearance_m`` while over the edge (off both footholds)
        prof_x = np.arange(wheels[:, 0].min() - 0.3, wheels[:, 0].max() + 0.3, 0.002)
        prof_z = np.asarray(terrain.height(prof_x, np.zeros_like(prof_x)))
        clear = np.full(zs.shape, np.inf)
        for i in range(4):
            swing = np.flatnonzero(self.stance[:, i] == 0)
            if not len(swing):
                continue
            wx, wz = wheels[swing, 0, i], zs[swing, i]
            dxs = np.abs(prof_x[None, :] - wx[:, None])
            dzs = np.maximum(wz[:, None] - prof_z[None, :], 0.0)
            dist = np.where(dxs <= r + 0.05, np.hypot(dxs, dzs), np.inf).min(axis=1)
            # each swing's lift-off and landing heights
            runs = np.split(swing, np.flatnonzero(np.diff(swing) > 1) + 1)
            g_from = np.concatenate([np.full(len(rn), self.support_heights[max(rn[0] - 1, 0), i]) for rn in runs])
            g_to = np.concatenate([np.full(len(rn), self.support_heights[min(rn[-1] + 1, len(zs) - 1), i])
                                   for rn in runs])
            h_under = np.asarray(terrain.height(wx, 0 * wx))
            over_edge = (np.abs(h_under - g_from) > 1e-3) & (np.abs(h_under - g_to) > 1e-3)
            over_edge |= wz - r - np.maximum(g_from, g_to) > o.clearance_m / 2
            need = np.where(over_edge, o.min_clearance_m, -1e-3)
            clear[swing, i] = dist - r - need
        checks["min_swing_clearance_m"] = float(clear.min()) if np.isfinite(clear).any() else float("inf")
        if clear.min() < 0:
            kk, i = np.unravel_index(np.argmin(clear), clear.shape)
            raise PlanInfeasible(f"swing wheel {i} misses its clearance from the terrain by {-clear[kk, i]:.3f} m "
                                 f"at t = {self.times[kk]:.2f} s (needs {o.min_clearance_m} m over an edge, no "
                                 f"contact elsewhere)")
        # trunk box bottom corners above the terrain
        corners = self._trunk_corners
        hz = np.asarray(terrain.height(corners[..., 0], corners[..., 1]))
        tc = (corners[..., 2] - hz).min()
        checks["min_trunk_clearance_m"] = float(tc)
        if tc < o.min_clearance_m:
            kk = int(np.argmin((corners[..., 2] - hz).min(axis=1)))
            raise PlanInfeasible(f"the trunk comes within {tc:.3f} m of the terrain at t = {self.times[kk]:.2f} s")
        # static support: CoM inside the polygon of the stance wheels
        sm = self.support_margin()
        checks["min_support_margin_m"] = float(sm.min())
        checks["min_zmp_support_margin_m"] = float(self.zmp_support_margin(params).min())
        if sm.min() < o.min_support_margin_m:
            kk = int(np.argmin(sm))
            raise PlanInfeasible(f"the CoM is {sm[kk]:.3f} m inside the support polygon at t = {self.times[kk]:.2f} s "
                                 f"(stance {self.stance[kk].astype(int).tolist()}; needs {o.min_support_margin_m} m)")
        self.checks = checks
        return checks

    def zmp_support_margin(self, params: VehicleParams) -> np.ndarray:
        """Distance of the zero-moment point (cart-table: the CoM less its height over the stance
        wheels' contact plane times its horizontal acceleration over g) inside the stance
        wheels' polygon at every node; the planned accelerations by differences."""
        acc = np.gradient(self.x_ref[:, X.v], self.options.dt, axis=0)
        wheels = self.state_wheels
        contact_z = np.array([wheels[k, 2, st > 0].mean() for k, st in enumerate(self.stance)]) - params.wheel_radius
        zmp = self.x_ref[:, X.p_xy] - ((self.x_ref[:, X.p_z] - contact_z) / -params.gravity[2])[:, None] * acc[:, :2]
        return support_margins(wheels[:, :2], self.stance, zmp)

    def support_margin(self) -> np.ndarray:
        """CoM distance inside the stance wheels' polygon at every node (see
        :func:`~mpc_expert.body_nlp.support_margins`)."""
        return support_margins(self.state_wheels[:, :2], self.stance, self.x_ref[:, X.p_xy])

    @property
    def state_wheels(self) -> np.ndarray:
        """The wheel centres of the plan's states (T, 3, 4), by the MPC's kinematics: ``wheels``
        for stage 2's plan, the dynamics NLP's own for its."""
        return self.wheels if self._state_wheels is None else self._state_wheels

    def set_states(self, params: VehicleParams, x_ref: np.ndarray, u_ref: np.ndarray) -> None:
        """Make ``x_ref``, ``u_ref`` the plan's states and inputs, with the geometry the
        feasibility checks read from them (wheel centres, leg reach, trunk corners)."""
        base, R, wheels = body_frames(params, x_ref[:, X.p], x_ref[:, X.theta], x_ref[:, X.q])
        self.x_ref, self.u_ref, self._state_wheels = x_ref, u_ref, wheels
        self._reach, self._trunk_corners = _reach_and_corners(params, base, R, wheels)

def _place_body(legs_at, base_x, W_x, hip_y, ST, lo, hi, max_reach, o) -> np.ndarray:
    """Body placement: where the heuristic base position leaves a joint within
    ``o.joint_margin_rad`` of its limit or a leg beyond its reach, shift the base along the heading
    (a grid search per node for the smallest shift that restores the margins and keeps the CoM in
    the support polygon), held over each such stretch and blended in and out over
    ``o.prep_time_s``. Returns the shift per node (zero where nothing is needed)."""
    T = len(base_x)

    def margins(bx_):
        q_, reach_, cb, com_s = legs_at(bx_)
        jm = np.minimum(q_ - lo, hi - q_).min(axis=1)
        rm = max_reach - reach_.max(axis=1)
        return jm, rm, com_s, cb[:, 1]

    jm, rm, _, _ = margins(base_x)
    bad = (jm < o.joint_margin_rad) | (rm < 0)
    if not bad.any():
        return np.zeros(T)
    grid = np.linspace(-o.max_body_shift_m, o.max_body_shift_m, 33)
    cand = [margins(base_x + d) for d in grid]
    wheels_sl = np.stack([W_x, np.broadcast_to(hip_y, W_x.shape)], axis=1)
    support = [support_margins(wheels_sl, ST, np.column_stack([cs_d, cl_d])) for _, _, cs_d, cl_d in cand]
    best = np.zeros(T)
    for k in np.flatnonzero(bad):
        scores = []
        for d, (jm_d, rm_d, _, _), sm_d in zip(grid, cand, support):
            sm = sm_d[k]
            feasible = jm_d[k] >= o.joint_margin_rad and rm_d[k] >= 0 and sm >= o.min_support_margin_m
            worst = min(jm_d[k] / o.joint_margin_rad, rm_d[k] / 0.01, sm / 0.01 if np.isfinite(sm) else 1.0)
            scores.append((0 if feasible else 1, abs(d) if feasible else -worst, d))
        best[k] = min(scores)[2]
    # hold the shift over each contiguous stretch (its largest magnitude), blend in and out
    shift = np.zeros(T)
    n_blend = max(int(round(o.prep_time_s / o.dt)), 1)
    idx = np.flatnonzero(bad)
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    for run in runs:
        v = best[run][np.argmax(np.abs(best[run]))]
        prof = np.zeros(T)
        prof[run[0]:run[-1] + 1] = 1.0
        for j in range(1, n_blend + 1):
            a = 1.0 - j / (n_blend + 1)
            ramp = a * a * (3 - 2 * a)
            if run[0] - j >= 0:
                prof[run[0] - j] = max(prof[run[0] - j], ramp)
            if run[-1] + j < T:
                prof[run[-1] + j] = max(prof[run[-1] + j], ramp)
        take = np.abs(v * prof) > np.abs(shift)
        shift[take] = (v * prof)[take]
    return shift


def _trapezoid(distance: float, v0: float, vmax: float, accel: float, dt: float) -> np.ndarray:
    """Positions (from 0) at spacing ``dt`` of a drive over ``distance`` starting at ``v0`` and
    ending at rest: cruise at ``vmax``, brake at ``accel``."""
    if distance <= 1e-6:
        return np.zeros(1)
    # time-optimal bang-cruise-bang profile, sampled by integrating
    s, v, out = 0.0, v0, [0.0]
    while s < distance - 1e-6:
        brake = v * v / (2 * accel)
        if distance - s <= brake + 1e-9:
            v = max(v - accel * dt, 0.02)
        else:
            v = min(v + accel * dt, vmax)
        s = min(s + v * dt, distance)
        out.append(s)
        if len(out) > 100000:
            raise PlanInfeasible("drive phase does not terminate")
    return np.array(out)


def plan_crossing(terrain, params: VehicleParams | None = None, options: PlanOptions | None = None,
                  x_goal: float | None = None, yaw: float = 0.0) -> TerrainPlan:
    """Plan the crossing of ``terrain``'s feature along +x (no cache; see :func:`plan_for_terrain`).

    The plan starts driving at ``options.speed`` along the heading ``yaw`` (rad; the edges run
    along y, so with a yaw each wheel meets an edge at its own distance: the plan works in the
    heading frame with per-wheel footholds), centred on y = 0, the front wheels ``lead_in_m``
    before their first stop, and ends at rest with the rear wheels past ``x_goal`` (default the
    feature end plus a wheelbase and 0.3 m).
    """
    start = time.perf_counter()
    P = params or vehicle_params()
    o = options or PlanOptions.for_terrain(terrain)
    r = P.wheel_radius
    if not abs(yaw) < 0.5:
        raise PlanInfeasible(f"heading {yaw:.2f} rad is too far from the crossing direction (+x)")
    hip_x = np.array([leg.hip[0] for leg in P.legs])
    hip_y = np.array([leg.hip[1] + leg.wheel[1] for leg in P.legs])  # wheel-centre y in the trunk frame
    wheelbase = float(hip_x[0] - hip_x[2])
    x_feat = float(terrain.feature_end_x)
    x_goal = x_feat + wheelbase + 0.3 if x_goal is None else float(x_goal)
    base_holds = footholds(terrain, P, o, x_start=-5.0, x_end=x_goal + wheelbase + 0.05)
    if len(base_holds) < 2:
        raise PlanInfeasible("the terrain has no edge to step over: trajectory mode is for trench and stairs")
    # heading-frame coordinate s of a world line x = X for the wheel at lateral offset l
    cy, sy = math.cos(yaw), math.sin(yaw)
    to_s = lambda X, i: (X + hip_y[i] * sy) / cy  # noqa: E731
    holds = [[Foothold(to_s(f.x0, i), to_s(f.x1, i), f.height) for f in base_holds] for i in range(4)]
    last = len(base_holds) - 1
    front0 = min(holds[0][0].x1, holds[1][0].x1) - o.lead_in_m
    wx = np.array([front0, front0, front0 - wheelbase, front0 - wheelbase])
    seg = [0, 0, 0, 0]
    # node arrays: wheel s, wheel z, foothold height under each wheel, stance, CoM s target, hip height
    W_x, W_z, G_z, ST, CX, HH = [], [], [], [], [], []
    events: list[tuple[float, int]] = []
    steps: list[float] = []
    hip_h = o.nominal_hip_height_m
    cx = float(wx.mean())

    def push(wxk, wzk, gzk, st, cxk, hh):
        W_x.append(np.array(wxk, dtype=float))
        W_z.append(np.array(wzk, dtype=float))
        G_z.append(np.array(gzk, dtype=float))
        ST.append(np.array(st, dtype=float))
        CX.append(float(cxk))
        HH.append(float(hh))

    def ground():
        return np.array([holds[i][seg[i]].height for i in range(4)])

    v_start = o.speed
    all_stance = [1, 1, 1, 1]
    while True:
        if all(k == last for k in seg):  # on the goal foothold: drive on, back to the nominal posture
            sg = to_s(x_goal, 2)
            target, block = np.array([sg + wheelbase] * 2 + [sg] * 2), []
        else:
            # the stepping pair stops at its edges (each wheel at its own), ``swing_back_fraction``
            # of the step behind the hips (the knees point backwards: reach is longer ahead of the
            # hip than behind it); the other pair ``crouch_m`` nearer to it than nominal, clamped
            # into its footholds (up to ``max_wheelbase_change_m``); front pair first
            target = None
            cands = []
            # both pairs at their edges at once (stairs whose run is near the wheelbase: the front
            # climbs a step while the rear climbs the one below)
            if seg[2] < seg[0] < last and seg[0] == seg[1] and seg[2] == seg[3]:
                tgt = np.array([holds[i][seg[i]].x1 for i in range(4)])
                wb = float(tgt[[0, 1]].mean() - tgt[[2, 3]].mean())
                if abs(wb - wheelbase) <= o.max_wheelbase_change_m and np.all(tgt >= wx - 1e-9):
                    target, block = tgt, list(o.both_pairs_order)
            if target is None and seg[0] < last and seg[0] == seg[1]:
                cands.append(([0, 1], [2, 3], -1.0, o.swing_back_fraction[0]))
            if target is None and seg[2] < min(seg[0], seg[1]) and seg[2] == seg[3]:
                cands.append(([2, 3], [0, 1], 1.0, o.swing_back_fraction[1]))
            for blk, oth, sign, back in cands:
                if target is not None:
                    break
                tgt = np.zeros(4)
                ok = True
                for i, j in zip(blk, oth):
                    edge = holds[i][seg[i]].x1
                    d = holds[i][seg[i] + 1].x0 + o.landing_extra_m - edge
                    want = edge + sign * (wheelbase + sign * back * d - o.crouch_m)
                    h = holds[j][seg[j]]
                    other = min(max(want, h.x0), h.x1)
                    ok &= abs(other - want) <= o.max_wheelbase_change_m
                    tgt[i], tgt[j] = edge, other
                if ok and np.all(tgt >= wx - 1e-9):
                    target, block = tgt, blk
            if target is None:
                raise PlanInfeasible(
                    f"no stop fits the footholds with the front wheels at s = {wx[0]:.3f} m and the rear at "
                    f"{wx[2]:.3f} m: the terrain's spacing does not suit the vehicle's wheelbase")
        travel = target - wx
        prof = _trapezoid(float(travel.max()), v_start, o.speed, o.accel, o.dt)
        prof = prof / max(prof[-1], 1e-9)
        n = len(prof)
        hh0, cx0 = hip_h, cx - float(wx.mean())
        for k in range(1 if W_x else 0, n):
            a = _smooth(k / max(n - 1, 1) * 2.0)  # posture back to nominal over the first half
            hip_h = hh0 + (o.nominal_hip_height_m - hh0) * a
            wxk = wx + travel * prof[k]
            cx = float(wxk.mean()) + cx0 * (1 - a)
            push(wxk, r + ground(), ground(), all_stance, cx, hip_h)
        wx = target.copy()
        v_start = 0.0
        if not block:
            break
        # the body's anchor during the block: the mean wheel position as it goes (one pair), or
        # where the block started (both pairs: otherwise the body follows the wheels that have
        # stepped and the last wheel is left far behind its hip, past the HFE limit)
        m0 = float(wx.mean())
        for i in block:
            nxt = seg[i] + 1
            land = holds[i][nxt].x0 + o.landing_extra_m
            if land > holds[i][nxt].x1:
                raise PlanInfeasible(f"the foothold after s = {wx[i]:.3f} m is too short to land on")
            # preparation: lower the body, move the CoM towards the centroid of the other three
            others = [j for j in range(4) if j != i]
            frac = o.com_shift_fraction[0 if i in _FRONT else 1]
            anchor = m0 if len(block) == 4 else float(wx.mean())
            cx_target = float(anchor + frac * (wx[others].mean() - anchor))
            n_prep = max(int(round(o.prep_time_s / o.dt)), 1)
            h0, c0 = hip_h, cx
            for k in range(1, n_prep + 1):
                a = _smooth(k / n_prep)
                push(wx, r + ground(), ground(), all_stance, c0 + (cx_target - c0) * a,
                     h0 + (o.step_hip_height_m - h0) * a)
            hip_h, cx = o.step_hip_height_m, cx_target
            # the swing: x smooth, z up to the apex and down (Eq. 40 generalised to a height change)
            g0, g1 = holds[i][seg[i]].height, holds[i][nxt].height
            z0, z1 = r + g0, r + g1
            apex = max(z0, z1) + o.clearance_m
            t_swing = (len(W_x) - 1) * o.dt  # the last node before the lift (s = 0)
            n_sw = max(int(round(o.swing_time_s / o.dt)), 2)
            st = [1, 1, 1, 1]
            st[i] = 0
            x_from = wx[i]
            w0, w1 = o.swing_x_window
            for k in range(1, n_sw + 1):
                sk = k / n_sw
                wxk = wx.copy()
                wzk = r + ground()
                gzk = ground()
                wxk[i] = x_from + (land - x_from) * _smooth((sk - w0) / (w1 - w0))
                if sk <= 0.5:
                    wzk[i] = z0 + (apex - z0) * _smooth(sk / 0.35)
                else:
                    wzk[i] = apex + (z1 - apex) * _smooth((sk - 0.65) / 0.35)
                gzk[i] = g0 + (g1 - g0) * _smooth(sk)
                push(wxk, wzk, gzk, st if k < n_sw else all_stance, cx, hip_h)
            events += [(t_swing, mode_number(st)), (t_swing + n_sw * o.dt, 15)]
            steps.append(land - x_from)
            wx[i] = land
            seg[i] = nxt
            n_settle = max(int(round(o.settle_time_s / o.dt)), 1)
            for _ in range(n_settle):
                push(wx, r + ground(), ground(), all_stance, cx, hip_h)

    W_x, W_z, G_z, ST = (np.array(a) for a in (W_x, W_z, G_z, ST))
    CX, HH = np.array(CX), np.array(HH)
    T = len(W_x)
    times = np.arange(T) * o.dt

    # trunk pose from the wheels (no HAA: the wheel centres' y is fixed in the trunk frame)
    front_g = G_z[:, list(_FRONT)].mean(axis=1)
    rear_g = G_z[:, [2, 3]].mean(axis=1)
    pitch = o.pitch_fraction * np.arctan2(rear_g - front_g, wheelbase)  # ZYX pitch > 0: nose down
    cp, sp = np.cos(pitch), np.sin(pitch)
    base_z = (G_z + r).mean(axis=1) + HH  # mean hip height above the wheel centres (mean hip x = 0)
    l1 = float(np.linalg.norm(P.legs[0].knee))
    l2 = float(np.linalg.norm(P.legs[0].wheel[[0, 2]]))
    qs = ca.SX.sym("q", 8)
    com_f = ca.Function("com", [qs], [com_base(P, qs)]).map(T)
    lo, hi = P.joint_lower, P.joint_upper
    max_reach = o.max_reach_fraction * (l1 + l2)

    def legs_at(bx_: np.ndarray):
        """IK of all legs for base positions ``bx_`` (T,): joints, reach, CoM s."""
        q_ = np.zeros((T, 8))
        reach_ = np.zeros((T, 4))
        for i in range(4):
            dxw = W_x[:, i] - bx_
            dzw = W_z[:, i] - base_z
            bx = cp * dxw - sp * dzw  # world offset base -> wheel centre, in the trunk frame
            bz = sp * dxw + cp * dzw
            q1, q2, d = leg_ik(bx - hip_x[i], bz - P.legs[i].hip[2], l1, l2)
            q_[:, 2 * i], q_[:, 2 * i + 1], reach_[:, i] = q1, q2, d
        cb = np.array(com_f(q_.T)).T  # (T, 3), trunk frame
        return q_, reach_, cb, bx_ + cp * cb[:, 0] + sp * cb[:, 2]

    base_x = CX.copy()
    for _ in range(4):  # the base where the whole-body CoM is at its target x
        q, reach, c_b, com_x = legs_at(base_x)
        base_x = base_x + (CX - com_x)
    base_x = base_x + _place_body(legs_at, base_x, W_x, hip_y, ST, lo, hi, max_reach, o)
    q, reach, c_b, com_x = legs_at(base_x)
    # the sequencer's CoM, in the heading frame (s, l, z), then rotated into the world
    rot = lambda s_, l_: (cy * s_ - sy * l_, sy * s_ + cy * l_)  # noqa: E731
    com_s = base_x + cp * c_b[:, 0] + sp * c_b[:, 2]
    com_z = base_z - sp * c_b[:, 0] + cp * c_b[:, 2]
    com = np.column_stack([*rot(com_s, c_b[:, 1]), com_z])
    roll = np.zeros(T)  # no abduction joints: the trunk stays level across the heading
    body = None
    if o.optimise_body:
        try:
            body = optimise_body(P, W_x, W_z, hip_y, ST, base_x, base_z, pitch, o.dt, o.joint_margin_rad, max_reach,
                                 BodyNlpOptions(target_support_margin_m=o.target_support_margin_m))
        except RuntimeError as err:
            raise PlanInfeasible(f"{err}: the wheel paths leave the legs no pose within their limits "
                                 f"(the plan's longest step is {max(steps, default=0.0):.3f} m; {terrain!r})") from None
        pitch, q = body.pitch, body.q
        com = np.column_stack([*rot(body.com[:, 0], body.com[:, 1]), body.com[:, 2]])
    plan = _assemble_plan(P, times, com, roll, pitch, q, yaw, ST, G_z, events, terrain, o)
    plan.wheel_paths = np.stack([*rot(W_x, np.broadcast_to(hip_y, W_x.shape)), W_z], axis=1)
    try:
        plan.check(terrain, P)
    except PlanInfeasible as err:
        raise PlanInfeasible(f"{err} (the plan's longest step is {max(steps, default=0.0):.3f} m; "
                             f"{terrain!r})") from None
    if body is not None:
        plan.checks.update({"body_nlp_status": body.status, "body_nlp_iterations": body.iterations,
                            "body_nlp_time_s": body.solve_time_s,
                            "body_nlp_swing_margins_m": [float(v) for v in body.swing_margins]})
    if o.optimise:
        _optimise(plan, P)
        if plan.checks["nlp_adopted"]:  # the NLP's solution is the plan: check it as such
            _check_nlp_plan(plan, terrain, P)
    plan.planning_time_s = time.perf_counter() - start
    return plan


def _assemble_plan(P: VehicleParams, times: np.ndarray, com: np.ndarray, roll: np.ndarray, pitch: np.ndarray,
                   q: np.ndarray, yaw: float, ST: np.ndarray, G_z: np.ndarray, events: list, terrain,
                   o: PlanOptions) -> "TerrainPlan":
    """The full-state plan from the body poses at every node: wheel centres by the MPC's
    kinematics, velocities and rates by differences, the weight shared among the stance wheels
    as the CoM's position over them demands (static loads: with three wheels the only
    solution, with four the least-norm one)."""
    T = len(times)
    theta = np.column_stack([roll, pitch, np.full(T, yaw)])
    base, R, wheels = body_frames(P, com, theta, q)
    grad = lambda a: np.gradient(a, o.dt, axis=0)  # noqa: E731
    x = np.zeros((T, NX))
    x[:, X.v] = grad(com)
    x[:, X.omega] = _world_rates(theta, grad(theta))
    x[:, X.p] = com
    x[:, X.theta] = theta
    x[:, X.q] = q
    cyaw, syaw = math.cos(yaw), math.sin(yaw)
    wheel_vel = grad(wheels)
    rolling = cyaw * wheel_vel[:, 0, :] + syaw * wheel_vel[:, 1, :]  # along the heading
    qd = grad(q)
    x[:, X.w] = np.where(ST > 0, _rolling_wheel_speeds(P, rolling, R[:, :, 1], x[:, X.omega], qd), 0.0)
    u = input_reference(P, ST)
    u[:, U.lam_z] = _static_loads(com, wheels, ST, -P.total_mass * P.gravity[2])
    u[:, U.uj] = qd
    u[:, U.a] = grad(x[:, X.w])  # with the legs' pitch rates in the wheel speeds, their changes too
    plan = TerrainPlan(times=times, x_ref=x, u_ref=u, stance=ST, wheels=wheels, wheel_vel=wheel_vel,
                       schedule=_schedule_from(events), support_heights=G_z, terrain=terrain.as_dict(), options=o)
    plan._reach, plan._trunk_corners = _reach_and_corners(P, base, R, wheels)
    return plan


def _reach_and_corners(P: VehicleParams, base: np.ndarray, R: np.ndarray, wheels: np.ndarray):
    """Per node the hip-wheel distances in the leg planes (the trunk's x-z; T, 4) and the
    trunk's bottom corners (T, 4, 3), from the trunk origin, rotation and wheel centres."""
    hips = np.array([leg.hip for leg in P.legs])  # (4, 3), trunk frame
    rel = np.einsum("kji,kjl->kil", R, wheels - base[:, :, None]) - hips.T[None]  # trunk frame (T, 3, 4)
    hx, hy, hz = P.trunk_half_size
    corners = np.array([(cx_, cy_, -hz) for cx_ in (-hx, hx) for cy_ in (-hy, hy)])  # (4, 3)
    return np.hypot(rel[:, 0], rel[:, 2]), base[:, None, :] + np.einsum("kij,cj->kci", R, corners)


def _rolling_wheel_speeds(P: VehicleParams, rolling: np.ndarray, axle: np.ndarray, omega: np.ndarray,
                          qd: np.ndarray) -> np.ndarray:
    """Wheel joint speeds (T, 4) that roll each wheel centre at ``rolling`` (T, 4, m/s along the
    heading) without slip: the wheel's true spin about the axle (``axle``, T x 3, world) is the
    trunk's ``omega`` along it plus the leg's HFE and KFE rates plus the joint's own
    (:func:`~mpc_expert.models.kinematics.contact_point_velocity`), so the joint turns at
    ``rolling / r`` less the rest. Exact for the plans' level trunk (no roll) on level treads, where
    the axle lies in the ground plane. On the trench plan the legs' pitching makes the difference
    up to 2.3 rad/s."""
    trunk_pitch_rate = np.einsum("ki,ki->k", omega, axle)
    leg_rates = qd[:, 0::2] + qd[:, 1::2]  # HFE + KFE, leg by leg (the state's joint order)
    return rolling / P.wheel_radius - trunk_pitch_rate[:, None] - leg_rates


def _world_rates(theta: np.ndarray, theta_dot: np.ndarray) -> np.ndarray:
    """World angular velocity from ZYX Euler angles and their rates (T, 3 each)."""
    roll, pitch, yaw = theta.T
    dr, dp, dy = theta_dot.T
    cyw, syw, cp_, sp_ = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    wx = cyw * cp_ * dr - syw * dp
    wy = syw * cp_ * dr + cyw * dp
    wz = -sp_ * dr + dy
    return np.column_stack([wx, wy, wz])


def _static_loads(com: np.ndarray, wheels: np.ndarray, ST: np.ndarray, weight: float) -> np.ndarray:
    """Normal loads (T, 4) that carry ``weight`` with no moment about the CoM's ground point
    (least norm over the stance wheels; zero in swing)."""
    loads = np.zeros(ST.shape)
    for k in range(len(ST)):
        idx = np.flatnonzero(ST[k] > 0)
        A = np.vstack([np.ones(len(idx)), wheels[k, 0, idx] - com[k, 0], wheels[k, 1, idx] - com[k, 1]])
        loads[k, idx] = np.linalg.lstsq(A, [weight, 0.0, 0.0], rcond=None)[0]
    return loads


def _optimise(plan: "TerrainPlan", P: VehicleParams) -> None:
    """Stage 3, the dynamics: the whole plan as one multiple-shooting NLP over the MPC's own
    models and constraints (:class:`~mpc_expert.problem.LegoWheelOCP` at ``nlp_dt`` spacing,
    the plan's contact schedule and wheel heights, the kinematic plan as reference and initial
    guess), solved by the project's SQP (:class:`~mpc_expert.solver.SqpSolver`) offline. Its
    result certifies that the plan can be carried out under the rigid-body dynamics, the tire
    equalities, the friction cones and the torque and joint limits (``plan.checks``); with
    ``require_dynamics_certificate`` a plan it cannot make consistent raises
    :class:`PlanInfeasible`. The solution is kept as ``plan.nlp`` and, when it certifies and
    ``plan_from_nlp``, becomes the plan (:func:`_adopt_nlp_solution`)."""
    from mpc_expert.problem import Barrier, LegoWheelOCP
    from mpc_expert.solver import SqpSolver

    o = plan.options
    start = time.perf_counter()
    N = max(int(round(plan.duration / o.nlp_dt)), 2)
    ocp = LegoWheelOCP(params=P, horizon_s=N * o.nlp_dt, num_nodes=N, joint_barrier=Barrier(*o.nlp_joint_barrier),
                       friction_barrier=Barrier(*o.nlp_friction_barrier), tire_model="linear",
                       wheel_position_time_constant=o.nlp_wheel_position_time_constant)
    solver = SqpSolver(ocp, tolerance=1e-3)  # stops once steps and violation are small
    ref = PlanReference(plan, t0=0.0)
    times = np.arange(N + 1) * ocp.dt
    xr, ur = ref(times, None, None)
    solver.x[:] = xr
    solver.u[:] = ur[:N]
    solver.has_solution = True
    sol = solver.solve(xr[0], 0.0, ref, plan.schedule, max_iterations=o.nlp_iterations)
    violation = sol.max_constraint_violation
    plan.nlp = sol
    plan.checks.update({"nlp_max_violation": float(violation), "nlp_min_inequality": float(sol.min_inequality),
                        "nlp_iterations": int(sol.iterations), "nlp_time_s": time.perf_counter() - start,
                        "nlp_max_state_deviation": float(np.abs(sol.x - xr).max()),
                        "nlp_max_com_deviation_m": float(np.abs(sol.x[:, X.p] - xr[:, X.p]).max())})
    problem = _certificate_problem(solver, sol, ref, times, o)
    plan.checks["nlp_certified"] = problem is None
    plan.checks["nlp_problem"] = problem
    plan.checks["nlp_adopted"] = False
    if problem is not None and o.require_dynamics_certificate:
        raise PlanInfeasible(problem)
    if problem is None and o.plan_from_nlp:
        _adopt_nlp_solution(plan, P, sol, ocp.dt)


def _certificate_problem(solver, sol, ref: "PlanReference", times: np.ndarray, o: PlanOptions) -> str | None:
    """Why the NLP's solution ``sol`` does not certify the plan (its dynamics and equality
    residual, or its worst inequality, which constraint and when), or None."""
    violation = sol.max_constraint_violation
    if not np.isfinite(violation) or violation > o.nlp_tolerance:
        return (f"the dynamics NLP over the plan ends with constraint violation {violation:.2e} "
                f"(> {o.nlp_tolerance:g}) after {sol.iterations} iterations ({sol.status})")
    if sol.min_inequality >= -o.nlp_inequality_tolerance:
        return None
    ocp, N = solver.ocp, len(sol.u)
    _, _, h = solver.evaluate(sol.x, sol.u, solver.padded(ref.wheel_heights(times[:N], ocp.dt)), derivatives=False)
    mask = np.stack([ocp.ineq_mask(st) for st in sol.stance], axis=1)
    row, k = np.unravel_index(np.argmin(np.where(mask, h, np.inf)), h.shape)
    legs = ("LF", "RF", "LH", "RH")
    joints = [f"{leg} {j}" for leg in legs for j in ("HFE", "KFE")]
    names = ([f"{leg} friction cone" for leg in legs] + [f"{leg} wheel torque" for leg in legs] * 2
             + [f"{j} lower limit" for j in joints] + [f"{j} upper limit" for j in joints])
    return (f"the dynamics NLP over the plan violates the {names[row]} by {-h[row, k]:.3g} at "
            f"t = {times[k]:.2f} s (accepted: {o.nlp_inequality_tolerance:g})")


def _resample_nlp(sol, nlp_dt: float, times: np.ndarray, stance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The NLP's states and inputs at the plan's node ``times``: states linearly; inputs held
    over each NLP interval, as the NLP applies them; no force on a wheel the plan has in swing."""
    nodes = np.arange(len(sol.x)) * nlp_dt
    x = interpolate_rows(times, nodes, sol.x)
    k = np.clip(np.searchsorted(nodes, times + 1e-6 * nlp_dt, side="right") - 1, 0, len(sol.u) - 1)
    u = sol.u[k].copy()
    u[:, U.lam] *= np.repeat(stance > 0, 3, axis=1)
    return x, u


def _adopt_nlp_solution(plan: "TerrainPlan", P: VehicleParams, sol, nlp_dt: float) -> None:
    """Make the certified NLP solution the plan (``plan.checks["nlp_adopted"]``): its states
    and inputs at the plan's nodes become ``x_ref`` and ``u_ref``, stage 2's are kept as
    ``kinematic_x_ref`` and ``kinematic_u_ref``, and the sequencer's paths stay the wheel
    targets. :func:`_check_nlp_plan` then checks it as a plan, its wheels within
    ``nlp_wheel_path_tolerance_m`` of their paths among the rest. Without it, stage 2's states
    and its static loads are the plan, and the MPC alone finds forces consistent with them
    online."""
    x, u = _resample_nlp(sol, nlp_dt, plan.times, plan.stance)
    plan.kinematic_x_ref, plan.kinematic_u_ref = plan.x_ref, plan.u_ref
    plan.set_states(P, x, u)
    plan.checks["nlp_adopted"] = True


def _refuse_adoption(plan: "TerrainPlan", problem: str) -> None:
    """Record why the NLP's solution is not the plan; raise with ``require_dynamics_certificate``."""
    plan.checks.update({"nlp_adopted": False, "nlp_adoption_problem": problem})
    if plan.options.require_dynamics_certificate:
        raise PlanInfeasible(problem)


def _check_nlp_plan(plan: "TerrainPlan", terrain, P: VehicleParams) -> None:
    """Run the feasibility checks on the adopted NLP solution as the plan, on its own wheel
    centres, reach and trunk; one it fails puts stage 2's plan (which passed them) back, or
    raises with ``require_dynamics_certificate``."""
    nlp_checks = plan.checks
    try:
        plan.check(terrain, P)
        failure = None
    except PlanInfeasible as err:
        failure = err
        plan.set_states(P, plan.kinematic_x_ref, plan.kinematic_u_ref)
        plan.kinematic_x_ref = plan.kinematic_u_ref = None
        plan.check(terrain, P)
    plan.checks = {**nlp_checks, **plan.checks}
    if failure is not None:
        _refuse_adoption(plan, f"the dynamics NLP's plan fails a check: {failure} ({terrain!r})")


def _schedule_from(events: list[tuple[float, int]]) -> ModeSchedule:
    times, modes = [], [15]
    for t, m in events:
        if times and abs(t - times[-1]) < 1e-9:
            modes[-1] = m
            continue
        if m == modes[-1]:
            continue
        times.append(float(t))
        modes.append(int(m))
    return ModeSchedule(times, modes, SwingProfile(0.0))


_MEMORY_PLANS = 256  # plans (or refusals) kept in memory; the disk keeps every one
_plans: dict[tuple, "TerrainPlan | PlanInfeasible"] = {}
_disk_warned = False


# the sources a plan depends on (the planner, the MPC problem and solver its NLP stage uses, the
# models, the terrain, the vehicle's geometry), relative to the repository root
_PLAN_SOURCES = ("mpc_expert/planner.py", "mpc_expert/body_nlp.py", "mpc_expert/modes.py", "mpc_expert/params.py", "mpc_expert/problem.py",
                 "mpc_expert/reference.py", "mpc_expert/solver*.py", "mpc_expert/codegen.py", "mpc_expert/models/*.py",
                 "legowheel_gym/terrain.py", "legowheel_gym/robot.py", "assets/*.xml")


@functools.cache
def _code_stamp() -> str:
    """A hash of everything a plan depends on besides its arguments (:data:`_PLAN_SOURCES` and
    the versions of casadi, numpy and mujoco, whose compiler gives the vehicle's masses and
    inertias from the MJCF): a plan cached on disk by another version of any of them is never
    loaded, and edits elsewhere (the expert, the learning code) keep the cache."""
    root = Path(__file__).resolve().parents[1]
    files = sorted(f for pattern in _PLAN_SOURCES for f in root.glob(pattern))
    digest = hashlib.sha1(f"{ca.__version__} {np.__version__} {mujoco.__version__}".encode())
    for f in files:
        digest.update(f.read_bytes())
    return digest.hexdigest()


def _disk_path(key: tuple) -> Path:
    from mpc_expert.codegen import cache_root

    name = hashlib.sha1((repr(key) + _code_stamp()).encode()).hexdigest()[:24]
    return cache_root() / "plans" / f"{name}.pkl"


def _remember(key: tuple, value: "TerrainPlan | PlanInfeasible") -> None:
    _plans[key] = value
    while len(_plans) > _MEMORY_PLANS:
        _plans.pop(next(iter(_plans)))


def _lookup(key: tuple) -> "TerrainPlan | PlanInfeasible | None":
    """A plan (or the refusal) computed before, in this process or on disk; None if never."""
    if key in _plans:
        return _plans[key]
    path = _disk_path(key)
    try:
        with open(path, "rb") as f:
            value = pickle.load(f)
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001  (unreadable or foreign: planned again and overwritten)
        return None
    if not isinstance(value, (TerrainPlan, PlanInfeasible)):
        return None
    _remember(key, value)
    return value


def _store(key: tuple, value: "TerrainPlan | PlanInfeasible") -> None:
    """Keep ``value`` in memory and on disk (written under a temporary name, then moved, so that
    processes planning the same terrain at once never read half a file)."""
    global _disk_warned
    _remember(key, value)
    path = _disk_path(key)
    partial = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, partial = tempfile.mkstemp(suffix=".tmp", dir=path.parent)
        with os.fdopen(handle, "wb") as f:
            pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(partial, path)
        partial = None
    except (OSError, pickle.PicklingError, TypeError, AttributeError) as err:
        if not _disk_warned:
            warnings.warn(f"mpc_expert: cannot cache plans on disk ({err}); plans are kept in memory only",
                          stacklevel=3)
            _disk_warned = True
    finally:
        if partial is not None and os.path.exists(partial):
            os.remove(partial)


def _plan_key(terrain, options: PlanOptions | None, x_goal: float | None, yaw: float,
              yaw_resolution: float) -> tuple:
    # numpy scalars as Python numbers: the disk key is the key's repr
    terrain_key = tuple(sorted((k, v.item() if isinstance(v, np.generic) else v) for k, v in terrain.as_dict().items()))
    yaw_q = round(round(float(yaw) / yaw_resolution) * yaw_resolution, 6)
    return terrain_key, options or PlanOptions.for_terrain(terrain), x_goal, yaw_q


def _plan_from_key(key: tuple) -> TerrainPlan:
    from legowheel_gym.terrain import Terrain

    terrain_key, options, x_goal, yaw = key
    terrain = Terrain.from_dict(dict(terrain_key))
    if not terrain.stepped:  # nothing to step over: velocity mode drives it
        raise PlanInfeasible(f"trajectory mode plans trench and stairs terrains, not {terrain.name!r}")
    return plan_crossing(terrain, options=options, x_goal=x_goal, yaw=yaw)


def plan_for_terrain(terrain, options: PlanOptions | None = None, x_goal: float | None = None,
                     yaw: float = 0.0, yaw_resolution: float = 0.005) -> TerrainPlan:
    """The plan for ``terrain`` (a :class:`legowheel_gym.terrain.Trench` or ``Stairs``) from heading
    ``yaw`` (rounded to ``yaw_resolution``), cached by the terrain's parameters, the options and
    the rounded heading, in memory and on disk (``$LEGOWHEEL_CACHE`` or ``~/.cache/legowheel``,
    folder ``plans``; keyed also by a hash of the package's code and the vehicle's MJCF): repeated
    episodes and later processes do not re-plan. A refusal (:class:`PlanInfeasible`) is cached too."""
    key = _plan_key(terrain, options, x_goal, yaw, yaw_resolution)
    found = _lookup(key)
    if found is None:
        try:
            found = _plan_from_key(key)
        except PlanInfeasible as err:
            found = err
        _store(key, found)
    if isinstance(found, PlanInfeasible):
        raise PlanInfeasible(*found.args)
    return found


def clear_plan_cache(disk: bool = False) -> None:
    """Forget the plans kept in memory (and, with ``disk``, delete the ones on disk)."""
    from mpc_expert.codegen import cache_root

    _plans.clear()
    if disk:
        for pattern in ("*.pkl", "*.tmp"):
            for path in (cache_root() / "plans").glob(pattern):
                path.unlink(missing_ok=True)


def cached_plan(terrain, options: PlanOptions | None = None, x_goal: float | None = None, yaw: float = 0.0,
                yaw_resolution: float = 0.005) -> TerrainPlan | None:
    """The plan :func:`plan_for_terrain` would return, if it has been computed before (in this
    process or on disk); None if not, or if the terrain was refused. Never plans."""
    found = _lookup(_plan_key(terrain, options, x_goal, yaw, yaw_resolution))
    return found if isinstance(found, TerrainPlan) else None


def resolve_plan_options(terrain, plan_options: "PlanOptions | dict | None", speed: float) -> PlanOptions:
    """A :class:`PlanOptions`: ``plan_options`` itself, or the terrain's defaults at ``speed``
    with a dict of overrides (JSON-friendly: lists become tuples; unknown names raise)."""
    if isinstance(plan_options, PlanOptions):
        return plan_options
    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in (plan_options or {}).items()}
    unknown = sorted(set(overrides) - set(PlanOptions.__dataclass_fields__))
    if unknown:
        raise ValueError(f"unknown plan option(s) {unknown}; PlanOptions has {sorted(PlanOptions.__dataclass_fields__)}")
    overrides.setdefault("speed", float(speed))
    return PlanOptions.for_terrain(terrain, **overrides)


START_LINE_HEADINGS = (0.0, 0.005, -0.005, 0.01, -0.01, 0.02, -0.02)
"""Heading offsets (rad) tried, in order, for the plan of the heading reached at the start line."""


def plan_at_start_line(terrain, options: PlanOptions, base: TerrainPlan, yaw: float, t: float,
                       front_x: float, compute: bool = True,
                       prepared: tuple[float, ...] = ()) -> tuple[TerrainPlan, float, str | None]:
    """The hand-over to a plan when the front wheels reach its start line at time ``t``.

    With ``compute`` the plan for the heading reached (cached per 5 mrad; the edges run along
    y, so with a yaw each wheel meets them at its own distance), trying the nearest headings
    first, and ``base`` (the straight-ahead plan) when none is feasible. With ``compute=False``
    (a plan takes 5-30 s, far too long for a control call) the nearest to ``yaw`` of the plans
    prepared for the headings ``prepared`` (:func:`prepare_start_plans`) and of ``base``
    (heading 0), and only those: other headings' plans in the cache, from other episodes or
    runs, are never taken, so the hand-over does not depend on what the cache holds. Returns
    the plan, its start time on the caller's clock (``t`` less the time since the front wheels
    passed the plan's start line at its speed) and the first error (None when the plan is for a
    heading within 0.02 rad of ``yaw``).
    """
    if not math.isfinite(yaw):
        raise ValueError(f"plan_at_start_line needs a finite heading, got yaw={yaw!r}")
    if compute:
        plan, error = _plan_for_heading(terrain, options, base, yaw)
    else:
        plan, error = _prepared_plan(terrain, options, base, yaw, prepared)
    t0 = t - (front_x - plan.start_front_x) / max(plan.options.speed, 1e-3)
    return plan, t0, error


def _plan_for_heading(terrain, options: PlanOptions, base: TerrainPlan, yaw: float) -> tuple[TerrainPlan, str | None]:
    """The plan for heading ``yaw`` or the nearest feasible of :data:`START_LINE_HEADINGS` around
    it (planned if need be), else ``base`` and the first refusal."""
    errors = []
    for dyaw in START_LINE_HEADINGS:
        try:
            return plan_for_terrain(terrain, options, yaw=yaw + dyaw), None
        except PlanInfeasible as err:
            errors.append(str(err))
    return base, errors[0]


def _prepared_plan(terrain, options: PlanOptions, base: TerrainPlan, yaw: float,
                   prepared: tuple[float, ...]) -> tuple[TerrainPlan, str | None]:
    """The nearest to ``yaw`` of the plans for the headings ``prepared`` (those the cache holds)
    and of ``base`` (heading 0); an error when it is more than 0.02 rad off."""
    plan, gap = base, abs(yaw)
    for heading in sorted(prepared, key=lambda h: abs(h - yaw)):
        if abs(heading - yaw) < gap:
            found = cached_plan(terrain, options, yaw=heading)
            if found is not None:
                plan, gap = found, abs(heading - yaw)
                break
    if gap > max(abs(h) for h in START_LINE_HEADINGS) + 1e-9:
        return plan, f"no plan prepared within 0.02 rad of the heading {yaw:.3f} rad"
    return plan, None


def prepare_start_plans(terrain, options: PlanOptions, yaw: float) -> tuple[float | None, str | None]:
    """Plan ahead (or find cached) the crossing from heading ``yaw``, or the nearest heading of
    :data:`START_LINE_HEADINGS` that is feasible, so that :func:`plan_at_start_line` with
    ``compute=False`` finds it. Returns the heading planned for and None, or None and the first
    refusal's reason when none is feasible."""
    errors = []
    for dyaw in START_LINE_HEADINGS:
        try:
            plan_for_terrain(terrain, options, yaw=yaw + dyaw)
            return yaw + dyaw, None
        except PlanInfeasible as err:
            errors.append(str(err))
    return None, errors[0]


class PlanReference:
    """A :class:`TerrainPlan` as the MPC's reference (trajectory mode), started at time ``t0`` of
    the controller's clock and shifted sideways by ``y_offset`` (the terrains are uniform in y).

    Besides ``(x_ref, u_ref)`` it gives the per-leg wheel-centre heights of the plan for the MPC's
    normal-velocity rows (``wheel_heights``): a swinging wheel follows the planned path, one in
    contact stays on its foothold (stairs: each wheel on its own tread).
    """

    def __init__(self, plan: TerrainPlan, t0: float, y_offset: float = 0.0) -> None:
        self.plan = plan
        self.t0 = float(t0)
        self.y_offset = float(y_offset)

    @property
    def t_end(self) -> float:
        return self.t0 + self.plan.duration

    def __call__(self, times, x0, schedule):
        tp = np.asarray(times, dtype=float) - self.t0
        xr = interpolate_rows(tp, self.plan.times, self.plan.x_ref)
        ur = interpolate_rows(tp, self.plan.times, self.plan.u_ref)
        xr[:, X.p_y] += self.y_offset
        return xr, ur

    def wheel_heights(self, times: np.ndarray, dt: float) -> np.ndarray:
        """Per node ``[v_ref (4), d_ref (4), n (3)]`` (vertical normal) from the planned wheel heights."""
        tp = np.asarray(times, dtype=float) - self.t0
        z0 = self.plan.wheels_at(tp)[0][:, 2, :]
        z1 = self.plan.wheels_at(tp + dt)[0][:, 2, :]
        out = np.zeros((len(tp), WHEEL_REF_HEIGHTS))
        out[:, 0:4] = (z1 - z0) / dt
        out[:, 4:8] = z0
        out[:, 10] = 1.0
        return out

    def wheel_positions(self, times: np.ndarray) -> np.ndarray:
        """Per node the planned wheel centres (4 x [x, y]) and their velocities (4 x [x, y]), world,
        for the MPC's wheel-position rows: (len(times), 16)."""
        pos, vel = self.plan.wheels_at(np.asarray(times, dtype=float) - self.t0)
        pos = pos[:, :2, :].copy()
        pos[:, 1, :] += self.y_offset
        n = len(pos)
        return np.concatenate([pos.transpose(0, 2, 1).reshape(n, 8), vel[:, :2, :].transpose(0, 2, 1).reshape(n, 8)],
                              axis=1)

    def state_at(self, t: float) -> np.ndarray:
        """The planned state (24) at controller time ``t``: the first row of ``self([t], ...)[0]``."""
        x = interpolate_rows(np.array([t - self.t0]), self.plan.times, self.plan.x_ref)[0]
        x[X.p_y] += self.y_offset
        return x

    def schedule(self) -> ModeSchedule:
        """The plan's mode schedule on the controller's clock."""
        s = self.plan.schedule
        return ModeSchedule([t + self.t0 for t in s.event_times], list(s.modes), s.swing)

    def wheels_at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Planned wheel centres (3, 4) and velocities at controller time ``t``."""
        pos, vel = self.plan.wheels_at(t - self.t0)
        pos = pos[0].copy()
        pos[1] += self.y_offset
        return pos, vel[0]
