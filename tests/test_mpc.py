"""The MPC: derivatives against finite differences, offline solves, trot, bad input."""

import casadi as ca
import numpy as np
import pytest

from legowheel_gym.tire import TireParams
from mpc_expert.modes import LF_RH, RF_LH, STANCE, ModeSchedule, SwingProfile, contact_flags, mode_number
from mpc_expert.models.skid_steer import wheel_speed_reference
from mpc_expert.mpc import LegoWheelMPC, standing_state
from mpc_expert.params import vehicle_params
from mpc_expert.problem import NU, NX, Barrier, LegoWheelOCP
from mpc_expert.reference import input_reference
from mpc_expert.solver import SolveStatus


@pytest.fixture(scope="module")
def ocp():
    # the paper's linear tire (rolling wheels: trajectory mode and the trot use it); the
    # saturating one, the default, has its own tests below
    return LegoWheelOCP(tire_model="linear")


@pytest.fixture(scope="module")
def x_stand(ocp):
    return standing_state(ocp)


def test_contact_mode_numbering():
    assert contact_flags(STANCE) == (True, True, True, True)
    assert contact_flags(LF_RH) == (True, False, False, True)
    assert contact_flags(RF_LH) == (False, True, True, False)
    assert all(mode_number(contact_flags(m)) == m for m in range(16))
    with pytest.raises(ValueError):
        contact_flags(16)
    trot = ModeSchedule.trot(period=0.8, t0=1.0)
    assert trot.mode_at(0.5) == STANCE and trot.mode_at(1.1) == LF_RH and trot.mode_at(1.5) == RF_LH
    assert trot.mode_at(1.9) == LF_RH
    with pytest.raises(ValueError):
        ModeSchedule([1.0, 0.5], [15, 9, 15])


def _scan_swing_phase(sched, t, leg):
    """The swing phase read directly off the modes (no tables): the run of phases around ``t`` in
    which ``leg`` is in the air."""
    k = sum(1 for e in sched.event_times if e <= t)
    if contact_flags(sched.modes[k])[leg]:
        return None
    start, end = k, k
    while start > 0 and not contact_flags(sched.modes[start - 1])[leg]:
        start -= 1
    while end < len(sched.modes) - 1 and not contact_flags(sched.modes[end + 1])[leg]:
        end += 1
    t0 = sched.event_times[start - 1] if start > 0 else t
    t1 = sched.event_times[end] if end < len(sched.event_times) else t0 + 1.0
    return t - t0, t1 - t0


def test_swing_tables_match_a_direct_scan_of_the_modes():
    """swing_phase / swing_heights / flags_array use tables built from the modes; they must say
    what a direct reading of the modes says: the swing starts at the event that lifted the leg
    and ends at the one that lands it (a custom schedule where the legs' swings overlap), also
    after the modes are edited in place or replaced."""
    sched = ModeSchedule([0.5, 1.0, 1.5, 2.0], [STANCE, 7, 5, 13, STANCE])  # LF up 0.5-1.5, LH up 1.0-2.0
    times = np.linspace(-0.5, 3.0, 351)
    for edit in (None, lambda s: s.modes.__setitem__(2, 3), lambda s: setattr(s, "modes", [STANCE, 6, 9, 6, STANCE]),
                 lambda s: setattr(s, "modes", [STANCE, 7, 5, 13, STANCE])):
        if edit is not None:
            edit(sched)
        for t in times:
            assert sched.flags_array(np.array([t]))[0].tolist() == list(contact_flags(sched.mode_at(t)))
            for leg in range(4):
                got, want = sched.swing_phase(t, leg), _scan_swing_phase(sched, t, leg)
                assert (got is None and want is None) or got == pytest.approx(want)
                height = 0.0 if want is None else sched.swing.height(*want)
                assert sched.swing_heights(np.array([t]))[0, leg] == pytest.approx(height, abs=1e-12)
    sched.modes = [STANCE, 7, 5, 13, STANCE]
    assert sched.swing_phase(0.7, 0) == pytest.approx((0.2, 1.0))
    assert sched.swing_phase(1.2, 2) == pytest.approx((0.2, 1.0))
    assert sched.swing_phase(1.2, 1) is None and sched.swing_phase(2.5, 2) is None
    times = np.linspace(-0.5, 3.0, 701)
    scalar = np.array([[sched.swing_height(t, i) for i in range(4)] for t in times])
    assert np.allclose(sched.swing_heights(times), scalar, rtol=0, atol=1e-12)
    assert scalar[:, 0].max() == pytest.approx(0.1, abs=1e-4) and scalar[:, 1].max() == 0.0
    assert np.array_equal(sched.flags_array(times), [contact_flags(sched.mode_at(t)) for t in times])
    sched.modes = [STANCE, 7, 3, 13, STANCE]  # replaced: the tables follow (RF now up 1.0-1.5)
    assert sched.swing_phase(1.2, 1) == pytest.approx((0.2, 0.5))
    assert sched.flags_array(np.array([1.2]))[0].tolist() == [0.0, 0.0, 1.0, 1.0]
    trot = ModeSchedule.trot(period=1.0, t0=1.0)
    times = np.linspace(0.0, 4.0, 401)
    assert np.allclose(trot.swing_heights(times), [[trot.swing_height(t, i) for i in range(4)] for t in times], rtol=0, atol=1e-12)


def test_swing_profile_eq40():
    p = SwingProfile(height_m=0.1)
    assert p.height(0.0, 0.4) == 0.0 and p.height(0.4, 0.4) == 0.0
    assert p.height(0.2, 0.4) == pytest.approx(0.1)
    assert p.velocity(0.0, 0.4) == 0.0 and p.velocity(0.2, 0.4) == pytest.approx(0.0)
    h = 1e-6  # velocity is the derivative of height
    assert p.velocity(0.1, 0.4) == pytest.approx((p.height(0.1 + h, 0.4) - p.height(0.1 - h, 0.4)) / (2 * h), rel=1e-6)


def test_every_solver_derivative_matches_finite_differences(ocp, x_stand):
    rng = np.random.default_rng(0)
    f = ocp.node_single
    for _ in range(5):
        x = x_stand + rng.normal(0, 0.05, NX)
        x[0:3] += [0.4, 0.05, 0.0]
        u = input_reference(ocp.params, np.ones((1, 4)))[0] + rng.normal(0, 1.0, NU)
        n = rng.normal([0, 0, 1], 0.2)
        p = np.concatenate([rng.normal(0, 0.1, 4), np.full(4, 0.07), n / np.linalg.norm(n)])
        out = [np.array(o) for o in f(x, u, p)]
        for value_idx, jac_idx, wrt in ((0, 1, "x"), (0, 2, "u"), (3, 4, "x"), (3, 5, "u"), (6, 7, "x"), (6, 8, "u")):
            base = x if wrt == "x" else u
            fd = np.zeros_like(out[jac_idx])
            for j in range(len(base)):
                e = np.zeros(len(base))
                e[j] = 1e-6
                args_p = (x + e, u, p) if wrt == "x" else (x, u + e, p)
                args_m = (x - e, u, p) if wrt == "x" else (x, u - e, p)
                fd[:, j] = (np.array(f(*args_p)[value_idx]) - np.array(f(*args_m)[value_idx])).ravel() / 2e-6
            scale = max(1.0, np.abs(out[jac_idx]).max())
            np.testing.assert_allclose(out[jac_idx], fd, rtol=1e-4, atol=1e-4 * scale)
    # the barrier's derivatives too, in both branches
    b = Barrier(5.0, 0.5)
    h = np.array([-3.0, 0.1, 0.49, 0.51, 2.0, 30.0])
    d1, d2 = b.derivatives(h)
    np.testing.assert_allclose(d1, (b.value(h + 1e-6) - b.value(h - 1e-6)) / 2e-6, rtol=1e-4)
    np.testing.assert_allclose(d2, (b.derivatives(h + 1e-6)[0] - b.derivatives(h - 1e-6)[0]) / 2e-6, rtol=1e-4)


def test_compiled_barriers_equal_the_barrier_formulas_bit_for_bit(ocp):
    """The solver's one-pass barriers (:meth:`LegoWheelOCP.barrier_terms_into`) against
    :meth:`~LegoWheelOCP.barrier_terms`: both branches, masked rows, NaN, infinities; and the sum
    of the values, which enters the cost, in numpy's order."""
    rng = np.random.default_rng(0)
    N, nh = ocp.num_nodes, ocp.n_h
    for trial in range(50):
        h = rng.normal(size=(N, nh)) * rng.choice([0.01, 0.1, 1.0, 10.0, 100.0], size=(N, nh))
        h[trial % N, trial % nh] = [np.nan, np.inf, -np.inf, 0.5, 5.0][trial % 5]  # and the branch points
        mask = (rng.random((N, nh)) > 0.3).astype(float)
        with np.errstate(invalid="ignore", over="ignore"):  # inf * 0 of a masked row: NaN, as intended
            expected = ocp.barrier_terms(np.ascontiguousarray(h.T), np.ascontiguousarray(mask.T))
        value_t, d1, d2 = np.empty((nh, N)), np.empty((N, nh)), np.empty((N, nh))
        ocp.barrier_terms_into(h, mask, value_t, d1, d2)
        for got, want in zip((value_t, d1.T, d2.T), expected):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(value_t.sum(), expected[0].sum())


def test_sliding_reference_kernels_equal_numpys_expressions():
    """The velocity reference's compiled pieces against the NumPy expressions they replace:
    ``np.ptp(x) == 0`` and the sliding tire's inputs (ramp forces, rotation, Eq. 6), bit for bit."""
    from mpc_expert.reference_kernels import all_constant, node_gradient, sliding_tire_inputs

    for x in ([1.0, 1.0], [1.0, 2.0], [np.nan, np.nan], [np.inf, np.inf], [-np.inf, np.inf], [0.0, -0.0]):
        x = np.array(x)
        with np.errstate(invalid="ignore"):  # inf - inf
            assert all_constant(x, x, x) == (np.ptp(x) == 0)
    rng = np.random.default_rng(1)
    n, m, Izz, r, Iw = 26, 52.0, 3.1, 0.1, 0.02
    side = np.array([-1.0, 1.0, -1.0, 1.0]) / 0.8
    for _ in range(20):
        t = np.sort(rng.uniform(0, 1, n))
        f, w = rng.normal(size=(n, 4, 2)) * 50, rng.normal(size=(n, 4)) * 10
        vk, wk = rng.normal(size=n), rng.normal(size=n)
        full = rng.random((n, 1)) > 0.3
        yaw = rng.normal(size=n) * 3
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        fx = f[:, :, 0] + (m * node_gradient(vk[:, None], t)[:, 0] / 4)[:, None] + (
            Izz * node_gradient(wk[:, None], t)[:, 0])[:, None] * side[None, :]
        wheel_acc = node_gradient(w, t)
        want = np.zeros((n, NU))
        want[:, 0:12:3], want[:, 1:12:3] = full * (c * fx - s * f[:, :, 1]), full * (s * fx + c * f[:, :, 1])
        want[:, 20:24], want[:, 24:28] = wheel_acc, full * r * fx + Iw * wheel_acc
        got = np.zeros((n, NU))
        sliding_tire_inputs(f, w, t, vk, wk, full[:, 0].astype(float), c[:, 0], s[:, 0], m, Izz, side, r, Iw, got,
                            0, 1, 20, 24)
        np.testing.assert_array_equal(got, want)


def test_offline_solve_from_standstill_to_half_a_metre_per_second(ocp, x_stand):
    mpc = LegoWheelMPC(ocp)
    mpc.set_command(0.5, 0.0)
    plan = mpc.solve_offline(x_stand)
    assert plan.status == SolveStatus.CONVERGED  # step and violation below solver.tolerance (1e-4)
    assert plan.max_constraint_violation < 1e-3
    assert plan.min_inequality > -0.5  # friction cones and limits hold (soft, within 0.5 N)
    # steady state at the end of the horizon: the wheel speeds of Eq. (22)
    w22 = wheel_speed_reference(0.5, 0.0, ocp.params.wheel_radius, ocp.params.track_width)
    np.testing.assert_allclose(plan.x[-3:, 20:24], np.tile(w22, (3, 1)), rtol=0.01)
    assert plan.x[-3:, 0] == pytest.approx(0.5, abs=0.01)


def test_forces_carry_the_weight_at_rest(ocp, x_stand):
    mpc = LegoWheelMPC(ocp)
    plan = mpc.solve_offline(x_stand)
    weight = ocp.params.total_mass * -ocp.params.gravity[2]
    # the last input only sets the terminal velocity, which the log barrier's interior push on
    # the friction cones (larger F_z, further inside) trades against a weak terminal cost: it
    # carries ~8 % more; every other node carries the weight
    np.testing.assert_allclose(plan.u[:-1, 2:12:3].sum(axis=1), weight, rtol=1e-3)
    assert plan.max_constraint_violation < 1e-3


def test_trot_swing_legs_carry_no_force_and_reach_swing_height(ocp, x_stand):
    schedule = ModeSchedule.trot(period=0.8, t0=0.1, swing_height=0.1)
    mpc = LegoWheelMPC(ocp, schedule=schedule)
    mpc.set_command(0.3, 0.0)
    plan = mpc.solve_offline(x_stand)
    assert plan.status == SolveStatus.CONVERGED and plan.max_constraint_violation < 1e-3
    forces = plan.u[:, :12].reshape(-1, 4, 3)
    swing = plan.stance < 0.5
    assert swing.any()
    assert np.abs(forces[swing]).max() < 1e-6
    z = np.array([np.asarray(ocp.wheel_centres(x))[2] for x in plan.x])
    r = ocp.params.wheel_radius
    for leg in range(4):
        planned = np.array([schedule.swing_height(t, leg) for t in plan.times])
        height = z[:, leg] - r
        # the contact switch happens at nodes (40 ms apart): the plan lags the profile by at
        # most one node, and its apex reaches the commanded 0.1 m
        np.testing.assert_allclose(height, planned, atol=0.012)
        swung = planned.max() > 0
        if swung:
            assert height.max() == pytest.approx(0.1, abs=0.005)
        # legs in contact, well after any touch-down, stay on the ground
        stance_nodes = np.array([contact_flags(schedule.mode_at(t))[leg] for t in plan.times])
        settled = stance_nodes & np.concatenate([[True, True], stance_nodes[:-2]]) & np.concatenate([[True], stance_nodes[:-1]])
        assert np.abs(height[settled]).max() < 2e-3


def test_bad_state_is_rejected_and_failures_fall_back(ocp, x_stand):
    mpc = LegoWheelMPC(ocp)
    with pytest.raises(ValueError, match="NaN"):
        mpc.solve(np.full(NX, np.nan), 0.0)
    with pytest.raises(ValueError, match="shape"):
        mpc.solve(np.zeros(10), 0.0)
    first = mpc.solve(x_stand, 0.0)
    bad = x_stand.copy()
    bad[10] = np.pi / 2  # pitch at the Euler singularity: the linearisation is not finite
    plan = mpc.solve(bad, 0.01)
    assert np.all(np.isfinite(plan.u)) and np.all(np.isfinite(plan.x))
    assert plan.status != SolveStatus.CONVERGED
    assert sum(mpc.status_counts.values()) == 2
    assert first.status in (SolveStatus.MAX_ITERATIONS, SolveStatus.CONVERGED)


def test_trajectory_mode_hook_reproduces_velocity_mode(ocp, x_stand):
    from mpc_expert.reference import TrajectoryReference, VelocityReference

    velocity = LegoWheelMPC(ocp)
    velocity.set_command(0.4, 0.5)
    plan_v = velocity.solve_offline(x_stand)
    ref = VelocityReference(ocp.params, velocity.com_height, 0.4, 0.5)
    xr, ur = ref(plan_v.times, x_stand, velocity.schedule)
    trajectory = LegoWheelMPC(ocp, reference=TrajectoryReference(plan_v.times, xr, ur))
    plan_t = trajectory.solve_offline(x_stand)
    np.testing.assert_allclose(plan_t.x, plan_v.x, atol=1e-6)
    with pytest.raises(TypeError):
        trajectory.set_command(0.1, 0.0)
    with pytest.raises(ValueError, match="x_ref"):
        TrajectoryReference(plan_v.times, xr[:, :5], ur)


def test_yaw_wrapping_across_pi_is_unwrapped(ocp, x_stand):
    mpc = LegoWheelMPC(ocp)
    x = x_stand.copy()
    x[11] = np.pi - 0.01
    mpc.solve_offline(x)
    x2 = x.copy()
    x2[11] = -np.pi + 0.005  # the same heading 0.015 rad later, as atan2 reports it
    plan = mpc.solve(x2, 0.01)
    assert plan.max_constraint_violation < 0.1  # a 2 pi jump would leave a 6.28 defect
    assert plan.x[0, 11] == pytest.approx(np.pi + 0.005)


@pytest.mark.parametrize("vx", [0.0, 0.5])
def test_the_plan_skid_steers_its_own_model_to_the_yaw_rate_command(vx):
    """The MPC's plan itself turns the vehicle (mu = 0.5): in a nominal loop, the MPC's own model
    as plant (mpc_expert.nominal), the planned and the achieved yaw rate meet the command within 5 %."""
    from mpc_expert.nominal import turn_in_loop

    ocp = LegoWheelOCP(tire=TireParams(mu=0.5))  # the saturating tire: a skid-steer turn slides
    for wz in (0.3, 1.0, 2.5):
        r = turn_in_loop(ocp, vx, wz, seconds=2.5)
        assert r["achieved_rad_s"] == pytest.approx(wz, rel=0.05), (vx, wz)
        assert r["planned_rad_s"] == pytest.approx(wz, rel=0.05), (vx, wz)
        assert abs(r["speed_m_s"] - vx) < 0.05


def test_the_linear_tire_cannot_plan_the_turn():
    """The paper's linear tire with the cone apart keeps the plan in the linear range: no turn."""
    ocp = LegoWheelOCP(tire_model="linear")
    mpc = LegoWheelMPC(ocp)
    mpc.set_command(0.0, 1.0)
    plan = mpc.solve_offline(standing_state(ocp))
    assert abs(plan.x[1:, 5].mean()) < 0.2
    with pytest.raises(ValueError, match="tire_model"):
        LegoWheelOCP(tire_model="magic")


def test_steady_turn_slides_and_balances_its_forces():
    """Eq. (8) with the tire's steady slip: in place the wheels' speed split is about
    (a^2 + b^2) / b^2 times Eq. (22)'s (a square footprint slides half of it away), and the tire
    forces supply the centripetal force with no yaw moment."""
    from mpc_expert.models.skid_steer import steady_turn
    from mpc_expert.reference import standing_contacts

    P = vehicle_params()
    xy, loads = standing_contacts(P)
    tire = TireParams(mu=0.5)
    w, vy, f = steady_turn(xy, loads, tire, P.total_mass, P.wheel_radius, 0.0, 1.0)
    w22 = wheel_speed_reference(0.0, 1.0, P.wheel_radius, P.track_width)
    a2, b2 = np.mean(xy[:, 0] ** 2), np.mean(xy[:, 1] ** 2)
    assert (w[1] - w[0]) / (w22[1] - w22[0]) == pytest.approx((a2 + b2) / b2, rel=0.1)
    for vx, wz in ((0.5, 1.0), (0.5, 2.5), (-0.3, -1.5)):
        w, vy, f = steady_turn(xy, loads, tire, P.total_mass, P.wheel_radius, vx, wz, com_height_m=0.23)
        assert f[:, 1].sum() == pytest.approx(P.total_mass * vx * wz, abs=1e-6)
        assert f[:, 0].sum() == pytest.approx(-P.total_mass * vy * wz, abs=1e-6)
        assert (xy[:, 0] * f[:, 1] - xy[:, 1] * f[:, 0]).sum() == pytest.approx(0.0, abs=1e-6)
        assert np.all(np.hypot(f[:, 0], f[:, 1]) < tire.mu * (loads + 15))  # inside the (shifted) cones


def test_ground_plane_estimate_follows_the_wheels(ocp, x_stand):
    from mpc_expert.models.kinematics import rotation_zyx

    mpc = LegoWheelMPC(ocp, ground="plane")
    x = x_stand.copy()
    x[9:12] = [0.1, -0.35, 0.4]  # the trunk (and its wheels) tilted as on a slope
    n, (a, b, c) = mpc.estimate_ground_plane(x)
    body_z = np.asarray(rotation_zyx(x[9:12]))[:, 2]
    assert n @ body_z == pytest.approx(1.0, abs=1e-6)  # wheels under the trunk: plane parallel to it
    flat_n, _ = LegoWheelMPC(ocp, ground="plane").estimate_ground_plane(x_stand)
    np.testing.assert_allclose(flat_n, [0, 0, 1], atol=1e-9)
    with pytest.raises(ValueError, match="ground"):
        LegoWheelMPC(ocp, ground="bumpy")


def test_slip_efficiencies_divide_the_eq22_wheel_speeds(ocp, x_stand):
    """Eq. (8)'s (1 - s): the turning and forward parts of Eq. (22) are divided separately."""
    from mpc_expert.reference import VelocityReference

    P = ocp.params
    ref = VelocityReference(P, 0.3, 0.4, 2.0)
    schedule = ModeSchedule.stance()
    times = np.array([0.0, 0.04])
    np.testing.assert_allclose(ref(times, x_stand, schedule)[0][0, 20:24],
                               wheel_speed_reference(0.4, 2.0, P.wheel_radius, P.track_width))
    ref.turn_efficiency, ref.drive_efficiency = 0.5, 0.8
    w = ref(times, x_stand, schedule)[0][0, 20:24]
    np.testing.assert_allclose(w, wheel_speed_reference(0.5, 4.0, P.wheel_radius, P.track_width))
    assert w[1] - w[0] == pytest.approx(2 * 4.0 * P.track_width / (2 * P.wheel_radius))  # twice the no-slip split


@pytest.mark.skipif(not __import__("shutil").which("cc") and not __import__("shutil").which("gcc"),
                    reason="no C compiler: the virtual machine is used (its own test below)")
def test_compiled_node_functions_equal_casadis_virtual_machine(ocp):
    """The solver's derivatives as compiled C (mpc_expert.codegen) are casadi's own numbers."""
    reference = LegoWheelOCP(tire_model="linear", compile=False)
    rng = np.random.default_rng(0)
    args = [rng.normal(size=(NX, 25)), rng.normal(size=(NU, 25)), rng.normal(size=(11, 25))]
    for fast, slow in ((ocp.node_derivatives, reference.node_derivatives), (ocp.node_values, reference.node_values)):
        assert fast.is_a("External")  # compiled (this machine has a C compiler)
        for a, b in zip(fast(*args), slow(*args)):
            np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-12, atol=1e-12)


def test_without_a_compiler_the_virtual_machine_is_used_with_a_warning(tmp_path, monkeypatch):
    from mpc_expert import codegen

    monkeypatch.setenv("LEGOWHEEL_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setattr(codegen, "_warned", False)
    x = ca.SX.sym("x", 2)
    fun = ca.Function("twice", [x], [2 * x])
    with pytest.warns(UserWarning, match="virtual machine"):
        out = codegen.compiled(fun)
    assert out is fun and float(out([1.0, 2.0])[1]) == 4.0
    assert not list(tmp_path.rglob("*.so"))


def test_the_sliding_reference_ramps_to_a_new_command_and_its_wheel_speeds_follow_the_ramp():
    from mpc_expert.mpc import VELOCITY_RAMP
    from mpc_expert.reference import VelocityReference

    P = vehicle_params()
    ref = VelocityReference(P, 0.228, tire=TireParams(), accel_limits=VELOCITY_RAMP)
    x = np.zeros(NX)
    x[0], x[5] = 0.7, 1.6  # driving at 0.7 m/s, turning left
    ref.set_command(0.7, 1.6)
    times = np.arange(26) * 0.04
    schedule = ModeSchedule.stance()
    start = ref(times, x, schedule)[0]
    ref.set_command(0.7, -2.3)  # only the yaw rate changes
    xr = ref(times, x, schedule)[0]
    ramp = np.clip(1.6 - VELOCITY_RAMP[1] * (times - times[0]), -2.3, None)
    np.testing.assert_allclose(xr[:, 5], ramp, atol=1e-9)
    np.testing.assert_allclose(xr[0, 20:24], start[0, 20:24], atol=1e-6)  # the wheels start where they were
    final = ref.steady_state()[0]
    np.testing.assert_allclose(xr[-1, 20:24], final, atol=1e-6)
    lam = (1.6 - xr[5, 5]) / 3.9  # halfway along the ramp, halfway between the wheel speeds
    np.testing.assert_allclose(xr[5, 20:24], start[0, 20:24] + lam * (final - start[0, 20:24]), atol=1e-6)
    with pytest.raises(ValueError, match="accel_limits"):
        VelocityReference(P, 0.228, tire=TireParams(), accel_limits=(1.0, -1.0))


def test_the_ramp_is_held_near_the_measured_speed_towards_the_command():
    """With ``ramp_lead`` the forward ramp starts at most the lead ahead of the body while the
    body lags, keeps the ramp's acceleration over the horizon, and goes on from the body when the
    body is ahead of it; without it the ramp runs on its own clock."""
    from mpc_expert.mpc import VELOCITY_RAMP
    from mpc_expert.reference import VelocityReference

    P = vehicle_params()
    times = np.arange(26) * 0.04
    schedule = ModeSchedule.stance()
    x = np.zeros(NX)
    held = VelocityReference(P, 0.228, tire=TireParams(), accel_limits=VELOCITY_RAMP, ramp_lead=0.05)
    free = VelocityReference(P, 0.228, tire=TireParams(), accel_limits=VELOCITY_RAMP)
    for ref in (held, free):
        ref.set_command(0.0, 0.0)
        ref(times, x, schedule)  # starts the ramp at rest
        ref.set_command(0.8, 0.0)
    later = times + 0.1  # 0.1 s on, the body still at rest
    xr_held, xr_free = held(later, x, schedule)[0], free(later, x, schedule)[0]
    np.testing.assert_allclose(xr_free[0, 0], VELOCITY_RAMP[0] * 0.1, atol=1e-9)  # 0.5 m/s: on its own clock
    np.testing.assert_allclose(xr_held[0, 0], 0.05, atol=1e-9)
    np.testing.assert_allclose(np.diff(xr_held[:4, 0]) / 0.04, VELOCITY_RAMP[0], atol=1e-9)  # still accelerating
    x[0] = 0.78  # the body ahead of the ramp: the ramp goes on from the body
    xr = held(later + 0.04, x, schedule)[0]
    assert xr[0, 0] == pytest.approx(0.78) and xr[-1, 0] == pytest.approx(0.8)
    with pytest.raises(ValueError, match="ramp_lead"):
        VelocityReference(P, 0.228, tire=TireParams(), ramp_lead=0.05)  # no ramp to hold
    with pytest.raises(ValueError, match="ramp_lead"):
        VelocityReference(P, 0.228, tire=TireParams(), accel_limits=VELOCITY_RAMP, ramp_lead=-1.0)


def test_householder_basis_is_numpys_complete_qr():
    """The compiled QR (mpc_expert.solver_kernels) gives numpy's factors: an orthogonal Q whose
    first m columns span M's and whose rest is their complement, and M = Q[:, :m] R, also with a
    column that needs no reflection."""
    from mpc_expert.solver_kernels import householder_basis

    rng = np.random.default_rng(1)
    for n, m in ((28, 16), (28, 18), (7, 7), (5, 1)):
        M = rng.normal(size=(n, m))
        if m > 2:
            M[2:, 1] = 0.0  # already triangular below the diagonal in column 1 (before any reflection)
            M[1:, 0] = 0.0
        Qt, R = np.empty((n, n)), np.empty((m, m))
        householder_basis(M.T.copy(), Qt, R)
        np.testing.assert_allclose(Qt @ Qt.T, np.eye(n), atol=1e-13)
        np.testing.assert_allclose(Qt[:m].T @ R, M, atol=1e-12)
        assert np.array_equal(R, np.triu(R))
        np.testing.assert_allclose(Qt[m:] @ M, 0.0, atol=1e-12)
        Q_np, R_np = np.linalg.qr(M, mode="complete")
        np.testing.assert_allclose(Qt.T, Q_np, atol=1e-12)
        np.testing.assert_allclose(R, R_np[:m], atol=1e-12)


def test_the_compiled_solves_equal_numpys_and_fail_as_numpy_does():
    from mpc_expert.solver_kernels import lower_triangular_solve, lu_solve

    rng = np.random.default_rng(2)
    A, B = rng.normal(size=(12, 12)), rng.normal(size=(12, 25))
    np.testing.assert_allclose(lu_solve(A, B), np.linalg.solve(A, B), rtol=1e-10, atol=1e-12)
    R = np.triu(rng.normal(size=(9, 9))) + 3 * np.eye(9)
    np.testing.assert_allclose(lower_triangular_solve(R, B[:9]), np.linalg.solve(R.T, B[:9]), rtol=1e-10, atol=1e-12)
    singular = A.copy()
    singular[:, 3] = 0.0
    for bad in (singular, np.where(A > 1.0, np.nan, A)):
        with pytest.raises(np.linalg.LinAlgError):
            lu_solve(bad, B)
    R[4, 4] = 0.0
    with pytest.raises(np.linalg.LinAlgError):
        lower_triangular_solve(R, B[:9])


def _random_lq_problem(rng, coupled, N=4, nx=4, nu=6, ng=5, nh=3):
    """A small LQ subproblem in the solver kernels' layout (Jacobians transposed per node), with a
    different number of active equality rows at each node; ``coupled``: an inequality involves
    both states and inputs."""
    p = {"x": rng.normal(size=(N + 1, nx)), "u": rng.normal(size=(N, nu)), "xr": rng.normal(size=(N + 1, nx)),
         "ur": rng.normal(size=(N, nu)), "Qdt": rng.uniform(0.5, 2.0, nx), "Rdt": rng.uniform(0.5, 2.0, nu),
         "Qf": rng.uniform(0.5, 2.0, nx), "At": rng.normal(size=(N, nx, nx)) * 0.5, "Bt": rng.normal(size=(N, nu, nx)),
         "Ct": rng.normal(size=(N, nx, ng)), "Dt": rng.normal(size=(N, nu, ng)), "Hxt": rng.normal(size=(N, nx, nh)),
         "Hut": rng.normal(size=(N, nu, nh)), "g": rng.normal(size=(N, ng)), "defects": rng.normal(size=(N, nx)) * 0.1,
         "d1": rng.normal(size=(N, nh)), "d2": rng.uniform(0.1, 1.0, (N, nh))}
    p["Hxt"][:, :, 0] = 0.0  # an inequality on the inputs alone, as a friction cone
    p["Hut"][:, 1:3, :] = 0.0
    if not coupled:
        p["Hut"][:, :, 1:] = 0.0  # the others on the states alone, as joint limits
    n_rows = np.array([2, 3, 1, 2])[:N]
    rows = np.zeros((N, ng), dtype=np.int64)
    for k, m in enumerate(n_rows):
        rows[k, :m] = rng.choice(ng, m, replace=False)
    return p, rows, n_rows


def _kkt_step(p, rows, n_rows):
    """The LQ step by one dense KKT solve of the linearised problem: the oracle."""
    N, nu = p["u"].shape
    nx = p["x"].shape[1]
    nz = (N + 1) * nx + N * nu
    ix = lambda k: slice(k * nx, (k + 1) * nx)  # noqa: E731
    iu = lambda k: slice((N + 1) * nx + k * nu, (N + 1) * nx + (k + 1) * nu)  # noqa: E731
    H, q, E, e = np.zeros((nz, nz)), np.zeros(nz), [], []
    for k in range(N):
        Hx, Hu = p["Hxt"][k].T, p["Hut"][k].T
        H[ix(k), ix(k)] = np.diag(p["Qdt"]) + Hx.T @ np.diag(p["d2"][k]) @ Hx
        H[iu(k), iu(k)] = np.diag(p["Rdt"]) + Hu.T @ np.diag(p["d2"][k]) @ Hu
        H[iu(k), ix(k)] = Hu.T @ np.diag(p["d2"][k]) @ Hx
        H[ix(k), iu(k)] = H[iu(k), ix(k)].T
        q[ix(k)] = p["Qdt"] * (p["x"][k] - p["xr"][k]) + Hx.T @ p["d1"][k]
        q[iu(k)] = p["Rdt"] * (p["u"][k] - p["ur"][k]) + Hu.T @ p["d1"][k]
        dyn = np.zeros((nx, nz))  # dx+ = A dx + B du + defect
        dyn[:, ix(k + 1)], dyn[:, ix(k)], dyn[:, iu(k)] = np.eye(nx), -p["At"][k].T, -p["Bt"][k].T
        E.append(dyn)
        e.append(p["defects"][k])
        r = rows[k, :n_rows[k]]
        eq = np.zeros((len(r), nz))  # C_r dx + D_r du + g_r = 0
        eq[:, ix(k)], eq[:, iu(k)] = p["Ct"][k].T[r], p["Dt"][k].T[r]
        E.append(eq)
        e.append(-p["g"][k, r])
    H[ix(N), ix(N)] = np.diag(p["Qf"])
    q[ix(N)] = p["Qf"] * (p["x"][N] - p["xr"][N])
    start = np.zeros((nx, nz))
    start[:, ix(0)] = np.eye(nx)  # dx_0 = 0
    E, e = np.vstack(E + [start]), np.concatenate(e + [np.zeros(nx)])
    kkt = np.block([[H, E.T], [E, np.zeros((len(E), len(E)))]])
    z = np.linalg.solve(kkt, np.concatenate([-q, e]))[:nz]
    return z[:(N + 1) * nx].reshape(N + 1, nx), z[(N + 1) * nx:].reshape(N, nu)


def test_the_compiled_lq_step_solves_the_linearised_problem():
    """Projection, Riccati recursion and rollout (mpc_expert.solver_kernels) give the step of the
    equality-constrained LQ subproblem that a dense KKT solve gives (up to the recursion's 1e-9
    regularisation), with the active rows changing from node to node."""
    from mpc_expert.solver_kernels import lq_step

    rng = np.random.default_rng(3)
    for coupled in (True, False, True):
        p, rows, n_rows = _random_lq_problem(rng, coupled)
        N = p["u"].shape[0]
        dx, du, _ = lq_step(p["x"], p["u"], p["xr"], p["ur"], p["Qdt"], p["Rdt"], p["At"], p["Bt"], p["Ct"], p["Dt"],
                            p["Hxt"], p["Hut"], p["g"], p["defects"], p["d1"], p["d2"], rows, n_rows, np.diag(p["Qf"]),
                            p["Qf"] * (p["x"][N] - p["xr"][N]))
        dx_kkt, du_kkt = _kkt_step(p, rows, n_rows)
        np.testing.assert_allclose(dx, dx_kkt, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(du, du_kkt, rtol=1e-6, atol=1e-7)
        for k in range(N):  # the step meets the active equalities and the dynamics exactly
            r = rows[k, :n_rows[k]]
            np.testing.assert_allclose(p["Ct"][k].T[r] @ dx[k] + p["Dt"][k].T[r] @ du[k], -p["g"][k, r], atol=1e-10)
            np.testing.assert_allclose(dx[k + 1], p["At"][k].T @ dx[k] + p["Bt"][k].T @ du[k] + p["defects"][k],
                                       atol=1e-10)


def test_the_warm_start_interpolation_is_numpys_interp_clamped_at_the_ends():
    from mpc_expert.solver_kernels import interpolate_rows

    rng = np.random.default_rng(4)
    t = np.arange(26) * 0.04
    rows = rng.normal(size=(26, 5))
    t_new = np.concatenate([t + 0.013, [-0.5, 0.0, 1.0, 3.0], rng.uniform(-0.2, 1.2, 20)])
    expected = np.column_stack([np.interp(t_new, t, rows[:, j]) for j in range(rows.shape[1])])
    np.testing.assert_allclose(interpolate_rows(t_new, t, rows), expected, rtol=0, atol=1e-14)
