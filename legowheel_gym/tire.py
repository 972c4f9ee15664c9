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
    if not fz > 0.0 or not math.isfinite(fz):
        return 0.0, 0.0, 0.0, 0.0
    sigma = params.relaxation_length_m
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
    fmax = params.mu * fz
    fx = params.cx_N * s
    fy = params.cy_N_per_rad * alpha
    f = math.hypot(fx, fy)
    if f > fmax:  # the patch slides: put the slip states back onto the cone (no wind-up)
        scale = fmax / f
        s *= scale
        alpha *= scale
        fx *= scale
        fy *= scale
    blend = 1.0 - abs(vx) / params.low_speed_m_s
    if blend > 0.0:
        damping = params.low_speed_damping_Ns_per_m * blend
        fx -= damping * vsx
        fy -= damping * vsy
        f = math.hypot(fx, fy)
        if f > fmax:
            scale = fmax / f
            fx *= scale
            fy *= scale
    return fx, fy, s, alpha


class TireModel:
    """Applies the tire forces of every wheel to a MuJoCo simulation, substep by substep.

    Use it around a split step::

        mujoco.mj_step1(model, data)
        tires.apply(data)            # tangential forces from slip, into data.xfrc_applied
        mujoco.mj_step2(model, data)
        tires.record_normal_forces(data)

    The normal force used in ``apply`` is the one MuJoCo computed for the same wheel in the
    previous substep (one substep of lag, 2 ms by default); everything else (contact point,
    normal, velocities) is that of the current substep. Wheel-centre position, axle and
    velocities come from the model's ``{leg}_wheel_pos|axle|linvel|angvel`` sensors, which
    MuJoCo evaluates in ``mj_step1``.

    Attributes after each substep (arrays of shape (n_wheels,)): ``fz`` (N), ``fx``, ``fy`` (N,
    in the wheel heading frame), ``slip_ratio``, ``slip_angle``, ``in_contact`` (bool).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        legs: list[str],
        params: TireParams,
    ) -> None:
        self.params = params
        self.dt = float(model.opt.timestep)
        self.n = len(legs)
        self.body_ids = [model.body(f"{leg}_wheel").id for leg in legs]
        geom_ids = [model.geom(f"{leg}_wheel").id for leg in legs]
        self._geom_to_wheel = {g: i for i, g in enumerate(geom_ids)}
        self._sensor_adr = []
        for leg in legs:
            adr = [int(model.sensor(f"{leg}_wheel_{k}").adr[0]) for k in ("pos", "axle", "linvel", "angvel")]
            self._sensor_adr.append(adr)
        self._s = [0.0] * self.n
        self._alpha = [0.0] * self.n
        self._fz = [0.0] * self.n
        self._fx = [0.0] * self.n
        self._fy = [0.0] * self.n
        self._efc = [-1] * self.n
        self._xfrc = np.zeros((self.n, 6))

    def reset(self) -> None:
        """Forget slip states and normal forces (call after resetting the simulation)."""
        for i in range(self.n):
            self._s[i] = self._alpha[i] = self._fz[i] = self._fx[i] = self._fy[i] = 0.0
            self._efc[i] = -1

    # -- hot path ---------------------------------------------------------------------------
    def apply(self, data: mujoco.MjData) -> None:
        """Compute the tire forces for the current contacts and write ``data.xfrc_applied``.

        Call after ``mj_step1`` (contacts and sensors are current) and before ``mj_step2``.
        """
        n = self.n
        chosen = [-1] * n
        efc_of = self._efc
        for w in range(n):
            efc_of[w] = -1
        ncon = data.ncon
        if ncon:
            contact = data.contact
            geoms = contact.geom.tolist()
            dist = contact.dist.tolist()
            efc = contact.efc_address.tolist()
            lookup = self._geom_to_wheel
            depth = [0.0] * n
            for c in range(ncon):
                g1, g2 = geoms[c]
                w = lookup.get(g1, -1)
                sign = -1.0  # contact normal points from geom1 to geom2: flip if wheel is geom1
                if w < 0:
                    w = lookup.get(g2, -1)
                    sign = 1.0
                if w < 0 or efc[c] < 0:
                    continue
                if chosen[w] < 0 or dist[c] < depth[w]:
                    chosen[w] = c if sign > 0 else -2 - c  # encode the flip in the index
                    depth[w] = dist[c]
                    efc_of[w] = efc[c]
        xfrc = self._xfrc
        if max(efc_of) < 0:
            if xfrc.any():
                xfrc[:] = 0.0
                data.xfrc_applied[self.body_ids] = xfrc
            for w in range(n):
                self._s[w] = self._alpha[w] = self._fx[w] = self._fy[w] = 0.0
            return
        frames = data.contact.frame.tolist()
        positions = data.contact.pos.tolist()
        sd = data.sensordata.tolist()
        params, dt = self.params, self.dt
        out = []
        for w in range(n):
            c = chosen[w]
            if c == -1:
                self._s[w] = self._alpha[w] = self._fx[w] = self._fy[w] = 0.0
                out.append((0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
                continue
            if c >= 0:
                nx, ny, nz = frames[c][0:3]
            else:
                c = -2 - c
                nx, ny, nz = frames[c][0:3]
                nx, ny, nz = -nx, -ny, -nz
            px, py, pz = positions[c]
            ap, aa, al, av = self._sensor_adr[w]
            ox, oy, oz = sd[ap : ap + 3]
            ax, ay, az = sd[aa : aa + 3]
            vcx, vcy, vcz = sd[al : al + 3]
            wx, wy, wz = sd[av : av + 3]
            # heading e_x = axle x normal (normalised), lateral e_y = normal x e_x
            ex, ey, ez = ay * nz - az * ny, az * nx - ax * nz, ax * ny - ay * nx
            norm = math.sqrt(ex * ex + ey * ey + ez * ez)
            if norm < 1e-9:  # axle along the normal: the wheel lies flat, no rolling direction
                self._s[w] = self._alpha[w] = self._fx[w] = self._fy[w] = 0.0
                out.append((0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
                continue
            ex, ey, ez = ex / norm, ey / norm, ez / norm
            lx, ly, lz = ny * ez - nz * ey, nz * ex - nx * ez, nx * ey - ny * ex
            # velocity of the wheel's material point at the contact: v_c + w x (p - centre)
            rx, ry, rz = px - ox, py - oy, pz - oz
            vpx = vcx + wy * rz - wz * ry
            vpy = vcy + wz * rx - wx * rz
            vpz = vcz + wx * ry - wy * rx
            fx, fy, s, alpha = tire_step(
                vcx * ex + vcy * ey + vcz * ez,
                vpx * ex + vpy * ey + vpz * ez,
                vpx * lx + vpy * ly + vpz * lz,
                self._fz[w],
                self._s[w],
                self._alpha[w],
                params,
                dt,
            )
            self._s[w], self._alpha[w], self._fx[w], self._fy[w] = s, alpha, fx, fy
            Fx = fx * ex + fy * lx
            Fy = fx * ey + fy * ly
            Fz = fx * ez + fy * lz
            # the force acts at the contact point: at the wheel centre (its CoM) that is the
            # same force plus the moment (p - centre) x F
            out.append((Fx, Fy, Fz, ry * Fz - rz * Fy, rz * Fx - rx * Fz, rx * Fy - ry * Fx))
        xfrc[:] = out
        data.xfrc_applied[self.body_ids] = xfrc

    def record_normal_forces(self, data: mujoco.MjData) -> None:
        """Store each wheel's contact normal force; call after ``mj_step2``."""
        efc_force = data.efc_force
        for w in range(self.n):
            a = self._efc[w]
            self._fz[w] = float(efc_force[a]) if a >= 0 else 0.0

    # -- read-outs ----------------------------------------------------------------------------
    @property
    def fz(self) -> np.ndarray:
        """Normal force of each wheel's contact, N (0 in the air)."""
        return np.array(self._fz)

    @property
    def fx(self) -> np.ndarray:
        """Longitudinal tire force of each wheel (heading frame), N."""
        return np.array(self._fx)

    @property
    def fy(self) -> np.ndarray:
        """Lateral tire force of each wheel (heading frame), N."""
        return np.array(self._fy)

    @property
    def slip_ratio(self) -> np.ndarray:
        """Longitudinal slip state ``s`` of each wheel."""
        return np.array(self._s)

    @property
    def slip_angle(self) -> np.ndarray:
        """Lateral slip state ``alpha`` of each wheel, rad."""
        return np.array(self._alpha)

    @property
    def in_contact(self) -> np.ndarray:
        """Whether each wheel has a contact with positive normal force."""
        return np.array([f > 0.0 for f in self._fz])

    def get_state(self) -> np.ndarray:
        """The tire's internal state ``[s (n), alpha (n), fz (n)]`` (for exact save/restore)."""
        return np.array(self._s + self._alpha + self._fz)

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state returned by :meth:`get_state`."""
        state = np.asarray(state, dtype=float).ravel()
        if state.shape != (3 * self.n,):
            raise ValueError(f"tire state must have shape ({3 * self.n},), got {state.shape}")
        n = self.n
        self._s = state[:n].tolist()
        self._alpha = state[n : 2 * n].tolist()
        self._fz = state[2 * n :].tolist()
