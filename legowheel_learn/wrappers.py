"""Observation wrappers of the students, and the environment a dataset or a student is made with.

* :class:`PlanFeatures`: the offline terrain plan on the expert's clock, 32 extra observations
  (trench and stairs).
* :class:`DropLastAction`: the observation without the previous action.
* :data:`WRAPPERS` names them as datasets record them; :func:`make_env` builds an environment
  wrapped by those names.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["PlanFeatures", "DropLastAction", "WRAPPERS", "wrapper_names", "make_env"]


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
    the lookup (about 30 us here, plus a one-off re-plan at the start line) stays cheap. A terrain
    drawn per episode from ranges is planned at the reset that draws it, as the expert does.
    """

    N_FEATURES = 32

    def __init__(self, env: gym.Env, plan_options: Any = None) -> None:
        super().__init__(env)
        from mpc_expert.planner import plan_for_terrain, resolve_plan_options

        u = env.unwrapped
        if not getattr(u.terrain, "stepped", False):
            raise ValueError(f"PlanFeatures needs a terrain plan (trench or stairs), got the {u.terrain.name!r} task")
        self._plan_options = plan_options
        self.options = resolve_plan_options(u.terrain, plan_options, speed=float(u.target_speed))
        self.base_plan = plan_for_terrain(u.terrain, self.options)
        self._planned_terrain = u.terrain
        base = env.observation_space
        n = base.shape[0] + self.N_FEATURES
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), dtype=base.dtype)
        self._prepared: tuple[float, ...] = ()  # the headings planned for at reset
        self._use(self.base_plan, None)

    @property
    def t0(self) -> float | None:
        """Start time (s) of :attr:`plan` on the environment's clock; None before the start line."""
        return self._t0

    def _use(self, plan, t0: float | None) -> None:
        self.plan, self._t0 = plan, t0
        self._start_front_x = float(plan.start_front_x)
        self._speed = max(float(plan.options.speed), 1e-3)
        self._duration = float(plan.duration)
        self._times = np.asarray(plan.times, dtype=float)
        self._table = np.hstack([plan.x_ref, plan.wheels[:, 0, :], plan.wheels[:, 2, :], plan.stance.astype(float)])

    def reset(self, **kwargs):
        from mpc_expert.planner import plan_for_terrain, prepare_start_plans, resolve_plan_options

        obs, info = self.env.reset(**kwargs)
        u = self.env.unwrapped
        if u.terrain != self._planned_terrain:  # drawn from ranges: this episode's plan
            self.options = resolve_plan_options(u.terrain, self._plan_options, speed=float(u.target_speed))
            self.base_plan = plan_for_terrain(u.terrain, self.options)
            self._planned_terrain = u.terrain
        self._use(self.base_plan, None)
        # plan ahead for this episode's heading, as the expert does: the hand-over never plans
        heading, _ = prepare_start_plans(u.terrain, self.options, float(u.roll_pitch_yaw()[2]))
        self._prepared = () if heading is None else (heading,)
        return self.observation(obs), info

    def features(self) -> np.ndarray:
        from mpc_expert.problem import NX, X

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
        xr = row[:NX]
        com = d.subtree_com[u.trunk_id]
        roll, pitch, _ = u.roll_pitch_yaw()
        f = np.empty(self.N_FEATURES, dtype=np.float32)
        f[0] = tp / self._duration
        f[1] = 0.0 if started else min((self._start_front_x - front_x) / self._speed, 2.0)
        f[2] = (xr[X.p_x] - com[0]) if started else 0.0  # before the start the time to it says it
        f[3] = xr[X.p_z] - com[2]
        f[4], f[5] = xr[X.roll] - roll, xr[X.pitch] - pitch
        f[6:14] = xr[X.q] - d.qpos[u.leg_qadr]
        f[14:18] = (row[24:28] - wheels[:, 0]) if started else 0.0
        f[18:22] = row[28:32] - wheels[:, 2]
        f[22], f[23] = xr[X.v_x], xr[X.v_z]
        f[24:28] = xr[X.w] / 10.0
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
