"""Terrains of the task suite, built programmatically with :class:`mujoco.MjSpec`.

Each terrain is a small dataclass whose fields are its dimensions (SI units). It knows how to
add itself to a spec (``build``) and answers ``height(x, y)``, the exact height of its top
surface, which the environments use for the height-scan observation and which planners use
for the terrain. The x axis is the driving direction; every terrain is flat ground (z = 0)
around the feature, and the vehicle starts at the origin facing +x.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import mujoco
import numpy as np
from numba import njit

__all__ = ["Terrain", "Flat", "Slope", "Trench", "Stairs", "TERRAIN_CONTYPE", "TERRAIN_CONAFFINITY"]

TERRAIN_CONTYPE = 1
TERRAIN_CONAFFINITY = 2
_GROUND_HALF = 20.0  # half-size of the flat ground, m


def _xy(x, y) -> tuple[np.ndarray, np.ndarray]:
    """Float arrays of a common shape (no copy when they already are)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape:
        x, y = np.broadcast_arrays(x, y)
    return x, y


@njit(cache=True)
def _check_points(x, y, out):
    """The kernels index without bounds checks: x, y and out must be 1-D of one length."""
    if not (x.ndim == y.ndim == out.ndim == 1 and x.shape[0] == y.shape[0] == out.shape[0]):
        raise ValueError("heights_at needs 1-D x, y and out of one length")


# The height kernels evaluate the terrain formulas point by point with numpy's comparison rules
# (np.clip and np.minimum keep the second value on ties), so they give what the same numpy
# array expressions give, to the bit: a height scan of 45 points costs ~1 us instead of ~8 us.
@njit(cache=True)
def _slope_height(x, y, out, x0, x3, tan_up, tan_down, rise, half_width):
    _check_points(x, y, out)
    for i in range(x.shape[0]):
        xi = x[i]
        up = (xi - x0) * tan_up
        down = (x3 - xi) * tan_down
        z = up if up < down else down
        z = z if z > 0.0 else 0.0
        z = z if z < rise else rise
        inside = xi > x0 and xi < x3 and abs(y[i]) <= half_width
        out[i] = z if inside else 0.0


@njit(cache=True)
def _trench_height(x, y, out, x0, x1, depth):
    _check_points(x, y, out)
    for i in range(x.shape[0]):
        out[i] = -depth if x[i] > x0 and x[i] < x1 else 0.0


@njit(cache=True)
def _stairs_height(x, y, out, x0, run, num_steps, rise, end, half_width):
    _check_points(x, y, out)
    for i in range(x.shape[0]):
        xi = x[i]
        k = np.floor((xi - x0) / run) + 1.0
        k = k if k > 0.0 else 0.0
        k = k if k < num_steps else num_steps
        inside = xi < end and abs(y[i]) <= half_width
        out[i] = k * rise if inside else 0.0


class Terrain:
    """Base class: a terrain is flat ground plus a feature; subclasses add the feature.

    Class attributes, what the feature is (controllers and planners read these, not ``name``):
        name: the terrain's type in :meth:`as_dict` (``"type"``) and in messages.
        stepped: the feature has edges that a rolling wheel cannot cross (a gap, a riser), so a
            vehicle crosses it by lifting its wheels over them (trench, stairs).
        climbs: those edges are risers climbed one after another, each foothold higher than the
            last (stairs), not a gap between two footholds at one height (trench).
    """

    name = "terrain"
    stepped = False
    climbs = False

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{type(self).__name__}.{f.name} must be a finite number, got {value!r}")
        self._validate()

    def _validate(self) -> None:
        """Check the dimensions; raise ValueError naming the bad one."""

    def as_dict(self) -> dict[str, float]:
        """Dimensions as a plain dict (metadata, caching keys)."""
        return {"type": self.name, **asdict(self)}

    @staticmethod
    def from_dict(record: dict[str, float]) -> "Terrain":
        """The terrain an :meth:`as_dict` record describes: the class named by ``record["type"]``
        (the first defined of that name), with the other entries as its dimensions."""
        classes: dict[str, type] = {}
        todo = Terrain.__subclasses__()
        while todo:  # every subclass, parents before children
            cls = todo.pop(0)
            classes.setdefault(cls.name, cls)
            todo += cls.__subclasses__()
        dims = dict(record)
        kind = dims.pop("type", None)
        if kind not in classes:
            raise ValueError(f"unknown terrain type {kind!r}; known: {sorted(classes)}")
        return classes[kind](**dims)

    # -- geometry ----------------------------------------------------------------------------
    def height(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        """Height (m) of the terrain's top surface at world (x, y); broadcasts like numpy."""
        x, y = _xy(x, y)
        out = np.empty(x.shape)
        self.heights_at(np.ravel(x), np.ravel(y), out.reshape(-1))
        return out

    def heights_at(self, x: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
        """:meth:`height` at 1-D float arrays ``x, y`` of one length, written into ``out``: no
        broadcasting and no allocation, for loops that ask every step (the height scan)."""
        _check_points(x, y, out)
        out[:] = 0.0

    def build(self, spec: mujoco.MjSpec, friction: float) -> None:
        """Add the terrain's geoms to ``spec.worldbody``."""
        self._add_ground(spec, friction)

    @property
    def feature_end_x(self) -> float:
        """x (m) past which the terrain is flat again (used for success checks)."""
        return 0.0

    # -- helpers -----------------------------------------------------------------------------
    @staticmethod
    def _geom(spec: mujoco.MjSpec, name: str, friction: float, **attrs) -> mujoco.MjsGeom:
        g = spec.worldbody.add_geom()
        g.name = name
        g.contype = TERRAIN_CONTYPE
        g.conaffinity = TERRAIN_CONAFFINITY
        g.condim = 3
        g.friction = [friction, 0.005, 0.0001]
        for k, v in attrs.items():
            setattr(g, k, v)
        return g

    def _add_ground(self, spec: mujoco.MjSpec, friction: float) -> None:
        self._geom(
            spec, "ground", friction, type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[_GROUND_HALF, _GROUND_HALF, 0.1], material="ground",
        )

    def _add_box(self, spec: mujoco.MjSpec, name: str, friction: float, x0, x1, y0, y1, z0, z1) -> None:
        self._geom(
            spec, name, friction, type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2],
            size=[(x1 - x0) / 2, (y1 - y0) / 2, (z1 - z0) / 2], material="obstacle",
        )


@dataclass
class Flat(Terrain):
    """Flat ground everywhere."""

    name = "flat"


@dataclass
class Slope(Terrain):
    """A trapezoidal hill: a ramp up, a level top, a ramp down (paper Fig. 8: 25 deg).

    Attributes:
        angle_deg: ramp inclination, degrees (paper: 25).
        up_length_m: length of the up ramp *along the incline* (paper: 2.2).
        top_length_m: length of the level top (paper: 2.0).
        down_length_m: length of the down ramp along the incline (paper: 2.2); it descends the
            whole rise, so its angle is ``asin(rise / down_length_m)`` (25 deg when symmetric).
        start_x_m: x where the up ramp starts.
        width_m: lateral extent of the hill (centred on y = 0).
    """

    name = "slope"
    angle_deg: float = 25.0
    up_length_m: float = 2.2
    top_length_m: float = 2.0
    down_length_m: float = 2.2
    start_x_m: float = 1.0
    width_m: float = 3.0

    def _validate(self) -> None:
        if not 0.0 < self.angle_deg < 60.0:
            raise ValueError(f"Slope.angle_deg must be in (0, 60), got {self.angle_deg}")
        for name in ("up_length_m", "down_length_m", "width_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"Slope.{name} must be > 0")
        if self.top_length_m < 0:
            raise ValueError("Slope.top_length_m must be >= 0")
        if self.down_length_m < self.rise_m:
            raise ValueError(f"Slope.down_length_m ({self.down_length_m}) must be at least the rise "
                             f"({self.rise_m:.3f} m) for the down ramp to reach the ground")

    @property
    def rise_m(self) -> float:
        """Height of the level top above the ground, m."""
        return self.up_length_m * math.sin(math.radians(self.angle_deg))

    @property
    def down_angle_rad(self) -> float:
        """Inclination of the down ramp: it descends ``rise_m`` over ``down_length_m``."""
        return math.asin(self.rise_m / self.down_length_m)

    @property
    def _xs(self) -> tuple[float, float, float, float]:
        x0 = self.start_x_m
        x1 = x0 + self.up_length_m * math.cos(math.radians(self.angle_deg))
        x2 = x1 + self.top_length_m
        x3 = x2 + self.down_length_m * math.cos(self.down_angle_rad)
        return x0, x1, x2, x3

    @property
    def feature_end_x(self) -> float:
        return self._xs[3]

    def heights_at(self, x, y, out):
        x0, x1, x2, x3 = self._xs
        _slope_height(x, y, out, x0, x3, math.tan(math.radians(self.angle_deg)), math.tan(self.down_angle_rad),
                      self.rise_m, self.width_m / 2)

    def build(self, spec, friction):
        self._add_ground(spec, friction)
        x0, x1, x2, x3 = self._xs
        w = self.width_m / 2
        h = self.rise_m
        profile = [(x0, 0.0), (x1, h), (x2, h), (x3, 0.0)]
        # close the (convex) profile below ground level; sink the bottom 1 cm below the plane
        # so that the seam with the ground never shows a gap
        verts = []
        for px, pz in [(x0, -0.01)] + profile + [(x3, -0.01)]:
            for py in (-w, w):
                verts += [px, py, pz]
        mesh = spec.add_mesh()
        mesh.name = "slope"
        mesh.uservert = verts
        self._geom(spec, "slope", friction, type=mujoco.mjtGeom.mjGEOM_MESH, meshname="slope", material="obstacle")


@dataclass
class Trench(Terrain):
    """A ditch across the whole width of the ground (paper Fig. 7: 0.15 m = wheel diameter).

    Attributes:
        start_x_m: x of the near edge of the trench.
        length_m: trench length in the driving direction (paper: 0.15 m).
        depth_m: trench depth; the default 0.2 m swallows a 0.075 m-radius wheel whole.
    """

    name = "trench"
    stepped = True
    start_x_m: float = 1.0
    length_m: float = 0.15
    depth_m: float = 0.20

    def _validate(self) -> None:
        if self.length_m <= 0:
            raise ValueError(f"Trench.length_m must be > 0, got {self.length_m}")
        if self.depth_m <= 0:
            raise ValueError(f"Trench.depth_m must be > 0, got {self.depth_m}")

    @property
    def feature_end_x(self) -> float:
        return self.start_x_m + self.length_m

    def heights_at(self, x, y, out):
        _trench_height(x, y, out, self.start_x_m, self.start_x_m + self.length_m, self.depth_m)

    def build(self, spec, friction):
        x0, x1 = self.start_x_m, self.start_x_m + self.length_m
        g, d = _GROUND_HALF, self.depth_m
        self._add_box(spec, "ground_near", friction, -g, x0, -g, g, -d - 0.1, 0.0)
        self._add_box(spec, "ground_far", friction, x1, g, -g, g, -d - 0.1, 0.0)
        self._add_box(spec, "trench_floor", friction, x0, x1, -g, g, -d - 0.1, -d)


@dataclass
class Stairs(Terrain):
    """A straight flight of steps up to a landing.

    Defaults: 4 steps of 0.08 m rise and 0.40 m run, then a 2 m landing. The run is close to
    the wheelbase (0.44 m) so that front and hind wheels are never on the same step edge at
    once; the rise is about one wheel radius (0.075 m).

    Attributes:
        start_x_m: x of the first riser.
        rise_m: height of each step.
        run_m: depth of each step.
        num_steps: number of steps.
        landing_m: length of the landing at the top.
        width_m: lateral extent of the flight (centred on y = 0).
    """

    name = "stairs"
    stepped = True
    climbs = True
    start_x_m: float = 1.0
    rise_m: float = 0.08
    run_m: float = 0.40
    num_steps: int = 4
    landing_m: float = 2.0
    width_m: float = 2.0

    def _validate(self) -> None:
        if self.rise_m <= 0 or self.run_m <= 0 or self.width_m <= 0 or self.landing_m <= 0:
            raise ValueError("Stairs.rise_m, run_m, landing_m and width_m must be > 0")
        if int(self.num_steps) != self.num_steps or self.num_steps < 1:
            raise ValueError(f"Stairs.num_steps must be a positive integer, got {self.num_steps}")
        self.num_steps = int(self.num_steps)

    @property
    def top_height_m(self) -> float:
        """Height of the landing, m."""
        return self.rise_m * self.num_steps

    @property
    def landing_start_x(self) -> float:
        """x where the top landing begins."""
        return self.start_x_m + (self.num_steps - 1) * self.run_m

    @property
    def feature_end_x(self) -> float:
        return self.landing_start_x

    def heights_at(self, x, y, out):
        end = self.landing_start_x + self.landing_m
        _stairs_height(x, y, out, self.start_x_m, self.run_m, float(self.num_steps), self.rise_m, end,
                       self.width_m / 2)

    def build(self, spec, friction):
        self._add_ground(spec, friction)
        w = self.width_m / 2
        end = self.landing_start_x + self.landing_m
        for k in range(self.num_steps):
            x0 = self.start_x_m + k * self.run_m
            # each step is a solid block from the ground up to its tread
            self._add_box(spec, f"step_{k}", friction, x0, end, -w, w, -0.01, (k + 1) * self.rise_m)
