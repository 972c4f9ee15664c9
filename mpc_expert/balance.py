"""Balance on a diagonal wheel pair: what lets the expert trot (paper Section 4.4, Table 1).

**Why the trot needs it.** On two diagonal wheels (LF + RH or RF + LH) the contact points lie on
one line, and no contact force has a moment about it: the vehicle is an inverted pendulum that
tips about that line with the time constant ``sqrt(h / g)`` ≈ 0.15 s, and a swing lasts 0.5 s.
Without HAA joints a wheel cannot be placed sideways; the only correction is to roll the pair
along its heading, which moves the line sideways at ``s = n · heading`` (≈ ±0.69 on our vehicle)
of the wheels' speed — a two-wheeled balancing robot whose axle is skewed to the line between
its wheels. Tracking the MPC's plan in the WBC without this law (``balance=False``) leaves the
unstable mode to the plan: in 8 s of trot at 0.3 m/s (seed 0) the trunk rolled up to 0.52 rad.
A balance law on the wheels' speed alone ran the vehicle backwards.

**What it does** (:class:`SupportLineBalance`, applied by :class:`~mpc_expert.expert.MPCExpert`
to each WBC target while exactly one diagonal pair is on the ground). Two sources of its targets
(``BalanceGains.target``):

* ``"plan"`` (the default): **the MPC's plan carries the trot.** The balance task tracks the
  plan's offset of the CoM from the support line, ``ë = kp (e_plan - e) + kd (ė_plan - ė)``
  (``e_plan`` and ``ė_plan`` of the plan's CoM and stance wheel centres at the current time, on
  the measured line), and the swinging pair lands where the plan puts it (its wheel centres
  ``placement_lookahead_s`` ahead, along the heading). The MPC plans the lean and the footholds
  over its horizon; the plan's velocity lags its reference on two wheels, so the expert raises
  the MPC's speed command by the integral of the measured speed error (``speed_ki``, offset-free
  tracking; without it the trot ran 0.21 m/s for 0.3). With a frozen plan (``plan="frozen"``)
  nothing places the landing wheels and the vehicle tips within about 2 s
  (``scripts/ablate_mpc.py``). Measured on seed 0, 8 s: R = 500 on the MPC's joint velocities
  (without the integral: 0.13 m/s for 0.3 at 1000, 0.21 at 500; at 100 the plan overshot to
  0.55 m/s and tipped); the plan's offset 40 ms ahead instead of now tipped the trot at 2.7 s,
  and the plan's second derivative as a feed-forward at 1.8 s. Tracking the plan's leg joints
  harder (WBC joint weight 1 instead of 0.01) tipped it at 2.1 s. It trots up to 0.3 m/s
  (backwards too); 0.4 m/s tipped at 9.3 s, 0.5 at 5.4 s.
* ``"law"``: the support-line law below sets the lean and the footholds itself and the MPC's
  plan supplies only the forces: a frozen plan trotted as well as the MPC (roll 0.006 against
  0.016 rad, both at 0.30 m/s). The trot turns, and runs 0.8 m/s, only this way: the plan's
  linear tire cannot slide the pair round, and with ``"plan"`` 0.5 rad/s rolled the trunk
  0.30 rad within 3 s.

The parts of the law (``"law"``):

* *A balance task in the WBC* (``WbcTarget.balance``, weight ``WbcWeights.balance``): the
  horizontal acceleration of the CoM relative to the stance wheels' centres, along the support
  line's normal ``n``, is PD-regulated, ``ë = kp (e* - e) - kd ė`` with ``e = n · (c - m)`` (``m``
  the stance wheels' midpoint). The QP then chooses wheel torques and leg motion from the
  floating-base dynamics; it is not told how.
* *Speed through lean* (like a two-wheeled robot): to accelerate at ``a`` along the heading the
  CoM must lean ahead of the line by ``a / ω²`` (``ω² = g / h``), i.e. ``e* = s a / ω²``, with
  ``a = kv (v* - v) + ki ∫(v* - v) dt`` (the integral only over two-wheel phases), clipped to
  ``max_acc``. The base's horizontal position and velocity tasks are off on two wheels (they
  asked for what the pendulum cannot do), and the stance wheels' speed task is weighted down to
  ``stance_wheel_weight`` (at 1 it held the wheels to the plan's speed and the vehicle ran
  backwards at 0.18 m/s).
* *Foot placement along the heading*: the swinging pair's targets are the standing posture's
  wheel positions centred under the CoM, shifted along the heading by ``(ξ - e*) / s`` (within
  ``max_placement``) so that its line passes through the capture point
  ``ξ = n · (c - line) + n · (sideways CoM velocity) / ω``; the position term is ~0 by the
  centring, so the shift answers the sideways velocity and the lean.
Both sources share the rest:

* *The tires' lateral forces on two wheels* (``lateral="tire"``, ``WbcTarget.tire_forces``
  with the longitudinal component NaN): the QP takes each stance wheel's lateral force as the
  tire delivers it and lets the wheel slide sideways, so the pair can yaw (skid steering on two
  wheels) and the trot turns. With the lateral force free the QP leaned on forces the tire did
  not deliver (roll up to 0.71 rad on seed 0). ``lateral="no_slip"`` holds the wheels with hard
  rows instead (``WbcTarget.lateral_no_slip``: on two wheels the 6 x 18 Jacobian has full rank):
  as steady straight ahead, but the pair cannot yaw.
* The WBC holds the reference height, a level trunk and the velocity reference's yaw and yaw
  rate, not the plan's first-node pose, with the base task at weight ``base_weight`` (3, not 1:
  the swing task otherwise lifts the trunk).

Measured (flat ground, μ = 0.5, 0.3 m/s, ``ModeSchedule.trot(period=1.0, t0=1.0)``, swing
height 0.1 m): see docs/wbc.md, "Trot".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import mujoco
import numpy as np

from mpc_expert.modes import LF_RH, RF_LH, mode_number
from mpc_expert.models.kinematics import com_base, wheel_centre_base
from mpc_expert.params import VehicleParams
from mpc_expert.problem import X
from mpc_expert.wbc import WbcTarget

__all__ = ["BalanceGains", "PlannedSupport", "SupportLineBalance"]


@dataclass
class BalanceGains:
    """Gains of :class:`SupportLineBalance` (see the module docstring)."""

    kp: float = 40.0  # 1/s^2, on the CoM's offset from the support line
    kd: float = 12.0  # 1/s
    kv: float = 6.0  # 1/s, speed error -> desired acceleration along the heading
    ki: float = 5.0  # 1/s^2, on the integral of the speed error
    max_acc: float = 1.0  # m/s^2
    placement_gain: float = 1.0
    max_placement: float = 0.08  # m, shift of a landing pair along the heading
    stance_wheel_weight: float = 0.01  # of the stance wheels' speed task (others keep 1)
    # the WBC's base task weight in every phase while the balance is on (WbcWeights.base, 1
    # otherwise). Seed 0, 10 s: at 1 the swing task (100) lifted the trunk 2-4 cm above its
    # standing 0.32 m and |roll, pitch| reached 0.030 rad; at 3, 0.296-0.326 m and 0.012 rad; at
    # 10 the trunk sank to 0.275 m
    base_weight: float = 3.0
    # the stance wheels' lateral contact on two wheels: "tire" pins the lateral force to the tire's
    # (the wheels may slide: the trot can turn), "no_slip" holds them with hard rows (no turning)
    lateral: str = "tire"
    # where the lean and the footholds come from: "plan" (the MPC's plan; straight trotting) or
    # "law" (the law's speed-through-lean and capture point; kv, ki, max_acc, placement_gain,
    # max_placement; the trot turns)
    target: str = "plan"
    placement_lookahead_s: float = 0.04  # "plan": the landing wheels' targets, this far along the plan
    speed_ki: float = 1.5  # 1/s, "plan": the MPC's speed command raised by this times the speed error's integral
    max_speed_boost: float = 0.3  # m/s, the most that integral adds to the command

    def __post_init__(self) -> None:
        if self.lateral not in ("tire", "no_slip"):
            raise ValueError(f"BalanceGains.lateral must be 'tire' or 'no_slip', got {self.lateral!r}")
        if self.target not in ("plan", "law"):
            raise ValueError(f"BalanceGains.target must be 'plan' or 'law', got {self.target!r}")
        for name in ("placement_lookahead_s", "speed_ki", "max_speed_boost"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"BalanceGains.{name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class PlannedSupport:
    """What the MPC's plan says at one tick, for ``BalanceGains(target="plan")`` (world x-y, m
    and m/s): the CoM and its velocity, the wheel centres and their velocities (4 x 2), and the
    wheel centres ``placement_lookahead_s`` ahead with their velocities over that time."""

    com: np.ndarray
    com_velocity: np.ndarray
    wheels: np.ndarray
    wheel_velocities: np.ndarray
    landing: np.ndarray
    landing_velocities: np.ndarray


def standing_wheel_offsets(params: VehicleParams) -> np.ndarray:
    """(4, 2) wheel-centre positions relative to the CoM in the trunk frame's x-y plane, standing
    posture, shifted so that their centroid is under the CoM (the diagonals cross beneath it)."""
    q = params.q_stand
    com = np.array(ca.DM(com_base(params, q))).ravel()
    wheels = np.array([np.array(ca.DM(wheel_centre_base(leg, q[2 * i], q[2 * i + 1]))).ravel()
                       for i, leg in enumerate(params.legs)])
    off = wheels[:, :2] - com[:2]
    return off - off.mean(axis=0)


class SupportLineBalance:
    """Balance on a diagonal pair; ``apply`` edits a WBC target (see the module docstring).

    Args:
        model, data: the MuJoCo simulation (read for the wheel-centre velocities).
        params: the vehicle's parameters (standing posture, wheel radius).
        gains: :class:`BalanceGains`.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, params: VehicleParams,
                 gains: BalanceGains | None = None) -> None:
        self.model, self.data = model, data
        self.gains = gains or BalanceGains()
        self.wheel_radius = params.wheel_radius
        self.gravity = -float(params.gravity[2])  # m/s^2, the model's
        self.offsets = standing_wheel_offsets(params)
        self._wheel_bodies = [model.body(f"{leg}_wheel").id for leg in ("LF", "RF", "LH", "RH")]
        self._vel6 = np.zeros(6)
        self.active_ticks = 0  # ticks on which the law was applied, over all episodes (like the expert's call counts)
        self.reset()

    def reset(self) -> None:
        """Forget the speed integral (every episode start)."""
        self.speed_integral = 0.0
        self.last: dict[str, float] = {}

    @staticmethod
    def applies(stance: np.ndarray) -> bool:
        """Exactly one diagonal pair on the ground."""
        return mode_number(stance) in (LF_RH, RF_LH)

    def _wheel_velocities(self) -> np.ndarray:
        # the environment refreshes positions after a step (mj_kinematics, mj_comPos), not cvel,
        # which mj_objectVelocity reads: without this the wheels' velocities were a substep old
        mujoco.mj_comVel(self.model, self.data)
        out = np.empty((4, 2))
        for i, body in enumerate(self._wheel_bodies):
            mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_BODY, body, self._vel6, 0)
            out[i] = self._vel6[3:5]
        return out

    @property
    def tracks_plan(self) -> bool:
        """Whether the lean and the footholds are the MPC plan's (``BalanceGains.target``)."""
        return self.gains.target == "plan"

    def apply(self, target: WbcTarget, x: np.ndarray, wheel_centres: np.ndarray, speed_command: float,
              dt: float, lateral_forces: np.ndarray | None = None, planned: PlannedSupport | None = None) -> WbcTarget:
        """Edit ``target`` for one tick with the vehicle's MPC state ``x`` (Eq. 15, measured),
        the (4, 3) wheel centres (world), the commanded speed along the heading, the tires'
        current lateral forces (4, N; needed with ``lateral="tire"``) and, with
        ``target="plan"``, what the MPC's plan says now (:class:`PlannedSupport`); a target
        whose stance is not one diagonal pair is returned unchanged."""
        stance = np.asarray(target.stance, dtype=bool)
        if not self.applies(stance):
            self.last = {}
            return target
        if self.tracks_plan and planned is None:
            raise ValueError("SupportLineBalance.apply needs the plan's support (planned=) with target='plan'")
        gn = self.gains
        c, cd = x[X.p_xy], x[X.v_xy]
        yaw = float(x[X.yaw])
        head = np.array([math.cos(yaw), math.sin(yaw)])
        v = float(head @ cd)

        # the support line of the stance pair and the CoM's offset from it
        legs = np.flatnonzero(stance)
        a, b = wheel_centres[legs[0], :2], wheel_centres[legs[1], :2]
        along = _unit(b - a)
        n = np.array([-along[1], along[0]])
        wv = self._wheel_velocities()
        e = float(n @ (c - 0.5 * (a + b)))
        e_dot = float(n @ (cd - (wv[legs[0]] + wv[legs[1]]) / 2))
        swing = np.flatnonzero(~stance)
        swing_x = np.full(4, np.nan)  # stance wheels: no x task (the balance moves them)
        swing_vx = np.full(4, v)
        if self.tracks_plan:
            acc, swing_x[swing], swing_vx[swing], self.last = self._plan_targets(planned, n, legs, swing, head,
                                                                                 e, e_dot)
        else:
            omega = math.sqrt(self.gravity / max(float(x[X.p_z]) - (float(wheel_centres[:, 2].min())
                                                                    - self.wheel_radius), 0.1))
            acc, swing_x[swing], self.last = self._law_targets(x, n, head, e, e_dot, omega, swing, speed_command,
                                                               v, dt)
        target.balance = (n, acc)
        target.base_horizontal = False
        if gn.lateral == "tire":
            if lateral_forces is None:
                raise ValueError("SupportLineBalance.apply needs the tires' lateral forces with lateral='tire'")
            target.tire_forces = np.empty((4, 2))
            target.tire_forces[:, 0] = np.nan
            target.tire_forces[:, 1] = lateral_forces
            target.lateral_no_slip = False
        else:
            target.tire_forces = None
            target.lateral_no_slip = True
        weights = np.ones(4)
        weights[legs] = gn.stance_wheel_weight
        target.wheel_weights = weights
        target.swing_x, target.swing_vx, target.swing_x_axis = swing_x, swing_vx, head
        self.active_ticks += 1
        return target

    def _plan_targets(self, planned: PlannedSupport, n, legs, swing, head, e, e_dot):
        """``target="plan"``: the balance acceleration towards the plan's offset from the measured
        support line, the plan's landing wheels along the heading and their speeds, the figures."""
        gn = self.gains
        a, b = legs
        mid = 0.5 * (planned.wheels[a] + planned.wheels[b])  # numpy's mean of two rows costs 20 us
        mid_velocity = 0.5 * (planned.wheel_velocities[a] + planned.wheel_velocities[b])
        e_plan = float(n @ (planned.com - mid))
        e_dot_plan = float(n @ (planned.com_velocity - mid_velocity))
        acc = gn.kp * (e_plan - e) + gn.kd * (e_dot_plan - e_dot)
        return (acc, planned.landing[swing] @ head, planned.landing_velocities[swing] @ head,
                {"e": e, "e_dot": e_dot, "e_plan": e_plan, "e_dot_plan": e_dot_plan})

    def _law_targets(self, x, n, head, e, e_dot, omega, swing, speed_command, v, dt):
        """``target="law"``: speed through lean and the capture point (see the module docstring):
        the balance acceleration, the landing wheels along the heading, the figures."""
        gn = self.gains
        c, cd = x[X.p_xy], x[X.v_xy]
        lat = np.array([-head[1], head[0]])
        err = speed_command - v
        a_raw = gn.kv * err + gn.ki * (self.speed_integral + err * dt)
        if abs(a_raw) < gn.max_acc:  # conditional integration: no wind-up while the lean is clipped
            self.speed_integral += err * dt
        a_des = _clipped(a_raw, gn.max_acc)
        s = float(n @ head)
        e_star = s * a_des / omega**2
        # the landing pair: its line through the capture point (plus the lean), by a shift along
        # the heading (a leg without HAA moves its wheel in the trunk's sagittal plane). The
        # nominal positions are centred on the CoM, so the capture point's position term is ~0
        # and the rule answers the CoM's lateral velocity and the lean.
        nominal = c + self.offsets[swing] @ np.array([head, lat])
        along2 = _unit(nominal[1] - nominal[0])
        n2 = np.array([-along2[1], along2[0]])
        s2 = float(n2 @ head)
        xi2 = float(n2 @ (c - nominal[0])) + float(n2 @ lat) * float(lat @ cd) / omega
        shift = _clipped(gn.placement_gain * (xi2 - s2 * a_des / omega**2) / s2, gn.max_placement)
        acc = gn.kp * (e_star - e) - gn.kd * e_dot
        return acc, nominal @ head + shift, {"e": e, "e_dot": e_dot, "e_star": e_star, "shift": shift, "a_des": a_des}


def _clipped(value: float, bound: float) -> float:
    """``value`` within ``[-bound, bound]`` (numpy's clip of one number costs 5 us)."""
    return float(min(max(value, -bound), bound))


def _unit(d: np.ndarray) -> np.ndarray:
    """``d / |d|``, as ``np.linalg.norm`` computes the length (the square root of ``d . d``)."""
    return d / math.sqrt(d.dot(d))
