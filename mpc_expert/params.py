"""Every number the MPC's model uses, read off the compiled MJCF (never retyped).

:func:`vehicle_params` compiles ``assets/legowheel.xml`` with MuJoCo and extracts the rigid
bodies (mass, CoM, inertia, parent offset), the hip/knee/wheel geometry, the trunk's box, the
wheel radius and inertia, the limits and the standing posture. The symbolic models in
:mod:`mpc_expert.models` are built from these, and the tests check them against MuJoCo.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from legowheel_gym import robot

__all__ = ["BodyParams", "LegParams", "VehicleParams", "vehicle_params"]


@dataclass(frozen=True)
class BodyParams:
    """One rigid body, in its own frame: mass (kg), CoM (m), inertia about the CoM (kg m^2)."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray  # 3x3, in the body frame


@dataclass(frozen=True)
class LegParams:
    """One leg: hip position in the trunk frame, knee offset in the thigh frame, wheel-centre
    offset in the shank frame (all m), and the bodies of thigh, shank and wheel."""

    hip: np.ndarray
    knee: np.ndarray
    wheel: np.ndarray
    thigh: BodyParams
    shank: BodyParams
    wheel_body: BodyParams


@dataclass(frozen=True)
class VehicleParams:
    """The vehicle as the MPC sees it (see the module docstring); ``trunk_half_size``: the
    half-sizes (x, y, z, m) of the trunk's collision box, centred on the trunk frame."""

    trunk: BodyParams
    trunk_half_size: np.ndarray
    legs: tuple[LegParams, ...]
    total_mass: float
    wheel_radius: float
    wheel_inertia: float
    track_width: float
    torque_limit: float
    joint_lower: np.ndarray
    joint_upper: np.ndarray
    q_stand: np.ndarray
    haa: bool = False  # the conventional robot: leg angles (HAA, HFE, KFE) per leg
    gravity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))


def _body(model: mujoco.MjModel, name: str) -> BodyParams:
    b = model.body(name).id
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, model.body_iquat[b])
    R = R.reshape(3, 3)
    return BodyParams(float(model.body_mass[b]), model.body_ipos[b].copy(),
                      R @ np.diag(model.body_inertia[b]) @ R.T)


def _trunk_half_size(model: mujoco.MjModel) -> np.ndarray:
    """Half-sizes of the trunk body's box geom (the planner's trunk clearance check)."""
    trunk = model.body(robot.TRUNK_BODY).id
    boxes = [g for g in range(model.ngeom)
             if model.geom_bodyid[g] == trunk and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX]
    if len(boxes) != 1:
        raise ValueError(f"the planner assumes one box geom on the {robot.TRUNK_BODY!r} body, found {len(boxes)}")
    g = boxes[0]
    if not (np.allclose(model.geom_pos[g], 0.0) and np.allclose(model.geom_quat[g], [1, 0, 0, 0])):
        raise ValueError("the planner assumes the trunk box centred on the trunk frame, unrotated")
    return model.geom_size[g].copy()


def vehicle_params(model: mujoco.MjModel | None = None) -> VehicleParams:
    """Read :class:`VehicleParams` from a compiled vehicle model (default: the asset; the HAA
    variant's gives 12 leg angles, HAA first in each leg, and ``haa=True``)."""
    if model is None:
        model = robot.load_spec().compile()
    haa = robot.leg_joints(model) == robot.HAA_LEG_JOINTS
    legs = []
    for leg in robot.LEGS:
        for j in ("HFE", "KFE", "WHEEL"):
            axis = model.joint(f"{leg}_{j}").axis
            if not np.allclose(axis, [0, 1, 0]):
                raise ValueError(f"{leg}_{j}: the MPC model assumes pitch joints about y, got axis {axis}")
        if haa and not np.allclose(model.joint(f"{leg}_HAA").axis, [1, 0, 0]):
            raise ValueError(f"{leg}_HAA: the contact-point model assumes abduction about x")
        for b in ("thigh", "shank", "wheel"):
            if not np.allclose(model.body(f"{leg}_{b}").quat, [1, 0, 0, 0]):
                raise ValueError(f"{leg}_{b}: the MPC model assumes unrotated leg bodies")
        legs.append(LegParams(
            hip=model.body(f"{leg}_thigh").pos.copy(),
            knee=model.body(f"{leg}_shank").pos.copy(),
            wheel=model.body(f"{leg}_wheel").pos.copy(),
            thigh=_body(model, f"{leg}_thigh"),
            shank=_body(model, f"{leg}_shank"),
            wheel_body=_body(model, f"{leg}_wheel"),
        ))
    info = robot.vehicle_info(model)
    return VehicleParams(
        trunk=_body(model, robot.TRUNK_BODY),
        trunk_half_size=_trunk_half_size(model),
        legs=tuple(legs),
        total_mass=info.total_mass_kg,
        wheel_radius=info.wheel_radius_m,
        wheel_inertia=info.wheel_inertia_kgm2,
        track_width=info.track_width_m,
        torque_limit=info.torque_limit_Nm,
        joint_lower=info.joint_range[:, 0].copy(),
        joint_upper=info.joint_range[:, 1].copy(),
        q_stand=info.default_leg_qpos.copy(),
        haa=haa,
        gravity=np.array(model.opt.gravity),
    )
