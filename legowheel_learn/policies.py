"""Students as ordinary SB3 PPO models: a fresh one, its observation standardisation, the
actor as NumPy matrix products, and an ensemble packed into one model."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv

from legowheel_learn.wrappers import make_env

if TYPE_CHECKING:
    from legowheel_learn.dataset import ExpertDataset

__all__ = ["NormalizedObservations", "NumpyPolicy", "new_student", "ensemble_students"]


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

    @property
    def batched(self) -> bool:
        """Whether the blocks (two or more of equal shape) run as one batched product per layer."""
        return self._stacked is not None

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
