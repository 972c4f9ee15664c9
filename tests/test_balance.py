"""The support-line balance (mpc_expert.balance) on its own: geometry and the WBC target it writes."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import legowheel_gym  # noqa: F401
from mpc_expert.balance import BalanceGains, PlannedSupport, SupportLineBalance, standing_wheel_offsets
from mpc_expert.expert import MPCExpert
from mpc_expert.modes import LF_RH, RF_LH, STANCE, ModeSchedule, contact_flags
from mpc_expert.mpc import state_from_mujoco
from mpc_expert.params import vehicle_params
from mpc_expert.problem import X


def test_standing_offsets_put_the_crossing_of_the_diagonals_under_the_com():
    off = standing_wheel_offsets(vehicle_params())
    assert off.shape == (4, 2)
    assert np.allclose(off.mean(axis=0), 0.0)
    # LF (0) / RH (3) and RF (1) / LH (2): each diagonal's midpoint is the CoM
    assert np.allclose(0.5 * (off[0] + off[3]), 0.0, atol=0.01)
    assert np.allclose(0.5 * (off[1] + off[2]), 0.0, atol=0.01)
    assert off[0, 0] > 0.15 and off[2, 0] < -0.15 and off[0, 1] > 0.15 and off[1, 1] < -0.15


LAW = BalanceGains(target="law")


def _expert_and_target(stance_mode, gains=LAW):
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    u = env.unwrapped
    env.reset(seed=0)
    expert = MPCExpert(env, schedule=ModeSchedule([], [stance_mode]), balance_gains=gains)
    x = state_from_mujoco(u.model, u.data)
    expert.mpc.solve(x, 0.0)
    xs, us = expert.mpc.plan.state_at(0.0), expert.mpc.plan.input_at(0.0)
    return expert, u, x, expert.wbc_target(xs, us, 0.0)


def test_balance_leaves_other_contact_modes_alone():
    expert, u, x, target = _expert_and_target(STANCE)
    assert expert.balance is None  # no diagonal phase in the schedule: off
    balance = SupportLineBalance(u.model, u.data, expert.mpc.ocp.params)
    out = balance.apply(target, x, u.wheel_positions(), 0.3, u.dt)
    assert out.balance is None and out.base_horizontal and not out.lateral_no_slip and out.wheel_weights is None
    assert balance.active_ticks == 0 and balance.speed_integral == 0.0


def test_balance_on_a_diagonal_writes_the_line_task_and_the_landing_targets():
    for mode in (LF_RH, RF_LH):
        expert, u, x, target = _expert_and_target(mode)
        assert expert.balance is not None
        stance = np.array(contact_flags(mode))
        out = expert.balance.apply(target, x, u.wheel_positions(), 0.0, u.dt, u.tires.fy)
        n, acc = out.balance
        legs = np.flatnonzero(stance)
        line = u.wheel_positions()[legs[1], :2] - u.wheel_positions()[legs[0], :2]
        assert abs(np.linalg.norm(n) - 1.0) < 1e-9 and abs(n @ line) < 1e-9  # the line's normal
        assert not out.base_horizontal and not out.lateral_no_slip  # lateral="tire": the tires' forces
        assert np.all(np.isnan(out.tire_forces[:, 0])) and np.allclose(out.tire_forces[:, 1], u.tires.fy)
        assert np.allclose(out.wheel_weights[stance], expert.balance.gains.stance_wheel_weight)
        assert np.allclose(out.wheel_weights[~stance], 1.0)
        assert np.all(np.isnan(out.swing_x[stance])) and np.all(np.isfinite(out.swing_x[~stance]))
        # the CoM moved 1 cm towards +n: the task asks for kp * 1 cm less acceleration along n
        moved = x.copy()
        moved[6:8] += 0.01 * n
        _, _, _, target2 = _expert_and_target(mode)
        acc2 = expert.balance.apply(target2, moved, u.wheel_positions(), 0.0, u.dt, u.tires.fy).balance[1]
        assert acc2 - acc == pytest.approx(-expert.balance.gains.kp * 0.01, rel=1e-6)


def test_the_landing_line_passes_through_the_capture_point():
    """A sideways CoM velocity moves the capture point; the landing pair's shift along the
    heading puts its support line through it (no speed error, so no lean)."""
    for mode, v_lat in ((LF_RH, 0.0), (LF_RH, 0.05), (RF_LH, -0.05)):
        expert, u, x, target = _expert_and_target(mode)
        x = x.copy()
        x[X.yaw] = yaw = 0.7  # a heading well away from world x
        head, lat = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
        x[X.v_xy] = v_lat * lat
        wheels = u.wheel_positions()
        out = expert.balance.apply(target, x, wheels, 0.0, u.dt, u.tires.fy)
        swing = np.flatnonzero(~np.array(contact_flags(mode)))
        c = x[X.p_xy]
        omega = np.sqrt(9.81 / (x[X.p_z] - (wheels[:, 2].min() - u.info.wheel_radius_m)))
        nominal = c + expert.balance.offsets[swing] @ np.array([head, lat])
        landing = out.swing_x[swing][:, None] * head + (nominal @ lat)[:, None] * lat  # world x-y
        along = (landing[1] - landing[0]) / np.linalg.norm(landing[1] - landing[0])
        capture = c + v_lat / omega * lat
        off = capture - landing[0]
        assert abs(along[0] * off[1] - along[1] * off[0]) < 1e-9  # on the line
        assert np.allclose(out.swing_x_axis, head)
        assert (abs(expert.balance.last["shift"]) > 0.005) == (v_lat != 0.0)


def test_the_speed_integral_does_not_wind_up_while_the_lean_is_clipped():
    expert, u, x, target = _expert_and_target(LF_RH)
    gains = expert.balance.gains
    expert.balance.apply(target, x, u.wheel_positions(), 0.1, u.dt, u.tires.fy)  # kv * 0.1 < max_acc: integrates
    assert expert.balance.speed_integral == pytest.approx(0.1 * u.dt, rel=1e-3, abs=1e-5)
    assert gains.kv * 0.3 > gains.max_acc
    before = expert.balance.speed_integral
    _, _, _, target = _expert_and_target(LF_RH)
    expert.balance.apply(target, x, u.wheel_positions(), 0.3, u.dt, u.tires.fy)  # clipped: holds
    assert expert.balance.speed_integral == before


def test_no_slip_lateral_rows_hold_the_wheels_and_say_that_the_trot_cannot_turn():
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    u.set_command(0.3, 0.5)
    expert = MPCExpert(env, schedule=ModeSchedule.trot(period=1.0, t0=0.0),
                       balance_gains=BalanceGains(lateral="no_slip", target="law"))
    x = state_from_mujoco(u.model, u.data)
    expert.mpc.solve(x, 0.0)
    target = expert.wbc_target(expert.mpc.plan.state_at(0.0), expert.mpc.plan.input_at(0.0), 0.0)
    out = expert.balance.apply(target, x, u.wheel_positions(), 0.3, u.dt)
    assert out.lateral_no_slip and out.tire_forces is None
    expert.reset()
    with pytest.raises(ValueError, match="lateral"):
        BalanceGains(lateral="free")
    with pytest.warns(UserWarning, match="does not turn"):
        expert.predict(obs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        expert.predict(obs)  # once per episode
    assert not [w for w in caught if "does not turn" in str(w.message)]


def test_on_the_plan_the_balance_tracks_the_plans_offset_and_lands_where_the_plan_puts_the_wheels():
    """target="plan" (the default): the line task's acceleration is a PD towards the plan's CoM
    offset from the measured support line, and the swinging pair's targets are the plan's landing
    wheels along the heading; without the plan's support it refuses."""
    expert, u, x, target = _expert_and_target(LF_RH, BalanceGains(target="plan"))
    gains = expert.balance.gains
    assert expert.balance.tracks_plan and BalanceGains().target == "plan"  # the default
    with pytest.raises(ValueError, match="planned"):
        expert.balance.apply(target, x, u.wheel_positions(), 0.3, u.dt, u.tires.fy)
    wheels = u.wheel_positions()[:, :2]
    planned = PlannedSupport(com=x[X.p_xy] + [0.01, 0.0], com_velocity=np.array([0.2, 0.0]), wheels=wheels,
                             wheel_velocities=np.zeros((4, 2)), landing=wheels + [0.05, 0.0],
                             landing_velocities=np.full((4, 2), 0.3))
    out = expert.balance.apply(target, x, u.wheel_positions(), 0.3, u.dt, u.tires.fy, planned)
    n, acc = out.balance
    last = expert.balance.last
    assert last["e_plan"] - last["e"] == pytest.approx(0.01 * n[0], abs=1e-12)  # the plan's CoM 1 cm along x
    assert last["e_dot_plan"] == pytest.approx(0.2 * n[0], abs=1e-12)  # the plan's CoM velocity, wheels at rest
    assert acc == pytest.approx(gains.kp * (last["e_plan"] - last["e"]) + gains.kd * (last["e_dot_plan"] - last["e_dot"]))
    head = out.swing_x_axis
    swing = np.array([False, True, True, False])  # LF_RH stands: RF and LH swing
    assert np.allclose(out.swing_x[swing], (wheels[swing] + [0.05, 0.0]) @ head)
    assert np.allclose(out.swing_vx[swing], np.full((2, 2), 0.3) @ head)
    assert np.all(np.isnan(out.swing_x[~swing]))
    with pytest.raises(ValueError, match="target"):
        BalanceGains(target="pendulum")
    with pytest.raises(ValueError, match="speed_ki"):
        BalanceGains(speed_ki=-1.0)


def test_the_plans_support_is_the_plan_interpolated_at_the_tick():
    """What the expert hands the balance: the plan's CoM and wheel centres between its nodes,
    their slopes, and the wheel centres the look-ahead later."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    u.set_command(0.3, 0.0)
    expert = MPCExpert(env, schedule=ModeSchedule.trot(period=1.0, t0=0.0))
    for _ in range(30):
        obs = env.step(expert.predict(obs)[0])[0]
    plan, centres = expert.mpc.plan, expert.mpc.ocp.wheel_centres
    tp = plan.times[0] + 0.013
    support = expert._planned_support(tp)
    k = plan.interval_at(tp)
    h = plan.times[k + 1] - plan.times[k]
    w0, w1 = (np.array(centres(plan.x[i]))[:2].T for i in (k, k + 1))
    assert np.allclose(support.wheels, w0 + (tp - plan.times[k]) / h * (w1 - w0), atol=1e-12)
    assert np.allclose(support.wheel_velocities, (w1 - w0) / h, atol=1e-12)
    assert np.allclose(support.com, plan.state_at(tp)[X.p_xy], atol=1e-12)
    later = np.array(centres(plan.state_at(tp + expert.balance.gains.placement_lookahead_s)))[:2].T
    assert np.abs(support.landing - later).max() < 1e-3  # the nodes' centres interpolated, not recomputed


def test_the_trots_speed_command_integrates_the_speed_error_on_two_wheels_within_its_bound():
    """The plan-carried trot's MPC command: the command plus speed_ki times the integral of the
    measured speed error over the diagonal phases, held at max_speed_boost without winding up;
    with all wheels down the command as it is; forgotten at reset."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    u = env.unwrapped
    env.reset(seed=0)
    expert = MPCExpert(env, schedule=ModeSchedule.trot(period=1.0, t0=1.0))
    gains, period = expert.balance.gains, expert.mpc_period
    x = state_from_mujoco(u.model, u.data)
    x[X.yaw] = 0.0
    x[X.v_xy] = [0.2, 0.0]  # 0.1 m/s short of the command
    assert expert._trot_speed_command(0.3, x, 0.5) == 0.3  # stance: no boost, nothing integrated
    assert expert._trot_speed_command(0.3, x, 1.2) == pytest.approx(0.3 + gains.speed_ki * 0.1 * period)
    for _ in range(1000):  # 10 s of the same error: the bound, not wind-up
        command = expert._trot_speed_command(0.3, x, 1.2)
    assert command == pytest.approx(0.3 + gains.max_speed_boost)
    x[X.v_xy] = [0.4, 0.0]  # now 0.1 m/s fast: the boost comes down at once
    assert expert._trot_speed_command(0.3, x, 1.2) < 0.3 + gains.max_speed_boost
    expert.reset()
    assert expert._trot_speed_command(0.3, x, 0.5) == 0.3 and expert._trot_speed_integral == 0.0
    with pytest.raises(ValueError, match="horizon"):
        MPCExpert(env, schedule=ModeSchedule.trot(period=1.0, t0=1.0),
                  balance_gains=BalanceGains(placement_lookahead_s=2.0))


def test_the_plan_carried_trot_says_when_a_command_is_beyond_what_it_was_measured_at():
    """Faster than 0.3 m/s the plan-carried trot tipped (0.4 m/s at 9.3 s): the expert warns once;
    the law, which trotted 0.8 m/s, does not."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    u.set_command(0.5, 0.0)
    expert = MPCExpert(env, schedule=ModeSchedule.trot(period=1.0, t0=0.0))
    with pytest.warns(UserWarning, match="stable up to 0.3 m/s"):
        expert.predict(obs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        expert.predict(obs)  # once per episode
        MPCExpert(env, schedule=ModeSchedule.trot(period=1.0, t0=0.0), balance_gains=LAW).predict(obs)
    assert not [w for w in caught if "stable up to" in str(w.message)]
