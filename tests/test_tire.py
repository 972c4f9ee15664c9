"""The tire model of Eq. (7) + (37): unit behaviour, then in the simulation on the 25° slope."""

import math

import gymnasium as gym
import numpy as np
import pytest

import legowheel_gym  # noqa: F401
from legowheel_gym.tire import TireParams, tire_step

DT = 0.002
P = TireParams()


def steady(vx, vsx, vsy, fz, params=P, steps=5000):
    s = a = 0.0
    for _ in range(steps):
        fx, fy, s, a = tire_step(vx, vsx, vsy, fz, s, a, params, DT)
    return fx, fy, s, a


@pytest.mark.parametrize("vx", [0.0, 1e-4, 0.3, -1.0, 3.0])
def test_zero_slip_gives_zero_force(vx):
    fx, fy, s, a = steady(vx, 0.0, 0.0, 40.0, steps=100)
    assert fx == 0.0 and fy == 0.0 and s == 0.0 and a == 0.0


def test_force_opposes_slip_velocity():
    rng = np.random.default_rng(0)
    for _ in range(500):
        vx, vsx, vsy = rng.normal(0, 1.0, 3)
        fz = rng.uniform(1, 80)
        fx, fy, _, _ = tire_step(vx, vsx, vsy, fz, 0.0, 0.0, P, DT)
        assert fx * vsx < 0 and fy * vsy < 0


def test_friction_cone_holds_for_any_slip():
    rng = np.random.default_rng(1)
    for _ in range(2000):
        vx = rng.normal(0, 2.0)
        vsx, vsy = rng.normal(0, 10.0, 2) * rng.choice([1e-6, 1e-2, 1.0, 1e3])
        fz = rng.uniform(0, 100)
        mu = rng.uniform(0.05, 1.2)
        p = TireParams(mu=mu)
        s, a = rng.normal(0, 10.0, 2)
        fx, fy, s2, a2 = tire_step(vx, vsx, vsy, fz, s, a, p, DT)
        assert math.hypot(fx, fy) <= mu * fz * (1 + 1e-12) + 1e-12
        # the slip states never wind up beyond the cone either
        assert math.hypot(p.cx_N * s2, p.cy_N_per_rad * a2) <= mu * fz * (1 + 1e-9) + 1e-9


@pytest.mark.parametrize("fz", [0.0, -3.0, float("nan")])
def test_wheel_in_the_air_has_no_force_and_resets(fz):
    assert tire_step(1.0, 0.5, 0.5, fz, 0.3, 0.1, P, DT) == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("vx,vsx,vsy", [(0.0, 0.0, 0.0), (0.0, 1e-3, -1e-3), (0.0, 5.0, 0.0), (1e-300, 0.2, 0.2)])
def test_standstill_is_finite(vx, vsx, vsy):
    out = steady(vx, vsx, vsy, 30.0, steps=200)
    assert all(math.isfinite(v) for v in out)


def test_steady_state_follows_eq7_slip_definitions():
    # wheel centre at 1 m/s, wheel surface 1 % faster: slip ratio s = (w r - V) / V = 0.01
    vx = 1.0
    fx, fy, s, a = steady(vx, vsx=-0.01, vsy=0.0, fz=40.0)
    assert s == pytest.approx(0.01, rel=1e-6)
    assert fx == pytest.approx(P.cx_N * 0.01, rel=1e-6)
    # lateral slip 0.02 m/s at 1 m/s forward: alpha = -0.02 (force to the left of a right slide)
    fx, fy, s, a = steady(vx, vsx=0.0, vsy=0.02, fz=40.0)
    assert a == pytest.approx(-0.02, rel=1e-6)
    assert fy == pytest.approx(-P.cy_N_per_rad * 0.02, rel=1e-6)


def test_standstill_acts_as_a_spring():
    # no forward speed: the force grows with the integrated displacement, not the speed
    s = a = 0.0
    for _ in range(10):  # 1 mm/s of creep for 20 ms = 20 um of patch displacement
        fx, fy, s, a = tire_step(0.0, -1e-3, 0.0, 40.0, s, a, P, DT)
    spring = P.cx_N / P.relaxation_length_m * 20e-6
    damping = P.low_speed_damping_Ns_per_m * 1e-3
    assert fx == pytest.approx(spring + damping, rel=1e-9)


def test_params_are_validated():
    with pytest.raises(ValueError, match="mu"):
        TireParams(mu=-0.1)
    with pytest.raises(ValueError, match="cx_N"):
        TireParams(cx_N=float("nan"))
    with pytest.raises(ValueError, match="relaxation_length_m"):
        TireParams(relaxation_length_m=0.0)


def _braked_on_slope(friction: float, seconds: float = 2.0, settle_s: float = 2.0) -> float:
    """Park the vehicle on the 25° ramp with its motors holding every joint.

    Returns how far the trunk moves in ``seconds`` after ``settle_s`` of settling.
    """
    env = gym.make("LegoWheel-Slope-v0", control_mode="torque", control_freq=500, friction=friction,
                   obs_noise=0.0, reset_noise_scale=0.0).unwrapped
    env.reset(seed=0)
    ramp = env.terrain
    x = ramp.start_x_m + 1.0 * math.cos(math.radians(ramp.angle_deg))
    env.place_robot(x, 0.0, 0.0, pitch=-math.radians(ramp.angle_deg))
    q_leg = env.data.qpos[env.leg_qadr].copy()
    q_wheel = env.data.qpos[env.wheel_qadr].copy()
    limit = env.info.torque_limit_Nm
    start = None
    for k in range(int((seconds + settle_s) * 500)):
        d = env.data
        tau_leg = 150.0 * (q_leg - d.qpos[env.leg_qadr]) - 3.0 * d.qvel[env.leg_dadr]
        tau_wheel = 30.0 * (q_wheel - d.qpos[env.wheel_qadr]) - 1.0 * d.qvel[env.wheel_dadr]
        _, _, term, _, info = env.step(np.concatenate([tau_leg, tau_wheel]) / limit)
        assert not term and not info["diverged"]
        if k == int(settle_s * 500):
            start = d.qpos[0:3].copy()
    return float(np.linalg.norm(env.data.qpos[0:3] - start))


def test_braked_vehicle_holds_on_25deg_slope_at_mu_05():
    # tan(25°) = 0.466 < 0.5: static friction suffices; once the landing transient has died out
    # (at mu = 0.5 the margin decelerates a sliding vehicle by only ~0.3 m/s^2), the tire
    # spring holds with no creep
    assert _braked_on_slope(0.5) < 1e-3


def test_braked_vehicle_slides_on_25deg_slope_at_mu_03():
    # mu < tan(25°): the vehicle slides down at about g (sin 25° - 0.3 cos 25°) = 1.5 m/s^2,
    # i.e. some 0.3 m between 0.2 s and 0.7 s (it reaches the foot of the ramp soon after)
    assert _braked_on_slope(0.3, seconds=0.5, settle_s=0.2) > 0.15


def _drive_onto_the_first_step(env, steps: int = 60) -> None:
    """Drive straight at the stairs' first riser (pd mode), so that wheels touch tread and riser."""
    env.reset(seed=0)
    action = np.zeros(12)
    action[8:] = 0.3
    for _ in range(steps):
        env.step(action)


def test_tire_patch_is_the_deepest_contact_of_its_wheel():
    import mujoco

    env = gym.make("LegoWheel-Stairs-v0", obs_noise=0.0).unwrapped
    m, d = env.model, env.data
    _drive_onto_the_first_step(env, steps=40)
    several = 0
    for _ in range(300):
        mujoco.mj_step1(m, d)
        env.tires.apply(d)
        for leg in ("LF", "RF", "LH", "RH"):
            g = m.geom(f"{leg}_wheel").id
            mine = [c for c in range(d.ncon) if g in d.contact.geom[c]]
            patch = d.sensor(f"{leg}_tire_patch").data  # found, position, normal
            assert patch[0] == len(mine)
            if not mine:
                continue
            several += len(mine) > 1
            deepest = min(mine, key=lambda c: d.contact.dist[c])
            np.testing.assert_array_equal(patch[1:4], d.contact.pos[deepest])
            # the tire's normal points from the terrain to the wheel
            towards_wheel = d.contact.frame[deepest, :3] * (-1.0 if d.contact.geom[deepest, 0] == g else 1.0)
            np.testing.assert_array_equal(env.tires.contact_normal[("LF", "RF", "LH", "RH").index(leg)], towards_wheel)
        mujoco.mj_step2(m, d)
        env.tires.record_normal_forces(d)
    assert several > 0  # the riser edge: a wheel on two boxes at once


def test_step_equals_split_substeps_with_their_records():
    import mujoco

    env = gym.make("LegoWheel-Stairs-v0", obs_noise=0.0).unwrapped
    m, d, tires = env.model, env.data, env.tires
    _drive_onto_the_first_step(env)
    start = env.get_full_state()
    env.set_full_state(start)
    rms_step = np.zeros(m.nu)
    power_step = tires.step(m, d, 10, rms_step)
    after_step = (d.qpos.copy(), d.qvel.copy(), tires.get_state())
    env.set_full_state(start)
    tau_split, power_split = np.zeros(m.nu), 0.0
    for _ in range(10):
        mujoco.mj_step1(m, d)
        tires.apply(d)
        mujoco.mj_step2(m, d)
        power_split += tires.record_normal_forces(d, tau_split)
    assert power_step == power_split and power_step > 0
    np.testing.assert_array_equal(rms_step, np.sqrt(tau_split / 10))
    for a, b in zip(after_step, (d.qpos, d.qvel, tires.get_state())):
        np.testing.assert_array_equal(a, b)


def test_model_without_tire_sensors_is_refused():
    from legowheel_gym import robot
    from legowheel_gym.tire import TireModel

    model = robot.load_spec().compile()
    with pytest.raises(ValueError, match="add_sensors"):
        TireModel(model, list(robot.LEGS), P)
    spec = robot.load_spec()
    TireModel.add_sensors(spec, list(robot.LEGS))
    assert TireModel(spec.compile(), list(robot.LEGS), P).n == 4
