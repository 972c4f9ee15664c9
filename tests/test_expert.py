"""MPCExpert in closed loop with the simulator (short runs)."""

import gymnasium as gym
import numpy as np
import pytest

import legowheel_gym  # noqa: F401
from legowheel_gym import robot
from mpc_expert.expert import MPCExpert
from mpc_expert.problem import X


def drive(env, expert, obs, steps, wz=None):
    """Run the expert for ``steps``; every action in range, no termination. Returns vx and trunk z
    (and appends the yaw rates to ``wz`` when given)."""
    vx, z = [], []
    for _ in range(steps):
        action, _ = expert.predict(obs, deterministic=True)
        assert action.shape == env.action_space.shape and np.all(np.abs(action) <= 1.0)
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
        vx.append(info["vx"])
        z.append(env.unwrapped.data.qpos[2])
        if wz is not None:
            wz.append(info["wz"])
    return vx, z


def test_expert_velocity_step_settles_within_5_percent():
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    u = env.unwrapped
    obs, _ = env.reset(seed=3)
    u.set_command(1.0, 0.0)
    expert = MPCExpert(env)
    vx, z = drive(env, expert, obs, 1000)  # 2 s
    # settled: the last second within 5 % of the 1 m/s step; the trunk holds its height
    assert np.all(np.abs(np.array(vx[500:]) - 1.0) < 0.05)
    assert np.ptp(z) < 0.01
    stats = expert.stats()
    assert stats["wbc_failures"] == 0
    assert stats["mpc_calls"] == pytest.approx(200, abs=1)  # 100 Hz: every fifth step
    assert stats["wbc_calls"] == 1000


@pytest.mark.parametrize("drive_mode", ["mpc", "wbc"])
def test_expert_spot_turns_at_2_5_rad_s_with_sliding_wheels(drive_mode):
    """Skid steering: Eq. (22)'s no-slip wheel speeds turn the vehicle at about half the command.
    drive="mpc" (the default): the plan slides the wheels (steady-turn reference); drive="wbc":
    the slip-adapted reference and the tire-force contacts. Both reach it and hold the trunk."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0, friction=0.6)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    u.set_command(0.0, 2.5)
    expert = MPCExpert(env, drive="auto" if drive_mode == "mpc" else drive_mode)
    assert expert.wheel_contact == "slip" and expert.drive == drive_mode  # the flat task's default: slip, mpc
    wz = []
    vx, z = drive(env, expert, obs, 1250, wz)  # 2.5 s
    assert np.all(np.abs(np.array(wz[-250:]) - 2.5) < 0.125)  # the last 0.5 s within 5 %
    assert np.all(np.abs(vx[-250:]) < 0.05)  # in place
    assert min(z) > 0.31  # the trunk (0.322 standing) does not sink
    if drive_mode == "wbc":
        assert 0.3 < expert.mpc.reference.turn_efficiency < 0.8  # Eq. (8)'s (1 - s) of a sliding turn
    assert expert.stats()["wbc_failures"] == 0


@pytest.mark.parametrize("drive_mode, pitch_error", [("mpc", 0.06), ("wbc", 0.03)])
def test_expert_climbs_the_slope_level(drive_mode, pitch_error):
    """Perception-free on the 25° ramp: the trunk pitches with the estimated ground plane and
    does not roll (the paper: within ±0.0533 rad). drive="mpc" (the default) tracks the MPC's
    plan, which pitches 0.044 rad short of the plane on the ramp (its last node too); "wbc"
    tracks the plane's attitude itself."""
    env = gym.make("LegoWheel-Slope-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    expert = MPCExpert(env, drive="auto" if drive_mode == "mpc" else drive_mode)
    assert expert.wheel_contact == "slip" and expert.mode == "velocity" and expert.drive == drive_mode
    roll, pitch = [], []
    for _ in range(2000):  # 4 s: onto the ramp and up it
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
        roll.append(info["roll"])
        pitch.append(info["pitch"])
    assert np.max(np.abs(roll)) < 0.02
    assert abs(np.mean(pitch[-250:]) + np.deg2rad(25)) < pitch_error  # nose up along the 25° incline
    assert u.data.qpos[0] > 1.5  # on the ramp (its foot at x = 1 m), climbing


def test_expert_rejects_an_unknown_wheel_contact():
    with pytest.raises(ValueError, match="wheel_contact"):
        MPCExpert(gym.make("LegoWheel-Flat-v0"), wheel_contact="sticky")
    with pytest.raises(ValueError, match="trajectory mode"):
        MPCExpert(gym.make("LegoWheel-Trench-v0"), wheel_contact="slip")


def test_expert_in_pd_mode_at_50_hz_tracks_speed():
    env = gym.make("LegoWheel-Flat-v0", control_mode="pd", control_freq=50, obs_noise=0.0)
    u = env.unwrapped
    obs, _ = env.reset(seed=1)
    u.set_command(1.0, 0.0)
    expert = MPCExpert(env)
    assert not expert.degraded
    vx, z = drive(env, expert, obs, 100)  # 2 s
    assert np.all(np.abs(np.array(vx[50:]) - 1.0) < 0.05)
    assert np.ptp(z) < 0.02
    assert expert.pd_targets == 800 and expert.stats()["pd_clipped_fraction"] < 0.01  # the WBC's torques, unclipped


def test_expert_needs_a_legowheel_env():
    with pytest.raises(TypeError, match="LegoWheel"):
        MPCExpert(gym.make("Ant-v5"))
    with pytest.raises(ValueError, match="HAA"):
        MPCExpert(gym.make("LegoWheel-Flat-v0", vehicle="haa"))


def test_expert_trots_on_diagonal_pairs_with_the_balance_task():
    """Trot (diagonal pairs, 1 s period, 0.3 m/s): two seconds of trotting (four swings) without
    tipping or a failed QP, the swing wheels near their 0.1 m apex, the trunk within 0.02 rad of
    level, near the commanded speed, and the WBC delivering the
    balance task's acceleration. (A QP object shared by both diagonals, warm-started from the
    other one's solution, declared feasible QPs primal infeasible from t = 1.7 s; the WBC retries
    those with a fresh object.)"""
    from mpc_expert.modes import ModeSchedule

    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0, friction=0.5)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    u.set_command(0.3, 0.0)
    expert = MPCExpert(env, schedule=ModeSchedule.trot(period=1.0, t0=1.0, swing_height=0.1))
    assert expert.wheel_contact == "rolling" and expert.balance is not None  # picked by "auto"
    lifted, tilt, vx, planned, requested = 0.0, 0.0, [], [], []
    for k in range(1500):
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
        lifted = max(lifted, float(u.wheel_positions()[:, 2].max()))
        tilt = max(tilt, abs(info["roll"]), abs(info["pitch"]))
        vx.append(info["vx"])
        if k >= 500 and expert.balance.last:
            planned.append(expert.wbc.last_balance[0])
            requested.append(expert.wbc.last_balance[1])
    assert expert.wbc.failures == 0
    assert expert.stats()["balance_ticks"] == 1000  # every tick of the two seconds on two wheels
    assert lifted > 0.075 + 0.08  # the swing wheels reach most of the 0.1 m apex
    assert tilt < 0.02  # 0.012 measured; 0.028 with the base task at weight 1 (BalanceGains.base_weight)
    assert abs(np.mean(vx[1000:]) - 0.3) < 0.1
    planned, requested = np.array(planned), np.array(requested)
    assert np.std(requested) > 0.05  # the task does ask for something
    assert np.median(np.abs(planned - requested)) < 0.2 * np.median(np.abs(requested))


def test_expert_turns_while_trotting_with_the_support_line_law():
    """0.3 m/s and 0.5 rad/s while trotting with BalanceGains(target="law"): on two wheels the
    tires' lateral forces are taken as they come (the wheels may slide), so the diagonal pair can
    yaw. The plan-carried trot (the default) says that it does not turn."""
    from mpc_expert.balance import BalanceGains
    from mpc_expert.modes import ModeSchedule

    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0, friction=0.5)
    u = env.unwrapped
    obs, _ = env.reset(seed=1)
    u.set_command(0.3, 0.5)
    on_plan = MPCExpert(env, schedule=ModeSchedule.trot(period=1.0, t0=0.0, swing_height=0.1))
    with pytest.warns(UserWarning, match="target='law'"):
        on_plan.predict(obs)
    expert = MPCExpert(env, schedule=ModeSchedule.trot(period=1.0, t0=1.0, swing_height=0.1),
                       balance_gains=BalanceGains(target="law"))
    yaw0 = u.roll_pitch_yaw()[2]
    wz, tilt = [], 0.0
    for _ in range(1500):
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
        wz.append(info["wz"])
        tilt = max(tilt, abs(info["roll"]), abs(info["pitch"]))
    assert expert.wbc.failures == 0 and tilt < 0.05
    assert abs(np.mean(wz[1000:]) - 0.5) < 0.05  # the last second, trotting
    assert u.roll_pitch_yaw()[2] - yaw0 > 0.7  # over the two seconds of trotting (four wheels rolling do not yaw)


def _trot(plan, seconds=2.5):
    """Max |roll| and |pitch| of a trot at 0.3 m/s (trotting from 1 s), whether and when it tipped."""
    from mpc_expert.modes import ModeSchedule

    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0, friction=0.5)
    u = env.unwrapped
    obs, _ = env.reset(seed=2)
    u.set_command(0.3, 0.0)
    expert = MPCExpert(env, schedule=ModeSchedule.trot(period=1.0, t0=1.0, swing_height=0.1), plan=plan)
    roll = pitch = 0.0
    for _ in range(int(seconds * 500)):
        obs, _, terminated, _, info = env.step(expert.predict(obs)[0])
        roll, pitch = max(roll, abs(info["roll"])), max(pitch, abs(info["pitch"]))
        if terminated:
            break
    return {"terminated": bool(terminated), "simulated_s": u.time_s, "max_abs_roll_rad": roll,
            "max_abs_pitch_rad": pitch}


def test_the_mpcs_plan_carries_the_trot():
    """The ablation (scripts/ablate_mpc.py): the trot's balance tracks the MPC plan's lean and
    landing wheels, so with a frozen plan (measured state, gravity shared) nothing places the
    landing pair and the vehicle tips within the first two swings."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("ablate_mpc", Path(__file__).parents[1] / "scripts" / "ablate_mpc.py")
    ablate = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ablate)
    planned, frozen = _trot("mpc"), _trot("frozen")
    assert not planned["terminated"] and planned["max_abs_roll_rad"] < 0.02 and planned["max_abs_pitch_rad"] < 0.02
    assert frozen["terminated"] and frozen["simulated_s"] < 2.5  # 1.85-2.07 s measured on seeds 0, 1, 10, 11
    assert ablate.degraded("trot", planned, frozen)


def test_balance_needs_velocity_mode_on_flat_ground_with_rolling_wheels():
    from mpc_expert.modes import ModeSchedule

    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500)
    env.reset(seed=0)
    trot = ModeSchedule.trot(period=1.0, t0=1.0)
    with pytest.raises(ValueError, match="balance=True"):
        MPCExpert(env, schedule=trot, wheel_contact="slip", balance=True)
    assert MPCExpert(env, schedule=trot, balance=False).balance is None
    assert MPCExpert(env).balance is None and MPCExpert(env).wheel_contact == "slip"  # all-stance driving
    trench = gym.make("LegoWheel-Trench-v0", control_mode="torque", control_freq=500)
    trench.reset(seed=0)
    with pytest.raises(ValueError, match="balance=True"):
        MPCExpert(trench, balance=True)


def test_a_lifting_schedule_is_refused_in_trajectory_mode():
    from mpc_expert.modes import ModeSchedule

    trench = gym.make("LegoWheel-Trench-v0", control_mode="torque", control_freq=500)
    trench.reset(seed=0)
    with pytest.raises(ValueError, match="velocity mode"):
        MPCExpert(trench, schedule=ModeSchedule.trot(period=1.0, t0=1.0))


def _spot_turn(plan, drive_mode, steps=750):
    """Mean yaw rate over the last 0.5 s of a 1.5 s spot turn at 2.5 rad/s, whether it tipped, the expert."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0, friction=0.6)
    u = env.unwrapped
    obs, _ = env.reset(seed=1)
    u.set_command(0.0, 2.5)
    expert = MPCExpert(env, plan=plan, drive=drive_mode)
    rates, terminated = [], False
    for _ in range(steps):
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        rates.append(info["wz"])
        if terminated:
            break
    return float(np.mean(rates[-250:])), terminated, expert


def test_with_the_wbc_tracking_the_plan_a_frozen_plan_does_not_turn():
    """The ablation (scripts/ablate_mpc.py): with drive="mpc" the WBC tracks the MPC's plan, so
    the spot turn is the plan's; with a frozen plan (measured state, gravity shared) the vehicle
    does not turn, and tips (nothing holds it: the equal shares do not match its CoM)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("ablate_mpc", Path(__file__).parents[1] / "scripts" / "ablate_mpc.py")
    ablate = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ablate)
    turning, tipped, expert = _spot_turn("mpc", "mpc")
    assert expert.mpc.ocp.tire_model == "saturating"
    assert turning > 1.5 and not tipped
    frozen, frozen_tipped, frozen_expert = _spot_turn("frozen", "mpc")
    assert frozen_tipped or abs(frozen) < 0.3
    stats = frozen_expert.stats()
    assert stats["mpc_status"] == {"frozen": stats["mpc_calls"] + stats["reset_solves"]}
    assert ablate.degraded("spot_turn", {"command_rad_s": 2.5, "terminated": False},
                           {"terminated": frozen_tipped, "mean_yaw_rate_last_5s_rad_s": frozen})


def test_a_plan_frozen_for_the_crossing_drives_the_approach_with_the_mpc():
    """Trajectory mode's ablation arm: the MPC solves on the way to the terrain and is frozen
    only while the terrain plan is tracked (here with the WBC tracking the offline plan itself,
    which crosses without the MPC, so that the arm's whole episode can be followed)."""
    env = gym.make("LegoWheel-Trench-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    obs, _ = env.reset(seed=0)
    expert = MPCExpert(env, plan="frozen_crossing", track_plan_in_wbc=True)
    phases = []
    for _ in range(1250):  # 2.5 s: the hand-over comes at about 1.6 s
        frozen_before = expert.mpc.status_counts["frozen"]
        action, _ = expert.predict(obs)
        phases.append(expert.phase)  # the phase this call ran in (predict hands over before it plans)
        obs, _, terminated, _, _ = env.step(action)
        assert not terminated
        if phases[-1] == "approach":
            assert expert.mpc.status_counts["frozen"] == frozen_before
    assert "approach" in phases and phases[-1] == "plan"
    counts = expert.mpc.status_counts
    assert counts["frozen"] > 50 and sum(v for k, v in counts.items() if k != "frozen") > 50
    while expert.phase == "plan":  # on to the plan's end: the MPC solves again, from a cold start
        action, _ = expert.predict(obs)
        obs, _, terminated, _, _ = env.step(action)
        assert not terminated
    frozen, solved = counts["frozen"], sum(counts.values()) - counts["frozen"]
    for _ in range(100):
        action, _ = expert.predict(obs)
        obs, _, terminated, _, _ = env.step(action)
        assert not terminated
    assert expert.phase == "velocity" and counts["frozen"] == frozen
    assert sum(counts.values()) - counts["frozen"] >= solved + 19  # 100 steps at 500 Hz: 20 MPC calls
    assert expert.mpc.plan.status != "frozen" and np.isfinite(expert.mpc.plan.cost)
    with pytest.raises(ValueError, match="frozen_crossing"):
        MPCExpert(gym.make("LegoWheel-Flat-v0"), plan="frozen_crossing")


def test_bad_plan_and_drive_options_are_refused():
    env = gym.make("LegoWheel-Flat-v0")
    with pytest.raises(ValueError, match="plan must be"):
        MPCExpert(env, plan="idle")
    with pytest.raises(ValueError, match="drive must be"):
        MPCExpert(env, drive="autopilot")
    with pytest.raises(ValueError, match="drive='mpc'"):
        MPCExpert(env, drive="mpc", wheel_contact="rolling")


def test_the_mpc_drives_a_speed_step_and_a_skid_steer_turn():
    """drive="mpc": the WBC tracks the MPC's plan (no reference or slip integrator of its own);
    1 m/s straight, then 0.5 m/s at 1.5 rad/s, each within 5 % after settling, the trunk level."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    u = env.unwrapped
    obs, _ = env.reset(seed=4)
    expert = MPCExpert(env, drive="mpc")
    log = []
    for k in range(2750):  # 5.5 s
        t = k / 500
        u.set_command(*((1.0, 0.0) if t < 2.5 else (0.5, 1.5)))
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
        log.append((t, info["vx"], info["wz"], info["roll"], u.data.qpos[2]))
    t, vx, wz, roll, z = np.array(log).T
    straight, turning = (t > 1.5) & (t < 2.5), t > 4.5
    assert np.all(np.abs(vx[straight] - 1.0) < 0.05)
    assert np.all(np.abs(vx[turning] - 0.5) < 0.05) and np.all(np.abs(wz[turning] - 1.5) < 0.075)
    assert np.max(np.abs(roll)) < 0.05 and np.ptp(z) < 0.02
    assert expert.stats()["wbc_failures"] == 0


def test_the_mpc_plans_with_the_environments_friction():
    """drive="mpc" plans with the environment's tire (mu = 0.2 here): it accelerates to 1 m/s and
    the wheels settle at the rolling speed (planned with mu = 0.5 they still spun at 53 rad/s,
    4x the rolling speed, after 2 s, and the speed had overshot to 1.6 m/s)."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0, friction=0.2)
    u = env.unwrapped
    obs, _ = env.reset(seed=0)
    expert = MPCExpert(env, drive="mpc")
    assert expert.mpc.ocp.tire.mu == pytest.approx(0.2)
    u.set_command(1.0, 0.0)
    vx, spin = [], []
    for _ in range(1250):  # 2.5 s
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
        vx.append(info["vx"])
        spin.append(np.max(np.abs(u.data.qvel[u.wheel_dadr])))
    rolling = 1.0 / u.info.wheel_radius_m
    assert np.all(np.abs(np.array(vx[-250:]) - 1.0) < 0.05) and max(vx) < 1.1
    assert max(spin[-250:]) < 1.05 * rolling and max(spin) < 2 * rolling


def test_the_public_names_import_from_the_package():
    import mpc_expert
    from mpc_expert import MPCExpert as Exported

    assert Exported is MPCExpert
    for name in mpc_expert.__all__:
        assert getattr(mpc_expert, name).__doc__
    with pytest.raises(AttributeError, match="no attribute"):
        mpc_expert.NoSuchThing  # noqa: B018


def test_reset_makes_the_first_plan_and_predict_uses_it_only_for_the_same_state():
    """The first MPC call (its cold start) happens at reset; the first predict() reuses that plan
    when the environment has not moved, and plans afresh when it has (expert reset before env reset)."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    obs, _ = env.reset(seed=0)
    expert = MPCExpert(env)
    assert expert.stats()["reset_solves"] == 1 and expert.stats()["mpc_calls"] == 0
    plan = expert.mpc.plan
    expert.predict(obs)
    assert expert.stats()["mpc_calls"] == 0 and expert.mpc.plan is plan
    expert.reset()
    obs, _ = env.reset(seed=1)  # the other order: the plan made at reset is stale
    expert.predict(obs)
    assert expert.stats()["reset_solves"] == 3 and expert.mpc.plan is not plan
    # a command set after the reset: planned afresh for it
    expert.reset()
    plan = expert.mpc.plan
    env.unwrapped.set_command(1.0, 0.5)
    expert.predict(obs)
    assert expert.mpc.plan is not plan and expert.stats()["reset_solves"] == 5
    np.testing.assert_allclose(expert.mpc.plan.x[0, X.p], env.unwrapped.data.subtree_com[env.unwrapped.trunk_id])


def test_construction_loads_the_torque_paths_kernels_without_touching_the_experts_parts(monkeypatch):
    """The expert runs its torque path once at construction on throwaway copies of the WBC, the
    anti-slip and the observer (loading their compiled kernels outside predict()): its own parts
    have not solved or estimated anything, and its actions are those of an expert built without
    that run, bit for bit."""
    def actions(expert, env, obs, steps=50):
        out = []
        for _ in range(steps):
            action, _ = expert.predict(obs)
            out.append(action)
            obs, *_ = env.step(action)
        return np.array(out)

    env = gym.make("LegoWheel-Trench-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    obs, _ = env.reset(seed=0)
    parts, torques = [], MPCExpert._torques

    def spy(self, q, v, target, x_now, t, wbc, anti_slip, observer):
        parts.append((wbc, anti_slip, observer))
        return torques(self, q, v, target, x_now, t, wbc, anti_slip, observer)

    monkeypatch.setattr(MPCExpert, "_torques", spy)
    expert = MPCExpert(env)
    assert len(parts) == 2 and parts[0][0].solves == 2 and parts[0][2].updates == 1  # the observer's kernel ran
    for wbc, anti_slip, observer in parts:
        assert wbc is not expert.wbc and anti_slip not in (None, expert.anti_slip)
        assert observer not in (None, expert.torque_observer)
    assert expert.wbc.solves == 0 and expert.torque_observer.updates == 0 and expert.anti_slip.active_ticks == 0
    loaded = actions(expert, env, obs)
    obs, _ = env.reset(seed=0)
    monkeypatch.setattr(MPCExpert, "_load_kernels", lambda self: None)
    np.testing.assert_array_equal(actions(MPCExpert(env), env, obs), loaded)


def test_trajectory_mode_prepares_the_episode_heading_at_reset():
    from mpc_expert.planner import cached_plan

    env = gym.make("LegoWheel-Trench-v0", control_mode="torque", control_freq=500)
    env.reset(seed=2)
    expert = MPCExpert(env)
    yaw = float(env.unwrapped.roll_pitch_yaw()[2])
    assert abs(yaw) > 0.005  # the start heading is jittered
    assert cached_plan(env.unwrapped.terrain, expert.plan_options, yaw=yaw) is not None


def _pitch_under_a_steady_knee_torque(angular_feedforward: bool, plan: str = "mpc") -> float:
    """Standing on rolling wheels (the trench and stairs approach: the WBC tracks the MPC's
    plan, which starts at the measured state), a steady 2 N m on the LF knee from t = 1 s; the
    trunk's pitch at t = 3 s."""
    import mujoco

    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    u.set_command(0.0, 0.0)
    expert = MPCExpert(env, wheel_contact="rolling", drive="wbc", plan=plan, angular_feedforward=angular_feedforward)
    knee = u.model.jnt_dofadr[mujoco.mj_name2id(u.model, mujoco.mjtObj.mjOBJ_JOINT, "LF_KFE")]
    for k in range(1500):
        if k == 500:
            u.data.qfrc_applied[knee] = 2.0  # held: the environment writes it only with motor_disturbance on
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
    return float(robot.euler_zyx(u.data.xmat[u.trunk_id].reshape(3, 3))[1])


def test_the_plans_angular_acceleration_is_what_holds_the_trunk_against_a_disturbance():
    """The ablation of the WBC's angular feed-forward: the slope of the MPC plan's angular
    velocity carries the plan's corrective wrench to the WBC. With it the trunk pitches about
    0.12 rad under the steady knee torque; with a zero target about 0.33 rad; with a frozen plan
    (constant angular velocity: no correction in it) as much as with a zero target."""
    with_ff = abs(_pitch_under_a_steady_knee_torque(True))
    without = abs(_pitch_under_a_steady_knee_torque(False))
    frozen = abs(_pitch_under_a_steady_knee_torque(True, plan="frozen"))
    assert with_ff < 0.2 and without > 2 * with_ff
    assert frozen > 2 * with_ff


def _rise_time_of_a_speed_step(ramp_lead: float | None) -> float:
    """drive="mpc", a 0.8 m/s step at t = 0.5 s (Fig. 9): seconds until 90 % of it."""
    env = gym.make("LegoWheel-Flat-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    expert = MPCExpert(env, drive="mpc", ramp_lead=ramp_lead)
    for k in range(750):
        t = k / 500
        u.set_command(0.8 if t >= 0.5 else 0.0, 0.0)
        action, _ = expert.predict(obs)
        obs, _, terminated, _, info = env.step(action)
        assert not terminated
        if t >= 0.5 and info["vx"] >= 0.72:
            return t + u.dt - 0.5
    return float("inf")


def test_holding_the_ramp_near_the_body_makes_the_speed_step_fast():
    """The ablation of ``ramp_lead``: with the reference's ramp held 0.05 m/s ahead of the body
    the step reaches 90 % in about 0.22 s; on its own clock the ramp ends (after 0.16 s) while
    the body lags, the reference's forces drop to the cruise's, and the step takes about 0.31 s."""
    held = _rise_time_of_a_speed_step(0.05)
    free = _rise_time_of_a_speed_step(None)
    assert held < 0.24 and free > held + 0.05


def test_the_mpc_carries_the_crossing():
    """The ablation of trajectory mode's default: with the MPC's plan frozen while the terrain
    plan is tracked (the measured state at every node, gravity shared by the stance wheels), the
    WBC, which tracks the MPC, cannot cross the trench; the full expert does
    (``docs/ablation.md``)."""
    env = gym.make("LegoWheel-Trench-v0", control_mode="torque", control_freq=500, obs_noise=0.0)
    results = {}
    for plan in ("mpc", "frozen_crossing"):
        obs, _ = env.reset(seed=0)
        expert = MPCExpert(env, plan=plan)
        info, done = {}, False
        while not done:
            action, _ = expert.predict(obs)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated or bool(info.get("success"))
        results[plan] = info
    assert results["mpc"].get("success")
    frozen = results["frozen_crossing"]
    assert not frozen.get("success") and (frozen.get("body_contact") or frozen.get("tipped"))


def test_trajectory_mode_tracks_the_mpc_under_500_hz_torque_control_and_the_plan_where_torques_are_held():
    expected = {("torque", 500): False, ("pd", 100): True, ("torque", 100): True}
    for (control_mode, freq), tracks_plan in expected.items():
        env = gym.make("LegoWheel-Trench-v0", control_mode=control_mode, control_freq=freq)
        env.reset(seed=0)
        expert = MPCExpert(env)
        assert expert.track_plan_in_wbc is tracks_plan
        # tracking the MPC, the MPC holds each wheel on its path; tracking the plan, the paper's OCP
        assert (expert.mpc.ocp.wheel_position_time_constant is None) is tracks_plan
        env.close()
    env = gym.make("LegoWheel-Trench-v0", control_mode="pd", control_freq=100)
    env.reset(seed=0)
    forced = MPCExpert(env, track_plan_in_wbc=False)  # the setting overrides the rule, OCP included
    assert forced.track_plan_in_wbc is False and forced.mpc.ocp.wheel_position_time_constant == 0.1
    env.close()
