"""What every LegoWheel task shares: model building, the tire loop, actions, observations.

A task (``legowheel_gym/tasks/*.py``) subclasses :class:`LegoWheelEnv` and supplies its terrain,
its command or goal, its reward terms and its success test. See the task modules' docstrings
for the per-task manual; this module documents the parts they share.

Action (``Box(-1, 1, (12,))``, order :data:`legowheel_gym.robot.ACTUATORS`: 8 leg joints then
4 wheels; with ``vehicle="haa"`` ``Box(-1, 1, (16,))``, 12 leg joints (HAA, HFE, KFE per leg)).
Finite values outside [-1, 1] are clipped; a wrong shape, NaN or inf raises
``ValueError``.

* ``control_mode="torque"``: ``tau = a * 33.5 N m`` for each motor (the paper's interface).
* ``control_mode="pd"``: legs track ``q* = q_stand + a * action_scale_rad`` (clipped to the
  joint range) with ``tau = kp (q* - q) - kd qd``; wheels track ``w* = a * max_wheel_speed`` with
  ``tau = kd_wheel (w* - w)``. The PD loop runs inside MuJoCo at the simulation rate (500 Hz),
  and every torque saturates at 33.5 N m.

Observation (flat ``float32`` vector; ``env.unwrapped.obs_layout`` maps names to slices):

=================  ====  =========================================================
name               size  content
=================  ====  =========================================================
gravity            3     unit gravity direction in the trunk frame (IMU)
gyro               3     trunk angular velocity, trunk frame, rad/s (IMU)
linvel             3     trunk linear velocity, trunk frame, m/s (state estimate)
joint_pos          8/12  leg joint angles minus the standing posture, rad
joint_vel          8/12  leg joint speeds, rad/s
wheel_vel          4     wheel speeds, rad/s
command            2/3   task command or goal (see the task)
last_action        12    the previous action
height_scan        45    (tasks with perception) trunk height above the terrain at a
                         15 x 3 grid around the trunk (x -0.4..1.0 m, y 0 and under the
                         wheels, -0.21/0.21 m, yaw-aligned) minus the standing height, m
=================  ====  =========================================================

Gaussian noise scaled by ``obs_noise`` (0 turns it off) is added per group.

Privileged state (for an expert): ``env.unwrapped.model`` / ``.data`` (the live MuJoCo
model and data), ``env.unwrapped.tires`` (the tire model, with its slip states and contact
forces), ``env.unwrapped.terrain`` (the episode's dimensions and ``height(x, y)``), and
``env.unwrapped.privileged_state()``, a dict of copies. ``get_full_state()`` /
``set_full_state()`` save and restore everything a step depends on.

Pickling (``pickle``, ``cloudpickle``) stores the constructor's arguments, ``spec``, the full
state and the random generators; the copy is rebuilt from them and continues bit for bit (its
``np_random_seed`` reads -1, Gymnasium's value for a generator that was set directly).

Termination: the trunk tilts more than ``max_tilt_rad`` (``info["tipped"]``), the trunk touches
the terrain (``info["body_contact"]``), or the simulation diverges (``info["diverged"]``: NaN or
huge values; the step then returns the last good observation). Truncation comes from the time
limit of the registration (``episode_duration_s * control_freq`` steps).

Reward: ``sum(scale * term) * dt`` over the task's rate terms plus its event terms (success,
termination) unscaled by ``dt``; every scaled term is in ``info`` as ``reward_<term>`` and they
sum to the reward. ``info["energy_J"]`` is the episode's mechanical energy ``∫ Σ|τ·ω| dt``
(integrated at the simulation rate), ``info["power_W"]`` its mean over the last step;
``info["torque_Nm"]`` holds the motor torques at the end of the step, ``info["torque_rms_Nm"]``
their RMS over the step's substeps.
"""

from __future__ import annotations

import math
import operator
from dataclasses import replace
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from numba import njit

from legowheel_gym import robot
from legowheel_gym.perturbations import MotorDisturbance, Perturbations, Pushes, Randomization
from legowheel_gym.terrain import TERRAIN_CONAFFINITY, TERRAIN_CONTYPE, Terrain
from legowheel_gym.terrain_ranges import Range, as_range, sample_terrain
from legowheel_gym.tire import TireModel, TireParams

__all__ = ["LegoWheelEnv"]

_DEFAULT_CAMERA = {"distance": 2.2, "elevation": -20.0, "azimuth": 120.0, "lookat": np.array([0.0, 0.0, 0.2])}
_BAD_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
)
_OBS_NOISE_STD = {
    "gravity": 0.02,
    "gyro": 0.1,
    "linvel": 0.05,
    "joint_pos": 0.01,
    "joint_vel": 0.5,
    "wheel_vel": 0.5,
    "command": 0.0,
    "last_action": 0.0,
    "height_scan": 0.01,
}
_PROPRIO = ("gravity", "gyro", "linvel", "joint_pos", "joint_vel", "wheel_vel")
"""The observation's first groups, in this order (what :func:`_observation` writes)."""
_GEOMETRY_FIELDS = tuple(name for name in dir(mujoco.MjModel) if name.startswith(("geom_", "mesh_", "bvh_")))
"""The model's arrays that the terrain and the friction determine (and more geom and mesh
arrays, which a terrain leaves as they are): what :meth:`LegoWheelEnv._set_terrain` copies."""


@njit(cache=True)
def _observation(buf, xmat_trunk, qvel, linvel, qpos, qpos_adr, qpos_ref, qvel_adr, noise, scale):
    """The observation ``float32(buf + noise * scale)`` as a new array (``noise`` empty: no
    noise), after writing the groups of :data:`_PROPRIO` into the head of ``buf``: gravity
    (minus the trunk's up axis in the trunk frame), gyro, linvel, leg angles minus
    ``qpos_ref``, then the joint speeds at ``qvel_adr`` (legs, then wheels)."""
    for i in range(3):
        buf[i] = -xmat_trunk[6 + i]
        buf[3 + i] = qvel[3 + i]  # the free joint's angular velocity is in the trunk frame
        buf[6 + i] = linvel[i]
    k = 9
    for i in range(qpos_adr.shape[0]):
        buf[k + i] = qpos[qpos_adr[i]] - qpos_ref[i]
    k += qpos_adr.shape[0]
    for i in range(qvel_adr.shape[0]):
        buf[k + i] = qvel[qvel_adr[i]]
    out = np.empty(buf.shape[0], np.float32)
    if noise.shape[0] == 0:
        for i in range(buf.shape[0]):
            out[i] = buf[i]
    else:
        for i in range(buf.shape[0]):
            out[i] = buf[i] + noise[i] * scale[i]
    return out


@njit(cache=True)
def _clip_unit(a, out):
    """Clip ``a`` to [-1, 1] into ``out``; return whether every entry of ``a`` is finite."""
    finite = True
    for i in range(a.shape[0]):
        x = a[i]
        finite = finite and math.isfinite(x)
        out[i] = min(max(x, -1.0), 1.0)
    return finite


@njit(cache=True)
def _pd_targets(a, scale, leg_offset, low, high, ctrl):
    """``ctrl = clip(a * scale (+ leg_offset for the first entries), low, high)``, in place."""
    for i in range(a.shape[0]):
        v = a[i] * scale[i]
        if i < leg_offset.shape[0]:
            v += leg_offset[i]
        v = v if v > low[i] else low[i]
        ctrl[i] = v if v < high[i] else high[i]


@njit(cache=True)
def _scan_points(x, y, c, s, local_x, local_y, px, py):
    """World (x, y) of the scan grid ``local_x, local_y`` (trunk heading frame) of a trunk at
    ``(x, y)`` with heading ``(cos, sin) = (c, s)``, into ``px, py``."""
    for i in range(local_x.shape[0]):
        px[i] = x + c * local_x[i] - s * local_y[i]
        py[i] = y + s * local_x[i] + c * local_y[i]


class LegoWheelEnv(MujocoEnv):
    """Base class of the LegoWheel tasks (see the module docstring for the shared manual).

    Args (shared by every task):
        control_mode: ``"pd"`` (joint position / wheel speed targets) or ``"torque"``.
        control_freq: control rate, Hz; must divide the 500 Hz simulation rate.
        friction: ground friction coefficient ``mu`` (tires and body), paper: 0.5; or a range
            ``(low, high)`` drawn at every reset (:mod:`legowheel_gym.terrain_ranges`; the task's
            ``range_limits["friction"]`` bounds it where the task has one). With a range of it or
            of a terrain dimension, ``info`` (at reset and every step) also holds ``terrain`` (the
            episode's ``terrain.as_dict()``) and ``friction``.
        tire_cx: longitudinal slip stiffness ``C_x`` of Eq. (7), N.
        tire_cy: lateral slip stiffness ``C_y`` of Eq. (7), N/rad.
        tire_relaxation_length: relaxation length of the slip states, m.
        obs_noise: scale of the observation noise (0: none).
        height_scan: include the height scan in the observation (``None``: the task's default).
        reset_noise_scale: uniform noise on the initial leg angles, rad.
        start_jitter_m: uniform noise on the start position (x and y), m.
        heading_jitter_rad: uniform noise on the start heading, rad.
        max_tilt_rad: trunk tilt from upright beyond which the episode ends as tipped.
        kp_joint, kd_joint: leg PD gains in ``"pd"`` mode, N m/rad and N m s/rad.
        kd_wheel: wheel speed gain in ``"pd"`` mode, N m s/rad (paper: 1).
        action_scale_rad: leg target range around the standing posture in ``"pd"`` mode.
        max_wheel_speed: wheel speed target at ``a = 1`` in ``"pd"`` mode, rad/s.
        episode_duration_s: episode length used by the registered time limit, s.
        reward_scales: overrides of the task's reward scales (unknown names raise).
        render_mode, width, height, camera_name: as in Gymnasium's MuJoCo environments.
        vehicle: ``"legowheel"`` (no HAA, the paper's vehicle) or ``"haa"`` (the conventional
            wheeled-legged robot of the paper's comparison: the same vehicle plus a hip
            abduction joint per leg, ``assets/legowheel_haa.xml``).
        pushes, motor_disturbance, randomization: perturbations and domain randomisation
            (:mod:`legowheel_gym.perturbations`; a dataclass or a dict of its fields), off by
            default: random pushes on the trunk, AR(1) torque disturbances on the motors, and
            per-episode scale factors of tire stiffness, trunk mass and motor strength, all drawn
            from the episode's seed. When one is on, ``info`` also holds ``push_force_N``,
            ``motor_disturbance_Nm`` and ``randomization`` (the episode's scale factors).
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"]}
    sim_dt = 0.002
    default_reward_scales: dict[str, float] = {}
    event_terms: tuple[str, ...] = ()
    default_height_scan = False
    default_episode_duration_s = 20.0
    command_size = 2
    range_limits: dict[str, Range] = {}
    """The task's keywords that take a ``(low, high)`` range and the bounds of each range
    (:mod:`legowheel_gym.terrain_ranges`); ``"friction"`` is bounded only where listed."""

    def __init__(
        self,
        control_mode: str = "pd",
        control_freq: float = 50.0,
        friction: float | tuple[float, float] = 0.5,
        tire_cx: float = 600.0,
        tire_cy: float = 500.0,
        tire_relaxation_length: float = 0.05,
        obs_noise: float = 1.0,
        height_scan: bool | None = None,
        reset_noise_scale: float = 0.02,
        start_jitter_m: float = 0.05,
        heading_jitter_rad: float = 0.05,
        max_tilt_rad: float = 1.0,
        kp_joint: float = 40.0,
        kd_joint: float = 1.0,
        kd_wheel: float = 1.0,
        action_scale_rad: float = 0.5,
        max_wheel_speed: float = 30.0,
        episode_duration_s: float | None = None,
        reward_scales: dict[str, float] | None = None,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        camera_name: str | None = "track",
        vehicle: str = "legowheel",
        pushes: Pushes | dict | None = None,
        motor_disturbance: MotorDisturbance | dict | None = None,
        randomization: Randomization | dict | None = None,
        _terrain: Terrain | None = None,
        _terrain_ranges: dict[str, Range] | None = None,
        _task_kwargs: dict[str, Any] | None = None,
    ) -> None:
        task_kwargs = dict(_task_kwargs or {})
        if _terrain is None:
            raise TypeError("LegoWheelEnv is a base class: build a task (legowheel_gym.tasks)")
        # what pickling rebuilds the environment from (see __getstate__)
        self._init_kwargs: dict[str, Any] = dict(
            control_mode=control_mode, control_freq=control_freq, friction=friction,
            tire_cx=tire_cx, tire_cy=tire_cy, tire_relaxation_length=tire_relaxation_length,
            obs_noise=obs_noise, height_scan=height_scan, reset_noise_scale=reset_noise_scale,
            start_jitter_m=start_jitter_m, heading_jitter_rad=heading_jitter_rad,
            max_tilt_rad=max_tilt_rad, kp_joint=kp_joint, kd_joint=kd_joint, kd_wheel=kd_wheel,
            action_scale_rad=action_scale_rad, max_wheel_speed=max_wheel_speed,
            episode_duration_s=episode_duration_s, reward_scales=reward_scales,
            render_mode=render_mode, width=width, height=height, camera_name=camera_name,
            vehicle=vehicle, pushes=pushes, motor_disturbance=motor_disturbance, randomization=randomization,
            **task_kwargs,
        )
        if vehicle not in ("legowheel", "haa"):
            raise ValueError(f"vehicle must be 'legowheel' or 'haa' (the conventional robot with HAA joints), got {vehicle!r}")
        self.vehicle = vehicle
        if control_mode not in ("pd", "torque"):
            raise ValueError(f"control_mode must be 'pd' or 'torque', got {control_mode!r}")
        sim_hz = 1.0 / self.sim_dt
        if not (isinstance(control_freq, (int, float)) and control_freq > 0):
            raise ValueError(f"control_freq must be a positive number of Hz, got {control_freq!r}")
        n_sub = int(round(sim_hz / control_freq))
        if n_sub < 1 or abs(n_sub * control_freq - sim_hz) > 1e-6 * sim_hz:
            raise ValueError(
                f"control_freq={control_freq} Hz must divide the {sim_hz:.0f} Hz simulation rate "
                f"(e.g. 25, 50, 100, 250, 500)"
            )
        self.friction_range = as_range("friction", friction, self.range_limits.get("friction"))
        if self.friction_range is not None:  # the midpoint until the first reset draws one
            friction = 0.5 * (self.friction_range[0] + self.friction_range[1])
            if self.friction_range[0] < 0:
                raise ValueError(f"friction range must be >= 0, got {self._init_kwargs['friction']!r}")
        for name, value in dict(friction=friction, kp_joint=kp_joint, kd_joint=kd_joint,
                                kd_wheel=kd_wheel, action_scale_rad=action_scale_rad,
                                max_wheel_speed=max_wheel_speed, obs_noise=obs_noise,
                                reset_noise_scale=reset_noise_scale, start_jitter_m=start_jitter_m,
                                heading_jitter_rad=heading_jitter_rad, max_tilt_rad=max_tilt_rad).items():
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        self.control_mode = control_mode
        self.control_freq = float(control_freq)
        self.friction = float(friction)
        for name, value in (("tire_cx", tire_cx), ("tire_cy", tire_cy),
                            ("tire_relaxation_length", tire_relaxation_length)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        self.tire_params = TireParams(
            cx_N=tire_cx, cy_N_per_rad=tire_cy, mu=friction, relaxation_length_m=tire_relaxation_length
        )
        self.obs_noise = float(obs_noise)
        self.use_height_scan = self.default_height_scan if height_scan is None else bool(height_scan)
        self.reset_noise_scale = reset_noise_scale
        self.start_jitter_m = start_jitter_m
        self.heading_jitter_rad = heading_jitter_rad
        self.max_tilt_rad = max_tilt_rad
        self.kp_joint, self.kd_joint, self.kd_wheel = kp_joint, kd_joint, kd_wheel
        self.action_scale_rad = action_scale_rad
        self.max_wheel_speed = max_wheel_speed
        if episode_duration_s is None:
            episode_duration_s = self.default_episode_duration_s
        if not (isinstance(episode_duration_s, (int, float)) and math.isfinite(episode_duration_s)
                and episode_duration_s * control_freq >= 1):
            raise ValueError(f"episode_duration_s must be at least one control step, got {episode_duration_s!r}")
        self.episode_duration_s = float(episode_duration_s)
        for name, value in (("width", width), ("height", height)):
            if not (isinstance(value, int) and value > 0):
                raise ValueError(f"{name} must be a positive integer of pixels, got {value!r}")
        self.reward_scales = dict(self.default_reward_scales)
        for k, v in (reward_scales or {}).items():
            if k not in self.reward_scales:
                raise ValueError(f"unknown reward term {k!r}; known: {sorted(self.reward_scales)}")
            self.reward_scales[k] = float(v)
        self.terrain: Terrain = _terrain
        self.terrain_ranges: dict[str, Range] = dict(_terrain_ranges or {})
        self._nominal_terrain = _terrain
        ranged = bool(self.terrain_ranges) or self.friction_range is not None
        self._terrain_record = _terrain.as_dict() if ranged else None  # for info, where drawn
        self.camera_name_ = camera_name

        # MujocoEnv builds the model through _initialize_simulation (overridden below).
        self.metadata = {**type(self).metadata, "render_fps": int(round(control_freq))}
        MujocoEnv.__init__(
            self, str(robot.HAA_ASSET_PATH if vehicle == "haa" else robot.ASSET_PATH), n_sub,
            observation_space=None, render_mode=render_mode,
            width=width, height=height, camera_name=camera_name,
            default_camera_config=None if camera_name else _DEFAULT_CAMERA,
            visual_options={mujoco.mjtVisFlag.mjVIS_CONTACTPOINT: False},
        )
        self._bind()
        self.has_reset = False
        self.perturbations = Perturbations(
            self.model, self.data, self.trunk_id, self.model.jnt_dofadr[self.model.actuator_trnid[:, 0]],
            np.isin(self.actuator_names, robot.WHEEL_JOINTS), pushes=pushes, motor_disturbance=motor_disturbance,
            randomization=randomization)
        obs_size = self.obs_layout_size()
        self.observation_space = spaces.Box(-np.inf, np.inf, (obs_size,), dtype=np.float32)

    # -- construction ------------------------------------------------------------------------
    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        model = self._compile(self.terrain, self.friction)
        return model, mujoco.MjData(model)

    def _compile(self, terrain: Terrain, friction: float) -> mujoco.MjModel:
        """The environment's MuJoCo model on ``terrain`` with ground and body friction ``friction``."""
        spec = robot.load_spec(self.fullpath)
        spec.option.timestep = self.sim_dt
        for g in spec.geoms:
            if g.condim == 3 and g.contype != TERRAIN_CONTYPE:
                g.friction = [friction, 0.005, 0.0001]
        self._add_scenery(spec)
        terrain.build(spec, friction)
        if self.control_mode == "pd":
            self._set_pd_actuators(spec)
        TireModel.add_sensors(spec, list(robot.LEGS))
        spec.visual.global_.offwidth = max(640, self.width)
        spec.visual.global_.offheight = max(480, self.height)
        return spec.compile()

    def _set_terrain(self, terrain: Terrain, friction: float) -> None:
        """Make ``terrain`` and ``friction`` the simulation's, in place: ``self.model`` stays the
        same object (the renderer, the perturbations and an expert hold it).

        The model for them is compiled afresh (as at construction) and its geometry copied into
        ``self.model``: every ``geom_*``, ``mesh_*`` and ``bvh_*`` array (positions, sizes, bounding
        spheres and boxes, the collision mid-phase's bounding-volume tree, a slope's mesh) and the
        model's bounding statistics, so that the model equals a fresh compile of the terrain and
        collisions see the new geometry; the tire model's ``mu`` follows ``friction``. The geoms'
        number and kinds stay (only dimensions change), so every id and address stays valid.

        Cost (2-core VM): a reset with ranges takes about 3.5 ms against 0.1-0.4 ms with fixed
        terrain, the MJCF's parse (0.6 ms) and compile (1.9 ms) most of it, about 2 % of a
        1000-step episode at 50 Hz. Changing the boxes' fields by hand would cost microseconds but
        needs the world body's bounding-volume tree rebuilt as MuJoCo builds it; the compile is
        exact by construction (``tests/test_terrain_ranges.py`` compares every array).
        """
        fresh = self._compile(terrain, friction)
        m = self.model
        for name in _GEOMETRY_FIELDS:
            dst, src = getattr(m, name), getattr(fresh, name)
            if dst.shape != src.shape:
                raise RuntimeError(f"the terrain {terrain!r} changes the model's {name} from shape "
                                   f"{dst.shape} to {src.shape}: it cannot replace the environment's in place")
            dst[...] = src
        m.stat.center[:] = fresh.stat.center
        m.stat.extent = fresh.stat.extent
        self._upload_meshes()
        self.terrain = terrain
        if self._terrain_record is not None:
            self._terrain_record = terrain.as_dict()
        self.friction = float(friction)
        self.tire_params = replace(self.tire_params, mu=self.friction)
        self.tires.set_params(self.tire_params)
        self._terrain_changed()

    def _upload_meshes(self) -> None:
        """Send a changed terrain mesh (the slope's) to the renderers' GPU contexts, if any."""
        if self.model.nmesh == 0 or self.mujoco_renderer is None:
            return
        for viewer in getattr(self.mujoco_renderer, "_viewers", {}).values():
            if getattr(viewer, "con", None) is None:
                continue
            viewer.make_context_current()
            for i in range(self.model.nmesh):
                mujoco.mjr_uploadMesh(self.model, viewer.con, i)

    def _terrain_changed(self) -> None:
        """Update what the task derives from ``self.terrain`` (e.g. the goal), after a new terrain."""

    @staticmethod
    def _add_scenery(spec: mujoco.MjSpec) -> None:
        tex = spec.add_texture()
        tex.name, tex.type, tex.builtin = "grid", mujoco.mjtTexture.mjTEXTURE_2D, mujoco.mjtBuiltin.mjBUILTIN_CHECKER
        tex.width = tex.height = 256
        tex.rgb1, tex.rgb2 = [0.78, 0.80, 0.82], [0.68, 0.70, 0.72]
        ground = spec.add_material()
        ground.name = "ground"
        ground.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
        ground.texrepeat = [10, 10]
        ground.texuniform = True
        obstacle = spec.add_material()
        obstacle.name, obstacle.rgba = "obstacle", [0.55, 0.50, 0.45, 1.0]
        sky = spec.add_texture()
        sky.name, sky.type, sky.builtin = "sky", mujoco.mjtTexture.mjTEXTURE_SKYBOX, mujoco.mjtBuiltin.mjBUILTIN_GRADIENT
        sky.width = sky.height = 128
        sky.rgb1, sky.rgb2 = [0.6, 0.75, 0.9], [0.95, 0.95, 0.95]
        light = spec.worldbody.add_light()
        light.pos, light.dir = [0, 0, 4], [0, 0.3, -1]
        light.castshadow = False
        light.mode = mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM

    def _set_pd_actuators(self, spec: mujoco.MjSpec) -> None:
        for act in spec.actuators:
            forcerange = list(act.forcerange)
            if act.name in robot.WHEEL_JOINTS:
                act.set_to_velocity(kv=self.kd_wheel)
            else:
                act.set_to_position(kp=self.kp_joint, kv=self.kd_joint)
            act.ctrllimited = False
            act.forcelimited = True
            act.forcerange = forcerange

    def _set_action_space(self) -> spaces.Box:
        self.action_space = spaces.Box(-1.0, 1.0, (self.model.nu,), dtype=np.float32)
        return self.action_space

    def _bind(self) -> None:
        """Look up ids and addresses once; allocate buffers once."""
        m = self.model
        self.info = robot.vehicle_info(m)
        self.tires = TireModel(m, list(robot.LEGS), self.tire_params)
        self.trunk_id = m.body(robot.TRUNK_BODY).id
        self.trunk_geom = m.geom(robot.TRUNK_BODY).id
        self.terrain_geoms = {i for i in range(m.ngeom) if m.geom_contype[i] == TERRAIN_CONTYPE
                              and m.geom_conaffinity[i] == TERRAIN_CONAFFINITY}
        self.leg_joint_names = robot.leg_joints(m)
        self.actuator_names = robot.actuators(m)
        self.n_leg = len(self.leg_joint_names)
        self.leg_qadr = np.array([m.joint(j).qposadr[0] for j in self.leg_joint_names])
        self.leg_dadr = np.array([m.joint(j).dofadr[0] for j in self.leg_joint_names])
        self.wheel_dadr = np.array([m.joint(j).dofadr[0] for j in robot.WHEEL_JOINTS])
        self.wheel_qadr = np.array([m.joint(j).qposadr[0] for j in robot.WHEEL_JOINTS])
        self._pd_scale = np.array([self.action_scale_rad] * self.n_leg + [self.max_wheel_speed] * 4)
        self._ctrl_low = np.concatenate([self.info.joint_range[:, 0], np.full(4, -np.inf)])
        self._ctrl_high = np.concatenate([self.info.joint_range[:, 1], np.full(4, np.inf)])
        act_order = [m.actuator(a).id for a in self.actuator_names]
        if act_order != list(range(m.nu)):
            raise RuntimeError("actuators in the MJCF are not in leg-joints-then-wheels order")
        self.stand_key = m.key("stand").id
        self.wheel_site_ids = [m.site(f"{leg}_wheel_center").id for leg in robot.LEGS]
        self._wheel_sites = np.array(self.wheel_site_ids)  # an index array: no list conversion per read
        self._last_action = np.zeros(m.nu)
        self._energy = 0.0
        self._step_energy = 0.0
        self._bad_warnings = operator.itemgetter(*(int(w) for w in _BAD_WARNINGS))
        self._tau_rms = np.zeros(m.nu)
        self._cos_max_tilt = math.cos(self.max_tilt_rad)
        self._dt = dt = m.opt.timestep * self.frame_skip  # MujocoEnv.dt, without the property call
        self._reward_mult = {k: v if k in self.event_terms else v * dt for k, v in self.reward_scales.items()}
        self._reward_names = {k: f"reward_{k}" for k in self.reward_scales}
        self._bind_views()
        self._rpy = (0.0, 0.0, 0.0)
        self._linvel = np.zeros(3)
        self._noise_rng = np.random.default_rng(0)
        self._last_obs: np.ndarray | None = None
        self._time0 = 0.0
        self._steps = 0
        self._start_xy = np.zeros(2)
        side = 0.5 * self.info.track_width_m  # the outer scan lines run under the wheels (0.21 m)
        gx, gy = np.meshgrid(np.linspace(-0.4, 1.0, 15), np.array([-side, 0.0, side]), indexing="ij")
        self._scan_x, self._scan_y = gx.ravel(), gy.ravel()  # the grid, trunk heading frame
        self._scan_px, self._scan_py = np.zeros(gx.size), np.zeros(gx.size)  # ... and in the world
        self._scan_h = np.zeros(gx.size)
        sizes = dict(zip(_PROPRIO, (3, 3, 3, self.n_leg, self.n_leg, 4)))
        sizes.update({"command": self.command_size, "last_action": m.nu})
        if self.use_height_scan:
            sizes["height_scan"] = gx.size
        self.obs_layout: dict[str, slice] = {}
        i = 0
        for name, n in sizes.items():
            self.obs_layout[name] = slice(i, i + n)
            i += n
        self._noise_std = np.concatenate([np.full(n, _OBS_NOISE_STD[k]) for k, n in sizes.items()])
        self._noise_scaled = self._noise_std * self.obs_noise
        self._obs_buf = np.zeros(i)
        self._noise_buf = np.zeros(i)
        self._no_noise = np.zeros(0)
        self._proprio_qvel_adr = np.concatenate([self.leg_dadr, self.wheel_dadr])
        self._command_slice = self.obs_layout["command"]
        self._last_action_slice = self.obs_layout["last_action"]
        if self.use_height_scan:
            self._scan_view = self._obs_buf[self.obs_layout["height_scan"]]

    def _bind_views(self) -> None:
        """Keep views of the ``data`` arrays that the step reads: each attribute read of
        ``MjData`` builds a new array (~0.1 us), and a step reads dozens. They stay valid for
        the life of ``data``, which MuJoCo resets in place."""
        d = self.data
        self._qpos, self._qvel, self._ctrl = d.qpos, d.qvel, d.ctrl
        self._trunk_xmat = d.xmat[self.trunk_id]
        self._trunk_R = self._trunk_xmat.reshape(3, 3)
        self._site_xpos = d.site_xpos
        self._actuator_force = d.actuator_force
        self._warning_number = d.warning.number

    def obs_layout_size(self) -> int:
        """Length of the observation vector."""
        return max(s.stop for s in self.obs_layout.values())

    # -- actions -----------------------------------------------------------------------------
    def _check_action(self, action: Any) -> np.ndarray:
        """The action as a new float array clipped to [-1, 1]; a wrong shape, NaN or inf raise."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.model.nu,):
            raise ValueError(f"action has shape {a.shape}, expected ({self.model.nu},)")
        clipped = np.empty_like(a)
        if not _clip_unit(a, clipped):
            bad = "NaN" if np.isnan(a).any() else "inf"
            idx = np.flatnonzero(~np.isfinite(a)).tolist()
            raise ValueError(f"action contains {bad} at indices {idx} (actuators {[self.actuator_names[i] for i in idx]})")
        return clipped

    def action_to_ctrl(self, a: np.ndarray) -> np.ndarray:
        """Map a normalised action in [-1, 1]^12 to MuJoCo ``ctrl`` for the control mode."""
        a = np.asarray(a, dtype=np.float64)
        if a.shape != (self.model.nu,):  # the kernel indexes without bounds checks
            raise ValueError(f"action has shape {a.shape}, expected ({self.model.nu},)")
        ctrl = np.empty(self.model.nu)
        self._write_ctrl(a, ctrl)
        return ctrl

    def _write_ctrl(self, a: np.ndarray, ctrl: np.ndarray) -> None:
        """:meth:`action_to_ctrl` into ``ctrl`` (the step writes ``data.ctrl`` directly)."""
        if self.control_mode == "torque":
            np.multiply(a, self.info.torque_limit_Nm, out=ctrl)
        else:
            _pd_targets(a, self._pd_scale, self.info.default_leg_qpos, self._ctrl_low, self._ctrl_high, ctrl)

    # -- simulation --------------------------------------------------------------------------
    def _step_mujoco_simulation(self, ctrl: np.ndarray, n_frames: int) -> None:
        self._ctrl[:] = ctrl
        self._simulate(n_frames)

    def _simulate(self, n_frames: int) -> None:
        """Advance ``n_frames`` substeps with the tire model from the current ``data.ctrl``;
        keep the step's torque RMS and motor energy."""
        energy = self.tires.step(self.model, self.data, n_frames, self._tau_rms)  # info copies _tau_rms
        self._step_energy = energy * self.tires.dt
        self._energy += self._step_energy

    def _warning_counts(self) -> int:
        return sum(self._bad_warnings(self._warning_number.tolist()))

    def _diverged(self, warnings_before: int) -> bool:
        """MuJoCo flagged bad qpos/qvel/qacc (and reset itself), or velocities blew up."""
        if self._warning_counts() != warnings_before:
            return True
        v = self._qvel
        speed2 = float(np.dot(v, v))  # NaN or inf anywhere makes this non-finite
        return not speed2 < 1e8

    def step(self, action: Any):
        a = self._check_action(action)
        before = self._warning_counts()
        prev_xy = self._qpos[0:2].tolist()
        self._write_ctrl(a, self._ctrl)  # action checked above
        if self.perturbations.active:
            self.perturbations.apply(self._steps * self.dt, self.dt)
        self._simulate(self.frame_skip)
        self._steps += 1
        if self._diverged(before):
            self.tires.reset()
            obs = self._last_obs.copy()
            mujoco.mj_kinematics(self.model, self.data)  # MuJoCo reset the state
            self._measure()
            info = self._get_info(tipped=False, body_contact=False)
            info.update({f"reward_{k}": 0.0 for k in self.reward_scales})
            info["diverged"] = True
            return obs, 0.0, True, False, info
        # mj_step2 integrated qpos/qvel after the last mj_step1: refresh the kinematics so that
        # observations, termination, success and an expert see the state the step ends in (the IMU is read
        # from qvel for the same reason; the contact list stays that of the last substep)
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)  # subtree CoMs too (experts read them)
        self._measure()
        tipped = self._tipped()
        body_contact = self._body_contact()
        terminated = tipped or body_contact
        self._task_update()
        terms = self._reward_terms(a, prev_xy, terminated)
        self._task_advance()
        self._last_action = a
        obs = self._get_obs()
        info = self._get_info(tipped=tipped, body_contact=body_contact)
        if self.perturbations.active:
            info.update(self.perturbations.info())
        mult, names = self._reward_mult, self._reward_names
        reward = 0
        for k, v in terms.items():  # each scaled term into info, summed in the same order
            info[names[k]] = scaled = mult[k] * v
            reward += scaled
        if self.render_mode == "human":
            self.render()
        return obs, reward, terminated, False, info

    # -- state -------------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time since the episode's reset (control steps times the control period), s."""
        return self._steps * self._dt  # MujocoEnv.dt reads the model's options anew (3 us a call)

    def trunk_rotation(self) -> np.ndarray:
        """Rotation matrix of the trunk (world from trunk), 3 x 3."""
        return self.data.xmat[self.trunk_id].reshape(3, 3)

    def trunk_linvel(self) -> np.ndarray:
        """Linear velocity of the trunk origin (the IMU site) in the trunk frame, m/s."""
        return self.data.qvel[0:3] @ self.trunk_rotation()

    def roll_pitch_yaw(self) -> tuple[float, float, float]:
        """Trunk roll, pitch, yaw (ZYX Euler angles), rad."""
        return robot.euler_zyx(self.trunk_rotation())

    def _measure(self) -> None:
        """Trunk angles and trunk-frame velocity of the current state, computed once for the
        reward terms, the task and the observation."""
        R = self._trunk_R
        self._rpy = robot.euler_zyx(R)
        self._linvel = self._qvel[0:3] @ R

    def _tipped(self) -> bool:
        return bool(self._trunk_xmat[8] < self._cos_max_tilt)

    def _body_contact(self) -> bool:
        d = self.data
        if d.ncon == 0:
            return False
        tg = self.trunk_geom
        for g1, g2 in d.contact.geom.tolist():  # a handful of contacts: plain Python is cheapest
            if g1 == tg or g2 == tg:
                if (g2 if g1 == tg else g1) in self.terrain_geoms:
                    return True
        return False

    def wheel_positions(self) -> np.ndarray:
        """World positions of the 4 wheel centres, (4, 3)."""
        return self._site_xpos[self._wheel_sites]  # fancy indexing copies

    def privileged_state(self) -> dict[str, Any]:
        """Copies of what only a simulator (or an expert) knows; see the module docstring."""
        d = self.data
        return {
            "time_s": self._steps * self.dt,
            "qpos": d.qpos.copy(),
            "qvel": d.qvel.copy(),
            "base_pos": d.qpos[0:3].copy(),
            "base_quat": d.qpos[3:7].copy(),
            "base_linvel_world": d.qvel[0:3].copy(),
            "base_angvel_body": d.qvel[3:6].copy(),
            "leg_qpos": d.qpos[self.leg_qadr].copy(),
            "leg_qvel": d.qvel[self.leg_dadr].copy(),
            "wheel_qvel": d.qvel[self.wheel_dadr].copy(),
            "wheel_pos": self.wheel_positions(),
            "wheel_normal_force_N": self.tires.fz,
            "tire_fx_N": self.tires.fx,
            "tire_fy_N": self.tires.fy,
            "slip_ratio": self.tires.slip_ratio,
            "slip_angle": self.tires.slip_angle,
            "actuator_force_Nm": d.actuator_force.copy(),
            "command": self.command_vector(),
            "terrain": self.terrain.as_dict(),
            "tire_params": self.tires.params.as_dict(),
        }

    def get_full_state(self) -> dict[str, Any]:
        """Everything the next step depends on (MuJoCo, tires, task), for exact restore."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        mj = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, mj, spec)
        return {"mujoco": mj, "tires": self.tires.get_state(), "last_action": self._last_action.copy(),
                "energy_J": self._energy, "steps": self._steps, "task": self._get_task_state(),
                "start_xy": self._start_xy.copy(), "rng": self.np_random.bit_generator.state,
                "terrain": self.terrain.as_dict(), "friction": self.friction,
                "noise_rng": self._noise_rng.bit_generator.state,
                "perturbations": self.perturbations.get_state() if self.perturbations.active else None}

    def set_full_state(self, state: dict[str, Any]) -> None:
        """Restore a state returned by :meth:`get_full_state`."""
        terrain = Terrain.from_dict(state["terrain"]) if "terrain" in state else self.terrain
        friction = float(state.get("friction", self.friction))
        if terrain != self.terrain or friction != self.friction:  # an episode of ranged terrain
            self._set_terrain(terrain, friction)
        if state.get("perturbations") is not None:  # the randomised model first: mj_forward uses it
            self.perturbations.set_state(state["perturbations"])
            self._set_tire_stiffness(self.perturbations.scales["tire_stiffness"])
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        mujoco.mj_setState(self.model, self.data, np.asarray(state["mujoco"]), spec)
        mujoco.mj_forward(self.model, self.data)
        self.tires.set_state(state["tires"])
        self._last_action = np.array(state["last_action"], dtype=float)
        self._energy = float(state["energy_J"])
        self._steps = int(state["steps"])
        self.has_reset = True
        self._start_xy = np.array(state["start_xy"], dtype=float)
        self.np_random.bit_generator.state = state["rng"]
        self._noise_rng.bit_generator.state = state["noise_rng"]
        self._measure()
        self._set_task_state(state["task"])
        self._last_obs = self._get_obs(noise=False)

    # -- pickling ----------------------------------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        """The constructor's arguments and, once reset, the full state: MuJoCo's model and data,
        the numba kernels and the renderer cannot be pickled, so unpickling rebuilds them."""
        state: dict[str, Any] = {"kwargs": self._init_kwargs, "spec": self.spec, "full_state": None}
        if self._last_obs is not None:  # reset (or restored) at least once
            # the generators themselves, not only their positions: an unseeded reset spawns
            # the noise stream from np_random's seed sequence
            state.update(full_state=self.get_full_state(), np_random=self.np_random,
                         noise_rng=self._noise_rng, last_obs=self._last_obs)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        type(self).__init__(self, **state["kwargs"])
        self.spec = state["spec"]
        if state["full_state"] is not None:
            self.set_full_state(state["full_state"])
            self.np_random = state["np_random"]
            self._noise_rng = state["noise_rng"]
            self._last_obs = state["last_obs"]

    # -- reset -------------------------------------------------------------------------------
    def reset_model(self) -> np.ndarray:
        m, d = self.model, self.data
        rng = self.np_random
        if self.terrain_ranges or self.friction_range is not None:
            self._reset_terrain()
        mujoco.mj_resetDataKeyframe(m, d, self.stand_key)
        j = self.start_jitter_m
        x, y = rng.uniform(-j, j, 2) + self._start_offset()
        yaw = rng.uniform(-self.heading_jitter_rad, self.heading_jitter_rad)
        d.qpos[self.leg_qadr] += rng.uniform(-self.reset_noise_scale, self.reset_noise_scale, self.n_leg)
        self.place_robot(x, y, yaw)
        self.tires.reset()
        self._last_action = np.zeros(m.nu)
        self._energy = 0.0
        self._step_energy = 0.0
        self._steps = 0
        self.has_reset = True  # the state is an episode's (before the first reset: the model's qpos0)
        self._start_xy = d.qpos[0:2].copy()
        self._measure()
        # observation noise has its own stream, so that the task's draws (commands, starts)
        # do not depend on obs_noise
        self._noise_rng = self.np_random.spawn(1)[0]
        self._task_reset()
        self._reset_perturbations()
        return self._get_obs()

    def _reset_terrain(self) -> None:
        """The episode's terrain and friction, drawn from their ranges with a generator spawned
        from ``np_random`` (before the task's draws, which it leaves as they are; the observation
        noise and the perturbations are then the spawns after it)."""
        rng = self.np_random.spawn(1)[0]
        terrain = sample_terrain(self._nominal_terrain, self.terrain_ranges, rng)
        friction = float(rng.uniform(*self.friction_range)) if self.friction_range is not None else self.friction
        self._set_terrain(terrain, friction)

    def _reset_perturbations(self) -> None:
        """New pushes, disturbances and randomised parameters for the episode (drawn after the
        task's draws, from a spawned stream, so that starts and commands do not depend on them)."""
        if not self.perturbations.active:
            return
        scales = self.perturbations.reset(self.np_random)
        self._set_tire_stiffness(scales["tire_stiffness"])

    def _set_tire_stiffness(self, scale: float) -> None:
        """The tires' slip stiffnesses at ``scale`` times the environment's."""
        p = self.tire_params
        self.tires.set_params(replace(p, cx_N=p.cx_N * scale, cy_N_per_rad=p.cy_N_per_rad * scale))

    def _start_offset(self) -> np.ndarray:
        return np.zeros(2)

    def place_robot(self, x: float, y: float, yaw: float, pitch: float = 0.0) -> None:
        """Put the trunk at (x, y) with heading ``yaw`` and ``pitch``, its wheels on the terrain.

        The leg angles in ``data.qpos`` are kept. The trunk height is found from MuJoCo's exact
        signed distances between the wheel and terrain geoms, so that the lowest wheel just
        touches (also on inclines and step edges); velocities are zeroed.
        """
        m, d = self.model, self.data
        cy, sy, cp, sp = math.cos(yaw / 2), math.sin(yaw / 2), math.cos(pitch / 2), math.sin(pitch / 2)
        d.qpos[0:3] = [x, y, 0.0]
        d.qpos[3:7] = [cy * cp, -sy * sp, cy * sp, sy * cp]  # yaw (z) then pitch (y)
        d.qvel[:] = 0.0
        mujoco.mj_kinematics(m, d)
        wheels = d.site_xpos[self.wheel_site_ids]
        ground = self.terrain.height(wheels[:, 0], wheels[:, 1])
        d.qpos[2] = float(np.max(ground - wheels[:, 2])) + self.info.wheel_radius_m
        wheel_geoms = [m.geom(f"{leg}_wheel").id for leg in robot.LEGS]
        for _ in range(20):
            mujoco.mj_kinematics(m, d)
            gap = min(mujoco.mj_geomDistance(m, d, w, t, 1.0, None)
                      for w in wheel_geoms for t in self.terrain_geoms)
            if abs(gap) < 1e-7:
                break
            d.qpos[2] -= gap
        mujoco.mj_forward(m, d)

    # -- observation -------------------------------------------------------------------------
    def _get_obs(self, noise: bool = True) -> np.ndarray:
        """The observation of the state measured last (:meth:`_measure`), from one buffer."""
        buf = self._obs_buf
        buf[self._command_slice] = self._task_obs()
        buf[self._last_action_slice] = self._last_action
        if self.use_height_scan:
            self._height_scan_into(self._rpy[2], self._scan_view)
        if noise and self.obs_noise > 0:
            noise_buf = self._noise_buf
            self._noise_rng.standard_normal(out=noise_buf)
        else:
            noise_buf = self._no_noise
        obs = _observation(buf, self._trunk_xmat, self._qvel, self._linvel, self._qpos, self.leg_qadr,
                           self.info.default_leg_qpos, self._proprio_qvel_adr, noise_buf, self._noise_scaled)
        self._last_obs = obs
        return obs

    def height_scan(self, yaw: float | None = None) -> np.ndarray:
        """Trunk height above the terrain at the scan grid, minus the standing height, m."""
        if yaw is None:
            yaw = self.roll_pitch_yaw()[2]
        out = np.empty(self._scan_x.shape)
        self._height_scan_into(yaw, out)
        return out

    def _height_scan_into(self, yaw: float, out: np.ndarray) -> None:
        x, y, z = self._qpos[0:3].tolist()
        px, py, h = self._scan_px, self._scan_py, self._scan_h
        _scan_points(x, y, math.cos(yaw), math.sin(yaw), self._scan_x, self._scan_y, px, py)
        self.terrain.heights_at(px, py, h)
        np.subtract(z, h, out=out)
        out -= self.info.standing_height_m

    def _get_info(self, tipped: bool, body_contact: bool) -> dict[str, Any]:
        x, y = self._qpos[0:2].tolist()
        roll, pitch, yaw = self._rpy
        info = {
            "time_s": self._steps * self._dt,
            "x_position": x,
            "y_position": y,
            "distance_m": x - float(self._start_xy[0]),
            "roll": roll,
            "pitch": pitch,
            "yaw": yaw,
            "tipped": tipped,
            "body_contact": body_contact,
            "diverged": False,
            "energy_J": self._energy,
            "power_W": self._step_energy / self._dt,
            "torque_Nm": self._actuator_force.copy(),
            "torque_rms_Nm": self._tau_rms.copy(),
            "wheel_normal_force_N": self.tires.fz,
        }
        info.update(self._task_info())
        if self._terrain_record is not None:  # terrain ranges: the episode's draw
            info["terrain"] = dict(self._terrain_record)
            info["friction"] = self.friction
        return info

    def _get_reset_info(self) -> dict[str, Any]:
        info = self._get_info(tipped=False, body_contact=False)
        info.update({f"reward_{k}": 0.0 for k in self.reward_scales})
        return info

    # -- task hooks --------------------------------------------------------------------------
    def _task_reset(self) -> None:
        """Sample the task's command or goal with ``self.np_random``."""

    def _task_update(self) -> None:
        """Update task state after the physics of a step, before the reward (latched flags)."""

    def _task_advance(self) -> None:
        """Advance the task after the reward of a step (e.g. resample a command)."""

    def _task_obs(self) -> np.ndarray:
        raise NotImplementedError

    def command_vector(self) -> np.ndarray:
        """The current command or goal, as in the observation (noise-free)."""
        return self._task_obs()

    def _task_info(self) -> dict[str, Any]:
        raise NotImplementedError

    def _reward_terms(self, action: np.ndarray, prev_xy: np.ndarray, terminated: bool) -> dict[str, float]:
        raise NotImplementedError

    def _get_task_state(self) -> dict[str, Any]:
        return {}

    def _set_task_state(self, state: dict[str, Any]) -> None:
        pass

    # shared reward terms ----------------------------------------------------------------------
    def _common_penalties(self, action: np.ndarray) -> dict[str, float]:
        gx, gy = self._qvel[3:5].tolist()
        R = self._trunk_xmat
        return {
            "lin_vel_z": float(self._linvel[2]) ** 2,
            "ang_vel_xy": gx**2 + gy**2,
            "orientation": float(R[6]) ** 2 + float(R[7]) ** 2,
            "energy": self._step_energy / self._dt,
            "action_rate": self._action_rate(action),
        }

    def _action_rate(self, action: np.ndarray) -> float:
        """``|a - a_prev|^2``."""
        diff = action - self._last_action
        diff *= diff
        return float(np.add.reduce(diff))  # ndarray.sum without its Python wrapper
