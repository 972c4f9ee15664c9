"""Training a student from expert data: behaviour cloning (maximum likelihood) and DAgger."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import torch
from stable_baselines3 import PPO

from legowheel_learn.collect import check_action_noise, check_action_noise_size, collect
from legowheel_learn.dataset import ExpertDataset
from legowheel_learn.policies import new_student

__all__ = ["behaviour_cloning", "dagger"]


def behaviour_cloning(data: ExpertDataset, model: PPO | None = None, epochs: int = 20, batch_size: int = 256,
                      lr: float = 1e-3, seed: int = 0, normalize: bool = False,
                      net_arch: list[int] | None = None) -> PPO:
    """Fit the policy of ``model`` (default :func:`new_student`, with observations standardised
    by the data when ``normalize``) to the expert's actions by maximum likelihood; returns the
    model (an ordinary PPO)."""
    if model is None:
        model = new_student(data.env_id, data.env_kwargs, seed=seed, data=data if normalize else None,
                            net_arch=net_arch, wrappers=data.wrappers)
    data.check_compatible(model.env)
    policy = model.policy
    policy.set_training_mode(True)
    opt = torch.optim.Adam(policy.parameters(), lr=lr)
    obs = torch.as_tensor(data.obs)
    act = torch.as_tensor(np.clip(data.actions, -1, 1))
    gen = torch.Generator().manual_seed(seed)
    losses = []
    for _ in range(epochs):
        perm = torch.randperm(len(obs), generator=gen)
        for i in range(0, len(obs), batch_size):
            idx = perm[i:i + batch_size]
            dist = policy.get_distribution(obs[idx])
            loss = -dist.log_prob(act[idx]).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
    policy.set_training_mode(False)
    model.bc_losses = losses  # the training losses, for inspection (saved with the model)
    return model


def dagger(data: ExpertDataset, iterations: int = 3, episodes_per_iteration: int = 4, beta0: float = 0.5,
           beta_decay: float = 0.5, workers: int = 2, seed: int = 0, bc_epochs: int = 20,
           model: PPO | None = None, backend: str = "process", normalize: bool = False,
           net_arch: list[int] | None = None, action_noise: float | list[float] = 0.0,
           noise_time_s: float = 0.1) -> tuple[PPO, ExpertDataset]:
    """DAgger from an initial dataset: BC, then ``iterations`` rounds of mixture rollouts with
    ``beta = beta0 * beta_decay**k``, expert labels on every visited state, aggregation, re-fit
    (``action_noise`` on the expert's executed steps, see :func:`rollout_episodes`)."""
    action_noise, noise_time_s = check_action_noise(action_noise, noise_time_s)
    check_action_noise_size(action_noise, data.actions.shape[1])  # before the first fit, not after it
    model = behaviour_cloning(data, model=model, epochs=bc_epochs, seed=seed, normalize=normalize,
                              net_arch=net_arch)
    next_seed = max(data.meta.get("seeds", [seed]) or [seed]) + 1
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(iterations):
            beta = beta0 * beta_decay**k
            path = str(Path(tmp) / f"student_{k}.zip")
            model.save(path)
            seeds = list(range(next_seed, next_seed + episodes_per_iteration))
            next_seed += episodes_per_iteration
            new = collect(data.env_id, data.env_kwargs, seeds, workers=workers, student_path=path,
                          beta=beta, backend=backend, expert_kwargs=data.meta.get("expert_kwargs"),
                          wrappers=data.wrappers, action_noise=action_noise, noise_time_s=noise_time_s)
            data = data + new
            model = behaviour_cloning(data, model=model, epochs=bc_epochs, seed=seed + k + 1)
    data.meta["dagger_iterations"] = iterations
    return model, data
