"""Learning from the MPC expert: distil it into an ordinary SB3 policy (datasets, rollouts, BC, DAgger).

The learning code lives here, apart from the expert (:mod:`mpc_expert`) and the environments
(:mod:`legowheel_gym`), so that those two stay free of torch and stable-baselines3. Modules:

* :mod:`legowheel_learn.dataset` — :class:`ExpertDataset`: observations, expert actions and
  episode boundaries with the env id and keyword arguments they came from, saved as one
  ``.npz`` (arrays ``obs``, ``actions``, ``episode_starts`` and a JSON string ``meta``: format
  tag, env id and kwargs, expert and its keywords, observation wrappers, seeds, beta, date; an
  aggregated DAgger dataset keeps one record per collection under ``parts``). Loading checks
  the file and, given an env, that id, shapes and control mode/rate match, raising
  ``ValueError`` that names the mismatch.
* :mod:`legowheel_learn.collect` — :func:`collect`: expert rollouts (optionally with a student
  acting, DAgger's mixture), in parallel worker processes, or through Ray when asked and
  installed. ``action_noise`` (DART, Laskey et al. 2017): the executed expert action is
  perturbed by temporally correlated Gaussian noise while the label stays the expert's clean
  action, so the data covers the states around the expert's path from which the expert recovers.
* :mod:`legowheel_learn.training` — :func:`behaviour_cloning`: maximum likelihood of the
  expert's actions under the policy of a PPO model (Gaussian, learned log-std), so the result
  is a ``PPO`` that ``PPO.load`` opens and PPO can fine-tune; :func:`dagger`: iterate: roll out
  the mixture ``beta * expert + (1 - beta) * student``, label every visited state with the
  expert's action, aggregate, re-fit (``beta`` decays).
* :mod:`legowheel_learn.policies` — :func:`new_student`, :class:`NumpyPolicy` (the student's
  actor as NumPy matrix products), :func:`ensemble_students` (several students' mean as one
  PPO model).
* :mod:`legowheel_learn.wrappers` — the students' observation wrappers (:class:`PlanFeatures`,
  :class:`DropLastAction`) and :func:`make_env`.
* :mod:`legowheel_learn.finetune` — :class:`StudentRegularizedPPO`: PPO from a student, with a
  behaviour-cloning term that holds it near the student.
* :mod:`legowheel_learn.shipped` — the shipped policies of ``assets/policies``:
  :func:`load_policy` runs one from its JSON card (:class:`PolicyCard`) alone,
  :func:`shipped_policies` lists them.

The expert acts through the public environment API (privileged state included), so it labels
the states the student visits online: nothing is relabelled offline. No dependency on the
``imitation`` package (it pins older gymnasium and SB3).
"""

from __future__ import annotations

from legowheel_learn.collect import collect, rollout_episodes
from legowheel_learn.dataset import ExpertDataset
from legowheel_learn.finetune import StudentRegularizedPPO
from legowheel_learn.policies import NormalizedObservations, NumpyPolicy, ensemble_students, new_student
from legowheel_learn.shipped import PolicyCard, ShippedPolicy, load_policy, shipped_policies
from legowheel_learn.training import behaviour_cloning, dagger
from legowheel_learn.wrappers import WRAPPERS, DropLastAction, PlanFeatures, make_env, wrapper_names

__all__ = ["ExpertDataset", "PlanFeatures", "DropLastAction", "NumpyPolicy", "NormalizedObservations", "WRAPPERS",
           "make_env", "wrapper_names", "rollout_episodes", "collect", "behaviour_cloning", "dagger", "new_student",
           "ensemble_students", "StudentRegularizedPPO", "PolicyCard", "ShippedPolicy", "load_policy", "shipped_policies"]
