"""The MPC's own model as a plant: does the plan reach what it plans, on its own model?

:class:`NominalPlant` integrates Eq. (17) with the plan's normal forces, joint velocities and wheel
accelerations, and the tangential forces of the saturating tire (Eq. 7 saturating at ``mu F_z``)
at the current state, on flat ground. :func:`turn_in_loop` runs the MPC against it at 100 Hz and
reports the planned and the achieved yaw rate (``scripts/nominal_turns.py`` prints the table).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from mpc_expert.models.tire import saturating_denominator
from mpc_expert.mpc import LegoWheelMPC, standing_state
from mpc_expert.problem import NU, NX, U, X, LegoWheelOCP

__all__ = ["NominalPlant", "turn_in_loop"]


class NominalPlant:
    """``x_dot(x, u)`` of the OCP's model, its tangential forces from the tire at ``x``."""

    def __init__(self, ocp: LegoWheelOCP) -> None:
        x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
        n = ca.DM([0.0, 0.0, 1.0])
        ex, ey = ocp.wheel_frame(x[X.theta], n)
        slip = ocp.slip_velocities(x, u[U.uj], n)
        tire, cols = ocp.tire, []
        for i in range(4):
            fz = ca.fmax(u[3 * i + 2], 0.0)
            cs = ca.vertcat(tire.cx_N * slip[1, i], tire.cy_N_per_rad * slip[2, i])
            den = saturating_denominator(ca.sqrt(slip[0, i] ** 2 + tire.low_speed_m_s**2), ca.sumsqr(cs),
                                         tire.mu * ca.sqrt(fz**2 + ocp.cone_eps**2))
            cols.append(cs[0] / den * ex + cs[1] / den * ey + fz * n)
        forces = ca.vec(ca.horzcat(*cols))
        self._xdot = ca.Function("nominal_plant", [x, u], [ocp.xdot(x, ca.vertcat(forces, u[U.lam.stop:]))])

    def step(self, x: np.ndarray, u: np.ndarray, dt: float, substeps: int = 5) -> np.ndarray:
        """``x`` after ``dt`` seconds with ``u`` held (explicit Euler, ``substeps`` steps)."""
        h = dt / substeps
        for _ in range(substeps):
            x = x + h * np.asarray(self._xdot(x, u)).ravel()
        return x


def turn_in_loop(ocp: LegoWheelOCP, vx: float, wz: float, seconds: float = 3.0,
                 average_s: float = 1.0) -> dict[str, float]:
    """The MPC at 100 Hz against :class:`NominalPlant` from standstill, commanded ``(vx, wz)``:
    the mean achieved and planned (over the horizon) yaw rate and the achieved forward speed over
    the last ``average_s`` seconds."""
    plant = NominalPlant(ocp)
    mpc = LegoWheelMPC(ocp)
    mpc.set_command(vx, wz)
    x = standing_state(ocp)
    achieved, planned, speed = [], [], []
    steps = int(round(seconds * 100))
    for k in range(steps):
        plan = mpc.solve(x, k * 0.01)
        x = plant.step(x, plan.u[0], 0.01)
        if k >= steps - int(round(average_s * 100)):
            achieved.append(x[X.yaw_rate])
            planned.append(plan.x[1:, X.yaw_rate].mean())
            speed.append(np.cos(x[X.yaw]) * x[X.v_x] + np.sin(x[X.yaw]) * x[X.v_y])
    return {"achieved_rad_s": float(np.mean(achieved)), "planned_rad_s": float(np.mean(planned)),
            "speed_m_s": float(np.mean(speed))}
