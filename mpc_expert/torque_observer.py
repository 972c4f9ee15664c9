"""A motor-torque disturbance observer: what the motors deliver beyond their command, from the
equations of motion's actuated rows, compensated in the next tick's torques.

Over one control step of length ``dt`` from the state ``(q, v)`` of the last tick,

    tau_hat = [ M(q) (v' - v) / dt + h(q, v) - tau_actuators - sum_i J_i(q)^T F_i ]_actuated,

with ``v'`` the velocities now, ``tau_actuators`` the generalised force the actuators applied
(MuJoCo's ``qfrc_actuator``: the command as the motors delivered it, limits and strength
included) and ``F_i`` each wheel's contact force (the tire model's longitudinal and lateral
forces and its normal force, at the contact point one radius below the centre along the normal).
Whatever else drives the actuated joints lands in ``tau_hat``: a torque disturbance on the
motors, and any effect the rigid-body model leaves out. A first-order filter (time constant
``ObserverGains.time_constant_s``) smooths it, and the expert subtracts ``compensation x
tau_hat`` from its next torques: a torque disturbance is cancelled one tick late, less what it
changed within the tick.

The observer uses the expert's privileged simulation state, as the rest of the expert does:
joint velocities without noise, and the tires' forces as a force sensor would measure them.
The WBC's Pinocchio terms of the last tick are reused (no extra kinematics). Measured (trench
and stairs, held-out seeds, ``docs/robustness``): it is what makes the crossings survive
motor-torque disturbances; without it 2 N m tipped every seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from legowheel_gym.validation import require_non_negative_numbers
from mpc_expert.wbc_qp import Kinematics

__all__ = ["ObserverGains", "TorqueObserver", "observed_torques"]

N_WHEELS = 4


@dataclass(frozen=True)
class ObserverGains:
    """Settings of :class:`TorqueObserver`.

    Attributes:
        time_constant_s: the estimate's first-order filter, s (0: the raw one-step estimate).
        compensation: the fraction of the estimate subtracted from the torques (0 observes
            without acting).
    """

    time_constant_s: float = 0.01
    compensation: float = 1.0

    def __post_init__(self) -> None:
        require_non_negative_numbers(self)
        if self.compensation > 1.0:
            raise ValueError(f"ObserverGains.compensation must be in [0, 1], got {self.compensation!r}")


@njit(cache=True)
def observed_torques(M, h, wheel_jacobians, wheel_v, v_prev, v, dt, qfrc_actuator, tire_forces, normals, radius,
                     act_v, out):
    """``out``: the unexplained generalised force on the actuated dofs ``act_v`` over the step
    ``dt`` from velocities ``v_prev`` to ``v`` (Pinocchio's), given the last tick's ``M`` (its
    upper triangle), ``h``, wheel-centre Jacobians (4, 6, nv; world-aligned), the actuators'
    force and per wheel ``tire_forces`` (longitudinal, lateral, normal; N) with ``normals``
    (4, 3). The heading is the axle (the wheel dof's angular column) x normal, as the tire's."""
    nv = v.shape[0]
    gen = np.empty(nv)
    for r in range(nv):
        acc = h[r] - qfrc_actuator[r]
        for c in range(nv):
            acc += (M[r, c] if r <= c else M[c, r]) * ((v[c] - v_prev[c]) / dt)
        gen[r] = acc
    force, moment, heading, lateral = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for i in range(N_WHEELS):
        fx, fy, fz = tire_forces[i, 0], tire_forces[i, 1], tire_forces[i, 2]
        if fz <= 0.0 and fx == 0.0 and fy == 0.0:
            continue  # in the air
        J, n = wheel_jacobians[i], normals[i]
        axle = J[3:6, wheel_v[i]]
        heading[0] = axle[1] * n[2] - axle[2] * n[1]
        heading[1] = axle[2] * n[0] - axle[0] * n[2]
        heading[2] = axle[0] * n[1] - axle[1] * n[0]
        norm = max(math.sqrt(heading[0] ** 2 + heading[1] ** 2 + heading[2] ** 2), 1e-9)
        for k in range(3):
            heading[k] /= norm
        lateral[0] = n[1] * heading[2] - n[2] * heading[1]
        lateral[1] = n[2] * heading[0] - n[0] * heading[2]
        lateral[2] = n[0] * heading[1] - n[1] * heading[0]
        for k in range(3):
            force[k] = fx * heading[k] + fy * lateral[k] + fz * n[k]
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
    """See the module docstring. Each tick: :meth:`estimate` (before the WBC's solve, with the
    velocities now), then :meth:`remember` (after it, with the WBC's kinematics of this tick).

    Args:
        act_v: the actuated dofs in action order (Pinocchio's velocity indices).
        wheel_v: the wheels' dofs.
        wheel_radius: m.
        gains: the filter and the compensated fraction.
    """

    def __init__(self, act_v, wheel_v, wheel_radius: float, gains: ObserverGains | None = None) -> None:
        self.gains = gains or ObserverGains()
        self._act_v = np.asarray(act_v, dtype=np.int64)
        self._wheel_v = np.asarray(wheel_v, dtype=np.int64)
        self.radius = float(wheel_radius)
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
        """Keep this tick's dynamics terms ``kin`` (None: none this tick), velocities and time."""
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

    def estimate(self, v: np.ndarray, t: float, qfrc_actuator: np.ndarray, tire_forces: np.ndarray,
                 normals: np.ndarray) -> np.ndarray:
        """The filtered disturbance (N m, action order) after the step from the remembered tick
        to time ``t`` with velocities ``v``; held when there is no remembered tick just before
        (the first tick, a skipped one, a failed WBC). ``tire_forces``: (4, 3) per wheel its
        longitudinal, lateral and normal force (N); ``normals``: (4, 3)."""
        dt = t - self._t
        if not dt > 0.0:  # NaN: no tick remembered
            return self.torque
        observed_torques(self._M, self._h, self._J, self._wheel_v, self._v, v, dt, qfrc_actuator, tire_forces,
                         normals, self.radius, self._act_v, self._raw)
        if not np.all(np.isfinite(self._raw)):
            return self.torque
        a = dt / (self.gains.time_constant_s + dt)
        self.torque += a * (self._raw - self.torque)
        self.updates += 1
        return self.torque

    def compensated(self, tau: np.ndarray, torque_limit: float) -> np.ndarray:
        """``tau`` less the compensated fraction of the estimate, within the motors' limit."""
        return np.clip(tau - self.gains.compensation * self.torque, -torque_limit, torque_limit)
