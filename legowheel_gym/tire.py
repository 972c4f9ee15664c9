"""Slip-aware tire model: the paper's Eq. (7) limited by the friction cone of Eq. (37).

MuJoCo supplies only the *normal* force of a wheel contact (the wheel collision geoms have
``condim=1``); this module supplies the tangential forces, in the wheel's own heading frame on
the local contact plane, and applies them at the contact point through ``xfrc_applied``.

Slip definitions (per wheel ``i``), with ``e_x`` the wheel heading (axle x contact normal),
``e_y = n x e_x`` the lateral direction, ``V_x`` the forward speed of the wheel centre and
``v_c`` the velocity of the wheel's material point at the contact (so ``v_c . e_x = V_x - w r``):

* longitudinal slip ratio   ``s     = (w r - V_x) / |V_x|  = -(v_c . e_x) / |V_x|``
* lateral slip (angle)      ``alpha = -(v_c . e_y) / |V_x|``  (``-tan`` of the slip angle)

Eq. (7): ``F_x = C_x s``, ``F_y = C_y alpha``, then Eq. (37): ``|F| <= mu F_z``.

Both definitions divide by ``|V_x|`` and are undefined at standstill. They are regularised
with a *relaxation length* ``sigma`` (Pacejka's first-order transient slip)::

    sigma * ds/dt     + |V_x| * s     = -(v_c . e_x)
    sigma * dalpha/dt + |V_x| * alpha = -(v_c . e_y)

whose steady state at speed is exactly the slip above, and which at standstill turns into a
stiff spring ``C/sigma`` on the contact-patch displacement: a braked wheel holds a static
load with no drift, until the friction cone is reached. Below ``low_speed_m_s`` a blended
damping term on the slip velocity removes the undamped spring oscillation at standstill.
When the force saturates, the slip states are scaled back onto the cone (the patch slides
instead of winding up). The states are integrated exactly for frozen inputs, so there is no
division by zero at ``V_x = 0`` and no stiffness limit from ``|V_x| dt / sigma``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import mujoco
import numpy as np
from numba import njit

__all__ = ["TireParams", "tire_step", "TireModel"]


@dataclass
class TireParams:
    """Parameters of the tire model (all SI).

    Attributes:
        cx_N: longitudinal slip stiffness ``C_x`` of Eq. (7), N per unit slip ratio.
        cy_N_per_rad: lateral slip stiffness ``C_y`` of Eq. (7), N per rad of slip angle.
        mu: friction coefficient of Eq. (37) (tile floor in the paper: about 0.5).
        relaxation_length_m: relaxation length ``sigma`` of the transient slip, m.
        low_speed_damping_Ns_per_m: damping on the slip velocity at standstill, N s/m.
        low_speed_m_s: the damping fades out linearly up to this forward speed, m/s.
    """

    cx_N: float = 600.0
    cy_N_per_rad: float = 500.0
    mu: float = 0.5
    relaxation_length_m: float = 0.05
    low_speed_damping_Ns_per_m: float = 60.0
    low_speed_m_s: float = 0.1

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"TireParams.{f.name} must be a finite number, got {value!r}")
            if value < 0:
                raise ValueError(f"TireParams.{f.name} must be >= 0, got {value!r}")
        if self.relaxation_length_m <= 0:
            raise ValueError("TireParams.relaxation_length_m must be > 0")
        if self.low_speed_m_s <= 0:
            raise ValueError("TireParams.low_speed_m_s must be > 0")

    def as_dict(self) -> dict[str, float]:
        """The parameters as a plain dict (for ``info`` and metadata)."""
        return asdict(self)

    def as_array(self) -> np.ndarray:
        """``[C_x, C_y, mu, sigma, low-speed damping, low-speed limit]`` for the kernels."""
        return np.array([self.cx_N, self.cy_N_per_rad, self.mu, self.relaxation_length_m,
                         self.low_speed_damping_Ns_per_m, self.low_speed_m_s])


@njit(cache=True)
def _tire_step_core(vx, vsx, vsy, fz, s, alpha, cx, cy, mu, sigma, c_low, v_low, dt):
    """Numba kernel of :func:`tire_step` (flat float arguments)."""
    if not fz > 0.0 or not math.isfinite(fz):
        return 0.0, 0.0, 0.0, 0.0
    k = abs(vx) / sigma
    x = k * dt
    if x > 1e-9:
        decay = math.exp(-x)
        phi = -math.expm1(-x) / k
    else:
        decay = 1.0 - x
        phi = dt
    s = s * decay - vsx / sigma * phi
    alpha = alpha * decay - vsy / sigma * phi
    fmax = mu * fz
    fx = cx * s
    fy = cy * alpha
    f = math.hypot(fx, fy)
    if f > fmax:  # the patch slides: put the slip states back onto the cone (no wind-up)
        scale = fmax / f
        s *= scale
        alpha *= scale
        fx *= scale
        fy *= scale
    blend = 1.0 - abs(vx) / v_low
    if blend > 0.0:
        damping = c_low * blend
        fx -= damping * vsx
        fy -= damping * vsy
        f = math.hypot(fx, fy)
        if f > fmax:
            scale = fmax / f
            fx *= scale
            fy *= scale
    return fx, fy, s, alpha


def tire_step(
    vx: float,
    vsx: float,
    vsy: float,
    fz: float,
    s: float,
    alpha: float,
    params: TireParams,
    dt: float,
) -> tuple[float, float, float, float]:
    """Advance one wheel's slip states by ``dt`` and return its tire forces.

    Args:
        vx: forward speed of the wheel centre along the heading ``e_x``, m/s.
        vsx: slip velocity of the contact point along ``e_x`` (``V_x - w r``), m/s.
        vsy: slip velocity of the contact point along ``e_y``, m/s.
        fz: normal force of the contact, N (``<= 0`` or non-finite: wheel in the air).
        s: longitudinal slip state before the step.
        alpha: lateral slip state before the step.
        params: tire parameters.
        dt: time step, s.

    Returns:
        ``(fx, fy, s, alpha)``: longitudinal and lateral force (N) and the new slip states.
        In the air the forces are zero and the states reset to zero.
    """
    return _tire_step_core(float(vx), float(vsx), float(vsy), float(fz), float(s), float(alpha),
                           *params.as_array().tolist(), float(dt))


# columns of the per-wheel state array: slip states, forces, contact normal
_S, _ALPHA, _FZ, _FX, _FY, _NX, _NY, _NZ = range(8)
# columns of the per-wheel address array: wheel body, then sensordata addresses
_BODY, _POS, _AXLE, _LINVEL, _ANGVEL, _PATCH, _FORCE = range(7)
# the patch sensor's data: found (count), then position and normal of the deepest contact
_PATCH_FIELDS = ("FOUND", "POS", "NORMAL")


@njit(cache=True)
def _apply_kernel(sensordata, adr, state, params, xfrc_applied):
    """One substep of the tire model for every wheel; writes ``xfrc_applied`` rows in place.

    ``adr`` holds, per wheel, the body id and the sensordata addresses (columns ``_BODY`` ..
    ``_FORCE``); ``params`` is :meth:`TireParams.as_array` followed by the time step.
    """
    cx, cy, mu, sigma, c_low, v_low, dt = params[0], params[1], params[2], params[3], params[4], params[5], params[6]
    for w in range(state.shape[0]):
        b = adr[w, _BODY]
        for j in range(6):
            xfrc_applied[b, j] = 0.0
        ac = adr[w, _PATCH]
        if sensordata[ac] == 0.0:  # no contact found: the wheel is in the air
            state[w, _S] = state[w, _ALPHA] = state[w, _FX] = state[w, _FY] = 0.0
            continue
        px, py, pz = sensordata[ac + 1], sensordata[ac + 2], sensordata[ac + 3]
        # the sensor's normal points away from the wheel: the tire's points from the terrain to it
        nx, ny, nz = -sensordata[ac + 4], -sensordata[ac + 5], -sensordata[ac + 6]
        state[w, _NX], state[w, _NY], state[w, _NZ] = nx, ny, nz
        ap, aa, al, av = adr[w, _POS], adr[w, _AXLE], adr[w, _LINVEL], adr[w, _ANGVEL]
        ox, oy, oz = sensordata[ap], sensordata[ap + 1], sensordata[ap + 2]
        ax, ay, az = sensordata[aa], sensordata[aa + 1], sensordata[aa + 2]
        vcx, vcy, vcz = sensordata[al], sensordata[al + 1], sensordata[al + 2]
        wx, wy, wz = sensordata[av], sensordata[av + 1], sensordata[av + 2]
        # heading e_x = axle x normal (normalised), lateral e_y = normal x e_x
        ex, ey, ez = ay * nz - az * ny, az * nx - ax * nz, ax * ny - ay * nx
        norm = math.sqrt(ex * ex + ey * ey + ez * ez)
        if norm < 1e-9:  # axle along the normal: the wheel lies flat, no rolling direction
            state[w, _S] = state[w, _ALPHA] = state[w, _FX] = state[w, _FY] = 0.0
            continue
        ex, ey, ez = ex / norm, ey / norm, ez / norm
        lx, ly, lz = ny * ez - nz * ey, nz * ex - nx * ez, nx * ey - ny * ex
        # velocity of the wheel's material point at the contact: v_centre + w x (p - centre)
        rx, ry, rz = px - ox, py - oy, pz - oz
        vpx = vcx + wy * rz - wz * ry
        vpy = vcy + wz * rx - wx * rz
        vpz = vcz + wx * ry - wy * rx
        fx, fy, s, alpha = _tire_step_core(
            vcx * ex + vcy * ey + vcz * ez,
            vpx * ex + vpy * ey + vpz * ez,
            vpx * lx + vpy * ly + vpz * lz,
            state[w, _FZ], state[w, _S], state[w, _ALPHA],
            cx, cy, mu, sigma, c_low, v_low, dt,
        )
        state[w, _S], state[w, _ALPHA], state[w, _FX], state[w, _FY] = s, alpha, fx, fy
        Fx = fx * ex + fy * lx
        Fy = fx * ey + fy * ly
        Fz = fx * ez + fy * lz
        # the force acts at the contact point: at the wheel centre (its CoM) that is the same
        # force plus the moment (p - centre) x F
        xfrc_applied[b, 0] = Fx
        xfrc_applied[b, 1] = Fy
        xfrc_applied[b, 2] = Fz
        xfrc_applied[b, 3] = ry * Fz - rz * Fy
        xfrc_applied[b, 4] = rz * Fx - rx * Fz
        xfrc_applied[b, 5] = rx * Fy - ry * Fx


@njit(cache=True)
def _record_kernel(sensordata, adr, state, actuator_force, actuator_velocity, tau_sq):
    """Store each wheel's normal force after ``mj_step2``, add ``τ²`` to ``tau_sq``; return the
    motors' ``Σ|τ·ω|``, W."""
    for w in range(state.shape[0]):
        found = sensordata[adr[w, _PATCH]] > 0.0
        state[w, _FZ] = sensordata[adr[w, _FORCE]] if found else 0.0
    power = 0.0
    for i in range(actuator_force.shape[0]):
        power += abs(actuator_force[i] * actuator_velocity[i])
        tau_sq[i] += actuator_force[i] * actuator_force[i]
    return power


@njit(cache=True)
def _work_views(work, n_wheels, nu):
    """The parts of :class:`TireModel`'s work array: the wheel states (n_wheels x 8 columns
    ``_S`` .. ``_NZ``), the parameters (:meth:`TireParams.as_array` and the time step), and for
    :meth:`TireModel.step` the actuator velocities of the substep before, the squared torques
    summed so far and a flag (1: the substep before awaits its record)."""
    a = 8 * n_wheels
    b = a + 7
    c = b + nu
    return work[:a].reshape((n_wheels, 8)), work[a:b], work[b:c], work[c:c + nu], work[c + nu:c + nu + 1]


@njit(cache=True)
def _substep_kernel(sensordata, xfrc_applied, actuator_force, actuator_velocity, adr, work):
    """One substep of :meth:`TireModel.step`, after ``mj_step1``, in one call (six arguments:
    each one costs ~80 ns of dispatch, ten calls a step).

    If the substep before awaits its record, first :func:`_record_kernel` for it: its normal
    forces (force-stage sensors) and actuator forces are still in ``data`` (``mj_step1``
    computes neither; only its reset of diverged data, at |qvel| > 1e10, would zero them), its
    actuator velocities were kept in the work array. Then this substep's velocities are kept
    and its tire forces applied. Returns the motors' power of the substep before (0 if none).
    """
    state, params, velocity_before, tau_sq, pending = _work_views(work, adr.shape[0], actuator_force.shape[0])
    power = 0.0
    if pending[0] > 0.0:
        power = _record_kernel(sensordata, adr, state, actuator_force, velocity_before, tau_sq)
    else:  # the step's first substep: start the sums
        tau_sq[:] = 0.0
    velocity_before[:] = actuator_velocity
    pending[0] = 1.0
    _apply_kernel(sensordata, adr, state, params, xfrc_applied)
    return power


@njit(cache=True)
def _last_record_kernel(sensordata, actuator_force, actuator_velocity, adr, work, n_substeps, tau_rms):
    """:func:`_record_kernel` for the last substep of :meth:`TireModel.step` (after its
    ``mj_step2``); writes the RMS motor torques over the step's substeps into ``tau_rms``;
    returns that substep's power."""
    state, params, velocity_before, tau_sq, pending = _work_views(work, adr.shape[0], actuator_force.shape[0])
    power = _record_kernel(sensordata, adr, state, actuator_force, actuator_velocity, tau_sq)
    for i in range(tau_sq.shape[0]):
        tau_rms[i] = math.sqrt(tau_sq[i] / n_substeps)
    return power


def _contact_sensor(spec: mujoco.MjSpec, name: str, geom: str, fields: tuple[str, ...]) -> None:
    """Add a contact sensor reporting ``fields`` of the deepest contact of ``geom``."""
    sensor = spec.add_sensor()
    sensor.name = name
    sensor.type = mujoco.mjtSensor.mjSENS_CONTACT
    sensor.objtype = mujoco.mjtObj.mjOBJ_GEOM
    sensor.objname = geom
    data = sum(1 << int(getattr(mujoco.mjtConDataField, f"mjCONDATA_{f}")) for f in fields)
    sensor.intprm = [data, 1, 1]  # data fields, reduce = "mindist", one contact


class TireModel:
    """Applies the tire forces of every wheel to a MuJoCo simulation, substep by substep.

    The model must carry the tire's contact sensors (:meth:`add_sensors`, before compiling).
    Use :meth:`step` to advance the simulation, or split the steps yourself::

        mujoco.mj_step1(model, data)
        tires.apply(data)                          # tangential forces, into data.xfrc_applied
        mujoco.mj_step2(model, data)
        power = tires.record_normal_forces(data)   # also returns the motors' Σ|τ·ω|, W

    The normal force used in ``apply`` is the one MuJoCo computed for the same wheel in the
    previous substep (one substep of lag, 2 ms by default); everything else (contact point,
    normal, velocities) is that of the current substep. Wheel-centre position, axle and
    velocities come from the model's ``{leg}_wheel_pos|axle|linvel|angvel`` sensors, the tire
    patch (contact point and normal) and its normal force from the ``{leg}_tire_patch`` and
    ``{leg}_tire_force`` contact sensors, which MuJoCo evaluates in ``mj_step1`` and
    ``mj_step2``. Of several contacts of one wheel (a step edge), the deepest is its tire
    patch; the others push along their normals only.

    The per-substep work is a numba kernel reading only ``sensordata``: a Python loop here
    cost ~15 us per substep, more than MuJoCo's own step of this model (~11 us), and reading
    the contact list from Python cost ~1.5 us per substep.

    Read-outs after each substep (arrays of shape (n_wheels,)): ``fz`` (N), ``fx``, ``fy`` (N,
    in the wheel heading frame), ``slip_ratio``, ``slip_angle``, ``in_contact`` (bool).
    """

    def __init__(self, model: mujoco.MjModel, legs: list[str], params: TireParams) -> None:
        self.params = params
        self.dt = float(model.opt.timestep)
        self.n = len(legs)
        self._work = np.zeros(8 * self.n + 7 + 2 * model.nu + 1)
        self._state, self._params, _, _, self._pending = _work_views(self._work, self.n, model.nu)
        self._params[:] = np.append(params.as_array(), self.dt)
        self.body_ids = np.array([model.body(f"{leg}_wheel").id for leg in legs], dtype=np.int64)
        self._adr = np.array(
            [[model.body(f"{leg}_wheel").id]
             + [self._sensor_adr(model, f"{leg}_wheel_{k}") for k in ("pos", "axle", "linvel", "angvel")]
             + [self._sensor_adr(model, f"{leg}_tire_{k}") for k in ("patch", "force")]
             for leg in legs], dtype=np.int64)
        self.reset()

    @staticmethod
    def add_sensors(spec: mujoco.MjSpec, legs: list[str]) -> None:
        """Add the contact sensors the tire model reads to a vehicle spec (before compiling).

        Per leg, on the ``{leg}_wheel`` geom, for its deepest contact: ``{leg}_tire_patch``
        (found, position, normal; evaluated with the positions) and ``{leg}_tire_force`` (the
        contact force, whose first component is the normal force; evaluated with the forces).
        """
        for leg in legs:
            _contact_sensor(spec, f"{leg}_tire_patch", f"{leg}_wheel", _PATCH_FIELDS)
            _contact_sensor(spec, f"{leg}_tire_force", f"{leg}_wheel", ("FORCE",))

    @staticmethod
    def _sensor_adr(model: mujoco.MjModel, name: str) -> int:
        try:
            return int(model.sensor(name).adr[0])
        except KeyError:
            raise ValueError(
                f"the model has no sensor {name!r}: the wheel sensors come with the vehicle MJCF, "
                "the tire contact sensors from TireModel.add_sensors(spec, legs)") from None

    def set_params(self, params: TireParams) -> None:
        """Use ``params`` from the next substep on (e.g. a randomised stiffness)."""
        self.params = params
        self._params[:-1] = params.as_array()

    def reset(self) -> None:
        """Forget slip states and normal forces (call after resetting the simulation)."""
        self._state[:] = 0.0
        self._state[:, _NZ] = 1.0

    def apply(self, data: mujoco.MjData) -> None:
        """Compute the tire forces for the current contacts and write ``data.xfrc_applied``.

        Call after ``mj_step1`` (contacts and sensors are current) and before ``mj_step2``.
        """
        _apply_kernel(data.sensordata, self._adr, self._state, self._params, data.xfrc_applied)

    def record_normal_forces(self, data: mujoco.MjData, tau_sq: np.ndarray | None = None) -> float:
        """Store each wheel's contact normal force; call after ``mj_step2``.

        Returns the motors' mechanical power ``Σ|τ·ω|`` (W) at this substep; adds the squared
        motor torques to ``tau_sq`` when given (for RMS torques over a control step).
        """
        if tau_sq is None:
            tau_sq = np.zeros(data.actuator_force.shape[0])
        return _record_kernel(data.sensordata, self._adr, self._state, data.actuator_force,
                              data.actuator_velocity, tau_sq)

    def step(self, model: mujoco.MjModel, data: mujoco.MjData, n_substeps: int, tau_rms: np.ndarray) -> float:
        """Advance the simulation ``n_substeps`` steps with tire forces (split steps as above).

        Writes the motor torques' RMS over the substeps into ``tau_rms`` (N m); returns the sum
        over the substeps of the motors' mechanical power ``Σ|τ·ω|``, W.
        """
        # the arrays are bound once: each attribute read costs ~0.1 us, ten substeps a step;
        # one kernel call per substep records the substep before and applies this one
        sensordata, xfrc_applied = data.sensordata, data.xfrc_applied
        force, velocity = data.actuator_force, data.actuator_velocity
        adr, work = self._adr, self._work
        self._pending[0] = 0.0  # no substep before this step's first
        step1, step2 = mujoco.mj_step1, mujoco.mj_step2
        power = 0.0
        for _ in range(n_substeps):
            step1(model, data)
            power += _substep_kernel(sensordata, xfrc_applied, force, velocity, adr, work)
            step2(model, data)
        return power + _last_record_kernel(sensordata, force, velocity, adr, work, n_substeps, tau_rms)

    # -- read-outs ----------------------------------------------------------------------------
    @property
    def fz(self) -> np.ndarray:
        """Normal force of each wheel's contact, N (0 in the air)."""
        return self._state[:, _FZ].copy()

    @property
    def fx(self) -> np.ndarray:
        """Longitudinal tire force of each wheel (heading frame), N."""
        return self._state[:, _FX].copy()

    @property
    def fy(self) -> np.ndarray:
        """Lateral tire force of each wheel (heading frame), N."""
        return self._state[:, _FY].copy()

    @property
    def slip_ratio(self) -> np.ndarray:
        """Longitudinal slip *state* ``s`` of each wheel: the regularised (relaxation-length)
        slip, clamped onto the friction cone when the patch slides. In steady rolling it is
        the slip ratio of Eq. (7); while sliding it is not the kinematic slip."""
        return self._state[:, _S].copy()

    @property
    def slip_angle(self) -> np.ndarray:
        """Lateral slip *state* ``alpha`` of each wheel (regularised and clamped like
        :attr:`slip_ratio`), rad."""
        return self._state[:, _ALPHA].copy()

    @property
    def contact_normal(self) -> np.ndarray:
        """Unit contact normal (terrain to wheel, world) of each wheel's tire patch, (n, 3);
        the last one seen while a wheel is in the air."""
        return self._state[:, _NX:_NZ + 1].copy()

    @property
    def in_contact(self) -> np.ndarray:
        """Whether each wheel has a contact with positive normal force."""
        return self._state[:, _FZ] > 0.0

    def get_state(self) -> np.ndarray:
        """The tire's internal state (slip states, normal forces, ...), for exact restore."""
        return self._state.copy()

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state returned by :meth:`get_state`."""
        state = np.asarray(state, dtype=float)
        if state.shape != self._state.shape:
            raise ValueError(f"tire state must have shape {self._state.shape}, got {state.shape}")
        self._state[:] = state
