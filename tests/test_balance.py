"""The support-line balance (mpc_expert.balance) on its own: geometry and the WBC target it writes."""

import gymnasium as gym
import numpy as np

import legowheel_gym  # noqa: F401
from mpc_expert.balance import SupportLineBalance, standing_wheel_offsets
from mpc_expert.expert import MPCExpert
from mpc_expert.modes import LF_RH, RF_LH, STANCE, ModeSchedule, contact_flags
from mpc_expert.mpc import state_from_mujoco
from mpc_expert.params import vehicle_params


def test_standing_offsets_put_the_crossing_of_the_diagonals_under_the_com():
    off = standing_wheel_offsets(vehicle_params())
    assert off.shape == (4, 2)
    assert np.allclose(off.mean(axis=0), 0.0)
    # LF (0) / RH (3) and RF (1) / LH (2): each diagonal's midpoint is the CoM
    assert np.allclose(0.5 * (off[0] + off[3]), 0.0, atol=0.01)
    assert np.allclose(0.5 * (off[1] + off[2]), 0.0, atol=0.01)
    assert off[0, 0] > 0.15 and off[2, 0] < -0.15 and off[0, 1] > 0.15 and off[1, 1] < -0.15


def _expert_and_target(stance_mode):
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    u = env.unwrapped
    env.reset(seed=0)
    expert = MPCExpert(env, schedule=ModeSchedule([], [stance_mode]))
    x = state_from_mujoco(u.model, u.data)
    expert.mpc.solve(x, 0.0)
    xs, us = expert.mpc.plan.state_at(0.0), expert.mpc.plan.input_at(0.0)
    return expert, u, x, expert._wbc_target(xs, us, 0.0)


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
        out = expert.balance.apply(target, x, u.wheel_positions(), 0.3, u.dt)
        n, acc = out.balance
        legs = np.flatnonzero(stance)
        line = u.wheel_positions()[legs[1], :2] - u.wheel_positions()[legs[0], :2]
        assert abs(np.linalg.norm(n) - 1.0) < 1e-9 and abs(n @ line) < 1e-9  # the line's normal
        assert np.isfinite(acc)
        assert not out.base_horizontal and out.lateral_no_slip
        assert np.allclose(out.wheel_weights[stance], expert.balance.gains.stance_wheel_weight)
        assert np.allclose(out.wheel_weights[~stance], 1.0)
        assert np.all(np.isnan(out.swing_x[stance])) and np.all(np.isfinite(out.swing_x[~stance]))
        # standing still with a forward command: speed error integrates, the landing shift is bounded
        assert expert.balance.speed_integral > 0.0
        assert abs(expert.balance.last["shift"]) <= expert.balance.gains.max_placement
