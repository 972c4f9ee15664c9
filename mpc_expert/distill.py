"""Distil the MPC expert into an ordinary SB3 policy: datasets, rollouts, BC and DAgger.

* :class:`ExpertDataset`: observations, expert actions and episode boundaries with the env id
  and keyword arguments they came from, saved as one ``.npz`` (arrays ``obs``, ``actions``,
  ``episode_starts`` and a JSON string ``meta``: format tag, env id and kwargs, expert and its
  keywords, observation wrappers, seeds, beta, date; an aggregated DAgger dataset keeps one
  record per collection under ``parts``).
  Loading checks the file and, given an env, that id, shapes and control mode/rate match,
  raising ``ValueError`` that names the mismatch.
* :func:`collect`: expert rollouts (optionally with a student acting, DAgger's mixture),
  in parallel worker processes, or through Ray when asked and installed.
* :func:`behaviour_cloning`: maximum likelihood of the expert's actions under the policy of
  a PPO model (Gaussian, learned log-std), so the result is a ``PPO`` that ``PPO.load`` opens
  and PPO can fine-tune.
* :func:`dagger`: iterate: roll out the mixture ``beta * expert + (1 - beta) * student``, label
  every visited state with the expert's action, aggregate, re-fit (``beta`` decays).
* ``action_noise`` (DART, Laskey et al. 2017): the executed expert action is perturbed by
  temporally correlated Gaussian noise while the label stays the expert's clean action, so
  the data covers the states around the expert's path from which the expert recovers.

The expert acts through the public environment API (privileged state included), so it labels
the states the student visits online: nothing is relabelled offline. No dependency on the
``imitation`` package (it pins older gymnasium and SB3).
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv

__all__ = ["ExpertDataset", "PlanFeatures", "DropLastAction", "NumpyPolicy", "WRAPPERS", "make_env", "wrapper_names", "rollout_episodes", "collect",
           "behaviour_cloning", "dagger", "new_student", "ensemble_students"]


class PlanFeatures(gym.ObservationWrapper):
    """The offline terrain plan as 32 extra observations (trench and stairs): a student that
    tracks the plan instead of inferring its clock.

    The plan is the one ``MPCExpert`` tracks (``plan_options``: the expert's, a
    :class:`~mpc_expert.planner.PlanOptions` or a dict of overrides; default the task's), on
    the same clock: when the front wheels reach the start line it is re-planned for the
    heading reached and started exactly as the expert does
    (:func:`~mpc_expert.planner.plan_at_start_line`). Appended, in this order: plan phase (0..1), time to the start line
    (s, at most 2), then the plan's value at the clock minus the robot's: CoM x and z (m),
    roll and pitch (rad), the 8 leg angles (rad), the 4 wheel centres' x and z (m); and the
    plan's CoM forward and vertical speed (m/s), wheel speeds / 10 (rad/s) and contact flags.
    The robot's values come from the simulation (odometry and joint encoders of a real robot);
    the lookup (about 30 us here, plus a one-off re-plan at the start line) stays cheap.
    """

    N_FEATURES = 32

    def __init__(self, env: gym.Env, plan_options: Any = None) -> None:
        super().__init__(env)
        from mpc_expert.planner import plan_for_terrain, resolve_plan_options

        u = env.unwrapped
        if getattr(u.terrain, "name", None) not in ("trench", "stairs"):
            raise ValueError(f"PlanFeatures needs a terrain plan (trench or stairs), got the {u.terrain.name!r} task")
        self.options = resolve_plan_options(u.terrain, plan_options, speed=float(u.target_speed))
        self.base_plan = plan_for_terrain(u.terrain, self.options)
        base = env.observation_space
        n = base.shape[0] + self.N_FEATURES
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), dtype=base.dtype)
        self._prepared: tuple[float, ...] = ()  # the headings planned for at reset
        self._use(self.base_plan, None)

    def _use(self, plan, t0: float | None) -> None:
        self.plan, self._t0 = plan, t0
        self._start_front_x = float(plan.start_front_x)
        self._speed = max(float(plan.options.speed), 1e-3)
        self._duration = float(plan.duration)
        self._times = np.asarray(plan.times, dtype=float)
        self._table = np.hstack([plan.x_ref, plan.wheels[:, 0, :], plan.wheels[:, 2, :], plan.stance.astype(float)])

    def reset(self, **kwargs):
        from mpc_expert.planner import prepare_start_plans

        self._use(self.base_plan, None)
        result = super().reset(**kwargs)
        # plan ahead for this episode's heading, as the expert does: the hand-over never plans
        u = self.env.unwrapped
        heading, _ = prepare_start_plans(u.terrain, self.options, float(u.roll_pitch_yaw()[2]))
        self._prepared = () if heading is None else (heading,)
        return result

    def features(self) -> np.ndarray:
        u = self.env.unwrapped
        d = u.data
        t = u.time_s
        wheels = d.site_xpos[u.wheel_site_ids]
        front_x = 0.5 * float(wheels[0, 0] + wheels[1, 0])  # legs 0, 1: the front pair
        if self._t0 is None and front_x >= self._start_front_x:
            from mpc_expert.planner import plan_at_start_line

            new, t0, _ = plan_at_start_line(u.terrain, self.options, self.base_plan, float(u.roll_pitch_yaw()[2]),
                                            t, front_x, compute=False, prepared=self._prepared)
            self._use(new, t0)
        started = self._t0 is not None
        tp = min(max(t - self._t0, 0.0), self._duration) if started else 0.0
        # one linear interpolation of the precomputed table
        times, table = self._times, self._table
        k = min(max(int(np.searchsorted(times, tp, side="right")) - 1, 0), len(times) - 2)
        w = min(max((tp - times[k]) / (times[k + 1] - times[k]), 0.0), 1.0)
        row = table[k] * (1.0 - w) + table[k + 1] * w
        xr = row[:24]
        com = d.subtree_com[u.trunk_id]
        roll, pitch, _ = u.roll_pitch_yaw()
        f = np.empty(self.N_FEATURES, dtype=np.float32)
        f[0] = tp / self._duration
        f[1] = 0.0 if started else min((self._start_front_x - front_x) / self._speed, 2.0)
        f[2] = (xr[6] - com[0]) if started else 0.0  # before the start the time to it says it
        f[3] = xr[8] - com[2]
        f[4], f[5] = xr[9] - roll, xr[10] - pitch
        f[6:14] = xr[12:20] - d.qpos[u.leg_qadr]
        f[14:18] = (row[24:28] - wheels[:, 0]) if started else 0.0
        f[18:22] = row[28:32] - wheels[:, 2]
        f[22], f[23] = xr[0], xr[2]
        f[24:28] = xr[20:24] / 10.0
        f[28:32] = table[k + (w >= 1.0), 32:36]  # contact flags: the node's, not interpolated
        return f

    def observation(self, observation):
        return np.concatenate([np.asarray(observation, dtype=np.float32), self.features()])


class DropLastAction(gym.ObservationWrapper):
    """The observation without its ``last_action`` group (12 values).

    A student cloned from an expert whose actions are smooth can predict each label from the
    previous one, which is in the observation, and learn little of the feedback: low training
    error, then compounding error once its own previous actions are what it sees (the "copycat"
    problem, Wen et al. 2020). Without the group it has to read the state.
    """

    def __init__(self, env: gym.Env, **_: Any) -> None:
        super().__init__(env)
        drop = env.unwrapped.obs_layout["last_action"]
        base = env.observation_space
        self._keep = np.r_[0:drop.start, drop.stop:base.shape[0]]
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (len(self._keep),), dtype=base.dtype)

    def observation(self, observation):
        return np.asarray(observation, dtype=np.float32)[self._keep]


WRAPPERS = {"plan_features": PlanFeatures, "no_last_action": DropLastAction}
"""Observation wrappers a dataset (``meta["wrappers"]``) and its student can be made with."""


def wrapper_names(plan_features: bool = False, no_last_action: bool = False) -> list[str]:
    """The :data:`WRAPPERS` names for the scripts' ``--plan-features`` / ``--no-last-action`` flags, in order."""
    return (["plan_features"] if plan_features else []) + (["no_last_action"] if no_last_action else [])


def make_env(env_id: str, env_kwargs: dict[str, Any], wrappers: list[str] | tuple[str, ...] = (),
             expert_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """``gym.make(env_id, **env_kwargs)`` wrapped by :data:`WRAPPERS` ``wrappers``, in order;
    ``PlanFeatures`` gets the expert's ``plan_options`` from ``expert_kwargs``."""
    env = gym.make(env_id, **env_kwargs)
    for name in wrappers:
        if name not in WRAPPERS:
            env.close()
            raise ValueError(f"unknown observation wrapper {name!r}; known: {sorted(WRAPPERS)}")
        env = WRAPPERS[name](env, plan_options=(expert_kwargs or {}).get("plan_options"))
    return env

_FORMAT = "legowheel-expert-dataset/1"


@dataclass
class ExpertDataset:
    """Expert-labelled transitions (see the module docstring for the file format)."""

    obs: np.ndarray
    actions: np.ndarray
    episode_starts: np.ndarray
    env_id: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.obs = np.asarray(self.obs, dtype=np.float32)
        self.actions = np.asarray(self.actions, dtype=np.float32)
        self.episode_starts = np.asarray(self.episode_starts, dtype=bool)
        n = len(self.obs)
        if self.obs.ndim != 2 or self.actions.ndim != 2 or len(self.actions) != n or len(self.episode_starts) != n:
            raise ValueError(f"dataset arrays disagree: obs {self.obs.shape}, actions {self.actions.shape}, "
                             f"episode_starts {self.episode_starts.shape}")

    def __len__(self) -> int:
        return len(self.obs)

    @property
    def wrappers(self) -> list[str]:
        """The observation wrappers (:data:`WRAPPERS`) the data was recorded through."""
        return list(self.meta.get("wrappers", []))

    @property
    def num_episodes(self) -> int:
        """Number of episodes (episode starts)."""
        return int(self.episode_starts.sum())

    def __add__(self, other: "ExpertDataset") -> "ExpertDataset":
        if other.env_id != self.env_id or other.obs.shape[1:] != self.obs.shape[1:]:
            raise ValueError(f"cannot join datasets of {self.env_id} {self.obs.shape[1:]} and "
                             f"{other.env_id} {other.obs.shape[1:]}")
        if other.env_kwargs.get("control_mode") != self.env_kwargs.get("control_mode"):
            raise ValueError(f"cannot join datasets of control modes {self.env_kwargs.get('control_mode')!r} "
                             f"and {other.env_kwargs.get('control_mode')!r}")
        mine, theirs = self.meta.get("expert_kwargs", {}), other.meta.get("expert_kwargs", {})
        if mine != theirs:
            raise ValueError(f"cannot join datasets of different experts: expert_kwargs {mine} and {theirs}")
        if self.wrappers != other.wrappers:
            raise ValueError(f"cannot join datasets of different observation wrappers: {self.wrappers} and {other.wrappers}")
        parts = self.meta.get("parts", [self.meta]) + other.meta.get("parts", [other.meta])
        meta = {"expert": self.meta.get("expert"), "expert_kwargs": mine, "wrappers": self.wrappers, "parts": parts,
                "seeds": [s for p in parts for s in p.get("seeds", [])]}
        return ExpertDataset(np.concatenate([self.obs, other.obs]), np.concatenate([self.actions, other.actions]),
                             np.concatenate([self.episode_starts, other.episode_starts]), self.env_id,
                             self.env_kwargs, meta)

    def save(self, path: str | Path) -> Path:
        """Write the dataset to ``path`` (``.npz``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {"format": _FORMAT, "env_id": self.env_id, "env_kwargs": self.env_kwargs, **self.meta}
        with open(path, "wb") as f:
            np.savez(f, obs=self.obs, actions=self.actions, episode_starts=self.episode_starts,
                     meta=np.array(json.dumps(meta)))
        return path

    @classmethod
    def load(cls, path: str | Path, env: gym.Env | None = None) -> "ExpertDataset":
        """Read a dataset; with ``env``, check that it was made for that env and its shapes."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = json.loads(str(z["meta"]))
                obs, actions, starts = z["obs"], z["actions"], z["episode_starts"]
        except Exception as err:
            raise ValueError(f"cannot read expert dataset {path}: {err}") from err
        if meta.get("format") != _FORMAT:
            raise ValueError(f"{path} is not an expert dataset (format {meta.get('format')!r}, expected {_FORMAT!r})")
        env_id, env_kwargs = meta.pop("env_id"), meta.pop("env_kwargs")
        meta.pop("format")
        data = cls(obs, actions, starts, env_id, env_kwargs, meta)
        if env is not None:
            data.check_compatible(env)
        return data

    def check_compatible(self, env: Any) -> None:
        """Raise ``ValueError`` naming the mismatch if ``env`` is not what the data came from."""
        if hasattr(env, "num_envs"):  # an SB3 VecEnv
            spec = env.get_attr("spec", [0])[0]
        else:
            spec = env.unwrapped.spec
        spec_id = spec.id if spec is not None else None
        if spec_id is not None and spec_id != self.env_id:
            raise ValueError(f"dataset is for {self.env_id}, the environment is {spec_id}")
        if env.observation_space.shape != self.obs.shape[1:]:
            raise ValueError(f"dataset observations have shape {self.obs.shape[1:]}, "
                             f"the environment's {env.observation_space.shape}")
        if env.action_space.shape != self.actions.shape[1:]:
            raise ValueError(f"dataset actions have shape {self.actions.shape[1:]}, "
                             f"the environment's {env.action_space.shape}")
        unwrapped = env.get_attr("unwrapped", [0])[0] if hasattr(env, "num_envs") else env.unwrapped
        for key in ("control_mode", "control_freq"):
            want, have = self.env_kwargs.get(key), getattr(unwrapped, key, None)
            if want is None or have is None:
                continue
            if (float(have) != float(want)) if key == "control_freq" else (have != want):
                raise ValueError(f"dataset was recorded with {key}={want!r}, the environment has {have!r}")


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

    action_noise, noise_time_s = _check_noise(action_noise, noise_time_s)
    env = make_env(env_id, env_kwargs, wrappers, expert_kwargs)
    rho = math.exp(-env.unwrapped.dt / noise_time_s)
    try:
        _check_noise_size(action_noise, env.action_space.shape[0])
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


def _check_noise(action_noise: Any, noise_time_s: Any) -> tuple[float | list[float], float]:
    """``action_noise``: a number >= 0, or one per action dimension; returned JSON-ready (the meta)."""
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


def _check_noise_size(action_noise: float | list[float], n_actions: int) -> None:
    if np.size(action_noise) not in (1, n_actions):
        raise ValueError(f"action_noise has {np.size(action_noise)} values, the action has {n_actions}")


def _rollout_star(args) -> ExpertDataset:
    return rollout_episodes(*args)


def collect(env_id: str, env_kwargs: dict[str, Any], seeds: list[int], workers: int = 2,
            backend: str = "process", student_path: str | None = None, beta: float = 1.0,
            expert_kwargs: dict[str, Any] | None = None, wrappers: list[str] | tuple[str, ...] = (),
            action_noise: float | list[float] = 0.0, noise_time_s: float = 0.1) -> ExpertDataset:
    """Expert rollouts for ``seeds``, split over ``workers`` processes (``backend="process"``)
    or Ray tasks (``backend="ray"``, needs ``pip install ray``; connects to a running cluster
    when ``RAY_ADDRESS`` is set); ``action_noise``: see :func:`rollout_episodes`."""
    if backend not in ("process", "ray"):
        raise ValueError(f"backend must be 'process' or 'ray', got {backend!r}")
    action_noise, noise_time_s = _check_noise(action_noise, noise_time_s)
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
            raise ValueError("backend='ray' needs Ray: pip install 'ray[default]'") from err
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


class NormalizedObservations(BaseFeaturesExtractor):
    """Flatten and standardise observations with fixed statistics (the expert data's mean and
    standard deviation), stored in the model as buffers: BC on raw observations weighs the
    height scan (metres) and joint speeds (rad/s) very differently. ``PPO.load`` restores them."""

    def __init__(self, observation_space, mean: list[float] | None = None, std: list[float] | None = None) -> None:
        n = int(np.prod(observation_space.shape))
        super().__init__(observation_space, features_dim=n)
        m = torch.zeros(n) if mean is None else torch.as_tensor(np.asarray(mean, dtype=np.float32))
        sd = torch.ones(n) if std is None else torch.as_tensor(np.asarray(std, dtype=np.float32))
        self.register_buffer("mean", m)
        self.register_buffer("std", torch.clamp(sd, min=1e-3))

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return (observations.flatten(1) - self.mean) / self.std


class NumpyPolicy:
    """The deterministic actor of an SB3 ``ActorCriticPolicy`` with an MLP (a PPO student) as
    plain NumPy matrix products: what a deployed controller runs, without torch's per-call
    dispatch (about 10 us per operator here) or SB3's ``predict`` checks.

    ``NumpyPolicy(model)(obs)`` equals ``model.predict(obs, deterministic=True)[0]`` (float32
    rounding apart) for one observation; ``predict`` has SB3's signature (one observation, not a
    batch). The weights are copied at construction: a model trained further needs a new one.
    Raises ``ValueError`` for a policy it cannot reproduce (not an actor-critic policy, such as
    SAC's; activations other than tanh/ReLU; a squashed or non-Gaussian action distribution).
    """

    def __init__(self, model: PPO) -> None:
        from stable_baselines3.common.distributions import DiagGaussianDistribution
        from stable_baselines3.common.policies import ActorCriticPolicy
        from stable_baselines3.common.torch_layers import FlattenExtractor

        policy = model.policy
        if not isinstance(policy, ActorCriticPolicy):
            raise ValueError(f"NumpyPolicy needs an actor-critic (PPO/A2C) policy, got {type(policy).__name__}")
        if not isinstance(policy.action_dist, DiagGaussianDistribution) or getattr(policy, "squash_output", False):
            raise ValueError(f"NumpyPolicy needs a Gaussian, unsquashed policy, got {type(policy.action_dist).__name__}")
        fe = policy.pi_features_extractor if hasattr(policy, "pi_features_extractor") else policy.features_extractor
        if isinstance(fe, NormalizedObservations):
            self.mean, self.std = fe.mean.numpy().astype(np.float32), fe.std.numpy().astype(np.float32)
        elif isinstance(fe, FlattenExtractor):
            self.mean = self.std = None
        else:
            raise ValueError(f"NumpyPolicy cannot reproduce the features extractor {type(fe).__name__}")
        self.layers: list[tuple[np.ndarray, np.ndarray, Any]] = []
        acts = {torch.nn.Tanh: np.tanh, torch.nn.ReLU: lambda x: np.maximum(x, np.float32(0.0))}
        modules = list(policy.mlp_extractor.policy_net) + [policy.action_net, None]
        for lin, act in zip(modules[0::2], modules[1::2]):
            if not isinstance(lin, torch.nn.Linear) or not (act is None or type(act) in acts):
                raise ValueError(f"NumpyPolicy needs Linear layers with tanh/ReLU, got {lin} / {act}")
            # float32 like torch: half the memory traffic of float64 (a 256 x 256 product: 6 vs 12 us)
            self.layers.append((lin.weight.detach().numpy().T.astype(np.float32).copy(),
                                lin.bias.detach().numpy().astype(np.float32).copy(), acts[type(act)] if act else None))
        space = model.action_space
        self.low, self.high = np.asarray(space.low, dtype=np.float32), np.asarray(space.high, dtype=np.float32)
        self.observation_space = model.observation_space
        self.blocks = self._split_blocks()
        self._stacked = self._stack_blocks()

    def _stack_blocks(self):
        """Blocks of equal shape, stacked: the first and last layers dense over all of them (they
        are: every block reads the whole input and writes the whole output), the hidden-to-hidden
        products as one batched ``matmul``. None for a single block or unequal ones."""
        if len(self.blocks) < 2 or len({tuple(w.shape for w, _, _ in blk) for blk in self.blocks}) != 1:
            return None
        first = (np.hstack([blk[0][0] for blk in self.blocks]), np.concatenate([blk[0][1] for blk in self.blocks]),
                 self.blocks[0][0][2])
        middle = [(np.stack([blk[k][0] for blk in self.blocks]), np.stack([blk[k][1] for blk in self.blocks])[:, None, :],
                   self.blocks[0][k][2]) for k in range(1, len(self.blocks[0]) - 1)]
        last = (np.vstack([blk[-1][0] for blk in self.blocks]), self.layers[-1][1])
        return first, middle, last

    def _split_blocks(self) -> list[list[tuple[np.ndarray, np.ndarray, Any]]]:
        """Independent sub-networks (hidden units connected only among themselves, as in an
        :func:`ensemble_students` model), each run on its own: the same sums without the zero
        blocks. One block for an ordinary dense network."""
        hidden = [w.shape[1] for w, _, _ in self.layers[:-1]]
        if len(hidden) < 2:
            return [self.layers]
        offsets = np.cumsum([0] + hidden)
        parent = np.arange(offsets[-1])

        def find(i):
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        for k in range(1, len(hidden)):
            rows, cols = np.nonzero(self.layers[k][0])
            for r, c in zip(rows + offsets[k - 1], cols + offsets[k]):
                a, b = find(r), find(c)
                if a != b:
                    parent[b] = a
        roots = np.array([find(i) for i in range(offsets[-1])])
        comps = list(dict.fromkeys(roots[:hidden[0]].tolist()))
        if len(comps) < 2:
            return [self.layers]
        blocks = []
        for root in comps:
            idx = [np.nonzero(roots[offsets[k]:offsets[k + 1]] == root)[0] for k in range(len(hidden))]
            sub = [(self.layers[0][0][:, idx[0]], self.layers[0][1][idx[0]], self.layers[0][2])]
            for k in range(1, len(hidden)):
                w, b, act = self.layers[k]
                sub.append((w[np.ix_(idx[k - 1], idx[k])].copy(), b[idx[k]], act))
            w, b, _ = self.layers[-1]
            sub.append((w[idx[-1]].copy(), np.zeros_like(b), None))  # the output bias is added once
            blocks.append(sub)
        return blocks

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32).reshape(-1)
        if x.shape != self.observation_space.shape:
            raise ValueError(f"observation has shape {x.shape}, the policy expects {self.observation_space.shape}")
        if self.mean is not None:
            x = (x - self.mean) / self.std
        if self._stacked is not None:  # equal blocks: one batched product per hidden layer
            (w0, b0, act0), middle, (wl, bl) = self._stacked
            h = act0(x @ w0 + b0).reshape(len(self.blocks), 1, -1)
            for w, b, act in middle:
                h = act(np.matmul(h, w) + b)
            return np.clip(h.reshape(-1) @ wl + bl, self.low, self.high).astype(np.float32)
        out = self.layers[-1][1] if len(self.blocks) > 1 else 0.0
        for block in self.blocks:
            h = x
            for w, b, act in block:
                h = h @ w + b
                if act is not None:
                    h = act(h)
            out = out + h
        return np.clip(out, self.low, self.high).astype(np.float32)

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        return self(obs), state


def ensemble_students(models: list[PPO], env_id: str, env_kwargs: dict[str, Any],
                      wrappers: list[str] | tuple[str, ...] = (), seed: int = 0) -> PPO:
    """One ordinary PPO model whose deterministic action is the mean of ``models``' (before the
    clip to the action space): their MLPs side by side in one wider network (block-diagonal
    hidden layers, the output layer averaging), each student's observation standardisation
    folded into its first layer. ``PPO.load`` opens the result and PPO can fine-tune it; the
    log-std is the first model's, the value network is new (BC does not train one). The students must share depth,
    activation and observation/action spaces; ``ValueError`` says which differs.
    """
    if len(models) < 2:
        raise ValueError(f"an ensemble needs at least two students, got {len(models)}")
    parts = []
    for m in models:
        fast = NumpyPolicy(m)  # checks the structure (MLP, tanh/ReLU, Gaussian)
        if m.observation_space.shape != models[0].observation_space.shape or \
                m.action_space.shape != models[0].action_space.shape:
            raise ValueError("the students have different observation or action spaces")
        parts.append((fast, type(m.policy.mlp_extractor.policy_net[1])))
    depth = {len(f.layers) for f, _ in parts}
    acts = {a for _, a in parts}
    if len(depth) != 1 or len(acts) != 1:
        raise ValueError(f"the students differ in depth {sorted(depth)} or activation {sorted(a.__name__ for a in acts)}")
    widths = [sum(f.layers[i][0].shape[1] for f, _ in parts) for i in range(len(parts[0][0].layers) - 1)]
    merged = new_student(env_id, env_kwargs, seed=seed, net_arch=widths, wrappers=wrappers,
                         policy_kwargs={"activation_fn": acts.pop()})
    if merged.observation_space.shape != models[0].observation_space.shape:
        raise ValueError(f"the students observe {models[0].observation_space.shape}, {env_id} with wrappers "
                         f"{list(wrappers)} gives {merged.observation_space.shape}")
    n = len(parts)
    lins = [l for l in merged.policy.mlp_extractor.policy_net if isinstance(l, torch.nn.Linear)] + [merged.policy.action_net]
    weights = [np.zeros((lin.in_features, lin.out_features)) for lin in lins]
    biases = [np.zeros(lin.out_features) for lin in lins]
    row = [0] * len(lins)
    col = [0] * len(lins)
    for fast, _ in parts:
        for i, (w, b, _) in enumerate(fast.layers):
            if i == 0 and fast.mean is not None:  # fold (x - mean) / std into the first layer
                w = w / fast.std[:, None]
                b = b - fast.mean @ w
            last = i == len(fast.layers) - 1
            r0, c0 = (0 if i == 0 else row[i]), (0 if last else col[i])
            weights[i][r0:r0 + w.shape[0], c0:c0 + w.shape[1]] = w / n if last else w
            biases[i][c0:c0 + w.shape[1]] += b / n if last else b
            if i > 0:
                row[i] += w.shape[0]
            if not last:
                col[i] += w.shape[1]
    with torch.no_grad():
        for lin, w, b in zip(lins, weights, biases):
            lin.weight.copy_(torch.as_tensor(w.T, dtype=lin.weight.dtype))
            lin.bias.copy_(torch.as_tensor(b, dtype=lin.bias.dtype))
        merged.policy.log_std.copy_(models[0].policy.log_std)
    return merged


def new_student(env_id: str, env_kwargs: dict[str, Any], seed: int = 0, data: "ExpertDataset | None" = None,
                net_arch: list[int] | None = None, wrappers: list[str] | tuple[str, ...] = (), **ppo_kwargs: Any) -> PPO:
    """A fresh PPO model (MLP policy) for the environment, to be trained by BC. With ``data``,
    its observations are standardised by the data's statistics (:class:`NormalizedObservations`);
    ``net_arch``: hidden layers of the policy and value networks (SB3 default 64, 64)."""
    venv = DummyVecEnv([lambda: make_env(env_id, env_kwargs, wrappers)])
    policy_kwargs = dict(ppo_kwargs.pop("policy_kwargs", {}))
    if data is not None:
        policy_kwargs.update(features_extractor_class=NormalizedObservations,
                             features_extractor_kwargs={"mean": data.obs.mean(axis=0).tolist(),
                                                        "std": data.obs.std(axis=0).tolist()})
    if net_arch is not None:
        policy_kwargs["net_arch"] = list(net_arch)
    return PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, policy_kwargs=policy_kwargs or None,
               **ppo_kwargs)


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
    action_noise, noise_time_s = _check_noise(action_noise, noise_time_s)
    _check_noise_size(action_noise, data.actions.shape[1])  # before the first fit, not after it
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
