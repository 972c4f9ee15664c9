"""The MPC's sub-models against MuJoCo: kinematics, Jacobians, mass, composite inertia."""

from types import SimpleNamespace

import casadi as ca
import mujoco
import numpy as np
import pytest

from legowheel_gym import robot
from mpc_expert.models.kinematics import (com_base, euler_rates_zyx, rotation_zyx, wheel_centres_world,
                                          wheel_velocity_world)
from mpc_expert.models.rigid_body import composite_inertia
from mpc_expert.models.skid_steer import skid_steer_velocity, wheel_speed_reference
from mpc_expert.params import vehicle_params

MODEL = robot.load_spec().compile()
PARAMS = vehicle_params(MODEL)
TRUNK = MODEL.body("trunk").id


def zyx(R):
    return np.array(robot.euler_zyx(R))


def vehicle_setup(model):
    """A compiled vehicle model with its MPC params and the indices the tests need."""
    joints = robot.leg_joints(model)
    return SimpleNamespace(model=model, params=vehicle_params(model), n_leg=len(joints),
                           leg_q=[model.joint(j).qposadr[0] for j in joints],
                           leg_v=[model.joint(j).dofadr[0] for j in joints],
                           sites=[model.site(f"{leg}_wheel_center").id for leg in robot.LEGS],
                           trunk=model.body("trunk").id)


VEHICLES = {"legowheel": vehicle_setup(MODEL),
            "haa": vehicle_setup(mujoco.MjModel.from_xml_path(str(robot.HAA_ASSET_PATH)))}
both_vehicles = pytest.mark.parametrize("vehicle", sorted(VEHICLES))


def random_states(n, seed=0, vehicle="legowheel"):
    veh = VEHICLES[vehicle]
    model, params, leg_q = veh.model, veh.params, veh.leg_q
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    for _ in range(n):
        data.qpos[0:3] = rng.uniform(-1, 1, 3)
        quat = rng.normal(size=4)
        data.qpos[3:7] = quat / np.linalg.norm(quat)
        data.qpos[leg_q] = rng.uniform(params.joint_lower, params.joint_upper)
        data.qvel[:] = rng.normal(size=model.nv)
        mujoco.mj_forward(model, data)
        yield data


def as_np(x):
    return np.array(ca.DM(x)).squeeze()


def test_mass_matches_mujoco():
    assert PARAMS.total_mass == pytest.approx(MODEL.body_subtreemass[TRUNK], rel=1e-12)


def test_trunk_box_is_the_models():
    np.testing.assert_array_equal(PARAMS.trunk_half_size, MODEL.geom("trunk").size)
    assert MODEL.geom("trunk").type == mujoco.mjtGeom.mjGEOM_BOX


@both_vehicles
def test_wheel_centres_com_and_inertia_match_mujoco(vehicle):
    veh = VEHICLES[vehicle]
    model, params, sites, trunk, leg_q = veh.model, veh.params, veh.sites, veh.trunk, veh.leg_q
    for data in random_states(100, vehicle=vehicle):
        R = data.xmat[trunk].reshape(3, 3)
        theta, qj = zyx(R), data.qpos[leg_q]
        np.testing.assert_allclose(rotation_zyx(theta), R, atol=1e-9)
        com = data.subtree_com[trunk]
        np.testing.assert_allclose(as_np(R @ com_base(params, qj)) + data.xpos[trunk], com, atol=1e-9)
        wheels = as_np(wheel_centres_world(params, com, theta, qj))
        np.testing.assert_allclose(wheels.T, data.site_xpos[sites], atol=1e-6)
        # composite inertia about the CoM, summed from MuJoCo's own body frames
        inertia = robot.composite_inertia_world(model, data, trunk)
        np.testing.assert_allclose(R @ as_np(composite_inertia(params, qj)) @ R.T, inertia, atol=1e-9)


@both_vehicles
def test_wheel_velocity_eq5_matches_mujoco_jacobians(vehicle):
    veh = VEHICLES[vehicle]
    model, params, sites, trunk, leg_q, leg_v, n = (veh.model, veh.params, veh.sites, veh.trunk, veh.leg_q,
                                                    veh.leg_v, veh.n_leg)
    sym = [ca.SX.sym(n_, k) for n_, k in (("v", 3), ("w", 3), ("th", 3), ("q", n), ("u", n))]
    fun = ca.Function("vel", sym, [ca.horzcat(*[wheel_velocity_world(params, i, *sym) for i in range(4)])])
    jac = np.zeros((3, model.nv))
    jcom = np.zeros((3, model.nv))
    for data in random_states(100, seed=1, vehicle=vehicle):
        R = data.xmat[trunk].reshape(3, 3)
        theta, qj, uj = zyx(R), data.qpos[leg_q], data.qvel[leg_v]
        mujoco.mj_jacSubtreeCom(model, data, jcom, trunk)
        v_com = jcom @ data.qvel
        omega = R @ data.qvel[3:6]  # MuJoCo's free-joint angular velocity is in the body frame
        v = np.array(fun(v_com, omega, theta, qj, uj))
        for i, site in enumerate(sites):
            mujoco.mj_jacSite(model, data, jac, None, site)
            np.testing.assert_allclose(v[:, i], jac @ data.qvel, atol=1e-6)


def test_euler_rates_invert_the_angular_velocity_map():
    rng = np.random.default_rng(2)
    for _ in range(50):
        theta = rng.uniform([-1, -1.2, -3], [1, 1.2, 3])
        rates = rng.normal(size=3)
        h = 1e-6  # omega_world from finite differences of R(theta(t))
        R0, R1 = np.array(rotation_zyx(theta)), np.array(rotation_zyx(theta + h * rates))
        W = (R1 - R0) / h @ R0.T
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        np.testing.assert_allclose(as_np(euler_rates_zyx(theta, omega)), rates, atol=1e-4)


def test_skid_steer_eq8_inverts_eq22():
    w = wheel_speed_reference(0.5, 1.2, PARAMS.wheel_radius, PARAMS.track_width)
    vx, vy, wz = skid_steer_velocity(w, np.zeros(4), PARAMS.wheel_radius, PARAMS.track_width)
    assert (vx, vy, wz) == pytest.approx((0.5, 0.0, 1.2))
    # with the tire model's slip s = (w r - V) / V, the wheel centres move at V = w r / (1 + s)
    r = PARAMS.wheel_radius
    w = np.full(4, 10.0)
    s = np.full(4, 0.05)
    vx, _, wz = skid_steer_velocity(w, s, r, PARAMS.track_width)
    assert (10.0 * r - vx) / vx == pytest.approx(0.05) and wz == pytest.approx(0.0)


def test_mpc_tire_matches_the_simulators_steady_state():
    from legowheel_gym.tire import TireParams, tire_step
    from mpc_expert.models.tire import tire_residuals

    p = TireParams()
    r = PARAMS.wheel_radius
    for vx, slip, vy in ((1.0, 0.01, 0.0), (2.0, -0.02, 0.03), (1.5, 0.0, -0.02)):
        w = vx * (1 + slip) / r  # the simulator's slip: (w r - V) / V
        s = a = 0.0
        for _ in range(5000):
            fx, fy, s, a = tire_step(vx, vx - w * r, vy, 60.0, s, a, p, 0.002)
        res = [float(v) for v in tire_residuals(p, fx, fy, vx, w * r - vx, -vy)]
        # the MPC smooths |V| to sqrt(V^2 + 0.1^2): equal to the simulator up to (0.1/V)^2
        scale = p.cx_N * max(abs(slip), abs(vy)) * vx
        assert abs(res[0]) < 0.01 * scale and abs(res[1]) < 0.01 * scale


def _contact_functions():
    """casadi functions of the MPC's contact-point velocity, tire frame and slips, per wheel."""
    from mpc_expert.models.kinematics import contact_point_velocity
    from mpc_expert.models.tire import slips
    from mpc_expert.problem import LegoWheelOCP
    from legowheel_gym.tire import TireParams

    sym = [ca.SX.sym(n_, k) for n_, k in (("v", 3), ("w", 3), ("th", 3), ("q", 8), ("u", 8), ("ws", 4), ("n", 3))]
    v, omega, theta, qj, uj, ws, n = sym
    ex, ey = LegoWheelOCP.wheel_frame(theta, n)
    outs = []
    for i in range(4):
        vc = contact_point_velocity(PARAMS, i, v, omega, theta, qj, uj, ws[i], n)
        vel = wheel_velocity_world(PARAMS, i, v, omega, theta, qj, uj)
        s, a = slips(TireParams(), ca.dot(ex, vel), -ca.dot(ex, vc), -ca.dot(ey, vc))
        outs.append(ca.vertcat(vc, s, a))
    return ca.Function("contact", sym, [ca.horzcat(*outs), ex, ey])


def test_contact_point_velocity_and_slips_match_the_simulators():
    """The MPC's tire inputs (contact-point velocity with the wheel's true spin, the heading
    frame axle x n, slip ratio and angle) against the simulator's, from MuJoCo's sensors."""
    from legowheel_gym.tire import TireParams

    fun = _contact_functions()
    veh = VEHICLES["legowheel"]
    wheel_dofs = [MODEL.joint(j).dofadr[0] for j in robot.WHEEL_JOINTS]
    adr = {k: [MODEL.sensor(f"{leg}_wheel_{k}").adr[0] for leg in robot.LEGS] for k in ("axle", "linvel", "angvel")}
    low = TireParams().low_speed_m_s
    rng = np.random.default_rng(5)
    r = PARAMS.wheel_radius
    for data in random_states(50, seed=3):
        n = rng.normal(size=3) * [0.4, 0.4, 0.0] + [0, 0, 1]
        n /= np.linalg.norm(n)
        R = data.xmat[TRUNK].reshape(3, 3)
        jcom = np.zeros((3, MODEL.nv))
        mujoco.mj_jacSubtreeCom(MODEL, data, jcom, TRUNK)
        out, ex, ey = (np.array(o) for o in fun(jcom @ data.qvel, R @ data.qvel[3:6], zyx(R), data.qpos[veh.leg_q],
                                                data.qvel[veh.leg_v], data.qvel[wheel_dofs], n))
        for i in range(4):
            sd = data.sensordata
            axle, vc, wv = (sd[adr[k][i]:adr[k][i] + 3] for k in ("axle", "linvel", "angvel"))
            e_x = np.cross(axle, n)
            e_x /= np.linalg.norm(e_x)
            e_y = np.cross(n, e_x)
            vp = vc + np.cross(wv, -r * n)  # the simulator's contact-point velocity
            den = np.hypot(vc @ e_x, low)
            np.testing.assert_allclose(out[0:3, i], vp, atol=1e-6)
            np.testing.assert_allclose(ex[:, 0], e_x, atol=1e-6)
            np.testing.assert_allclose(ey[:, 0], e_y, atol=1e-6)
            np.testing.assert_allclose(out[3:5, i], [-(vp @ e_x) / den, -(vp @ e_y) / den], atol=1e-6)


def test_inertia_rate_matches_mujoco():
    """``I_W_dot`` of Eq. (2) (gyroscopic part plus ``dI/dq q_dot``) against a finite difference of
    MuJoCo's composite inertia along the motion."""
    q = ca.SX.sym("q", 8)
    u = ca.SX.sym("u", 8)
    I_b = composite_inertia(PARAMS, q)
    rate = ca.Function("rate", [q, u], [ca.reshape(ca.jacobian(ca.vec(I_b), q) @ u, 3, 3)])
    veh = VEHICLES["legowheel"]
    h = 1e-6
    for data in random_states(20, seed=4):
        R = data.xmat[TRUNK].reshape(3, 3)
        omega = R @ data.qvel[3:6]
        W = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
        I0 = robot.composite_inertia_world(MODEL, data, TRUNK)
        model_rate = W @ I0 - I0 @ W + R @ np.array(rate(data.qpos[veh.leg_q], data.qvel[veh.leg_v])) @ R.T
        d1 = mujoco.MjData(MODEL)
        d1.qpos[:] = data.qpos
        mujoco.mj_integratePos(MODEL, d1.qpos, data.qvel, h)
        mujoco.mj_kinematics(MODEL, d1)
        mujoco.mj_comPos(MODEL, d1)
        np.testing.assert_allclose(model_rate, (robot.composite_inertia_world(MODEL, d1, TRUNK) - I0) / h, atol=1e-4)
