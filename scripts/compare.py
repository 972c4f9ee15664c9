"""Compare the MPC expert, RL-from-scratch and distilled policies on LegoWheel tasks.

Every policy runs through the same SB3-style ``predict`` on the same seeds; per episode it
records success, distance progressed, energy (∫|τ·ω| dt, the env's ``energy_J``), RMS motor
torque, tipping/body contact, and the compute time per action. Writes ``results.md`` (a
table), ``results.json`` and ``results.png`` under ``--out``.

    python scripts/compare.py --tasks trench stairs --seeds 10 --expert \\
        --rl runs/rl/trench_ppo_s0/model.zip --distilled runs/distill/trench/model.zip --out runs/compare

With no policy flags it compares every shipped policy (``assets/policies``, each in its card's
environment) with the MPC expert and the scripted Eq. (22) driver in the same environment, on
held-out seeds, nominal and again with random pushes, per-episode randomisation and a friction
range (:data:`PERTURBED`), and writes ``docs/results.md``, ``docs/results.json`` and
``docs/results.png``:

    python scripts/compare.py

An RL model is run with the VecNormalize statistics saved with it by ``train_rl.py`` (a missing
file is an error, not a silent run on raw observations); a distilled model without (BC trains
on raw observations). A model whose ``config.json`` records another control mode is refused. Policies must match the task's
observation space (an RL/distilled model trained on one task is skipped on others).
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from stable_baselines3 import PPO, SAC  # noqa: E402
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize  # noqa: E402

from legowheel_gym import TASK_IDS, standard_control_freq  # noqa: E402
from legowheel_gym.scripted import SkidSteerDriver  # noqa: E402
from legowheel_learn import NumpyPolicy, make_env, wrapper_names  # noqa: E402
from legowheel_learn.shipped import POLICY_DIR, ShippedPolicy, load_policy, shipped_policies, statistics_beside  # noqa: E402
from mpc_expert.expert import MPCExpert  # noqa: E402



def recorded_mode(model_path: Path) -> str | None:
    """The control mode a model was trained in, from the ``config.json`` its script wrote."""
    for cfg in (model_path.parent / "config.json", model_path.parent.parent / "config.json"):
        if cfg.exists():
            mode = json.loads(cfg.read_text()).get("control_mode")
            return mode if mode in ("pd", "torque") else None
    return None


class SB3Policy:
    """An SB3 model, with the VecNormalize statistics of its training when there are some."""

    def __init__(self, path: Path, model, stats: Path | None, mode: str | None) -> None:
        self.path, self.model, self.stats, self.mode = Path(path), model, stats, mode
        self.norm = None

    @classmethod
    def open(cls, path: Path, normalize: bool) -> "SB3Policy":
        """The model file ``path`` (PPO or SAC), with its statistics when ``normalize``."""
        try:
            model = PPO.load(path, device="cpu")
        except Exception:
            try:
                model = SAC.load(path, device="cpu")
            except Exception as err:
                raise ValueError(f"cannot load policy {path}: {err}") from err
        stats = statistics_beside(Path(path)) if normalize else None
        if normalize and stats is None:
            raise ValueError(f"no VecNormalize statistics found for {path} (vecnormalize.pkl or "
                             "model_vecnormalize_<N>_steps.pkl beside it): the policy would see raw observations")
        return cls(path, model, stats, recorded_mode(Path(path)))

    def bind(self, env: gym.Env) -> bool:
        """Prepare for ``env``; False when the model does not fit its observation space."""
        if self.model.observation_space.shape != env.observation_space.shape:
            return False
        if self.mode is not None and self.mode != env.unwrapped.control_mode:
            raise ValueError(f"{self.path} was trained in control_mode={self.mode!r}, the comparison runs "
                             f"{env.unwrapped.control_mode!r} (use --control-mode {self.mode})")
        if self.stats is not None:
            self.norm = VecNormalize.load(str(self.stats), DummyVecEnv([lambda: env]))
            self.norm.training = False
        return True

    def reset(self) -> None:
        pass

    def predict(self, obs):
        if self.norm is not None:
            obs = self.norm.normalize_obs(obs)
        action, _ = self.model.predict(obs, deterministic=True)
        return action

    def network_ms(self, obs: np.ndarray, repeats: int = 200) -> float:
        """Time (ms) of the policy network alone on one observation: SB3's ``predict`` adds
        numpy/torch conversions and checks that a deployed policy would not pay."""
        import torch

        x = torch.as_tensor(np.asarray(obs, dtype=np.float32)[None])
        policy = self.model.policy
        if hasattr(policy, "actor"):  # SAC: the actor network
            act = lambda o: policy.actor(o, deterministic=True)  # noqa: E731
        else:  # PPO: the mode of the action distribution, what SB3's predict computes inside
            act = lambda o: policy.get_distribution(o).get_actions(deterministic=True)  # noqa: E731
        with torch.no_grad():
            act(x)
            t0 = time.perf_counter()
            for _ in range(repeats):
                act(x)
        return (time.perf_counter() - t0) / repeats * 1e3

    def numpy_ms(self, obs: np.ndarray, repeats: int = 500) -> float:
        """Time (ms) of the same network as NumPy matrix products (:class:`NumpyPolicy`, checked
        against ``predict`` here); NaN for a policy it cannot reproduce (SAC)."""
        if not hasattr(self, "_fast"):  # built once (it splits the network into blocks), not per episode
            try:
                self._fast = NumpyPolicy(self.model)
            except ValueError:  # e.g. SAC's policy
                self._fast = None
        fast = self._fast
        if fast is None:
            return float("nan")
        want, _ = self.model.predict(obs, deterministic=True)
        if not np.allclose(fast(obs), want, atol=1e-4):
            raise RuntimeError(f"NumpyPolicy disagrees with {self.path}'s predict")
        t0 = time.perf_counter()
        for _ in range(repeats):
            fast(obs)
        return (time.perf_counter() - t0) / repeats * 1e3


class CardPolicy(SB3Policy):
    """A shipped policy (:mod:`legowheel_learn.shipped`): its card's model and standardisation."""

    def __init__(self, shipped: ShippedPolicy) -> None:
        super().__init__(shipped.path, shipped.model, None, shipped.card.env_kwargs.get("control_mode"))
        self.shipped = shipped

    def predict(self, obs):
        return self.shipped.predict(obs)


class ScriptedPolicy:
    """The open-loop skid-steer driver of Eq. (22) (:class:`legowheel_gym.scripted.SkidSteerDriver`)."""

    def bind(self, env: gym.Env) -> bool:
        if env.unwrapped.control_mode != "pd":
            return False
        self.driver = SkidSteerDriver(env)
        return True

    def reset(self) -> None:
        pass

    def predict(self, obs):
        return self.driver.predict(obs)[0]


class ExpertPolicy:
    """The MPC expert, ``MPCExpert(env, **kwargs)`` (re-created per environment, reset per episode)."""

    def __init__(self, **kwargs) -> None:
        self.kwargs = kwargs

    def bind(self, env: gym.Env) -> bool:
        self.expert = MPCExpert(env, **self.kwargs)
        return True

    def reset(self) -> None:
        self.expert.reset()

    def predict(self, obs):
        return self.expert.predict(obs)[0]


def timed_wrappers(env: gym.Env) -> list[float]:
    """Time every observation wrapper of ``env`` (e.g. ``PlanFeatures``' plan lookup): part of a
    student's compute per action that its ``predict`` does not see. Returns the list the
    per-call seconds are appended to (one entry per wrapper and call: :func:`run_episode` sums
    a step's entries)."""
    times: list[float] = []
    layer = env
    while isinstance(layer, gym.Wrapper):
        if isinstance(layer, gym.ObservationWrapper):
            def timed(o, _inner=layer.observation):
                t0 = time.perf_counter()
                out = _inner(o)
                times.append(time.perf_counter() - t0)
                return out
            layer.observation = timed
        layer = layer.env
    return times


def run_episode(env: gym.Env, policy, seed: int, wrapper_times: list[float] | None = None) -> dict:
    obs, _ = env.reset(seed=seed)
    network = policy.network_ms(obs) if hasattr(policy, "network_ms") else float("nan")
    network_np = policy.numpy_ms(obs) if hasattr(policy, "numpy_ms") else float("nan")
    policy.reset()
    if wrapper_times is not None:
        wrapper_times.clear()
    compute, torque_sq, per_step, done, info = [], [], [], False, {}
    while not done:
        t0 = time.perf_counter()
        action = policy.predict(obs)
        compute.append(time.perf_counter() - t0)
        mark = len(wrapper_times) if wrapper_times is not None else 0
        obs, _, terminated, truncated, info = env.step(np.clip(action, -1, 1))
        if wrapper_times is not None:
            per_step.append(sum(wrapper_times[mark:]))  # all the wrappers of this step
        torque_sq.append(info["torque_rms_Nm"] ** 2)  # RMS over the step's substeps
        done = terminated or truncated
    return {"seed": seed, "success": bool(info["success"]), "distance_m": float(info["distance_m"]),
            "energy_J": float(info["energy_J"]), "rms_torque_Nm": float(np.sqrt(np.mean(torque_sq))),
            "tipped": bool(info["tipped"] or info["body_contact"]), "diverged": bool(info["diverged"]),
            "steps": len(compute), "compute_ms_per_action": float(np.mean(compute) * 1e3),
            "network_ms_per_action": network, "numpy_network_ms_per_action": network_np,
            # mean: with the one-off start-line re-plan of PlanFeatures; median: the per-step lookup
            "wrappers_ms_per_action": float(np.mean(per_step) * 1e3) if per_step else 0.0,
            "wrappers_median_ms": float(np.median(per_step) * 1e3) if per_step else 0.0,
            "rms_vx_error": float(info.get("rms_vx_error", np.nan)),
            "rms_wz_error": float(info.get("rms_wz_error", np.nan))}


FLAG_MODE_OPTIONS = ("tasks", "control_mode", "env_kwargs", "plan_features", "no_last_action")
# the shipped comparison's second condition: legowheel_gym.perturbations' default pushes (20-60 N
# for 0.05-0.2 s every 2-5 s) and randomisation (tires, trunk mass, motors), and friction drawn
# per episode
PERTURBED = {"pushes": {}, "randomization": {}, "friction": [0.4, 0.8]}
PERTURBED_LABEL = "pushes, randomisation, friction 0.4-0.8"


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", choices=sorted(TASK_IDS), default=["trench", "stairs"])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--seed-offset", type=int, default=10_000,
                        help="evaluate on seeds offset..offset+N-1, away from training seeds (0, 1, ...)")
    parser.add_argument("--expert", action="store_true", help="include the MPC expert")
    parser.add_argument("--rl", type=Path, default=None, help="RL model.zip (vecnormalize.pkl beside it)")
    parser.add_argument("--distilled", type=Path, default=None, help="distilled model.zip")
    parser.add_argument("--control-mode", choices=["pd", "torque"], default="pd")
    parser.add_argument("--episode-seconds", type=float, default=None)
    parser.add_argument("--env-kwargs", type=json.loads, default={},
                        help='extra environment keywords as JSON, e.g. \'{"wz_range": [0, 0]}\'')
    parser.add_argument("--expert-kwargs", type=json.loads, default={},
                        help='JSON keyword arguments of MPCExpert, e.g. \'{"plan_options": {"com_shift_fraction": [0.9, 0.95]}}\'')
    parser.add_argument("--plan-features", action="store_true",
                        help="wrap the task in legowheel_learn.PlanFeatures (for students distilled with it)")
    parser.add_argument("--no-last-action", action="store_true",
                        help="drop the previous action from the observations (legowheel_learn.DropLastAction)")
    parser.add_argument("--policies", type=Path, default=POLICY_DIR,
                        help="with no policy flags: the folder of shipped policies (cards and models)")
    parser.add_argument("--out", type=Path, default=None,
                        help="output folder (default: docs with no policy flags, else runs/compare)")
    args = parser.parse_args()
    args.shipped = not (args.expert or args.rl or args.distilled)
    if args.shipped:
        # the shipped policies run in their cards' environments: a flag-mode option is a mistake
        flag_mode = [name for name in FLAG_MODE_OPTIONS if getattr(args, name) != parser.get_default(name)]
        if flag_mode:
            parser.error(f"{', '.join('--' + n.replace('_', '-') for n in flag_mode)} need --expert, --rl or "
                         "--distilled; with no policy flags the shipped policies run in their cards' environments")
    args.out = args.out or Path("docs" if args.shipped else "runs/compare")
    return args


def flag_runs(args: argparse.Namespace) -> list[tuple[str, str, dict, list, dict]]:
    """(label, env id, env kwargs, wrappers, policies) of each task for the policies the flags name."""
    policies = {}
    if args.expert:
        policies["expert (MPC+WBC)"] = ExpertPolicy(**args.expert_kwargs)
    if args.rl:
        policies["RL from scratch"] = SB3Policy.open(args.rl, normalize=True)
    if args.distilled:
        policies["distilled (BC/DAgger)"] = SB3Policy.open(args.distilled, normalize=False)
    kwargs = {"control_mode": args.control_mode, "control_freq": standard_control_freq(args.control_mode)}
    if args.episode_seconds:
        kwargs["episode_duration_s"] = args.episode_seconds
    kwargs.update(args.env_kwargs)
    wrappers = wrapper_names(args.plan_features, args.no_last_action)
    return [(task, TASK_IDS[task], kwargs, wrappers, policies) for task in args.tasks]


def shipped_runs(directory: Path, episode_seconds: float | None,
                 expert_kwargs: dict) -> list[tuple[str, str, dict, list, dict]]:
    """One run per distinct card environment (``episode_seconds`` overriding its duration): its
    shipped policies from ``directory``, the expert (``MPCExpert(env, **expert_kwargs)``) and
    the scripted driver."""
    groups: dict[str, tuple[str, dict, dict]] = {}
    for name in shipped_policies(directory):
        policy = load_policy(name, directory)
        env_id, kwargs = policy.card.env_id, dict(policy.card.env_kwargs)
        if episode_seconds:
            kwargs["episode_duration_s"] = episode_seconds
        key = f"{env_id} {json.dumps(kwargs, sort_keys=True)}"
        if key not in groups:
            groups[key] = (env_id, kwargs, {"expert (MPC+WBC)": ExpertPolicy(**expert_kwargs),
                                            "scripted (Eq. 22)": ScriptedPolicy()})
        groups[key][2][f"{name} ({policy.card.kind})"] = CardPolicy(policy)
    if not groups:
        raise SystemExit(f"no shipped policies in {directory}")
    runs = []
    for key, (env_id, kwargs, policies) in groups.items():
        runs.append((key, env_id, kwargs, [], policies))
        # the same seeds again with Playground-style pushes and per-episode randomisation
        runs.append((f"{key} + {PERTURBED_LABEL}", env_id, {**kwargs, **PERTURBED}, [], policies))
    return runs


def evaluate(runs, seeds: range, expert_kwargs: dict) -> dict[str, dict[str, list]]:
    """Every policy of every run on ``seeds``: the per-episode rows by run label and policy."""
    results: dict[str, dict[str, list]] = {}
    for label, env_id, kwargs, wrappers, policies in runs:
        env = make_env(env_id, kwargs, wrappers, expert_kwargs)
        wrapper_times = timed_wrappers(env)
        results[label] = {}
        for name, policy in policies.items():
            if not policy.bind(env):
                print(f"skip {name} on {label}: observation shapes or control mode differ")
                continue
            results[label][name] = [run_episode(env, policy, s, wrapper_times) for s in seeds]
            print(label, name, "success", np.mean([r["success"] for r in results[label][name]]), flush=True)
        env.close()
    return results


def table(results: dict[str, dict[str, list]], title: str, command: str) -> list[str]:
    lines = [f"# {title}", "", f"Command: `{command}`", "",
             "| task | policy | success rate | distance (m) | energy ∫|τ·ω| (J) | RMS torque (N·m) | "
             "tipped/body contact | compute per action (ms) | network alone, torch / NumPy (ms) | "
             "observation wrappers, mean / median (ms) | RMS vx, wz error (Flat) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for task, per in results.items():
        for name, rows in per.items():
            col = lambda k: np.array([r[k] for r in rows], dtype=float)  # noqa: E731
            lines.append(f"| {task} | {name} | {col('success').mean():.2f} | {col('distance_m').mean():.2f} | "
                         f"{col('energy_J').mean():.1f} | {col('rms_torque_Nm').mean():.2f} | "
                         f"{int(col('tipped').sum())}/{len(rows)} | {col('compute_ms_per_action').mean():.3f} | "
                         f"{col('network_ms_per_action').mean():.3f} / {col('numpy_network_ms_per_action').mean():.3f} | "
                         f"{col('wrappers_ms_per_action').mean():.3f} / {col('wrappers_median_ms').mean():.3f} | "
                         f"{col('rms_vx_error').mean():.3f}, {col('rms_wz_error').mean():.3f} |")
    return lines


def plot(results: dict[str, dict[str, list]], path: Path) -> None:
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    labels = [f"{t.split(' ')[0]}\n{n}" for t, per in results.items() for n in per]
    succ = [np.mean([r["success"] for r in rows]) for per in results.values() for rows in per.values()]
    comp = [np.mean([r["compute_ms_per_action"] for r in rows]) for per in results.values() for rows in per.values()]
    ax[0].bar(range(len(labels)), succ)
    ax[0].set_ylabel("success rate")
    ax[1].bar(range(len(labels)), comp)
    ax[1].set_yscale("log")
    ax[1].set_ylabel("compute per action (ms)")
    for a in ax:
        a.set_xticks(range(len(labels)), labels, fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def main() -> None:
    args = parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    runs = shipped_runs(args.policies, args.episode_seconds, args.expert_kwargs) if args.shipped else flag_runs(args)
    seeds = range(args.seed_offset, args.seed_offset + args.seeds)
    start = time.perf_counter()
    results = evaluate(runs, seeds, args.expert_kwargs)
    (args.out / "results.json").write_text(json.dumps(results, indent=2))
    title = (f"Shipped policies against the MPC expert and the scripted driver ({args.seeds} seeds from "
             f"{args.seed_offset})" if args.shipped else
             f"Policy comparison ({args.seeds} seeds from {args.seed_offset}, control mode `{args.control_mode}`)")
    lines = table(results, title, shlex.join(["python", "scripts/compare.py", *sys.argv[1:]]))
    lines += ["", f"Wall time: {time.perf_counter() - start:.0f} s."]
    (args.out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    plot(results, args.out / "results.png")


if __name__ == "__main__":
    main()
