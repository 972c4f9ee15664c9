"""``ExpertConfig``: every setting of :class:`~mpc_expert.expert.MPCExpert`, in one dataclass.

It is validated at construction (a bad choice or range raises ``ValueError`` naming the field),
and round-trips through JSON (``ExpertConfig.from_json(config.to_json()) == config``), so that a
script's command line, a dataset's metadata or a shipped policy's card can carry it::

    config = ExpertConfig(drive="mpc", mpc_rate=100.0)
    expert = MPCExpert(env, config)
    ExpertConfig.from_dict({"drive": "mpc", "plan_options": {"speed": 0.3}})

Objects that are not settings (a mode schedule, an OCP) stay arguments of ``MPCExpert``.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from legowheel_gym.validation import dataclass_from_dict
from mpc_expert.anti_slip import AntiSlipGains
from mpc_expert.balance import BalanceGains
from mpc_expert.mpc import VELOCITY_RAMP_LEAD
from mpc_expert.planner import PlanOptions
from mpc_expert.torque_observer import ObserverGains

__all__ = ["ExpertConfig"]

_CHOICES = {
    "mode": ("auto", "velocity", "trajectory"),
    "drive": ("auto", "wbc", "mpc"),
    "plan": ("mpc", "frozen", "frozen_crossing"),
    "wheel_contact": ("auto", "rolling", "slip"),
}
_POSITIVE = ("mpc_rate", "goal_slowdown_m", "slip_time_constant")
_NON_NEGATIVE = ("heading_gain", "wheel_position_gain")


@dataclass(frozen=True)
class ExpertConfig:
    """Settings of the MPC expert (see :class:`~mpc_expert.expert.MPCExpert` for what each does).

    Attributes:
        mpc_rate: MPC calls per second of simulated time (paper: 100).
        mode: ``"auto"``, ``"velocity"`` or ``"trajectory"``.
        drive: ``"auto"``, ``"wbc"`` or ``"mpc"``: who makes the motion with sliding wheels.
        plan: ``"mpc"`` (solve the OCP), ``"frozen"`` (the ablation's plan) or ``"frozen_crossing"``
            (frozen only while the terrain plan is tracked).
        wheel_contact: ``"auto"``, ``"rolling"`` or ``"slip"``.
        balance: balance on diagonal wheel pairs; ``None`` picks by task and schedule.
        balance_gains: :class:`~mpc_expert.balance.BalanceGains`.
        plan_options: trajectory-mode planner overrides of the terrain's defaults, by
            :class:`~mpc_expert.planner.PlanOptions` field name (``None``: the defaults at the
            task's target speed).
        heading_gain: yaw-rate command per rad of bearing error on the goal tasks, 1/s.
        goal_slowdown_m: the goal tasks slow down over this last distance, m.
        wheel_position_gain: with ``track_plan_in_wbc``, the WBC's correction of a rolling wheel's
            position error along its heading, 1/s (3: 12/20 stair climbs, the rest tipped).
        slip_time_constant: s, of the online ``1 - s`` adaptation (``drive="wbc"``).
        track_plan_in_wbc: trajectory mode: the WBC tracks the offline plan's pose and posture
            and the paper's OCP is used; off, the WBC tracks the MPC's predicted state, and the
            MPC holds the wheels on their paths. ``None`` (auto): off under torque control at
            500 Hz, on where the torques are held longer (PD mode, lower rates: tracking the MPC
            there, the stairs' climb in PD mode at 100 Hz touched the trunk down at 25 s). The OCP
            follows only where the expert builds it (no ``ocp=`` given): a given OCP without
            ``wheel_position_time_constant`` leaves the MPC's wheels free along the ground.
        angular_feedforward: the WBC's angular-acceleration target is the MPC plan's (the slope
            of its angular velocity), which carries the plan's corrective wrench; ``None`` (auto):
            on with rolling wheels outside the trot's balance (a steady 2 N m on a knee pitched
            the standing trunk 0.12 rad with it, 0.33 rad with a zero target; on sliding wheels and
            in the trot it cost speed and roll: the MPC plans the slide and the balance the trot).
        ramp_lead: ``drive="mpc"``: the velocity reference's ramp towards a new command is held at
            most this far ahead of the measured forward speed, m/s (None: the ramp runs on its
            own clock; Fig. 9's 0.8 m/s step then rose to 90 % in 0.24 s instead of 0.19 s).
        anti_slip: Eq. (35)'s anti-slip control of the wheel torques
            (:class:`~mpc_expert.anti_slip.AntiSlipGains`, on by default), or ``None`` for none.
        torque_observer: the motor-torque disturbance observer (:mod:`mpc_expert.torque_observer`);
            ``None`` (auto): on in trajectory mode under torque control with one simulation
            substep per tick (500 Hz), where it is exact and measured (``docs/robustness``); off
            at lower rates and in PD mode (it mixes several substeps there), and in velocity
            mode (not measured there: velocity mode's published results are without it).
        observer_gains: :class:`~mpc_expert.torque_observer.ObserverGains`.
    """

    mpc_rate: float = 100.0
    mode: str = "auto"
    drive: str = "auto"
    plan: str = "mpc"
    wheel_contact: str = "auto"
    balance: bool | None = None
    balance_gains: BalanceGains = field(default_factory=BalanceGains)
    plan_options: dict[str, Any] | None = None
    heading_gain: float = 1.0
    goal_slowdown_m: float = 1.0
    wheel_position_gain: float = 6.0
    slip_time_constant: float = 0.3
    track_plan_in_wbc: bool | None = None
    angular_feedforward: bool | None = None
    ramp_lead: float | None = VELOCITY_RAMP_LEAD
    anti_slip: AntiSlipGains | None = field(default_factory=AntiSlipGains)
    torque_observer: bool | None = None
    observer_gains: ObserverGains = field(default_factory=ObserverGains)

    def __post_init__(self) -> None:
        for name, allowed in _CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"ExpertConfig.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        for name in _POSITIVE + _NON_NEGATIVE:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"ExpertConfig.{name} must be a finite number, got {value!r}")
            if value <= 0 if name in _POSITIVE else value < 0:
                raise ValueError(f"ExpertConfig.{name} must be {'> 0' if name in _POSITIVE else '>= 0'}, got {value!r}")
        for name in ("balance", "track_plan_in_wbc", "angular_feedforward", "torque_observer"):
            value = getattr(self, name)
            if not (isinstance(value, bool) or (value is None and name in ("balance", "track_plan_in_wbc",
                                                                           "angular_feedforward", "torque_observer"))):
                raise ValueError(f"ExpertConfig.{name} must be a bool, got {value!r}")
        if self.ramp_lead is not None and (isinstance(self.ramp_lead, bool) or not isinstance(self.ramp_lead, (int, float))
                                           or not math.isfinite(self.ramp_lead) or self.ramp_lead <= 0):
            raise ValueError(f"ExpertConfig.ramp_lead must be a positive speed (m/s) or None, got {self.ramp_lead!r}")
        if isinstance(self.balance_gains, dict):
            object.__setattr__(self, "balance_gains", dataclass_from_dict(BalanceGains, self.balance_gains, "balance_gains"))
        if not isinstance(self.balance_gains, BalanceGains):
            raise ValueError(f"ExpertConfig.balance_gains must be a BalanceGains, got {self.balance_gains!r}")
        if isinstance(self.anti_slip, dict):
            object.__setattr__(self, "anti_slip", dataclass_from_dict(AntiSlipGains, self.anti_slip, "anti_slip"))
        if not (self.anti_slip is None or isinstance(self.anti_slip, AntiSlipGains)):
            raise ValueError(f"ExpertConfig.anti_slip must be an AntiSlipGains or None, got {self.anti_slip!r}")
        if isinstance(self.observer_gains, dict):
            object.__setattr__(self, "observer_gains",
                               dataclass_from_dict(ObserverGains, self.observer_gains, "observer_gains"))
        if not isinstance(self.observer_gains, ObserverGains):
            raise ValueError(f"ExpertConfig.observer_gains must be an ObserverGains, got {self.observer_gains!r}")
        object.__setattr__(self, "plan_options", _plan_overrides(self.plan_options))

    # -- JSON --------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain values only (tuples as lists), for JSON."""
        return json.loads(self.to_json())

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> ExpertConfig:
        """The config from :meth:`to_dict`'s form (or any subset of it); unknown names raise."""
        return dataclass_from_dict(cls, values, "ExpertConfig")

    @classmethod
    def from_json(cls, text: str) -> ExpertConfig:
        return cls.from_dict(json.loads(text))

    def with_overrides(self, **overrides: Any) -> ExpertConfig:
        """A copy with some fields changed; unknown names raise ``TypeError`` naming them."""
        unknown = sorted(set(overrides) - {f.name for f in fields(self)})
        if unknown:
            raise TypeError(f"unknown expert setting(s) {unknown}; ExpertConfig has {sorted(f.name for f in fields(self))}")
        return replace(self, **overrides)




def _plan_overrides(options: Any) -> dict[str, Any] | None:
    """Planner overrides as a dict of known ``PlanOptions`` names, lists as tuples."""
    if options is None:
        return None
    if isinstance(options, PlanOptions):
        options = asdict(options)
    if not isinstance(options, dict):
        raise ValueError(f"ExpertConfig.plan_options must be a dict of PlanOptions fields, got {options!r}")
    unknown = sorted(set(options) - {f.name for f in fields(PlanOptions)})
    if unknown:
        raise ValueError(f"unknown plan option(s) {unknown}; PlanOptions has {sorted(f.name for f in fields(PlanOptions))}")
    return {k: tuple(v) if isinstance(v, list) else v for k, v in options.items()}
