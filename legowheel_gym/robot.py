"""The LegoWheel vehicle: names, constants and the loader of ``assets/legowheel.xml``.

Everything numeric about the vehicle (masses, lengths, limits) lives in the MJCF file; this
module holds only names and the few figures derived from the model at load time.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

__all__ = [
    "ASSET_PATH",
    "LEGS",
    "LEG_JOINTS",
    "WHEEL_JOINTS",
    "ACTUATORS",
    "TRUNK_BODY",
    "IMU_SITE",
    "load_spec",
    "VehicleInfo",
    "vehicle_info",
]

ASSET_PATH = Path(__file__).resolve().parent.parent / "assets" / "legowheel.xml"
if not ASSET_PATH.exists():  # a non-editable install puts the assets under <prefix>/share
    ASSET_PATH = Path(sys.prefix) / "share" / "legowheel" / "assets" / "legowheel.xml"

LEGS: tuple[str, ...] = ("LF", "RF", "LH", "RH")
"""Leg order everywhere in this project (OCS2's): left-front, right-front, left-hind, right-hind."""

LEG_JOINTS: tuple[str, ...] = tuple(f"{leg}_{j}" for leg in LEGS for j in ("HFE", "KFE"))
"""The 8 leg joints (hip flexion-extension, knee flexion-extension), leg by leg."""

WHEEL_JOINTS: tuple[str, ...] = tuple(f"{leg}_WHEEL" for leg in LEGS)
"""The 4 driven wheel joints."""

ACTUATORS: tuple[str, ...] = LEG_JOINTS + WHEEL_JOINTS
"""Actuator order of the action vector: 8 leg motors then 4 wheel motors."""

TRUNK_BODY = "trunk"
IMU_SITE = "imu"


def load_spec(path: str | Path = ASSET_PATH) -> mujoco.MjSpec:
    """Parse the vehicle MJCF into an editable :class:`mujoco.MjSpec`."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"vehicle description not found: {path}")
    return mujoco.MjSpec.from_file(str(path))


@dataclass(frozen=True)
class VehicleInfo:
    """Figures of the vehicle, read off the compiled model (not retyped).

    Attributes:
        total_mass_kg: mass of the whole vehicle.
        wheel_radius_m: radius of the wheel collision sphere.
        track_width_m: lateral distance ``B`` between left and right wheel centres (Eq. 8, 22).
        wheelbase_m: longitudinal distance between front and hind wheel centres.
        torque_limit_Nm: motor torque limit (all 12 motors).
        wheel_inertia_kgm2: wheel inertia about its axle, armature included (``I_w``, Eq. 6).
        standing_height_m: trunk-centre height above flat ground in the ``stand`` keyframe.
        default_leg_qpos: HFE/KFE angles of the ``stand`` keyframe, rad, in ``LEG_JOINTS`` order.
        joint_range: (8, 2) leg joint limits, rad.
    """

    total_mass_kg: float
    wheel_radius_m: float
    track_width_m: float
    wheelbase_m: float
    torque_limit_Nm: float
    wheel_inertia_kgm2: float
    standing_height_m: float
    default_leg_qpos: np.ndarray
    joint_range: np.ndarray


def vehicle_info(model: mujoco.MjModel) -> VehicleInfo:
    """Derive :class:`VehicleInfo` from a compiled model containing the vehicle."""
    data = mujoco.MjData(model)
    key = model.key("stand").id
    mujoco.mj_resetDataKeyframe(model, data, key)
    mujoco.mj_kinematics(model, data)
    centres = np.array([data.site(f"{leg}_wheel_center").xpos for leg in LEGS])
    trunk = model.body(TRUNK_BODY).id
    radius = float(model.geom(f"{LEGS[0]}_wheel").size[0])
    leg_qadr = [int(model.joint(j).qposadr[0]) for j in LEG_JOINTS]
    wheel_body = model.body(f"{LEGS[0]}_wheel").id
    wheel_dof = int(model.joint(WHEEL_JOINTS[0]).dofadr[0])
    torque = float(model.actuator(ACTUATORS[0]).forcerange[1])
    return VehicleInfo(
        total_mass_kg=float(model.body_subtreemass[trunk]),
        wheel_radius_m=radius,
        track_width_m=float(centres[0, 1] - centres[1, 1]),
        wheelbase_m=float(centres[0, 0] - centres[2, 0]),
        torque_limit_Nm=torque,
        wheel_inertia_kgm2=float(model.body_inertia[wheel_body, 1] + model.dof_armature[wheel_dof]),
        standing_height_m=float(data.xpos[trunk, 2] - (centres[0, 2] - radius)),
        default_leg_qpos=np.array([model.key_qpos[key, a] for a in leg_qadr]),
        joint_range=np.array([model.joint(j).range for j in LEG_JOINTS]),
    )
