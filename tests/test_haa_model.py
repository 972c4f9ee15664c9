"""The conventional (HAA) variant: derived from the LegoWheel MJCF, identical but for the HAA joints."""

import mujoco
import numpy as np
import pytest

from legowheel_gym import robot


def models():
    return (mujoco.MjModel.from_xml_path(str(robot.ASSET_PATH)),
            mujoco.MjModel.from_xml_path(str(robot.HAA_ASSET_PATH)))


def test_committed_haa_asset_is_the_fresh_derivation():
    assert robot.HAA_ASSET_PATH.read_text() == robot.haa_variant_xml(robot.ASSET_PATH.read_text())


def test_haa_joints_exist_with_the_right_limits():
    base, haa = models()
    assert haa.njnt == base.njnt + 4 and haa.nu == base.nu + 4
    for leg in robot.LEGS:
        j = haa.joint(f"{leg}_HAA")
        np.testing.assert_array_equal(j.axis, [1, 0, 0])
        np.testing.assert_allclose(j.range, robot.HAA_RANGE_RAD)
        assert j.bodyid[0] == haa.body(f"{leg}_thigh").id
        assert j.id == haa.joint(f"{leg}_HFE").id - 1  # abduction first, then flexion
        act = haa.actuator(f"{leg}_HAA")
        np.testing.assert_allclose(act.forcerange, [-33.5, 33.5])
        assert haa.dof_armature[j.dofadr[0]] == base.dof_armature[base.joint(f"{leg}_HFE").dofadr[0]]


def test_everything_else_matches_exactly():
    base, haa = models()
    assert base.nbody == haa.nbody and base.ngeom == haa.ngeom and base.nsite == haa.nsite
    for b in range(base.nbody):
        name = base.body(b).name
        hb = haa.body(name).id
        assert base.body_mass[b] == haa.body_mass[hb]
        np.testing.assert_array_equal(base.body_inertia[b], haa.body_inertia[hb])
        np.testing.assert_array_equal(base.body_pos[b], haa.body_pos[hb])
        np.testing.assert_array_equal(base.body_ipos[b], haa.body_ipos[hb])
    for g in range(base.ngeom):
        np.testing.assert_array_equal(base.geom_size[g], haa.geom_size[g])
        np.testing.assert_array_equal(base.geom_pos[g], haa.geom_pos[g])
    # with the HAA angles at zero the standing posture is the same posture
    d0, d1 = mujoco.MjData(base), mujoco.MjData(haa)
    mujoco.mj_resetDataKeyframe(base, d0, base.key("stand").id)
    mujoco.mj_resetDataKeyframe(haa, d1, haa.key("stand").id)
    mujoco.mj_kinematics(base, d0)
    mujoco.mj_kinematics(haa, d1)
    np.testing.assert_allclose(d1.site_xpos, d0.site_xpos, atol=1e-12)
    assert haa.body_subtreemass[1] == pytest.approx(base.body_subtreemass[1], abs=0)


def test_pinocchio_parses_the_haa_variant():
    import pinocchio as pin

    m = pin.buildModelFromMJCF(str(robot.HAA_ASSET_PATH))
    assert m.nv == 22
    assert sum(m.inertias[i].mass for i in range(m.njoints)) == pytest.approx(15.2)


@pytest.mark.parametrize("env_id", ["LegoWheel-Flat-v0", "LegoWheel-Trench-v0"])
@pytest.mark.parametrize("mode", ["pd", "torque"])
def test_every_task_takes_the_haa_vehicle(env_id, mode):
    import warnings

    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, vehicle="haa", control_mode=mode)
    assert env.action_space.shape == (16,)
    u = env.unwrapped
    assert u.obs_layout["joint_pos"].stop - u.obs_layout["joint_pos"].start == 12
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(u, skip_render_check=True)
    obs, _ = env.reset(seed=0)
    for _ in range(25):
        obs, _, terminated, _, info = env.step(np.zeros(16))
    if mode == "pd":  # the PD loop holds the standing posture, HAA at zero
        assert not terminated
        assert np.abs(u.data.qpos[u.leg_qadr][0::3]).max() < 0.05
    with pytest.raises(ValueError, match="vehicle"):
        gym.make(env_id, vehicle="tank")
