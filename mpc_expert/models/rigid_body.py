"""Single rigid-body dynamics, paper Eqs. (1)-(2), with the composite inertia I(q).

``m v_dot = m g + sum(lambda_i)`` and ``I_W omega_dot = sum(r_i x lambda_i) - I_W_dot omega``
with ``I_W = R I(q) R^T`` the whole-body inertia about the CoM. Its rate has two parts:
``I_W_dot omega = omega x I_W omega + R (dI/dq q_dot) R^T omega``, the gyroscopic term and the
change of ``I(q)`` as the legs move (given the joint velocities ``uj``; the MuJoCo comparison
in the tests checks ``I(q)`` itself). Contact forces act at the contact points, a wheel radius
from the wheel centres along the ground normal.
"""

from __future__ import annotations

import casadi as ca

from mpc_expert.models.kinematics import com_base, leg_angles, leg_frames, rotation_zyx
from mpc_expert.params import VehicleParams

__all__ = ["composite_inertia", "srbd_accelerations"]


def composite_inertia(params: VehicleParams, qj):
    """Whole-body inertia about the CoM in the trunk frame, ``I(q)`` (3 x 3)."""
    c = com_base(params, qj)
    bodies = [(ca.DM.zeros(3), ca.DM.eye(3), params.trunk)]
    for i, leg in enumerate(params.legs):
        haa, hfe, kfe = leg_angles(params, qj, i)
        frames = leg_frames(leg, hfe, kfe, haa)
        bodies += [(o, R, b) for (o, R), b in zip(frames, (leg.thigh, leg.shank, leg.wheel_body))]
    inertia = ca.SX.zeros(3, 3) if isinstance(qj, ca.SX) else ca.DM.zeros(3, 3)
    for origin, R, body in bodies:
        d = origin + R @ ca.DM(body.com) - c
        inertia = inertia + R @ ca.DM(body.inertia) @ R.T + body.mass * (ca.dot(d, d) * ca.DM.eye(3) - d @ d.T)
    return inertia


def srbd_accelerations(params: VehicleParams, theta, omega, qj, forces, arms, uj=None):
    """Eqs. (1)-(2): CoM acceleration and angular acceleration (world).

    Args:
        forces: 3 x 4 contact forces (world); arms: 3 x 4 contact points relative to the CoM.
        uj: joint velocities, for the ``I_dot`` term (symbolic ``qj`` needed); None drops it.
    """
    R = rotation_zyx(theta)
    I_b = composite_inertia(params, qj)
    I_w = R @ I_b @ R.T
    total = forces[:, 0] + forces[:, 1] + forces[:, 2] + forces[:, 3]
    v_dot = ca.DM(params.gravity) + total / params.total_mass
    moment = sum((ca.cross(arms[:, i], forces[:, i]) for i in range(4)), ca.DM.zeros(3))
    rate = ca.cross(omega, I_w @ omega)
    if uj is not None:
        I_b_dot = ca.reshape(ca.jacobian(ca.vec(I_b), qj) @ uj, 3, 3)
        rate = rate + R @ I_b_dot @ R.T @ omega
    omega_dot = ca.solve(I_w, moment - rate)
    return v_dot, omega_dot
