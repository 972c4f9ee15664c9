"""Expert rollouts as Ray tasks on a local Ray cluster that the test starts (a user names a
remote one with RAY_ADDRESS; here it is unset so that the test never joins someone's cluster)."""

import numpy as np
import pytest

from legowheel_learn import collect

ray = pytest.importorskip("ray", reason="Ray is in the dev extras")

ENV_ID = "LegoWheel-Flat-v0"
KWARGS = {"control_mode": "pd", "episode_duration_s": 0.4, "obs_noise": 0.0}


def test_ray_tasks_collect_the_same_expert_data_as_worker_processes(monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        assert ray.cluster_resources()["CPU"] == 2
        on_ray = collect(ENV_ID, KWARGS, seeds=[3, 4], workers=2, backend="ray")
    finally:
        ray.shutdown()
    local = collect(ENV_ID, KWARGS, seeds=[3, 4], workers=1)
    assert on_ray.num_episodes == 2 and on_ray.meta["seeds"] == [3, 4]
    np.testing.assert_allclose(on_ray.obs, local.obs, atol=1e-5)
    np.testing.assert_allclose(on_ray.actions, local.actions, atol=1e-5)
