"""The paper's switched-system MPC + whole-body controller as an expert policy.

    from mpc_expert import MPCExpert
    expert = MPCExpert(env)              # env: any LegoWheel environment
    action, _ = expert.predict(obs)

Public names (imported on first use, so that ``import mpc_expert`` stays light):

* :class:`MPCExpert` — MPC + WBC as an SB3-style policy (:mod:`mpc_expert.expert`), and
  :class:`ExpertConfig`, its settings in one JSON-round-trippable dataclass (:mod:`mpc_expert.config`).
* :class:`ContactPointController` — the HAA robot's conventional controller (:mod:`mpc_expert.contact_point`).
* :class:`ModeSchedule` — contact-mode schedules and gaits (:mod:`mpc_expert.modes`).
* :class:`PlanOptions`, :class:`PlanInfeasible` — trajectory-mode planning (:mod:`mpc_expert.planner`).
* :class:`LegoWheelOCP`, :class:`LegoWheelMPC` — the optimal control problem and the real-time MPC.
* :class:`WbcWeights`, :class:`BalanceGains`, :class:`ImpedanceGains`, :class:`AntiSlipGains`,
  :class:`ObserverGains` — settings dataclasses.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "MPCExpert": "mpc_expert.expert",
    "ExpertConfig": "mpc_expert.config",
    "ContactPointController": "mpc_expert.contact_point",
    "ImpedanceGains": "mpc_expert.contact_point",
    "ModeSchedule": "mpc_expert.modes",
    "PlanOptions": "mpc_expert.planner",
    "PlanInfeasible": "mpc_expert.planner",
    "LegoWheelOCP": "mpc_expert.problem",
    "LegoWheelMPC": "mpc_expert.mpc",
    "WbcWeights": "mpc_expert.wbc",
    "BalanceGains": "mpc_expert.balance",
    "AntiSlipGains": "mpc_expert.anti_slip",
    "ObserverGains": "mpc_expert.torque_observer",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    """Import a public name from its module on first use."""
    if name not in _EXPORTS:
        raise AttributeError(f"module 'mpc_expert' has no attribute {name!r}")
    value = getattr(importlib.import_module(_EXPORTS[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
