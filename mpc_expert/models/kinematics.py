"""Full kinematics of the wheel centres (CoW), paper Eqs. (4)-(5).

Frames: the trunk (base) frame B at the trunk body origin; world frame W. Legs are planar
(HFE and KFE pitch about y, no HAA): ``b_i(q) = hip_i + Ry(q_hfe) (knee_i + Ry(q_kfe) wheel_i)``.
The conventional robot's legs (:mod:`mpc_expert.contact_point`) add an abduction joint about
x at the hip, before HFE: ``Rx(q_haa) Ry(q_hfe)``. Every function here takes the leg angles
as 8 (HFE, KFE per leg) or 12 (HAA, HFE, KFE per leg) values and tells them apart by length.
The MPC's position state is the whole-body CoM, so positions are expressed relative to it:
``r_i = R(theta) (b_i(q) - c(q))`` with ``c(q)`` the CoM in the trunk frame.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from mpc_expert.params import LegParams, VehicleParams

__all__ = ["leg_angles", "rot_x", "rot_y", "rot_z", "rotation_zyx", "euler_rates_zyx", "leg_frames",
           "wheel_centre_base", "com_base", "wheel_centres_world", "wheel_velocity_world", "wheel_axle_world",
           "contact_point_velocity"]


def rot_x(a):
    """Rotation about x by ``a`` (rad)."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))


def rot_y(a):
    """Rotation about y by ``a`` (rad)."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))


def rot_z(a):
    """Rotation about z by ``a`` (rad)."""
    c, s = ca.cos(a), ca.sin(a)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def rotation_zyx(theta):
    """World-from-trunk rotation ``R(theta)`` for ZYX Euler angles ``theta = (roll, pitch, yaw)``."""
    return rot_z(theta[2]) @ rot_y(theta[1]) @ rot_x(theta[0])


def euler_rates_zyx(theta, omega_world):
    """``theta_dot`` from the world angular velocity (the ``W T_B`` map of Eq. 17)."""
    cp, sp = ca.cos(theta[1]), ca.sin(theta[1])
    cy, sy = ca.cos(theta[2]), ca.sin(theta[2])
    a = (cy * omega_world[0] + sy * omega_world[1]) / cp
    return ca.vertcat(a, -sy * omega_world[0] + cy * omega_world[1], omega_world[2] + sp * a)


def leg_angles(params: VehicleParams, qj, i: int):
    """``(q_haa, q_hfe, q_kfe)`` of leg ``i`` from the leg angles ``qj``: 8 (HFE, KFE per leg;
    ``q_haa`` is None) for the LegoWheel, 12 (HAA, HFE, KFE per leg) for the HAA variant
    (``params.haa``). A count that does not match the vehicle raises ``ValueError``."""
    if not isinstance(qj, (ca.SX, ca.MX, ca.DM)):
        qj = np.ravel(np.asarray(qj, dtype=float))
    n = int(qj.numel()) if isinstance(qj, (ca.SX, ca.MX, ca.DM)) else qj.size
    expected = 12 if params.haa else 8
    if n != expected:
        raise ValueError(f"the {'HAA variant' if params.haa else 'LegoWheel'} has {expected} leg angles "
                         f"({'HAA, HFE, KFE' if params.haa else 'HFE, KFE'} per leg), got {n}")
    if n == 8:
        return None, qj[2 * i], qj[2 * i + 1]
    return qj[3 * i], qj[3 * i + 1], qj[3 * i + 2]


def leg_frames(leg: LegParams, q_hfe, q_kfe, q_haa=None):
    """Origins and rotations of thigh, shank and wheel in the trunk frame (``q_haa``: the
    abduction angle of the conventional robot, about x before HFE; None without one)."""
    R1 = rot_y(q_hfe) if q_haa is None else rot_x(q_haa) @ rot_y(q_hfe)
    R2 = R1 @ rot_y(q_kfe)
    thigh = ca.DM(leg.hip)
    shank = thigh + R1 @ ca.DM(leg.knee)
    wheel = shank + R2 @ ca.DM(leg.wheel)
    return (thigh, R1), (shank, R2), (wheel, R2)


def wheel_centre_base(leg: LegParams, q_hfe, q_kfe, q_haa=None):
    """Eq. (4) in the trunk frame: wheel-centre position ``b_i(q)``."""
    return leg_frames(leg, q_hfe, q_kfe, q_haa)[2][0]


def com_base(params: VehicleParams, qj):
    """Whole-body CoM in the trunk frame, ``c(q)``; ``qj`` = 8 or 12 leg angles (see :func:`leg_angles`)."""
    acc = params.trunk.mass * ca.DM(params.trunk.com)
    for i, leg in enumerate(params.legs):
        haa, hfe, kfe = leg_angles(params, qj, i)
        for (origin, R), body in zip(leg_frames(leg, hfe, kfe, haa),
                                     (leg.thigh, leg.shank, leg.wheel_body)):
            acc = acc + body.mass * (origin + R @ ca.DM(body.com))
    return acc / params.total_mass


def wheel_centres_world(params: VehicleParams, p_com, theta, qj):
    """Eq. (4): the four wheel centres in the world frame, as a 3 x 4 matrix."""
    R = rotation_zyx(theta)
    c = com_base(params, qj)
    cols = []
    for i, leg in enumerate(params.legs):
        haa, hfe, kfe = leg_angles(params, qj, i)
        cols.append(p_com + R @ (wheel_centre_base(leg, hfe, kfe, haa) - c))
    return ca.horzcat(*cols)


def wheel_velocity_world(params: VehicleParams, i: int, v_com, omega, theta, qj, uj):
    """Eq. (5): velocity of wheel centre ``i`` (world) from the CoM velocity, the angular
    velocity ``omega`` (world) and the joint velocities ``uj``: ``v + omega x r_i + R J_i uj``.

    ``qj`` must be symbolic (``casadi.SX``): the Jacobian ``J_i`` is taken by casadi; wrap the
    result in a ``casadi.Function`` to evaluate it at numbers."""
    R = rotation_zyx(theta)
    haa, hfe, kfe = leg_angles(params, qj, i)
    rel = wheel_centre_base(params.legs[i], hfe, kfe, haa) - com_base(params, qj)
    J = ca.jacobian(rel, qj)  # trunk-frame Jacobian of (b_i - c) w.r.t. the 8 (12) joint angles
    return v_com + ca.cross(omega, R @ rel) + R @ (J @ uj)


def wheel_axle_world(theta):
    """The wheels' axle direction (world): the trunk's y axis, as every leg joint pitches about it."""
    return rotation_zyx(theta)[:, 1]


def contact_point_velocity(params: VehicleParams, i: int, v_com, omega, theta, qj, uj, wheel_speed, normal):
    """Velocity (world) of wheel ``i``'s material point at the contact, ``-r n`` from its centre.

    The wheel's absolute angular velocity is the trunk's ``omega`` plus, about the axle, the
    spin of every pitch joint between trunk and tyre: ``q_hfe_dot + q_kfe_dot + w``. The
    simulator's tire (:mod:`legowheel_gym.tire`) uses the same point velocity, so the slip
    follows the wheel's true spin, not the wheel joint's speed alone (a leg pitching at
    2 rad/s moves the contact point by 0.15 m/s). Only for the LegoWheel (8 leg angles).
    """
    _, hfe, kfe = leg_angles(params, qj, i)
    _, uh, uk = leg_angles(params, uj, i)
    spin = omega + wheel_axle_world(theta) * (uh + uk + wheel_speed)
    arm = -params.wheel_radius * normal
    return wheel_velocity_world(params, i, v_com, omega, theta, qj, uj) + ca.cross(spin, arm)
