"""Fine-tuning a distilled student with PPO while a behaviour-cloning term holds it near the student.

PPO started from a student forgets it quickly when its first rewards disagree with the
student's actions (a policy-gradient step is not a small step in action space).
:class:`StudentRegularizedPPO` is an ordinary PPO (``PPO.load`` opens what it saves) whose
``train`` is followed, at every update, by ``epochs`` passes (default: PPO's ``n_epochs``) of
behaviour cloning towards the
frozen student on the rollout's observations: the loss ``coef * |mu(o) - mu_student(o)|^2`` on
the mean actions (the log-likelihood of the student's mean would mostly shrink the policy's
standard deviation), with ``coef`` decaying linearly to zero over ``decay_steps`` environment
steps (``None``: constant). The student's observation standardisation lives inside its policy,
so the fine-tuned policy keeps seeing the environment's raw observations
(``train_rl.py --init-policy`` turns VecNormalize's observation standardisation off).
"""

from __future__ import annotations

import copy

import numpy as np
import torch
from stable_baselines3 import PPO

__all__ = ["StudentRegularizedPPO"]


class StudentRegularizedPPO(PPO):
    """PPO with a behaviour-cloning term towards a frozen student (see the module docstring)."""

    student = None  # set by regularize_towards; None: plain PPO
    bc_coef, bc_epochs, bc_batch_size, bc_decay_steps = 0.0, 1, 256, None

    def regularize_towards(self, student: PPO, coef: float, epochs: int | None = None, batch_size: int = 256,
                           decay_steps: int | None = None) -> "StudentRegularizedPPO":
        """Hold the policy near ``student``'s mean actions with weight ``coef`` from now on
        (``epochs``: BC passes per update, default PPO's own ``n_epochs``)."""
        epochs = self.n_epochs if epochs is None else epochs
        if not (np.isfinite(coef) and coef >= 0):
            raise ValueError(f"coef must be a finite number >= 0, got {coef!r}")
        if epochs < 1 or batch_size < 1:
            raise ValueError(f"epochs and batch_size must be >= 1, got {epochs!r}, {batch_size!r}")
        if decay_steps is not None and decay_steps < 1:
            raise ValueError(f"decay_steps must be >= 1 or None, got {decay_steps!r}")
        self.student = copy.deepcopy(student.policy).eval()  # frozen: PPO's steps must not move it
        self.bc_coef, self.bc_epochs, self.bc_batch_size, self.bc_decay_steps = float(coef), int(epochs), int(batch_size), decay_steps
        return self

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "student"]  # the saved model is the policy alone

    def current_bc_coef(self) -> float:
        """The BC weight at the model's current step count."""
        if self.student is None or self.bc_decay_steps is None:
            return self.bc_coef if self.student is not None else 0.0
        return self.bc_coef * max(0.0, 1.0 - self.num_timesteps / self.bc_decay_steps)

    def train(self) -> None:
        super().train()
        coef = self.current_bc_coef()
        if coef > 0.0:
            self.logger.record("train/student_bc_loss", self._clone_student(coef))

    def _clone_student(self, coef: float) -> float:
        """BC passes towards the student on the rollout's observations; the last pass's mean loss."""
        buffer = self.rollout_buffer
        obs = torch.as_tensor(buffer.observations.reshape(-1, *buffer.obs_shape), dtype=torch.float32)
        with torch.no_grad():
            target = self.student.get_distribution(obs).get_actions(deterministic=True)
        self.policy.set_training_mode(True)
        for _ in range(self.bc_epochs):
            losses = []
            for idx in torch.randperm(len(obs)).split(self.bc_batch_size):
                mean = self.policy.get_distribution(obs[idx]).get_actions(deterministic=True)
                loss = coef * ((mean - target[idx]) ** 2).sum(dim=1).mean()
                self.policy.optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
                losses.append(float(loss.detach()))
        self.policy.set_training_mode(False)
        return float(np.mean(losses))
