"""Expert rollouts: one episode per seed labelled by ``MPCExpert``, optionally with a student
acting (DAgger's mixture) and DART's action noise, in worker processes or Ray tasks."""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import time
from typing import Any

import numpy as np
from stable_baselines3 import PPO

from legowheel_learn.dataset import ExpertDataset
from legowheel_learn.wrappers import make_env

__all__ = ["rollout_episodes", "collect", "check_action_noise", "check_action_noise_size"]


def rollout_episodes(env_id: str, env_kwargs: dict[str, Any], seeds: list[int], student_path: str | None = None,
                     beta: float = 1.0, expert_kwargs: dict[str, Any] | None = None,
                     wrappers: list[str] | tuple[str, ...] = (), action_noise: float | list[float] = 0.0,
                     noise_time_s: float = 0.1) -> ExpertDataset:
    """Run one episode per seed; the expert (``MPCExpert(env, **expert_kwargs)``) labels every
    state. With a student, each step's action is the expert's with probability ``beta``, else
    the student's (DAgger). With ``action_noise`` > 0 (one number, or one per action dimension)
    the expert's executed action gets first-order autoregressive Gaussian noise of that standard
    deviation (action units) and correlation time ``noise_time_s``; the label is the clean action."""
    from mpc_expert.expert import MPCExpert

    action_noise, noise_time_s = check_action_noise(action_noise, noise_time_s)
    env = make_env(env_id, env_kwargs, wrappers, expert_kwargs)
    rho = math.exp(-env.unwrapped.dt / noise_time_s)
    try:
        check_action_noise_size(action_noise, env.action_space.shape[0])
    except ValueError:
        env.close()
        raise
    sigma = np.broadcast_to(np.asarray(action_noise, dtype=float), env.action_space.shape)
    student = PPO.load(student_path, device="cpu") if student_path else None
    obs_l, act_l, start_l = [], [], []
    for seed in seeds:
        rng = np.random.default_rng(seed + 7919)
        obs, _ = env.reset(seed=seed)
        expert = MPCExpert(env, **(expert_kwargs or {}))
        done, first = False, True
        noise_rng = np.random.default_rng(seed + 104729)  # its own stream: beta's draws stay as they were
        noise = noise_rng.normal(0.0, sigma)
        while not done:
            a_exp, _ = expert.predict(obs)
            obs_l.append(obs)
            act_l.append(a_exp)
            start_l.append(first)
            first = False
            act = a_exp
            if sigma.any():
                noise = rho * noise + math.sqrt(1.0 - rho**2) * noise_rng.normal(0.0, sigma)
                act = np.clip(a_exp + noise, -1.0, 1.0).astype(np.float32)
            if student is not None and rng.uniform() >= beta:
                act, _ = student.predict(obs, deterministic=True)
            obs, _, terminated, truncated, _ = env.step(act)
            done = terminated or truncated
    env.close()
    return ExpertDataset(np.array(obs_l), np.array(act_l), np.array(start_l), env_id, env_kwargs,
                         {"expert": "MPCExpert", "expert_kwargs": dict(expert_kwargs or {}), "wrappers": list(wrappers),
                          "seeds": list(seeds), "beta": beta, "action_noise": action_noise,
                          "noise_time_s": noise_time_s, "created": time.strftime("%Y-%m-%dT%H:%M:%S")})


def check_action_noise(action_noise: Any, noise_time_s: Any) -> tuple[float | list[float], float]:
    """``action_noise`` (a number >= 0, or one per action dimension) JSON-ready (the meta) and
    ``noise_time_s`` (> 0) as a float; ``ValueError`` naming the bad one."""
    try:
        values = np.asarray(action_noise, dtype=float)
    except (TypeError, ValueError):
        values = None
    if (values is None or values.ndim > 1 or values.size == 0 or isinstance(action_noise, (bool, str))
            or not np.all(np.isfinite(values)) or np.any(values < 0)):
        raise ValueError(f"action_noise must be a finite number >= 0 or a list of them, got {action_noise!r}")
    try:
        tau = float(noise_time_s)
    except (TypeError, ValueError):
        tau = float("nan")
    if not (math.isfinite(tau) and tau > 0) or isinstance(noise_time_s, bool):
        raise ValueError(f"noise_time_s must be a finite number > 0, got {noise_time_s!r}")
    return (float(values) if values.ndim == 0 else values.tolist()), tau


def check_action_noise_size(action_noise: float | list[float], n_actions: int) -> None:
    """``ValueError`` unless ``action_noise`` is one value or one per action dimension."""
    if np.size(action_noise) not in (1, n_actions):
        raise ValueError(f"action_noise has {np.size(action_noise)} values, the action has {n_actions}")


def _rollout_star(args) -> ExpertDataset:
    return rollout_episodes(*args)


def collect(env_id: str, env_kwargs: dict[str, Any], seeds: list[int], workers: int = 2,
            backend: str = "process", student_path: str | None = None, beta: float = 1.0,
            expert_kwargs: dict[str, Any] | None = None, wrappers: list[str] | tuple[str, ...] = (),
            action_noise: float | list[float] = 0.0, noise_time_s: float = 0.1) -> ExpertDataset:
    """Expert rollouts for ``seeds``, split over ``workers`` processes (``backend="process"``)
    or Ray tasks (``backend="ray"``: Ray is in the ``dev`` extras; a cluster the caller started
    with ``ray.init`` is used, else the one ``RAY_ADDRESS`` names, else a local one is started);
    ``action_noise``: see :func:`rollout_episodes`."""
    if backend not in ("process", "ray"):
        raise ValueError(f"backend must be 'process' or 'ray', got {backend!r}")
    action_noise, noise_time_s = check_action_noise(action_noise, noise_time_s)
    try:  # recorded in the dataset's JSON meta: say so now, not after the rollouts
        expert_kwargs = json.loads(json.dumps(expert_kwargs or {}))
    except TypeError as err:
        raise ValueError(f"expert_kwargs must be JSON-serialisable (they are recorded in the dataset): {err}") from err
    chunks = [list(c) for c in np.array_split(np.asarray(seeds), max(1, min(workers, len(seeds)))) if len(c)]
    jobs = [(env_id, env_kwargs, [int(s) for s in c], student_path, beta, expert_kwargs, list(wrappers),
             action_noise, noise_time_s) for c in chunks]
    if backend == "ray":
        try:
            import ray
        except ImportError as err:
            raise ValueError("backend='ray' needs Ray: pip install ray") from err
        ray.init(ignore_reinit_error=True)
        remote = ray.remote(_rollout_star)
        parts = ray.get([remote.remote(j) for j in jobs])
    elif len(jobs) == 1:
        parts = [_rollout_star(jobs[0])]
    else:
        with mp.get_context("spawn").Pool(len(jobs)) as pool:
            parts = pool.map(_rollout_star, jobs)
    data = parts[0]
    for p in parts[1:]:
        data = data + p
    if len(parts) > 1:  # one collection: flatten the worker parts into one record
        data.meta = {"expert": "MPCExpert", "expert_kwargs": dict(expert_kwargs or {}), "wrappers": list(wrappers),
                     "seeds": [int(s) for s in seeds], "beta": beta, "action_noise": action_noise,
                     "noise_time_s": noise_time_s, "created": parts[0].meta["created"]}
    return data
