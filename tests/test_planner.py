"""Trajectory mode: the trench/stairs planner, its feasibility checks, and the expert's hand-over."""

import re

import gymnasium as gym
import numpy as np
import pytest

import legowheel_gym  # noqa: F401  (registers the environments)
from legowheel_gym.terrain import Flat, Stairs, Trench
from mpc_expert.modes import contact_flags
from mpc_expert.params import vehicle_params
from mpc_expert.planner import (PlanInfeasible, PlanOptions, PlanReference, footholds, plan_crossing,
                                plan_for_terrain)
from mpc_expert.body_nlp import support_margins
from mpc_expert.problem import WHEEL_REF_HEIGHTS, WHEEL_REF_POSITIONS, U, X, LegoWheelOCP


@pytest.fixture(scope="module")
def trench_plan():
    return plan_for_terrain(Trench())  # the expert's plan of the default trench, shared through the cache


def test_footholds_leave_out_the_trench_floor_and_keep_margins():
    P, o = vehicle_params(), PlanOptions()
    t = Trench()
    holds = footholds(t, P, o, -1.0, 3.0)
    assert len(holds) == 2  # near side and far side; the 0.15 m floor is too short for a wheel
    assert holds[0].x1 == pytest.approx(t.start_x_m - o.edge_margin_m, abs=2e-3)
    assert holds[1].x0 == pytest.approx(t.start_x_m + t.length_m + o.edge_margin_m, abs=2e-3)
    s = Stairs()
    treads = footholds(s, P, o, -1.0, s.landing_start_x + 1.0)
    # before a riser the wheel keeps a radius plus the margin from the face
    assert treads[0].x1 == pytest.approx(s.start_x_m - P.wheel_radius - o.edge_margin_m, abs=2e-3)
    assert [f.height for f in treads] == pytest.approx([k * s.rise_m for k in range(s.num_steps + 1)])


def test_trench_plan_steps_each_wheel_over_once_and_passes_its_checks(trench_plan):
    plan = trench_plan
    lifted = [m for m in plan.schedule.modes if m != 15]
    # one single-wheel swing per leg, front pair first
    assert [next(i for i, f in enumerate(contact_flags(m)) if not f) for m in lifted] == [0, 1, 2, 3]
    assert plan.checks["min_support_margin_m"] >= plan.options.min_support_margin_m
    assert plan.checks["joint_limit_margin_rad"] >= 0
    t = Trench()
    far = t.start_x_m + t.length_m
    assert np.all(plan.wheels[-1, 0] > far)  # every wheel ends past the trench
    # no wheel in contact is ever over the trench
    over = (plan.wheels[:, 0] > t.start_x_m) & (plan.wheels[:, 0] < far)
    assert not np.any(over & (plan.stance > 0))


def test_dynamics_nlp_certifies_the_plan_and_rejects_a_too_fast_one(trench_plan):
    c = trench_plan.checks
    assert c["nlp_max_violation"] < trench_plan.options.nlp_tolerance
    assert c["nlp_min_inequality"] > -trench_plan.options.nlp_inequality_tolerance
    n = len(trench_plan.nlp.u)
    assert trench_plan.nlp.x.shape == (n + 1, 24)
    assert c["nlp_certified"] and c["nlp_problem"] is None
    # braking at 8 m/s^2 on mu = 0.5 cannot be done: the NLP says so, and why (the sequencer's
    # body: the body NLP smooths the CoM's braking to 7.8 m/s^2)
    fast = PlanOptions(accel=8.0, speed=1.0, optimise_body=False)
    refused = plan_crossing(Trench(), options=fast)
    problem = refused.checks["nlp_problem"]
    assert not refused.checks["nlp_certified"] and re.search(r"violat\w+ .*\d", problem)
    assert refused.kinematic_x_ref is None and not refused.checks["nlp_adopted"]  # never the plan
    with pytest.raises(PlanInfeasible, match=re.escape(problem)):  # the same reason, raised
        plan_crossing(Trench(), options=PlanOptions(accel=8.0, speed=1.0, optimise_body=False,
                                                    require_dynamics_certificate=True))


def test_plan_states_agree_with_the_mpc_kinematics(trench_plan):
    ocp = LegoWheelOCP(num_nodes=2)
    tolerance = trench_plan.options.nlp_wheel_path_tolerance_m
    for k in range(0, len(trench_plan.times), 37):
        # stage 2's body puts the wheels on the sequencer's paths exactly, the NLP's within its tolerance
        centres = np.asarray(ocp.wheel_centres(trench_plan.kinematic_x_ref[k]))
        np.testing.assert_allclose(centres, trench_plan.wheel_paths[k], atol=1e-6)
        centres = np.asarray(ocp.wheel_centres(trench_plan.x_ref[k]))
        np.testing.assert_allclose(centres, trench_plan.wheel_paths[k], atol=tolerance)


def test_the_dynamics_nlps_solution_is_the_plan(trench_plan):
    """The plan the MPC tracks is the NLP's: its states follow the MPC's dynamics under its own
    inputs, and its forces are chosen, not the static loads: the tires push and brake and the
    loads shift as the body accelerates."""
    plan, sol = trench_plan, trench_plan.nlp
    np.testing.assert_array_equal(plan.x_ref[:len(sol.x)], sol.x)
    np.testing.assert_allclose(plan.u_ref[:len(sol.u)], sol.u, atol=1e-12)  # swing forces: exactly 0
    ocp = LegoWheelOCP(num_nodes=2, tire_model="linear", compile=False)
    dt = plan.options.nlp_dt
    assert dt == plan.options.dt  # the NLP's nodes are the plan's
    nodes = range(0, len(sol.u), 23)
    step = np.array([plan.x_ref[k] + dt * np.asarray(ocp.xdot(plan.x_ref[k], plan.u_ref[k])).ravel() for k in nodes])
    np.testing.assert_allclose(step, plan.x_ref[[k + 1 for k in nodes]], atol=1e-5)  # explicit Euler, the MPC's
    loads_shift = np.abs(plan.u_ref[:, U.lam_z] - plan.kinematic_u_ref[:, U.lam_z]).max()
    assert loads_shift > 5.0  # N
    assert np.abs(plan.u_ref[:, U.lam_x]).max() > 1.0  # N: drive and brake forces from the tires
    assert plan.checks["nlp_adopted"]
    # with plan_from_nlp=False the NLP only certifies, and stage 2's body is the plan
    kinematic = plan_crossing(Trench(), options=PlanOptions(plan_from_nlp=False, nlp_iterations=2))
    assert kinematic.kinematic_x_ref is None and not kinematic.checks["nlp_adopted"]
    np.testing.assert_allclose(kinematic.x_ref, plan.kinematic_x_ref, atol=1e-9)


def test_the_nlps_plan_is_resampled_onto_the_plans_nodes():
    """At 40 ms NLP nodes under the plan's 20 ms ones: the states interpolate, each input holds
    over its NLP interval, and a wheel in swing at a plan node carries no force."""
    plan = plan_crossing(Trench(), options=PlanOptions(nlp_dt=0.04))
    assert plan.checks["nlp_adopted"]
    sol = plan.nlp
    np.testing.assert_allclose(plan.x_ref[::2][:len(sol.x)], sol.x, atol=1e-12)  # every other node is the NLP's
    np.testing.assert_allclose(plan.x_ref[1:2 * len(sol.u):2], 0.5 * (sol.x[:-1] + sol.x[1:]), atol=1e-9)  # midpoints
    held = plan.u_ref[:2 * len(sol.u)].reshape(len(sol.u), 2, -1)  # both plan nodes of each NLP interval
    both_stance = np.all(plan.stance[:2 * len(sol.u)].reshape(len(sol.u), 2, 4) > 0, axis=(1, 2))
    np.testing.assert_allclose(held[both_stance, 0], sol.u[both_stance], atol=1e-12)
    np.testing.assert_allclose(held[both_stance, 1], sol.u[both_stance], atol=1e-12)
    swing = np.repeat(plan.stance == 0, 3, axis=1)
    assert swing.any() and np.all(plan.u_ref[:, U.lam][swing] == 0.0)


def test_an_nlp_plan_that_fails_a_check_leaves_stage_2s_plan_or_raises():
    """The NLP's CoM is a little nearer a support edge than stage 2's: with the least margin
    asked between the two, the NLP's plan fails the support check on its own wheels, and stage
    2's plan (which passes it) stays; with require_dynamics_certificate the planner refuses."""
    base = plan_for_terrain(Trench())
    stage2 = support_margins(base.wheel_paths[:, :2], base.stance, base.kinematic_x_ref[:, X.p_xy]).min()
    nlp = base.checks["min_support_margin_m"]
    assert nlp < stage2
    between = PlanOptions(min_support_margin_m=0.5 * (nlp + stage2))
    kept = plan_crossing(Trench(), options=between)
    assert kept.checks["nlp_certified"] and not kept.checks["nlp_adopted"]
    assert "support polygon" in kept.checks["nlp_adoption_problem"] and kept.kinematic_x_ref is None
    np.testing.assert_allclose(kept.x_ref, base.kinematic_x_ref, atol=1e-9)
    assert kept.checks["min_support_margin_m"] == pytest.approx(stage2)
    with pytest.raises(PlanInfeasible, match="the dynamics NLP's plan fails a check"):
        plan_crossing(Trench(), options=PlanOptions(min_support_margin_m=0.5 * (nlp + stage2),
                                                    require_dynamics_certificate=True))


def test_planned_wheel_speeds_roll_the_stance_wheels_without_slip(trench_plan):
    # the wheel joint's speed is the rolling speed less the trunk's and the leg's pitch rates: the
    # contact point of every stance wheel then stands still in the MPC's tire model
    ocp = LegoWheelOCP(num_nodes=2, tire_model="linear", compile=False)
    x, u = trench_plan.kinematic_x_ref, trench_plan.kinematic_u_ref  # stage 2's: no force, no slip
    slip = np.array([np.asarray(ocp.slip_velocities(x[k], u[k, U.uj], [0.0, 0.0, 1.0]))[1] for k in range(len(x))])
    stance = trench_plan.stance > 0
    assert np.abs(slip[stance]).max() < 2e-3  # m/s, finite differences of the planned paths
    legs = u[:, U.uj][:, 0::2] + u[:, U.uj][:, 1::2]
    assert np.abs(legs[stance]).max() > 1.0  # the legs do pitch while rolling (so the test is not void)


def test_wheel_position_rows_hold_the_planned_wheel_paths(trench_plan):
    ocp = LegoWheelOCP(num_nodes=2, tire_model="linear", wheel_position_time_constant=0.1, compile=False)
    assert ocp.n_wheel_ref == WHEEL_REF_POSITIONS
    ref = PlanReference(trench_plan, t0=0.0)
    times = trench_plan.times[::50]
    x, u = ref(times, None, None)
    wheel_ref = np.zeros((len(times), ocp.n_wheel_ref))
    wheel_ref[:, :WHEEL_REF_HEIGHTS] = ref.wheel_heights(times, 0.04)
    wheel_ref[:, WHEEL_REF_HEIGHTS:] = ref.wheel_positions(times)
    rows = [ocp.n_eq_leg * i + ocp.n_eq_leg - 1 for i in range(4)]  # the position row ends each leg's block
    on_plan = np.array([np.asarray(ocp.node_single(x[k], u[k], wheel_ref[k])[3]).ravel()[rows] for k in range(len(x))])
    assert np.abs(on_plan).max() < 2e-3  # m/s: the plan's own wheel paths meet the rows
    shifted = x.copy()
    shifted[:, X.p_x] += 0.01  # the whole vehicle 1 cm ahead of the plan along its heading (+x)
    off = np.array([np.asarray(ocp.node_single(shifted[k], u[k], wheel_ref[k])[3]).ravel()[rows] for k in range(len(x))])
    np.testing.assert_allclose(off - on_plan, 0.01 / 0.1, rtol=1e-3)  # Baumgarte: error / time constant
    assert ocp.active_rows(np.ones(4), positions=True).size == ocp.active_rows(np.ones(4)).size + 4
    with pytest.raises(ValueError, match="wheel_position_time_constant"):
        LegoWheelOCP(num_nodes=2, compile=False).active_rows(np.ones(4), positions=True)
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ValueError, match="wheel_position_time_constant"):
            LegoWheelOCP(num_nodes=2, wheel_position_time_constant=bad, compile=False)


def test_body_nlp_moves_the_trunk_not_the_wheels_and_holds_three_cm_of_support():
    P = vehicle_params()
    sequencer = plan_crossing(Trench(), options=PlanOptions(optimise=False, optimise_body=False))
    optimised = plan_crossing(Trench(), options=PlanOptions(optimise=False))
    # the wheels (the MPC's kinematics of the plan's states) are on the sequencer's paths to 1e-6...
    for plan in (sequencer, optimised):
        np.testing.assert_allclose(plan.wheels, plan.wheel_paths, atol=1e-6)
    np.testing.assert_allclose(optimised.wheel_paths, sequencer.wheel_paths, atol=1e-12)
    # ...the trunk is not: the NLP moved the CoM, and the support margin is its doing
    assert np.abs(optimised.x_ref[:, X.p_xy] - sequencer.x_ref[:, X.p_xy]).max() > 0.01
    three = optimised.stance.sum(axis=1) == 3
    assert optimised.zmp_support_margin(P)[three].min() >= 0.03
    assert optimised.support_margin()[three].min() >= 0.03
    assert sequencer.support_margin()[three].min() < 0.02
    assert optimised.checks["body_nlp_status"] == "Solve_Succeeded"
    # the static loads carry the weight with no moment about the CoM, pushing only, on stance wheels only
    u = optimised.u_ref
    np.testing.assert_allclose(u[:, U.lam_z].sum(axis=1), -P.total_mass * P.gravity[2], rtol=1e-9)
    arms = optimised.wheels[:, :2] - optimised.x_ref[:, X.p_xy, None]
    np.testing.assert_allclose((arms * u[:, None, U.lam_z]).sum(axis=2), 0.0, atol=1e-6)
    assert np.all(u[:, U.lam_z][optimised.stance > 0] > 0) and np.all(u[:, U.lam_z][optimised.stance == 0] == 0)


def test_yawed_start_is_planned_per_wheel():
    plan = plan_crossing(Trench(), options=PlanOptions(optimise=False), yaw=0.05)
    assert plan.x_ref[0, X.yaw] == pytest.approx(0.05)
    # with a yaw the front wheels meet the edge at different distances along the heading: each
    # stops at its own, the edge margin short of the edge in the world
    stop = int(np.argmax(plan.stance[:, 0] == 0))  # first LF lift
    x_edge = Trench().start_x_m
    assert plan.wheels[stop, 0, :2] == pytest.approx(x_edge - plan.options.edge_margin_m, abs=3e-3)


def test_terrains_the_planner_cannot_handle_fail_with_a_reason():
    with pytest.raises(PlanInfeasible, match="no edge"):
        plan_crossing(Flat())
    with pytest.raises(PlanInfeasible, match="wheelbase"):
        plan_crossing(Stairs(run_m=0.15))
    # the body NLP's refusal names the constraint its last iterate violates most (which one
    # depends on the solver's path: a joint limit here)
    with pytest.raises(PlanInfeasible, match=r"(joint \d \((HFE|KFE) of leg \d\) past its (upper|lower) limit|"
                                             r"leg \d past its reach) by .* at t = .*longest step"):
        plan_crossing(Trench(length_m=0.30), options=PlanOptions(optimise=False))



def test_planner_defaults_follow_the_kind_of_terrain_not_its_name():
    from types import SimpleNamespace

    assert PlanOptions.for_terrain(SimpleNamespace(name="steps", climbs=True)) == PlanOptions.for_terrain(Stairs())
    assert PlanOptions.for_terrain(Stairs()).step_hip_height_m == 0.21
    assert PlanOptions.for_terrain(Trench()) == PlanOptions()


def test_default_stairs_are_planned_with_both_pairs_stepping_at_each_riser():
    plan = plan_for_terrain(Stairs())
    s = Stairs()
    lifted = [m for m in plan.schedule.modes if m != 15]
    assert len(lifted) == 4 * s.num_steps  # every wheel climbs every step once
    # each wheel ends on the landing at landing height
    assert np.all(plan.wheels[-1, 0] > s.landing_start_x)
    np.testing.assert_allclose(plan.wheels[-1, 2], s.top_height_m + vehicle_params().wheel_radius, atol=1e-6)
    assert plan.checks["min_support_margin_m"] >= plan.options.min_support_margin_m


def test_plans_are_cached_by_terrain_parameters():
    a = plan_for_terrain(Trench())
    b = plan_for_terrain(Trench())
    c = plan_for_terrain(Trench(length_m=0.12), PlanOptions(optimise=False))
    assert a is b and a is not c
    assert a.planning_time_s > 0


def test_plan_reference_feeds_the_planned_wheel_heights(trench_plan):
    ref = PlanReference(trench_plan, t0=2.0, y_offset=0.1)
    lift = trench_plan.schedule.event_times[0] + 2.0
    times = lift + np.arange(25) * 0.04
    h = ref.wheel_heights(times, 0.04)
    assert h[:, 4].max() > vehicle_params().wheel_radius + 0.03  # LF rises
    np.testing.assert_allclose(h[:, 5:8], vehicle_params().wheel_radius, atol=1e-6)  # others stay down
    xr, _ = ref(times, None, None)
    np.testing.assert_allclose(xr[:, X.p_y], trench_plan.x_ref[0, X.p_y] + 0.1, atol=0.02)


def test_expert_picks_trajectory_mode_and_hands_over_to_the_plan():
    from mpc_expert.expert import MPCExpert

    env = gym.make("LegoWheel-Trench-v0", control_mode="torque", control_freq=500)
    obs, _ = env.reset(seed=0)
    expert = MPCExpert(env)
    assert expert.mode == "trajectory" and expert.phase == "approach"
    for _ in range(1000):  # 2 s: the front wheels pass the plan's start point at 0.3 m/s
        action, _ = expert.predict(obs)
        obs, _, terminated, _, _ = env.step(action)
        assert not terminated
        if expert.phase == "plan":
            break
    assert expert.phase == "plan"
    assert np.isfinite(expert.mpc.plan.u).all()
    # an explicit trajectory mode on a terrain it cannot plan raises; auto mode warns and drives
    # (stairs too short for the wheelbase: the sequencer refuses them before any NLP runs)
    short_steps = gym.make("LegoWheel-Stairs-v0", control_mode="torque", control_freq=500, run_m=0.15)
    with pytest.raises(PlanInfeasible, match="wheelbase"):
        MPCExpert(short_steps, mode="trajectory")
    with pytest.warns(UserWarning, match="velocity mode"):
        fallback = MPCExpert(short_steps)
    assert fallback.mode == "velocity" and fallback.plan_error
    with pytest.raises(ValueError, match="mode"):
        MPCExpert(env, mode="walk")


def test_plans_are_cached_on_disk_and_the_hand_over_never_plans(tmp_path, monkeypatch):
    """A plan (and a refusal) survives the in-memory cache on disk; a corrupt file is planned
    again; the start-line hand-over without planning takes only prepared plans."""
    from mpc_expert.planner import (cached_plan, clear_plan_cache, plan_at_start_line, prepare_start_plans)

    monkeypatch.setenv("LEGOWHEEL_CACHE", str(tmp_path))
    clear_plan_cache()
    terrain, options = Trench(length_m=0.12), PlanOptions(optimise=False)
    assert cached_plan(terrain, options) is None
    plan = plan_for_terrain(terrain, options)
    files = list((tmp_path / "plans").glob("*.pkl"))
    assert len(files) == 1
    clear_plan_cache()
    loaded = cached_plan(terrain, options)
    assert loaded is not None and loaded is not plan
    np.testing.assert_array_equal(loaded.x_ref, plan.x_ref)
    assert loaded.planning_time_s == plan.planning_time_s  # read back, not planned again
    files[0].write_bytes(b"not a pickle")
    clear_plan_cache()
    assert cached_plan(terrain, options) is None
    np.testing.assert_array_equal(plan_for_terrain(terrain, options).x_ref, plan.x_ref)
    # a refusal is cached as well (steps too short for the wheelbase: refused before any NLP)
    too_short = Stairs(run_m=0.15)
    for _ in range(2):
        with pytest.raises(PlanInfeasible):
            plan_for_terrain(too_short, options)
    assert len(list((tmp_path / "plans").glob("*.pkl"))) == 2
    # the hand-over: a heading nobody planned for falls back to the base plan, and says so
    yaw = 0.043
    same, _, error = plan_at_start_line(terrain, options, plan, yaw, t=1.0, front_x=plan.start_front_x,
                                        compute=False)
    assert same is plan and "no plan prepared" in error
    heading, refusal = prepare_start_plans(terrain, options, yaw)
    assert refusal is None and heading == pytest.approx(yaw)
    turned, _, error = plan_at_start_line(terrain, options, plan, yaw + 0.001, t=1.0, front_x=plan.start_front_x,
                                          compute=False, prepared=(heading,))
    assert error is None and turned is not plan and turned is cached_plan(terrain, options, yaw=yaw)
    # a plan in the cache for a heading this episode did not prepare is never taken
    unprepared, _, error = plan_at_start_line(terrain, options, plan, yaw + 0.001, t=1.0,
                                              front_x=plan.start_front_x, compute=False)
    assert unprepared is plan and "no plan prepared" in error
    # further off than 0.02 rad: the nearest prepared heading, if nearer than straight ahead
    drifted, _, error = plan_at_start_line(terrain, options, plan, yaw + 0.03, t=1.0, front_x=plan.start_front_x,
                                           compute=False, prepared=(heading,))
    assert "no plan prepared" in error and drifted is turned
    back, _, _ = plan_at_start_line(terrain, options, plan, 0.01, t=1.0, front_x=plan.start_front_x,
                                    compute=False, prepared=(heading,))
    assert back is plan  # the straight-ahead plan: within 0.02 rad
    with pytest.raises(ValueError, match="finite heading"):
        plan_at_start_line(terrain, options, plan, float("nan"), t=1.0, front_x=plan.start_front_x, compute=False)
    clear_plan_cache()


def test_a_foreign_or_corrupt_cache_file_is_planned_again(tmp_path, monkeypatch):
    from mpc_expert.planner import cached_plan, clear_plan_cache

    monkeypatch.setenv("LEGOWHEEL_CACHE", str(tmp_path))
    clear_plan_cache()
    terrain, options = Trench(length_m=0.12), PlanOptions(optimise=False)
    plan_for_terrain(terrain, options)
    (path,) = (tmp_path / "plans").glob("*.pkl")  # the plan's file, overwritten below
    import pickle

    for payload in (b"\x80\x05X\x02\x00\x00\x00\xff\xfe.", pickle.dumps({"not": "a plan"})):
        path.write_bytes(payload)
        clear_plan_cache()
        assert cached_plan(terrain, options) is None
    assert plan_for_terrain(terrain, options).x_ref.shape[1] == 24
    assert not list(path.parent.glob("*.tmp"))
    clear_plan_cache()


def test_the_body_nlps_margin_is_what_holds_a_mid_swing_push():
    """The ablation (scripts/ablate_plan.py): a 45 N push for 0.1 s in the middle of the trench's
    thinnest swing, outward across the nearest support edge. The optimised plan (3.5 cm of
    CoM margin) holds it; the sequencer's rule-placed body (under 1 cm) does not."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("ablate_plan", Path(__file__).parents[1] / "scripts" / "ablate_plan.py")
    ablate = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ablate)
    swing = ablate.thinnest_swing("trench")
    held, optimised = ablate.survives("trench", ablate.VARIANTS["optimised"], swing, 45.0)
    fell, sequencer = ablate.survives("trench", ablate.VARIANTS["sequencer"], swing, 45.0)
    assert held and not fell
    assert optimised["min_com_margin_cm"] >= 3.0 > sequencer["min_com_margin_cm"]


def test_the_body_nlp_plans_stairs_the_sequencers_body_cannot_reach():
    """0.10 m rises: with the rule-placed body a leg would have to reach past 97 % of its length;
    the body NLP places the trunk so that every leg stays within reach, with 3 cm of margin."""
    steep = Stairs(rise_m=0.10, run_m=0.40)
    with pytest.raises(PlanInfeasible, match="reach"):
        plan_crossing(steep, options=PlanOptions.for_terrain(steep, optimise=False, optimise_body=False))
    plan = plan_crossing(steep, options=PlanOptions.for_terrain(steep, optimise=False))
    three = plan.stance.sum(axis=1) == 3
    assert plan.support_margin()[three].min() >= 0.03
    assert plan.checks["body_nlp_status"] == "Solve_Succeeded"


def test_support_margins_are_distances_inside_the_stance_polygon():
    from mpc_expert.body_nlp import support_margins

    # wheels LF, RF, LH, RH at the corners of a 0.4 m x 0.3 m rectangle
    rect = np.array([[0.2, 0.2, -0.2, -0.2], [0.15, -0.15, 0.15, -0.15]])
    wheels = np.repeat(rect[None], 6, axis=0)
    stance = np.array([[1, 1, 1, 1], [1, 1, 1, 1], [0, 1, 1, 1], [1, 1, 0, 0], [1, 1, 1, 1], [1, 1, 1, 1]])
    points = np.array([[0.0, 0.0], [0.3, 0.0], [0.05, -0.05], [0.0, 0.0], [np.nan, 0.0], [0.0, 0.0]])
    wheels[5, :, 2] = wheels[5, :, 0]  # LH on top of LF: a stance edge of no length
    m = support_margins(wheels, stance, points)
    assert m[0] == pytest.approx(0.15)  # the centre: half the track inside the side edges
    assert m[1] == pytest.approx(-0.1)  # 0.1 m ahead of the front edge
    # without LF: the triangle RF-RH-LH; its diagonal LH-RF (0.3 x + 0.4 y = 0) passes 0.01 m from the point
    assert m[2] == pytest.approx(0.01)
    assert m[3] == -np.inf and m[4] == -np.inf and m[5] == -np.inf
