"""A motor-torque disturbance observer: what drove the actuated joints beyond the motors'
torques and the known forces, from the equations of motion, compensated in the next tick.

Over one control step of length ``dt`` from the state ``(q, v)`` of the last tick,

    tau_hat = [ M(q) (v' - v) / dt + h(q, v) - tau_act - tau_constraint - sum_i J_i(q)^T F_i ]_actuated,

with ``v'`` the velocities now, ``tau_act`` the generalised force the actuators applied
(MuJoCo's ``qfrc_actuator``: the command as the motors delivered it, limits and strength
included), ``tau_constraint`` the simulator's constraint forces (``qfrc_constraint``: the
wheels' normal contact forces, joint limits, any other contact) and ``F_i`` each wheel's
tangential tire force (the tire model's longitudinal and lateral forces, at the contact point
one radius below the centre along the normal). A torque on the motors that nobody commanded
lands in ``tau_hat``; a joint stop or a shank on an edge does not (compensating those would
push the joint further into them). A first-order filter (``ObserverGains.time_constant_s``)
smooths it, each motor's estimate is capped (``max_torque_Nm``), and the expert subtracts
``compensation x tau_hat`` from its next torques: a torque disturbance is cancelled one tick
late, less what it changed within the tick.

The forces are those of the step's last simulation substep, so the observer is exact only with
one substep per control tick (500 Hz torque control); at 50-100 Hz it mixes ten or five
substeps' velocity change with the last one's forces (undisturbed, up to 0.9-1.3 N m of
spurious estimate while driving) and the expert does not turn it on there by default. Like the
rest of the expert it reads the simulator's exact state and forces (a real robot would
estimate them), and it compares with the torque the actuators delivered, so an actuator that is
weaker than its model (``Randomization``'s motor strength) is not compensated. The WBC's
Pinocchio terms of the last tick are reused (no extra kinematics).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from legowheel_gym.validation import require_non_negative_numbers
from mpc_expert.wbc_qp import HEADING, LATERAL, Kinematics, contact_frame

__all__ = ["ObserverGains", "TorqueObserver", "observed_torques"]

N_WHEELS = 4


@dataclass(frozen=True)
class ObserverGains:
    """Settings of :class:`TorqueObserver`.

    Attributes:
        time_constant_s: the estimate's first-order filter, s (0: the raw one-step estimate).
        compensation: the fraction of the estimate subtracted from the torques (0 observes
            without acting).
        max_torque_Nm: each motor's estimate is held within this, N m (a bound on what a
            wrong estimate can do; the 3 N m disturbance of the robustness sweep peaks near 9).
    """

    time_constant_s: float = 0.01
    compensation: float = 1.0
    max_torque_Nm: float = 10.0

    def __post_init__(self) -> None:
        require_non_negative_numbers(self)
        if self.compensation > 1.0:
            raise ValueError(f"ObserverGains.compensation must be in [0, 1], got {self.compensation!r}")


@njit(cache=True)
def observed_torques(M, h, wheel_jacobians, wheel_v, v_prev, v, dt, qfrc_actuator, qfrc_constraint, tire_forces,
                     normals, radius, act_v, out):
    """``out``: the unexplained generalised force on the actuated dofs ``act_v`` over the step
    ``dt`` from velocities ``v_prev`` to ``v`` (Pinocchio's), given the last tick's ``M`` (its
    upper triangle), ``h``, wheel-centre Jacobians (4, 6, nv; world-aligned), the actuators' and
    the constraints' generalised forces and per wheel the tire's tangential forces
    ``tire_forces`` (4, 2: longitudinal, lateral; N) with the contact ``normals`` (4, 3). The
    heading is the axle (the wheel dof's angular column) x normal, as the tire's and the WBC's
    (:func:`~mpc_expert.wbc_qp.contact_frame`)."""
    nv = v.shape[0]
    gen = np.empty(nv)
    for r in range(nv):
        acc = h[r] - qfrc_actuator[r] - qfrc_constraint[r]
        for c in range(nv):
            acc += (M[r, c] if r <= c else M[c, r]) * ((v[c] - v_prev[c]) / dt)
        gen[r] = acc
    force, moment, frame = np.empty(3), np.empty(3), np.empty((3, 3))
    for i in range(N_WHEELS):
        fx, fy = tire_forces[i, 0], tire_forces[i, 1]
        if fx == 0.0 and fy == 0.0:
            continue  # in the air (or no tangential force)
        J, n = wheel_jacobians[i], normals[i]
        contact_frame(J, wheel_v[i], n, True, 0.0, 0.0, frame)  # the WBC's frame: normal, heading, lateral
        for k in range(3):
            force[k] = fx * frame[HEADING, k] + fy * frame[LATERAL, k]
        # at the contact point o = -r n from the centre: J_p^T F = J_lin^T F + J_ang^T (o x F)
        ox, oy, oz = -radius * n[0], -radius * n[1], -radius * n[2]
        moment[0] = oy * force[2] - oz * force[1]
        moment[1] = oz * force[0] - ox * force[2]
        moment[2] = ox * force[1] - oy * force[0]
        for c in range(nv):
            gen[c] -= (J[0, c] * force[0] + J[1, c] * force[1] + J[2, c] * force[2]
                       + J[3, c] * moment[0] + J[4, c] * moment[1] + J[5, c] * moment[2])
    for j in range(act_v.shape[0]):
        out[j] = gen[act_v[j]]


class TorqueObserver:
    """See the module docstring. Each tick: :meth:`estimate` (with the velocities now, from the
    tick remembered last), then :meth:`remember` (this tick's WBC kinematics, for the next).

    Args:
        act_v: the actuated dofs in action order (Pinocchio's velocity indices).
        wheel_v: the four wheels' dofs.
        wheel_radius: m.
        step_s: the control step, s: a tick that follows the remembered one by another time
            (a skipped tick, a reset) holds the estimate.
        gains: the filter, the compensated fraction and the cap.
    """

    def __init__(self, act_v, wheel_v, wheel_radius: float, step_s: float, gains: ObserverGains | None = None) -> None:
        self.gains = gains or ObserverGains()
        if not isinstance(self.gains, ObserverGains):
            raise TypeError(f"gains must be an ObserverGains, got {type(self.gains).__name__}")
        if len(wheel_v) != N_WHEELS:
            raise ValueError(f"TorqueObserver needs {N_WHEELS} wheel dofs, got {len(wheel_v)}")
        if not (wheel_radius > 0 and step_s > 0):
            raise ValueError(f"wheel_radius and step_s must be > 0, got {wheel_radius!r}, {step_s!r}")
        self._act_v = np.asarray(act_v, dtype=np.int64)
        self._wheel_v = np.asarray(wheel_v, dtype=np.int64)
        self.radius, self.step_s = float(wheel_radius), float(step_s)
        self.torque = np.zeros(len(self._act_v))  # the filtered estimate, N m, action order
        self._raw = np.zeros(len(self._act_v))
        self._M = self._h = self._J = self._v = None
        self._t = math.nan
        self.updates = 0

    def reset(self) -> None:
        """Forget the estimate and the last tick (an episode start)."""
        self.torque[:] = 0.0
        self._t = math.nan
        self.updates = 0

    def remember(self, kin: Kinematics | None, v: np.ndarray, t: float) -> None:
        """Copy this tick's dynamics terms ``kin`` (views the WBC's next solve overwrites; None:
        none this tick), velocities and time, for the next :meth:`estimate`."""
        if kin is None:
            self._t = math.nan
            return
        if self._M is None:
            nv = len(v)
            self._M, self._h, self._J = np.empty((nv, nv)), np.empty(nv), np.empty((N_WHEELS, 6, nv))
            self._v = np.empty(nv)
        self._M[:] = kin.mass_matrix
        self._h[:] = kin.nonlinear_effects
        for i, J in enumerate(kin.wheel_jacobians):
            self._J[i] = J
        self._v[:] = v
        self._t = t

    def estimate(self, v: np.ndarray, t: float, qfrc_actuator: np.ndarray, qfrc_constraint: np.ndarray,
                 tire_forces: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """The filtered estimate (N m, action order; a copy) after the control step from the
        remembered tick to time ``t``, with velocities ``v``, the actuators' and the constraints'
        generalised forces over the step, ``tire_forces`` (4, 2: each wheel's longitudinal and
        lateral force, N) and the contact ``normals`` (4, 3). Held (not updated) when no tick
        is remembered one control step before."""
        if tire_forces.shape != (N_WHEELS, 2) or normals.shape != (N_WHEELS, 3):
            raise ValueError(f"tire_forces must be ({N_WHEELS}, 2) and normals ({N_WHEELS}, 3), got "
                             f"{tire_forces.shape} and {normals.shape}")
        dt = t - self._t
        if not abs(dt - self.step_s) < 1e-9:  # NaN: nothing remembered
            return self.torque.copy()
        observed_torques(self._M, self._h, self._J, self._wheel_v, self._v, v, dt, qfrc_actuator, qfrc_constraint,
                         tire_forces, normals, self.radius, self._act_v, self._raw)
        if np.all(np.isfinite(self._raw)):
            a = dt / (self.gains.time_constant_s + dt)
            cap = self.gains.max_torque_Nm
            self.torque = np.clip(self.torque + a * (self._raw - self.torque), -cap, cap)
            self.updates += 1
        return self.torque.copy()

    def compensated(self, tau: np.ndarray, torque_limit: float) -> np.ndarray:
        """``tau`` less the compensated fraction of the estimate, within the motors' limit."""
        return np.clip(tau - self.gains.compensation * self.torque, -torque_limit, torque_limit)
