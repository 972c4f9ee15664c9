"""Terrain height functions against MuJoCo's own geometry; the vehicle model against SPEC."""

import math

import mujoco
import numpy as np
import pytest

from legowheel_gym import robot
from legowheel_gym.terrain import Flat, Slope, Stairs, Terrain, Trench, TERRAIN_CONTYPE

TERRAINS = [Flat(), Slope(), Trench(), Stairs(), Trench(length_m=0.10, depth_m=0.3),
            Stairs(rise_m=0.12, run_m=0.3, num_steps=6), Slope(angle_deg=15, top_length_m=0.5),
            Slope(down_length_m=1.0), Slope(down_length_m=3.0)]


def compiled(terrain):
    spec = mujoco.MjSpec()
    for name in ("ground", "obstacle"):
        spec.add_material().name = name
    terrain.build(spec, friction=0.5)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


@pytest.mark.parametrize("terrain", TERRAINS, ids=[f"{t.name}-{i}" for i, t in enumerate(TERRAINS)])
def test_height_function_matches_mujoco_ray_casts(terrain):
    model, data = compiled(terrain)
    assert all(model.geom_contype[g] == TERRAIN_CONTYPE for g in range(model.ngeom))
    rng = np.random.default_rng(0)
    xs = rng.uniform(-1.0, 9.0, 400)
    ys = rng.uniform(-2.0, 2.0, 400)
    down = np.array([0.0, 0.0, -1.0])
    geomid = np.zeros(1, dtype=np.int32)
    checked = 0
    for x, y in zip(xs, ys):
        # skip points within 2 mm of a discontinuity: there the two sides legitimately differ
        near = terrain.height(np.array([x - 2e-3, x + 2e-3, x, x]), np.array([y, y, y - 2e-3, y + 2e-3]))
        if np.ptp(near) > 1e-2:
            continue
        dist = mujoco.mj_ray(model, data, np.array([x, y, 5.0]), down, None, True, -1, geomid)
        assert dist >= 0
        assert 5.0 - dist == pytest.approx(float(terrain.height(x, y)), abs=1e-6)
        checked += 1
    assert checked > 300


def test_terrain_dimensions():
    s = Slope()
    assert s.rise_m == pytest.approx(2.2 * math.sin(math.radians(25)))
    assert float(s.height(s.start_x_m + 1.0, 0.0)) == pytest.approx(math.tan(math.radians(25)), rel=1e-9)
    st = Stairs()
    assert st.top_height_m == pytest.approx(0.32)
    assert float(Trench().height(1.07, 0.0)) == -0.2
    with pytest.raises(ValueError, match="num_steps"):
        Stairs(num_steps=2.5)
    with pytest.raises(ValueError, match="angle_deg"):
        Slope(angle_deg=90)
    with pytest.raises(ValueError, match="depth_m"):
        Trench(depth_m=float("inf"))


@pytest.mark.parametrize("terrain", TERRAINS[:4], ids=lambda t: t.name)
def test_heights_at_fills_what_height_gives_and_refuses_mismatched_arrays(terrain):
    rng = np.random.default_rng(3)
    x, y = rng.uniform(-1.0, 8.0, 200), rng.uniform(-2.0, 2.0, 200)
    out = np.full(200, np.nan)
    terrain.heights_at(x, y, out)
    np.testing.assert_array_equal(out, terrain.height(x, y))
    with pytest.raises(ValueError, match="one length"):
        terrain.heights_at(x, y[:100], out)



def test_terrains_declare_their_feature_and_rebuild_from_their_record():
    kinds = {t.name: (t.stepped, t.climbs) for t in (Flat(), Slope(), Trench(), Stairs())}
    assert kinds == {"flat": (False, False), "slope": (False, False), "trench": (True, False), "stairs": (True, True)}
    for terrain in TERRAINS:
        back = Terrain.from_dict(terrain.as_dict())
        assert type(back) is type(terrain) and back == terrain
    with pytest.raises(ValueError, match="unknown terrain type 'moat'"):
        Terrain.from_dict({"type": "moat"})


def test_vehicle_matches_spec():
    model = robot.load_spec().compile()
    info = robot.vehicle_info(model)
    assert model.nu == 12 and model.nv == 18
    assert [model.actuator(i).name for i in range(model.nu)] == list(robot.ACTUATORS)
    assert np.allclose(model.actuator_forcerange, [-33.5, 33.5])
    assert info.torque_limit_Nm == 33.5
    assert info.wheel_radius_m == 0.075
    assert 14.0 < info.total_mass_kg < 16.0
    for leg in robot.LEGS:  # thigh and shank 0.15 m each
        knee = model.body(f"{leg}_shank").pos
        wheel = model.body(f"{leg}_wheel").pos
        assert np.linalg.norm(knee) == pytest.approx(0.15)
        assert abs(wheel[2]) == pytest.approx(0.15)
    # the wheels carry much more mass than the legs (hub motors)
    wheel = model.body_mass[model.body("LF_wheel").id]
    legs = model.body_mass[model.body("LF_thigh").id] + model.body_mass[model.body("LF_shank").id]
    assert wheel > legs
    # no HAA: every leg joint is a pitch joint about y
    for j in robot.LEG_JOINTS:
        np.testing.assert_array_equal(model.joint(j).axis, [0, 1, 0])
    # in the standing keyframe every wheel touches flat ground exactly
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("stand").id)
    mujoco.mj_kinematics(model, data)
    for leg in robot.LEGS:
        assert data.site(f"{leg}_wheel_center").xpos[2] == pytest.approx(info.wheel_radius_m, abs=1e-5)
    assert info.track_width_m == pytest.approx(0.42)
    assert info.wheelbase_m == pytest.approx(0.44)
