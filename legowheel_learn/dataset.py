"""Expert-labelled transitions and their file format (see :class:`ExpertDataset`)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["ExpertDataset"]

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
