"""Perturbations and domain randomisation, off by default, in the style of MuJoCo Playground.

Playground's locomotion tasks carry a ``pert_config`` (random velocity kicks with durations and
waits) and a ``randomize.py`` (friction, masses, gains). The LegoWheel environments take three
settings, each a dataclass or a dict of its fields (``gym.make`` keyword arguments stay
JSON-friendly), each ``None`` by default:

* ``pushes`` (:class:`Pushes`): a horizontal force on the trunk's CoM, of a random magnitude,
  direction and duration, every random interval.
* ``motor_disturbance`` (:class:`MotorDisturbance`): a correlated torque on every motor, an AR(1)
  process (stationary standard deviation per group, correlation time), added to what the motor
  applies, as an unmodelled friction or a faulty current loop would.
* ``randomization`` (:class:`Randomization`): per episode, scale factors of the tires' slip
  stiffnesses, the trunk's mass and inertia, and the motors' strength (the actuators' gains and
  force limits: in torque mode the torque per unit action, in PD mode the stiffness and damping,
  with the same setpoints).

All draws come from a generator spawned from the environment's ``np_random`` at each ``reset``
(spawning draws nothing from it), so ``reset(seed=...)`` fixes them and the task's own draws
(starts, commands) are the same with or without perturbations; with every setting ``None`` the
environment behaves bit for bit as without this module.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

import mujoco
import numpy as np

from legowheel_gym.validation import require_non_negative_numbers

__all__ = ["Pushes", "MotorDisturbance", "Randomization", "Perturbations"]


def _check_range(owner: str, name: str, value: Any, low: float = 0.0) -> tuple[float, float]:
    """``value`` as a ``(low, high)`` tuple of finite numbers with ``low <= high``."""
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be a (low, high) pair, got {value!r}") from None
    if not (math.isfinite(a) and math.isfinite(b)):
        raise ValueError(f"{owner}.{name} must be finite, got {value!r}")
    if a > b:
        raise ValueError(f"{owner}.{name}: low > high in {value!r}")
    if a < low:
        raise ValueError(f"{owner}.{name} must be >= {low}, got {value!r}")
    return a, b


@dataclass(frozen=True)
class Pushes:
    """Random pushes on the trunk.

    Attributes:
        magnitude_N: range of the push force, N (horizontal, uniform direction).
        duration_s: range of each push's duration, s.
        interval_s: range of the wait from one push's start to the next, s (the first push
            comes one interval after the reset).
        lateral: push across the trunk's heading only (left or right), not in any direction.
    """

    magnitude_N: tuple[float, float] = (20.0, 60.0)
    duration_s: tuple[float, float] = (0.05, 0.2)
    interval_s: tuple[float, float] = (2.0, 5.0)
    lateral: bool = False

    def __post_init__(self) -> None:
        for name in ("magnitude_N", "duration_s", "interval_s"):
            object.__setattr__(self, name, _check_range("Pushes", name, getattr(self, name)))
        if not isinstance(self.lateral, bool):
            raise ValueError(f"Pushes.lateral must be a bool, got {self.lateral!r}")
        if self.interval_s[0] <= 0.0:
            raise ValueError(f"Pushes.interval_s must be > 0, got {self.interval_s!r}")


@dataclass(frozen=True)
class MotorDisturbance:
    """AR(1) torque disturbances on the motors.

    Attributes:
        legs_Nm: stationary standard deviation on each leg motor, N m.
        wheels_Nm: the same on each wheel motor, N m.
        time_constant_s: correlation time of the process, s.
    """

    legs_Nm: float = 1.0
    wheels_Nm: float = 0.25
    time_constant_s: float = 0.1

    def __post_init__(self) -> None:
        require_non_negative_numbers(self)
        if self.time_constant_s <= 0:
            raise ValueError(f"MotorDisturbance.time_constant_s must be > 0, got {self.time_constant_s!r}")


@dataclass(frozen=True)
class Randomization:
    """Per-episode scale factors (uniform in each range; 1 is the nominal model).

    Attributes:
        tire_stiffness: of both slip stiffnesses ``C_x`` and ``C_y``.
        trunk_mass: of the trunk's mass and inertia.
        motor_strength: of every actuator's gain, bias (a PD actuator's stiffness and damping)
            and force limit: the torque for the same command, and the torque limit.
    """

    tire_stiffness: tuple[float, float] = (0.8, 1.2)
    trunk_mass: tuple[float, float] = (0.9, 1.1)
    motor_strength: tuple[float, float] = (0.9, 1.1)

    def __post_init__(self) -> None:
        for f in fields(self):
            a, b = _check_range("Randomization", f.name, getattr(self, f.name))
            if a <= 0.0:
                raise ValueError(f"Randomization.{f.name} must be > 0, got {getattr(self, f.name)!r}")
            object.__setattr__(self, f.name, (a, b))


def _as(cls, value: Any, name: str):
    """``value`` as ``cls``: itself, built from a dict of its fields, or None."""
    if value is None or isinstance(value, cls):
        return value
    if isinstance(value, dict):
        unknown = sorted(set(value) - {f.name for f in fields(cls)})
        if unknown:
            raise ValueError(f"unknown {name} field(s) {unknown}; {cls.__name__} has {[f.name for f in fields(cls)]}")
        return cls(**value)
    raise ValueError(f"{name} must be a {cls.__name__}, a dict of its fields or None, got {value!r}")


class Perturbations:
    """Applies the three settings to one environment's MuJoCo model and data.

    Args:
        model, data: the environment's.
        trunk_id: the trunk's body id; ``motor_dofs`` the dof of each actuator, in actuator order;
            ``wheel_motors`` a boolean mask of the wheel actuators.
        pushes, motor_disturbance, randomization: the settings (dataclass, dict or None).
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, trunk_id: int, motor_dofs: np.ndarray,
                 wheel_motors: np.ndarray, pushes: Pushes | dict | None = None,
                 motor_disturbance: MotorDisturbance | dict | None = None,
                 randomization: Randomization | dict | None = None) -> None:
        self.pushes = _as(Pushes, pushes, "pushes")
        self.motor_disturbance = _as(MotorDisturbance, motor_disturbance, "motor_disturbance")
        self.randomization = _as(Randomization, randomization, "randomization")
        self.model, self.data, self.trunk_id = model, data, int(trunk_id)
        self.motor_dofs = np.asarray(motor_dofs, dtype=int)
        sigma = np.where(np.asarray(wheel_motors, dtype=bool),
                         0.0 if self.motor_disturbance is None else self.motor_disturbance.wheels_Nm,
                         0.0 if self.motor_disturbance is None else self.motor_disturbance.legs_Nm)
        self.motor_sigma = sigma
        self._nominal = {"mass": float(model.body_mass[trunk_id]), "inertia": model.body_inertia[trunk_id].copy(),
                         "gain": model.actuator_gainprm[:, 0].copy(), "bias": model.actuator_biasprm[:, 1:3].copy(),
                         "forcerange": model.actuator_forcerange.copy()}
        self.rng: np.random.Generator | None = None
        self._scratch = mujoco.MjData(model) if self.randomization is not None else None
        self.torque = np.zeros(len(self.motor_dofs))  # the motors' disturbance torques now, N m
        self.push_force = np.zeros(3)  # the push now (world), N
        self.scales = {"tire_stiffness": 1.0, "trunk_mass": 1.0, "motor_strength": 1.0}
        self._push_start = self._push_end = math.inf

    @property
    def active(self) -> bool:
        return any(s is not None for s in (self.pushes, self.motor_disturbance, self.randomization))

    def settings(self) -> dict[str, Any]:
        """The settings as plain dicts (None where off), for metadata."""
        return {name: None if value is None else asdict(value) for name, value in
                (("pushes", self.pushes), ("motor_disturbance", self.motor_disturbance),
                 ("randomization", self.randomization))}

    # -- episode -----------------------------------------------------------------------------
    def reset(self, np_random: np.random.Generator) -> dict[str, float]:
        """New draws for an episode; returns the randomisation's scale factors (all 1 when off).
        The model is restored to nominal first; ``tire_stiffness`` is for the caller to apply."""
        if not self.active:
            return dict(self.scales)
        self.rng = np_random.spawn(1)[0]
        self._restore_model()
        self.torque[:] = 0.0
        if self.motor_disturbance is not None:  # start in the stationary distribution
            self.torque = self.rng.normal(0.0, 1.0, self.torque.shape) * self.motor_sigma
        self.push_force[:] = 0.0
        self._push_start, self._push_end = self._next_push(0.0), math.inf
        if self.randomization is not None:
            r = self.randomization
            self.scales = {name: float(self.rng.uniform(*getattr(r, name))) for name in self.scales}
            self._apply_model_scales()
        return dict(self.scales)

    def _restore_model(self) -> None:
        m, b = self.model, self.trunk_id
        m.body_mass[b] = self._nominal["mass"]
        m.body_inertia[b] = self._nominal["inertia"]
        self._set_strength(1.0)
        self.scales = {name: 1.0 for name in self.scales}

    def _apply_model_scales(self) -> None:
        m, b = self.model, self.trunk_id
        m.body_mass[b] = self._nominal["mass"] * self.scales["trunk_mass"]
        m.body_inertia[b] = self._nominal["inertia"] * self.scales["trunk_mass"]
        self._set_strength(self.scales["motor_strength"])
        # the subtree masses and the other derived constants (on scratch data: it poses qpos0)
        mujoco.mj_setConst(m, self._scratch)

    def info(self) -> dict[str, Any]:
        """What acts now, for the step's ``info`` (only when a setting is on)."""
        return {"push_force_N": self.push_force.copy(), "motor_disturbance_Nm": self.torque.copy(),
                "randomization": dict(self.scales)}

    def get_state(self) -> dict[str, Any]:
        """Everything the next draws and forces depend on, for an exact restore."""
        return {"rng": None if self.rng is None else self.rng.bit_generator.state, "torque": self.torque.copy(),
                "push_force": self.push_force.copy(), "push": (self._push_start, self._push_end),
                "scales": dict(self.scales)}

    def set_state(self, state: dict[str, Any]) -> None:
        if state["rng"] is not None:
            self.rng = np.random.default_rng()
            self.rng.bit_generator.state = state["rng"]
        self.torque = np.array(state["torque"], dtype=float)
        self.push_force = np.array(state["push_force"], dtype=float)
        self._push_start, self._push_end = state["push"]
        self._restore_model()
        self.scales = dict(state["scales"])
        if self.randomization is not None:
            self._apply_model_scales()

    def _set_strength(self, k: float) -> None:
        """Scale every actuator's force for the same command (not its gear: a PD actuator's
        length is gear times the joint angle, so scaling the gear would move its setpoint)."""
        m, n = self.model, self._nominal
        m.actuator_gainprm[:, 0] = n["gain"] * k
        m.actuator_biasprm[:, 1:3] = n["bias"] * k
        m.actuator_forcerange[:] = n["forcerange"] * k

    def _next_push(self, t: float) -> float:
        return math.inf if self.pushes is None else t + float(self.rng.uniform(*self.pushes.interval_s))

    # -- control step ------------------------------------------------------------------------
    def apply(self, t: float, dt: float) -> None:
        """Set the disturbances for the control step starting at ``t`` (s), of length ``dt``: the
        push on the trunk (``xfrc_applied``) and the motors' torques (``qfrc_applied``), both held
        over the step's substeps."""
        if self.pushes is not None:
            self._update_push(t)
            self.data.xfrc_applied[self.trunk_id, 0:3] = self.push_force
        if self.motor_disturbance is not None:
            a = math.exp(-dt / self.motor_disturbance.time_constant_s)
            noise = self.rng.normal(0.0, 1.0, self.torque.shape) * self.motor_sigma
            self.torque = a * self.torque + math.sqrt(1.0 - a * a) * noise
            self.data.qfrc_applied[self.motor_dofs] = self.torque

    def _update_push(self, t: float) -> None:
        if t >= self._push_end:
            self.push_force[:] = 0.0
            self._push_end = math.inf
        if t >= self._push_start:
            p = self.pushes
            if p.lateral:  # left or right of the trunk's heading
                R = self.data.xmat[self.trunk_id]
                heading = math.atan2(R[3], R[0]) + math.copysign(math.pi / 2, self.rng.uniform(-1.0, 1.0))
            else:
                heading = float(self.rng.uniform(-math.pi, math.pi))
            magnitude = float(self.rng.uniform(*p.magnitude_N))
            self.push_force[:] = magnitude * np.array([math.cos(heading), math.sin(heading), 0.0])
            self._push_end = t + float(self.rng.uniform(*p.duration_s))
            self._push_start = self._next_push(t)
