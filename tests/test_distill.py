"""Distillation: dataset format, expert rollouts in worker processes, BC and DAgger into PPO."""

import json

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

import legowheel_gym  # noqa: F401
from legowheel_learn import ExpertDataset, behaviour_cloning, collect, dagger

ENV_ID = "LegoWheel-Flat-v0"
KWARGS = {"control_mode": "pd", "episode_duration_s": 0.6, "obs_noise": 0.0}


@pytest.fixture(scope="module")
def data():
    return collect(ENV_ID, KWARGS, seeds=[0, 1], workers=2)


def test_rollouts_in_worker_processes_are_expert_labelled(data):
    assert data.num_episodes == 2 and len(data) == 2 * 30
    assert data.obs.shape == (60, 43) and data.actions.shape == (60, 12)
    assert np.all(np.abs(data.actions) <= 1.0) and np.abs(data.actions).max() > 0.01
    assert data.meta["seeds"] == [0, 1] and data.env_kwargs == KWARGS
    # the same seeds in one process give the same data (workers are deterministic)
    again = collect(ENV_ID, KWARGS, seeds=[0, 1], workers=1)
    np.testing.assert_allclose(again.obs, data.obs, atol=1e-5)


def test_dataset_reloads_identically_and_rejects_mismatches(data, tmp_path):
    path = data.save(tmp_path / "d.npz")
    back = ExpertDataset.load(path, env=gym.make(ENV_ID, **KWARGS))
    np.testing.assert_array_equal(back.obs, data.obs)
    np.testing.assert_array_equal(back.actions, data.actions)
    np.testing.assert_array_equal(back.episode_starts, data.episode_starts)
    assert back.env_id == ENV_ID and back.env_kwargs == KWARGS and back.meta["seeds"] == [0, 1]
    with pytest.raises(ValueError, match="LegoWheel-Trench-v0"):
        ExpertDataset.load(path, env=gym.make("LegoWheel-Trench-v0"))
    with pytest.raises(ValueError, match="observations have shape"):
        back.check_compatible(gym.make(ENV_ID, **KWARGS).unwrapped.__class__(height_scan=True))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"garbage")
    with pytest.raises(ValueError, match="bad.npz"):
        ExpertDataset.load(bad)
    with open(tmp_path / "other.npz", "wb") as f:
        np.savez(f, obs=data.obs, actions=data.actions, episode_starts=data.episode_starts,
                 meta=np.array(json.dumps({"format": "something-else"})))
    with pytest.raises(ValueError, match="not an expert dataset"):
        ExpertDataset.load(tmp_path / "other.npz")


def test_bc_and_one_dagger_iteration_give_a_ppo_model(data, tmp_path):
    model = behaviour_cloning(data, epochs=30, batch_size=32)
    assert model.bc_losses[-1] < model.bc_losses[0]
    model, aggregated = dagger(data, iterations=1, episodes_per_iteration=1, workers=1, bc_epochs=5, model=model)
    assert len(aggregated) > len(data) and aggregated.meta["dagger_iterations"] == 1
    model.save(tmp_path / "student.zip")
    loaded = PPO.load(tmp_path / "student.zip", device="cpu")
    env = gym.make(ENV_ID, **KWARGS)
    obs, _ = env.reset(seed=5)
    action, _ = loaded.predict(obs, deterministic=True)
    assert env.action_space.contains(np.clip(action, -1, 1).astype(np.float32)) and action.shape == (12,)
    # and PPO can go on training it
    loaded.set_env(model.env)
    loaded.learn(64)


def test_distill_script_end_to_end(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    out = tmp_path / "distill"
    subprocess.run([sys.executable, str(root / "scripts" / "distill.py"), "--task", "flat", "--episodes", "2",
                    "--dagger-iters", "1", "--dagger-episodes", "1", "--episode-seconds", "0.4",
                    "--bc-epochs", "2", "--workers", "1", "--out", str(out)], check=True, capture_output=True,
                   timeout=300)
    data = ExpertDataset.load(out / "dataset_dagger.npz", env=gym.make(ENV_ID))
    assert data.num_episodes == 3
    PPO.load(out / "model.zip", device="cpu")


def test_compare_runs_policies_and_writes_its_table(tmp_path, data):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    student = behaviour_cloning(data, epochs=2)
    (tmp_path / "student").mkdir()
    student.save(tmp_path / "student" / "model.zip")
    out = tmp_path / "cmp"
    subprocess.run([sys.executable, str(root / "scripts" / "compare.py"), "--tasks", "flat", "--seeds", "1",
                    "--expert", "--distilled", str(tmp_path / "student" / "model.zip"),
                    "--episode-seconds", "0.3", "--out", str(out)], check=True, capture_output=True, timeout=300)
    table = (out / "results.md").read_text()
    assert "expert (MPC+WBC)" in table and "distilled (BC/DAgger)" in table
    results = json.loads((out / "results.json").read_text())
    assert results["flat"]["expert (MPC+WBC)"][0]["steps"] == 15
    assert (out / "results.png").exists()


def test_dataset_rejects_another_control_mode(data):
    with pytest.raises(ValueError, match="control_mode"):
        data.check_compatible(gym.make(ENV_ID, control_mode="torque"))


def test_bc_with_standardised_observations_keeps_the_statistics_in_the_model(data, tmp_path):
    model = behaviour_cloning(data, epochs=5, batch_size=32, normalize=True, net_arch=[32, 32])
    ext = model.policy.features_extractor
    np.testing.assert_allclose(ext.mean.numpy(), data.obs.mean(axis=0), rtol=1e-5, atol=1e-6)
    model.save(tmp_path / "norm.zip")
    loaded = PPO.load(tmp_path / "norm.zip", device="cpu")
    np.testing.assert_allclose(loaded.policy.features_extractor.std.numpy(), ext.std.numpy())
    a, _ = model.predict(data.obs[:4], deterministic=True)
    b, _ = loaded.predict(data.obs[:4], deterministic=True)
    np.testing.assert_allclose(a, b, atol=1e-6)
    # a plain model on the same data is not standardised: the statistics make the difference
    plain = behaviour_cloning(data, epochs=1, batch_size=32)
    assert not hasattr(plain.policy.features_extractor, "mean")


def test_dataset_refuses_to_join_another_experts_data(data):
    """Datasets record the expert's keywords (``--expert-kwargs``); DAgger relabels with them,
    and data of differently configured experts is not mixed."""
    assert data.meta["expert_kwargs"] == {}
    other = ExpertDataset(data.obs, data.actions, data.episode_starts, data.env_id, data.env_kwargs,
                          {**data.meta, "expert_kwargs": {"plan_options": {"com_shift_fraction": [0.9, 0.95]}}})
    with pytest.raises(ValueError, match="different experts"):
        data + other
    assert (other + other).meta["expert_kwargs"] == other.meta["expert_kwargs"]


def test_expert_plan_option_overrides_are_checked():
    from mpc_expert.expert import MPCExpert

    env = gym.make("LegoWheel-Trench-v0", control_mode="pd", control_freq=100)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="unknown plan option.*com_shift"):
        MPCExpert(env, plan_options={"com_shift": 0.9})


def test_plan_features_wrap_the_obstacle_tasks_and_travel_with_the_data(tmp_path):
    """``PlanFeatures`` appends the offline plan (32 values) on the expert's clock; datasets
    record the wrapper, students are built with it, and other tasks or names are refused."""
    from legowheel_learn import PlanFeatures, make_env

    kwargs = {"control_mode": "pd", "control_freq": 100, "episode_duration_s": 0.3}
    env = make_env("LegoWheel-Trench-v0", kwargs, ["plan_features"])
    base = gym.make("LegoWheel-Trench-v0", **kwargs)
    assert env.observation_space.shape[0] == base.observation_space.shape[0] + PlanFeatures.N_FEATURES
    obs, _ = env.reset(seed=0)
    f = obs[-PlanFeatures.N_FEATURES:]
    assert f[0] == 0.0 and f[1] > 0.5  # before the plan: phase 0, the start line ahead
    np.testing.assert_array_equal(f[28:32], 1.0)  # the plan starts with all wheels down
    with pytest.raises(ValueError, match="trench or stairs"):
        make_env("LegoWheel-Flat-v0", {}, ["plan_features"])
    with pytest.raises(ValueError, match="unknown observation wrapper"):
        make_env("LegoWheel-Trench-v0", {}, ["plan"])
    data = collect("LegoWheel-Trench-v0", kwargs, [0], workers=1, wrappers=["plan_features"])
    assert data.wrappers == ["plan_features"] and data.obs.shape[1] == env.observation_space.shape[0]
    model = behaviour_cloning(data, epochs=1, net_arch=[16])
    assert model.observation_space.shape == env.observation_space.shape
    plain = ExpertDataset(data.obs, data.actions, data.episode_starts, data.env_id, data.env_kwargs,
                          {**data.meta, "wrappers": []})
    with pytest.raises(ValueError, match="observation wrappers"):
        data + plain
    path = data.save(tmp_path / "d.npz")
    assert ExpertDataset.load(path).wrappers == ["plan_features"]


def test_plan_features_run_on_the_experts_clock():
    """Past the start line the wrapper has re-planned for the heading and started the plan
    exactly as the expert did: its leg features are the expert's own plan minus the robot."""
    from legowheel_learn import PlanFeatures, make_env
    from mpc_expert.expert import MPCExpert
    from mpc_expert.problem import X

    env = make_env("LegoWheel-Trench-v0", {"control_mode": "pd", "control_freq": 100}, ["plan_features"])
    obs, _ = env.reset(seed=1)
    expert = MPCExpert(env)
    u, n0, checked = env.unwrapped, env.env.observation_space.shape[0], 0
    for _ in range(260):
        action, _ = expert.predict(obs)
        obs, *_ = env.step(action)
        if expert.phase == "plan":
            assert env.t0 == expert.plan_reference.t0 and env.plan is expert.plan
            xr = expert.plan_reference(np.array([u.time_s]), None, None)[0][0]
            np.testing.assert_allclose(obs[n0 + 6:n0 + 14], xr[X.q] - u.data.qpos[u.leg_qadr], atol=1e-5)
            assert 0.0 < obs[n0] < 1.0  # the phase runs
            checked += 1
    assert checked > 20
    env.reset(seed=2)
    assert env.t0 is None and env.plan is env.base_plan
    with pytest.raises(ValueError, match="unknown plan option"):
        PlanFeatures(gym.make("LegoWheel-Trench-v0"), plan_options={"margin": 1})


def test_collect_refuses_expert_kwargs_it_cannot_record():
    with pytest.raises(ValueError, match="JSON-serialisable"):
        collect(ENV_ID, {}, [0], workers=1, expert_kwargs={"schedule": object()})


def test_action_noise_perturbs_the_executed_actions_not_the_labels(data):
    noisy = collect(ENV_ID, KWARGS, seeds=[0], workers=1, action_noise=0.3)
    clean = data.obs[:30]
    assert noisy.meta["action_noise"] == 0.3 and data.meta["action_noise"] == 0.0
    assert np.array_equal(noisy.obs[0], clean[0])  # same start, then the noise moves the robot
    assert np.abs(noisy.obs[1:] - clean[1:]).max() > 1e-3
    # each observation holds the action executed before it: without noise that is the label,
    # with noise it is the label plus the noise (std 0.3), clipped to the range
    la = gym.make(ENV_ID, **KWARGS).unwrapped.obs_layout["last_action"]
    np.testing.assert_allclose(data.obs[1:30, la], data.actions[:29], atol=1e-6)
    executed, labels = noisy.obs[1:, la], noisy.actions[:-1]
    assert np.all(np.abs(executed) <= 1.0) and np.all(np.abs(labels) <= 1.0)
    assert 0.1 < np.std(executed - labels) < 0.4
    for bad in (-0.1, float("nan"), [0.1, -1.0], True, "0.1", [[0.1]]):
        with pytest.raises(ValueError, match="action_noise"):
            collect(ENV_ID, KWARGS, [0], workers=1, action_noise=bad)
    with pytest.raises(ValueError, match="noise_time_s"):
        collect(ENV_ID, KWARGS, [0], workers=1, action_noise=0.1, noise_time_s=0.0)


def test_drop_last_action_removes_exactly_that_group():
    from legowheel_learn import make_env

    env = make_env(ENV_ID, KWARGS, ["no_last_action"])
    plain = gym.make(ENV_ID, **KWARGS)  # obs_noise is 0: the same observations, whole
    drop = plain.unwrapped.obs_layout["last_action"]
    assert env.observation_space.shape == (plain.observation_space.shape[0] - 12,)
    env.reset(seed=0)
    plain.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step(np.full(12, 0.3, dtype=np.float32))
        full, *_ = plain.step(np.full(12, 0.3, dtype=np.float32))
    assert full[drop].tolist() == pytest.approx([0.3] * 12)
    # the rest of the observation is the environment's own, in order
    np.testing.assert_allclose(obs, np.concatenate([full[:drop.start], full[drop.stop:]]), atol=1e-6)


def test_action_noise_per_dimension_is_checked_against_the_action():
    legs_only = collect(ENV_ID, KWARGS, seeds=[0], workers=1, action_noise=[0.3] * 8 + [0.0] * 4)
    assert legs_only.meta["action_noise"] == [0.3] * 8 + [0.0] * 4
    la = gym.make(ENV_ID, **KWARGS).unwrapped.obs_layout["last_action"]
    executed, labels = legs_only.obs[1:, la], legs_only.actions[:-1]
    np.testing.assert_allclose(executed[:, 8:], labels[:, 8:], atol=1e-6)  # the wheels: no noise
    assert np.std(executed[:, :8] - labels[:, :8]) > 0.1
    with pytest.raises(ValueError, match="action_noise has 3 values, the action has 12"):
        collect(ENV_ID, KWARGS, [0], workers=1, action_noise=[0.1, 0.1, 0.1])


def test_compare_times_the_observation_wrappers_per_action():
    import importlib.util
    from pathlib import Path

    from legowheel_learn import make_env

    spec = importlib.util.spec_from_file_location("compare", Path(__file__).resolve().parent.parent / "scripts" / "compare.py")
    compare = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(compare)
    # two stacked observation wrappers: each step's figure is the sum of both
    env = gym.wrappers.TransformObservation(make_env(ENV_ID, KWARGS, ["no_last_action"]), lambda o: o + 0.0,
                                            None)
    times = compare.timed_wrappers(env)

    class Zero:
        def reset(self):
            pass

        def predict(self, obs):
            assert obs.shape == env.observation_space.shape  # the timed wrappers still transform
            return np.zeros(12, dtype=np.float32)

    row = compare.run_episode(env, Zero(), 0, times)
    assert row["steps"] == 30 and len(times) == 2 * 30 and all(t > 0 for t in times)
    assert row["wrappers_ms_per_action"] == pytest.approx(sum(times) / 30 * 1e3)
    assert row["wrappers_median_ms"] >= np.median(times) * 1e3


def test_numpy_policy_refuses_policies_it_cannot_reproduce():
    from stable_baselines3 import SAC

    from legowheel_learn import NumpyPolicy

    with pytest.raises(ValueError, match="actor-critic"):
        NumpyPolicy(SAC("MlpPolicy", gym.make(ENV_ID, **KWARGS), device="cpu"))


def test_numpy_policy_reproduces_the_students_predict(data):
    from legowheel_learn import NumpyPolicy

    for normalize in (False, True):
        student = behaviour_cloning(data, epochs=2, normalize=normalize, net_arch=[32, 16])
        fast = NumpyPolicy(student)
        for obs in data.obs[::7]:
            np.testing.assert_allclose(fast(obs), student.predict(obs, deterministic=True)[0], atol=1e-5)
        assert fast.predict(data.obs[0])[0].shape == (12,)
    with pytest.raises(ValueError, match="observation has shape"):
        fast(data.obs[0][:-1])
    elu_student = PPO("MlpPolicy", gym.make(ENV_ID, **KWARGS), policy_kwargs={"activation_fn": torch.nn.ELU}, device="cpu")
    with pytest.raises(ValueError, match="tanh/ReLU"):
        NumpyPolicy(elu_student)


def test_ensemble_of_students_is_one_ppo_model_averaging_them(data, tmp_path):
    from legowheel_learn import NumpyPolicy, ensemble_students

    a = behaviour_cloning(data, epochs=2, normalize=True, net_arch=[32, 16], seed=1)
    b = behaviour_cloning(data, epochs=2, normalize=False, net_arch=[24, 8], seed=2)
    merged = ensemble_students([a, b], ENV_ID, KWARGS)
    merged.save(tmp_path / "ens.zip")
    back = PPO.load(tmp_path / "ens.zip", device="cpu")
    obs = torch.as_tensor(data.obs[::5])

    def mean(m):
        with torch.no_grad():
            return m.policy.get_distribution(obs).distribution.mean.numpy()

    np.testing.assert_allclose(mean(back), 0.5 * (mean(a) + mean(b)), atol=1e-5)
    assert back.policy.mlp_extractor.policy_net[0].out_features == 32 + 24
    fast = NumpyPolicy(back)  # runs the two students as separate blocks, with the same result
    assert len(fast.blocks) == 2 and len(NumpyPolicy(a).blocks) == 1
    for o in data.obs[::9]:
        np.testing.assert_allclose(fast(o), back.predict(o, deterministic=True)[0], atol=1e-5)
    # equal students: the stacked (batched) path, same result
    twins = ensemble_students([a, behaviour_cloning(data, epochs=2, net_arch=[32, 16], seed=3)], ENV_ID, KWARGS)
    fast = NumpyPolicy(twins)
    assert fast.batched
    for o in data.obs[::9]:
        np.testing.assert_allclose(fast(o), twins.predict(o, deterministic=True)[0], atol=1e-5)
    with pytest.raises(ValueError, match="depth"):
        ensemble_students([a, behaviour_cloning(data, epochs=1, net_arch=[16])], ENV_ID, KWARGS)
    with pytest.raises(ValueError, match="at least two"):
        ensemble_students([a], ENV_ID, KWARGS)
