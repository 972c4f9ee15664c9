"""Shipped policies: an SB3 model beside a JSON card that says how to run it.

A shipped policy is ``<name>.zip`` (an SB3 model that ``PPO.load`` or ``SAC.load`` opens) and
``<name>.json`` in ``assets/policies/``, with an optional observation-statistics file. The
card's fields (:class:`PolicyCard`):

* ``env_id``, ``env_kwargs``: the environment the policy acts in, ``gym.make(env_id, **env_kwargs)``;
* ``algo``: the SB3 class name (``"PPO"`` or ``"SAC"``);
* ``kind``: ``"distilled"`` (from the MPC expert) or ``"rl"`` (from scratch or fine-tuned);
* ``vecnormalize``: the file name of the ``VecNormalize`` statistics the policy's observations
  are standardised with (``train_rl.py`` saves them), or ``null``;
* ``training_command``: the command that made the model;
* ``expert_success``: the MPC expert's success on the same evaluation, when measured;
* ``evaluation``: the policy's own figures on that evaluation (success, episodes, seeds);
* ``description``: one sentence.

:func:`load_policy` needs nothing but the card and the files it names; the policy sees the
environment's own observations::

    policy = load_policy("flat_ppo")
    env = policy.make_env()
    obs, _ = env.reset(seed=0)
    action = policy.predict(obs)
"""

from __future__ import annotations

import json
import pickle
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.vec_env import VecNormalize

import legowheel_gym  # noqa: F401  (registers the environments)
from legowheel_gym.validation import dataclass_from_dict

__all__ = ["POLICY_DIR", "PolicyCard", "ShippedPolicy", "shipped_policies", "load_policy", "statistics_beside"]

POLICY_DIR = Path(__file__).resolve().parent.parent / "assets" / "policies"
if not POLICY_DIR.exists():  # a non-editable install puts the assets under <prefix>/share
    POLICY_DIR = Path(sys.prefix) / "share" / "legowheel" / "assets" / "policies"
ALGOS = {"PPO": PPO, "SAC": SAC}
KINDS = ("distilled", "rl")
MAX_MODEL_BYTES = 5 * 1024 * 1024  # a shipped model stays small enough for the repository


@dataclass(frozen=True)
class PolicyCard:
    """The JSON card of a shipped policy (see the module docstring for the fields)."""

    env_id: str
    algo: str
    kind: str
    training_command: str
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    vecnormalize: str | None = None
    expert_success: float | None = None
    evaluation: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise ValueError(f"PolicyCard.algo must be one of {sorted(ALGOS)}, got {self.algo!r}")
        if self.kind not in KINDS:
            raise ValueError(f"PolicyCard.kind must be one of {KINDS}, got {self.kind!r}")
        if self.env_id not in gym.registry:
            raise ValueError(f"PolicyCard.env_id {self.env_id!r} is not a registered environment")
        if not isinstance(self.env_kwargs, dict):
            raise ValueError(f"PolicyCard.env_kwargs must be a dict, got {self.env_kwargs!r}")

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "PolicyCard":
        """A card from its JSON fields; an unknown or missing field is an error that names it."""
        return dataclass_from_dict(cls, data, "policy card")

    @classmethod
    def read(cls, path: Path) -> "PolicyCard":
        """The card in the JSON file ``path``."""
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise ValueError(f"cannot read policy card {path}: {err}") from err
        return cls.from_dict(data)

    def write(self, path: Path) -> None:
        """Save the card as JSON at ``path``."""
        Path(path).write_text(json.dumps(asdict(self), indent=2) + "\n")


class ShippedPolicy:
    """A loaded shipped policy: its card, its SB3 model and its observation standardisation."""

    def __init__(self, card: PolicyCard, model_path: Path) -> None:
        self.card = card
        self.path = Path(model_path)
        if not self.path.exists():
            raise ValueError(f"policy model {self.path} does not exist")
        try:
            self.model = ALGOS[card.algo].load(self.path, device="cpu")
        except Exception as err:  # SB3 raises several kinds for a corrupt or foreign file
            raise ValueError(f"cannot load {card.algo} model {self.path}: {err}") from err
        self._obs_rms, self._clip, self._eps = self._read_statistics()

    def _read_statistics(self) -> tuple[Any, float, float]:
        """The mean/variance, clip and epsilon of the card's ``VecNormalize`` file, or Nones."""
        if self.card.vecnormalize is None:
            return None, np.inf, 0.0
        stats_path = self.path.with_name(self.card.vecnormalize)
        try:
            with open(stats_path, "rb") as fh:
                norm = pickle.load(fh)
        except Exception as err:  # a missing, truncated or foreign pickle fails in many ways
            raise ValueError(f"cannot read observation statistics {stats_path}: {err}") from err
        if not isinstance(norm, VecNormalize) or not norm.norm_obs:
            raise ValueError(f"observation statistics {stats_path} are not a VecNormalize that standardises "
                             f"observations (got {type(norm).__name__})")
        shape = self.model.observation_space.shape
        if norm.obs_rms.mean.shape != shape:
            raise ValueError(f"observation statistics {stats_path} are for observations of shape "
                             f"{norm.obs_rms.mean.shape}, the model's are {shape}")
        return norm.obs_rms, float(norm.clip_obs), float(norm.epsilon)

    def make_env(self, **overrides: Any) -> gym.Env:
        """The card's environment, ``gym.make(env_id, **env_kwargs)``, with ``overrides`` on top."""
        return gym.make(self.card.env_id, **{**self.card.env_kwargs, **overrides})

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """The observation as the policy saw it in training (standardised when the card says so)."""
        obs = np.asarray(obs, dtype=np.float32)
        if self._obs_rms is None:
            return obs
        z = (obs - self._obs_rms.mean) / np.sqrt(self._obs_rms.var + self._eps)
        return np.clip(z, -self._clip, self._clip).astype(np.float32)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The action for one observation (or a batch) of the card's environment."""
        obs = np.asarray(obs)
        shape = self.model.observation_space.shape
        if obs.shape[-len(shape):] != shape:
            raise ValueError(f"observation of shape {obs.shape} does not fit the policy's {shape}")
        action, _ = self.model.predict(self.normalize(obs), deterministic=deterministic)
        return action


def statistics_beside(model: Path, file_name: str = "vecnormalize.pkl") -> Path | None:
    """The ``VecNormalize`` statistics saved with ``model`` by ``train_rl.py``: for a checkpoint
    ``model_<N>_steps.zip`` its own ``model_vecnormalize_<N>_steps.pkl``, else ``file_name``
    beside the model or one folder up (``eval/best_model.zip``)."""
    model = Path(model)
    if model.name.startswith("model_") and model.name.endswith("_steps.zip"):
        own = model.with_name(model.name.replace("model_", "model_vecnormalize_", 1).replace(".zip", ".pkl"))
        return own if own.exists() else None
    return next((c for c in (model.parent / file_name, model.parent.parent / file_name) if c.exists()), None)


def shipped_policies(directory: Path = POLICY_DIR) -> list[str]:
    """The names of the policies shipped in ``directory`` (each a ``<name>.json`` card)."""
    return sorted(p.stem for p in Path(directory).glob("*.json"))


def load_policy(name: str | Path, directory: Path = POLICY_DIR) -> ShippedPolicy:
    """The shipped policy ``name`` (in ``directory``), or the one whose card is the path ``name``."""
    card_path = Path(name)
    if card_path.suffix != ".json":
        card_path = Path(directory) / f"{name}.json"
        if not card_path.exists():
            raise ValueError(f"no shipped policy {name!r} in {directory}; shipped: {shipped_policies(directory)}")
    card = PolicyCard.read(card_path)
    return ShippedPolicy(card, card_path.with_suffix(".zip"))
