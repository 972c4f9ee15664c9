"""``MPCExpert``: the MPC + WBC as a policy in the LegoWheel environments (SB3-style ``predict``).

It reads the privileged state of the environment it was built for (``env.unwrapped``), runs
the MPC at ``mpc_rate`` Hz of simulated time (on a fixed grid; at most once per step, so at the
control rate when that is lower) and the WBC at the environment's control rate (500 Hz is the
paper's architecture: ``gym.make(id, control_mode="torque", control_freq=500)``, where the
MPC runs every fifth step), and returns actions in the environment's action mode:

* ``"torque"``: the WBC's motor torques, normalised by 33.5 N m.
* ``"pd"``: joint-angle and wheel-speed targets for which the environment's PD law gives the
  WBC's torques at the start of the step (for distillation into PD-mode students). Plain plan
  targets (joint angles and wheel speeds of the plan) let the legs sag under the PD's
  steady-state error, and the trunk sank 14 cm.

Wheel contact (``wheel_contact``, ``"auto"`` picks by task):

* ``"rolling"`` (trench, stairs): the WBC's wheels roll without slipping along their heading
  (hard rows), the lateral force is free; the MPC's plan (and in trajectory mode the offline
  plan's pose) is tracked.
* ``"slip"`` (flat ground, slope): skid steering slides the wheels. Who makes the motion is
  ``drive``:

  - ``"mpc"`` (the default on flat ground and the slope at 500 Hz): the MPC plans the slide with its saturating tire and a steady-turn reference
    (:class:`~mpc_expert.reference.VelocityReference`), and the WBC tracks the plan: its state,
    its contact forces (tangential ones pinned, normal ones with weight 100: at 0.01 the trunk
    sank 10 cm in 4 s of spot turn, as nothing else holds it), its wheel torques, and its joint
    velocities and wheel accelerations as feed-forward. With a frozen plan the vehicle then
    tips within 1.3 s (``scripts/ablate_mpc.py``). On the slope the MPC's rows, tire frame and
    reference use the ground plane estimated through the wheels at each call.
  - ``"wbc"`` (the default in PD mode and below 500 Hz): the paper's linear tire, which cannot plan a slide (its plan turned
    0.00 rad/s for 0.3 commanded; tracking it made the WBC shuffle the legs instead of turning).
    The WBC's tangential contact forces are pinned to the tires' current ones (it chooses normal
  forces, accelerations and torques around them), and it tracks the velocity reference itself:
  height, level attitude, yaw and yaw rate, the standing posture (joint weight 1: nothing else
  holds the legs when the wheels slide) and Eq. (22)'s wheel speeds with the turning and forward
  parts divided by Eq. (8)'s ``1 - s``, adapted online until the measured yaw rate and speed meet
  the command (about 0.52 for the turn at 2.5 rad/s on mu = 0.6). The MPC still runs at its rate and supplies the normal
  forces and the vertical feed-forward; its joint-velocity and wheel-acceleration plan is not
  used (tracked, it drove a 1.5 Hz surge of +-0.1 m/s at 0.5 m/s). On the slope the reference
  is the estimated ground plane's (height, roll and pitch), tracked the same way: |roll| stays
  below 0.01 rad where the rolling model let it drift to 0.2 rad. Here the MPC carries little
  weight: a frozen plan does as well (``scripts/ablate_mpc.py``).

At control rates below 500 Hz the WBC runs once per step and its torques are held for the
step (zero-order hold): the feedback bandwidth drops with the rate (see ``degraded``).

Modes (``mode="auto"`` picks by terrain):

* ``"velocity"`` (flat, slope): on ``LegoWheel-Flat-v0`` the environment's own command; on the
  goal tasks, velocity mode towards the goal at the task's target speed, slowing down over the
  last ``goal_slowdown_m`` and stopping at the goal (the episode runs on to its time limit).
* ``"trajectory"`` (trench, stairs): at construction the planner (:mod:`mpc_expert.planner`)
  plans the crossing of the environment's terrain (cached by terrain parameters; a terrain it
  cannot handle raises :class:`~mpc_expert.planner.PlanInfeasible` with the reason), and again
  at each reset that finds a new terrain (one drawn from ranges,
  :mod:`legowheel_gym.terrain_ranges`; ``planned_terrain`` says which). Each episode: velocity
  mode at the plan's speed, heading aligned with +x, until the front wheels reach the plan's
  start; then the MPC tracks the plan (its states, inputs, mode schedule and wheel heights
  replace Eqs. 19-22) and the WBC steps the swinging wheels along the planned paths; when the
  plan ends, velocity mode towards the goal. ``phase`` says which part runs. With
  ``mode="trajectory"`` an infeasible plan raises; with ``"auto"`` it warns, keeps the reason in
  ``plan_error`` and drives in velocity mode (the plan is never executed; with ranges, until an
  episode's terrain it can cross). In this mode the MPC re-plans from the measured state every
  call, tracking the offline plan (the dynamics NLP's solution) with each wheel held on its
  path (:meth:`default_ocp` with ``terrain_plan``); the WBC tracks the MPC: its predicted state,
  contact forces, wheel torques, joint velocities and wheel accelerations. With the MPC's plan
  frozen during the crossing, the crossings fail (``docs/ablation.md``). That is under torque
  control at 500 Hz; where the torques are held longer (PD mode, lower rates) and with
  ``track_plan_in_wbc=True``, the WBC tracks the offline plan's pose, posture and wheel paths
  itself instead (then the crossings hold with a frozen MPC: the WBC, not the MPC, carries
  them).
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any, NamedTuple

import numpy as np

from legowheel_gym.base import LegoWheelEnv
from legowheel_gym.tire import TireParams
from mpc_expert.anti_slip import AntiSlip, unplanned_slip
from mpc_expert.balance import PlannedSupport, SupportLineBalance
from mpc_expert.codegen import BufferedFunction, compiled
from mpc_expert.config import ExpertConfig
from mpc_expert.modes import LF_RH, RF_LH, STANCE, ModeSchedule
from mpc_expert.mpc import LegoWheelMPC, StateReader
from mpc_expert.planner import (PlanInfeasible, PlanOptions, PlanReference, plan_at_start_line, plan_for_terrain,
                                prepare_start_plans, resolve_plan_options)
from mpc_expert.problem import U, X, LegoWheelOCP, default_Q, default_R
from mpc_expert.reference import VelocityReference, forward_speed
from mpc_expert.timing import ControllerTiming
from mpc_expert.torque_observer import TorqueObserver
from mpc_expert.wbc import WbcTarget, WbcWeights, WholeBodyController

__all__ = ["MPCExpert"]


PLAN_TROT_SPEED = 0.3  # m/s: the fastest trot measured stable with the balance on the MPC's plan (docs/wbc.md)


class _PlanNodes(NamedTuple):
    """A plan's nodes' CoM (N+1, 2) and wheel centres (N+1, 4, 2), world x-y, with their slopes
    over each node interval (N, ...)."""

    plan: Any
    com: np.ndarray
    com_slopes: np.ndarray
    wheels: np.ndarray
    wheel_slopes: np.ndarray


class MPCExpert:
    """See the module docstring.

    Args:
        env: a LegoWheel environment, wrapped or not.
        config: an :class:`~mpc_expert.config.ExpertConfig` (default: its defaults); any of its
            fields may also be given as a keyword, which overrides the config's value (an unknown
            keyword raises ``TypeError`` naming it). The settings, in short:

            * ``mode``: ``"auto"``, ``"velocity"`` or ``"trajectory"`` (see the module docstring).
            * ``plan_options``: trajectory mode's planner overrides of the terrain's defaults, by
              :class:`PlanOptions` field (JSON-friendly; lists become tuples).
            * ``wheel_contact``: ``"auto"`` is ``"rolling"`` on the trench and stairs (trajectory
              mode) and with a ``schedule`` that lifts wheels (trot), ``"slip"`` otherwise.
            * ``balance``: balance on diagonal wheel pairs (:mod:`mpc_expert.balance`); ``None``
              (auto): on ``LegoWheel-Flat-v0`` when the ``schedule`` has diagonal phases (a warning
              when such a schedule cannot have it). It needs rolling wheels and velocity mode on
              flat ground; when on, the WBC also holds the reference height and a level trunk in
              every phase, not the plan's first-node pose. ``balance_gains`` are its gains.
            * ``plan``: ``"mpc"`` (solve the OCP every MPC tick) or ``"frozen"``, the ablation's
              plan (every node the measured state, gravity shared by the wheels in contact;
              ``scripts/ablate_mpc.py``); ``"frozen_crossing"``: frozen only while the terrain
              plan is tracked (trajectory mode's ablation: a plan frozen from the start never
              drives to the terrain).
            * ``drive``: with sliding wheels, who makes the motion: ``"auto"`` is ``"mpc"`` on
              flat ground and the slope in torque mode at 500 Hz (the slope: 10/10 seeds crossed at
              mu = 0.5 and 0.6 with |roll| <= 0.018 rad, ``docs/paper/fig8_slope.md``; a frozen plan tips) and
              ``"wbc"`` in PD mode and below 500 Hz (there ``"mpc"`` reached only 0.87-0.93 m/s
              1-2 s after a 1 m/s step at 50 Hz). ``"wbc"``: the WBC tracks the
              velocity reference with Eq. (8)'s ``1 - s`` adapted online and pins the tires'
              current forces; the MPC supplies normal forces. ``"mpc"``: the MPC plans the slide
              (saturating tire, R = 1000 on joint velocities) and the WBC tracks the plan: its
              state, its contact forces (tangential ones pinned) and wheel torques, its joint
              velocities and wheel accelerations as feed-forward.
            * ``mpc_rate``, ``heading_gain``, ``goal_slowdown_m``, ``wheel_position_gain``,
              ``slip_time_constant``, ``track_plan_in_wbc``: see :class:`~mpc_expert.config.ExpertConfig`.
        schedule: contact-mode schedule (default all-stance driving).
        ocp: the MPC's problem (default: chosen by the schedule and the drive, see below).

    A ``schedule`` that lifts wheels is for velocity mode (in trajectory mode it raises). With one
    and no ``ocp``, the OCP's R on joint velocities is 500 instead of the paper's 80 000 (with
    ``drive="mpc"``, 1000): the plan moves the legs to lean and to place the landing wheels (the
    trot's balance, :mod:`mpc_expert.balance`; at 1000 it trotted at 0.13 m/s for 0.3, at 100 it
    overshot and tipped).
    """

    def __init__(self, env: Any, config: ExpertConfig | None = None, *, schedule: ModeSchedule | None = None,
                 ocp: LegoWheelOCP | None = None, **settings: Any) -> None:
        if config is not None and not isinstance(config, ExpertConfig):
            raise TypeError(f"config must be an ExpertConfig, got {type(config).__name__}")
        self.config = config = (config or ExpertConfig()).with_overrides(**settings)
        mode, wheel_contact, drive, plan = config.mode, config.wheel_contact, config.drive, config.plan
        balance = config.balance
        u: LegoWheelEnv = env.unwrapped
        if not isinstance(u, LegoWheelEnv):
            raise TypeError(f"MPCExpert needs a LegoWheel environment, got {type(u).__name__}")
        if u.vehicle != "legowheel":
            raise ValueError(f"MPCExpert models the LegoWheel (no HAA joints); vehicle={u.vehicle!r} needs "
                             "the conventional controller, mpc_expert.contact_point.ContactPointController")
        self.env = u
        self._dt = u.dt  # the control period (MujocoEnv.dt reads the model's options anew: 3 us a call)
        modes = [] if schedule is None else list(schedule.modes)
        lifts = any(m != STANCE for m in modes)
        tracks_plan = mode == "trajectory" or (mode == "auto" and u.terrain.stepped)
        if lifts and tracks_plan:
            raise ValueError("a schedule that lifts wheels is for velocity mode (mode='velocity'); trajectory mode "
                             "takes its contact schedule from the plan and drives in stance before and after it")
        if wheel_contact == "auto":  # rolling where a terrain plan is tracked or wheels lift, slip elsewhere
            wheel_contact = "rolling" if u.terrain.stepped or lifts else "slip"
        self.wheel_contact = wheel_contact
        slip = wheel_contact == "slip"
        if drive == "auto":  # the MPC drives sliding wheels at 500 Hz torque control (see the Args)
            drive = "mpc" if slip and not self._zero_order_hold(u) else "wbc"
        if drive == "mpc" and not slip:
            raise ValueError("drive='mpc' is for sliding wheels in velocity mode (wheel_contact='slip': flat ground, "
                             f"slope); got wheel_contact={wheel_contact!r}")
        self.drive = drive
        # trajectory mode: the WBC tracks the MPC under 500 Hz torque control; where its torques
        # are held longer (PD mode, lower rates) it tracks the offline plan itself (the stairs'
        # climb in PD mode at 100 Hz touched the trunk down at 25 s tracking the MPC)
        track = config.track_plan_in_wbc
        self.track_plan_in_wbc = self._zero_order_hold(u) if track is None else track
        if ocp is None:
            # drive="mpc": the saturating tire, whose plan slides the wheels (the plan turns the
            # vehicle); otherwise the paper's linear tire
            ocp = self.default_ocp(lifts, drive, u.tire_params, terrain_plan=tracks_plan and not self.track_plan_in_wbc)
        # on the obstacle tasks the ground is estimated as a plane through the wheels (the slope)
        self.mpc = LegoWheelMPC(ocp, schedule=schedule, ground="flat" if u.command_size == 2 else "plane",
                                ramp_lead=config.ramp_lead)
        # with sliding wheels nothing but the joint task holds the legs' posture (weight 0.1: the
        # trunk rolled 0.025 rad in a spot turn; 0.01: the legs splayed and it sank 8 cm)
        weights = WbcWeights(joints=1.0, forces=100.0 if drive == "mpc" else 0.01) if slip else None
        self.wbc = WholeBodyController(weights=weights, wheel_radius=u.info.wheel_radius_m,
                                       torque_limit=u.info.torque_limit_Nm)
        self.plan_source = plan
        self.mpc_period = 1.0 / config.mpc_rate
        self.degraded = u.control_mode == "torque" and u.control_freq < 500
        self.mpc_rate_effective = min(config.mpc_rate, u.control_freq)
        self.timing = ControllerTiming()
        self.reset_solves = 0  # MPC calls made at reset (in the status counts, not in the timing)
        self._read_state = StateReader(u.model)
        self.anti_slip = AntiSlip(config.anti_slip) if config.anti_slip is not None else None
        if self.anti_slip is not None:
            fn = self.mpc.ocp.slip_velocities
            self._slip_velocities = BufferedFunction(compiled(fn) if self.mpc.ocp.compile else fn)
        self.pd_targets = self.pd_clipped = 0  # leg PD targets given / clipped to the action range
        auto = mode == "auto"
        if auto:
            mode = "trajectory" if u.terrain.stepped else "velocity"
        if mode == "trajectory" and slip:
            raise ValueError("wheel_contact='slip' is for velocity mode; trajectory mode tracks its plan "
                             "with rolling wheels (wheel_contact='rolling' or 'auto')")
        self.mode = mode
        self.plan = self._base_plan = None
        self.plan_error: str | None = None
        self.replan_failures = 0
        self._auto_mode = auto
        self._tracks_terrain = mode == "trajectory"  # each episode's terrain is planned (see reset)
        if plan == "frozen_crossing" and not self._tracks_terrain:
            raise ValueError("plan='frozen_crossing' freezes the plan while a terrain plan is tracked: it needs "
                             f"trajectory mode (trench, stairs), got mode={mode!r} on {u.terrain.name!r}")
        self._planned_terrain = None
        if self._tracks_terrain:
            self._plan_terrain(u.terrain)
        diagonal = any(m in (LF_RH, RF_LH) for m in modes)
        if balance is None:
            balance = diagonal and self.mode == "velocity" and u.command_size == 2 and not slip
            if diagonal and not balance and self.mode == "velocity":
                warnings.warn("MPCExpert: a schedule with diagonal phases but no balance on them "
                              f"(wheel_contact={self.wheel_contact!r}, terrain={u.terrain.name!r}; the balance needs "
                              "rolling wheels on LegoWheel-Flat-v0): expect the vehicle to tip within seconds",
                              stacklevel=2)
        elif balance and (self.mode != "velocity" or u.command_size != 2 or slip):
            raise ValueError("balance=True needs velocity mode on LegoWheel-Flat-v0 with rolling wheels "
                             f"(mode={self.mode!r}, terrain={u.terrain.name!r}, wheel_contact={self.wheel_contact!r})")
        self.balance = SupportLineBalance(u.model, u.data, self.mpc.ocp.params, config.balance_gains) if balance else None
        ff = config.angular_feedforward
        self.angular_feedforward = (not slip and not balance) if ff is None else ff
        if self.balance is not None:
            self.wbc.w.base = self.balance.gains.base_weight
        if self.balance is not None and self.balance.tracks_plan:
            if self.balance.gains.placement_lookahead_s > self.mpc.ocp.horizon_s:
                raise ValueError(f"BalanceGains.placement_lookahead_s ({self.balance.gains.placement_lookahead_s:g} s) "
                                 f"reaches past the MPC's horizon ({self.mpc.ocp.horizon_s:g} s)")
            # compiled and called on buffers: the mapped function's ordinary call took 0.31 ms a plan, this 0.013
            fn = self.mpc.ocp.wheel_centres.map(self.mpc.ocp.num_nodes + 1)
            self._node_wheel_centres = BufferedFunction(compiled(fn) if self.mpc.ocp.compile else fn)
        if drive == "mpc" and u.friction_range is not None:
            warnings.warn(f"MPCExpert: drive='mpc' plans the slide with the tire of mu = {u.tire_params.mu:g} "
                          f"(the environment's at construction) while friction is drawn from {u.friction_range} per "
                          "episode; the WBC uses each episode's mu", stacklevel=2)
        observe = config.torque_observer
        if observe is None:  # where it is exact and measured: one simulation substep per torque-control tick
            observe = (self.mode == "trajectory" and u.control_mode == "torque"
                       and abs(u.dt - u.model.opt.timestep) < 1e-12)
        self.torque_observer = self._new_observer() if observe else None
        self._user_schedule = self.mpc.schedule
        self._velocity_reference = self.mpc.reference
        self.reset()
        self._load_kernels()

    def _new_observer(self) -> TorqueObserver:
        u = self.env
        return TorqueObserver(self.wbc.robot.act_v, self.wbc.robot.wheel_v, u.info.wheel_radius_m, u.dt,
                              self.config.observer_gains)

    def _load_kernels(self) -> None:
        """Run the torque path once on throwaway copies of the WBC, the anti-slip and the observer,
        so that their compiled kernels are loaded from numba's on-disk cache now (in a new process
        that took 80 ms inside the first ``predict()``); the expert's own WBC, anti-slip and observer
        are untouched. An expert built before ``env.reset()`` loads them in its first ``predict()``."""
        u = self.env
        if not u.has_reset:  # no state to run from: the first predict() loads them
            return
        plan = self.mpc.plan
        tp = float(plan.times[0])
        ground = self._ground
        target = self.wbc_target(plan.state_at(tp), plan.input_at(tp), tp)
        self._ground = ground  # the first predict() sets it, as without this
        q, v = self.wbc.robot.from_mujoco(u.model, u.data)
        wbc = WholeBodyController(self.wbc.robot, self.wbc.w, self.wbc.r, self.wbc.torque_limit)
        anti_slip = AntiSlip(self.anti_slip.gains) if self.anti_slip is not None else None
        observer = self._new_observer() if self.torque_observer is not None else None
        x_now = self._read_state(u.data)
        for t in (u.time_s, u.time_s + u.dt):  # the second: the observer's estimate from the first's tick
            self._torques(q, v, target, x_now, t, wbc, anti_slip, observer)

    @staticmethod
    def _zero_order_hold(env: LegoWheelEnv) -> bool:
        """Whether the WBC's torques are held for longer than a 500 Hz tick (PD mode, or a lower rate)."""
        return env.control_mode != "torque" or env.control_freq < 500

    @staticmethod
    def default_ocp(lifts: bool, drive: str, tire: TireParams, terrain_plan: bool = False) -> LegoWheelOCP:
        """The OCP for a schedule that lifts wheels (or not) and a ``drive``: the paper's Q and R,
        except R = 500 on joint velocities when wheels lift (the trot), 1000 when the MPC drives, and with
        ``drive="mpc"`` the saturating tire with the environment's parameters ``tire`` (mu and
        stiffnesses; the default drive keeps the MPC's default tire) and Q = 100 on wheel speeds
        (1000 held the plan to the steady-turn wheel speeds, whose geometry is the standing
        posture's: the spot turn settled 6 % fast; 10 let it settle 18 % slow).

        ``terrain_plan``: trajectory mode with the WBC tracking the MPC's prediction. The MPC's
        plan then carries the posture and the wheels, so it gets the wheel-position rows
        (``wheel_position_time_constant`` 0.1 s: each wheel held on its planned path along the
        heading), R = 50 on joint velocities (the paper's 80000 all but froze the predicted legs,
        which drifted from the plan) and Q = 10 on wheel speeds (the position rows, not the
        plan's speeds, say where a wheel rolls)."""
        Q, R = default_Q(), default_R()
        if lifts and drive != "mpc":  # the trot: the plan leans and places the wheels with the legs
            R[U.uj] = 500.0
            return LegoWheelOCP(Q=Q, R=R, tire_model="linear")
        if terrain_plan:
            Q[X.w] = 10.0
            R[U.uj] = 50.0
            return LegoWheelOCP(Q=Q, R=R, tire_model="linear", wheel_position_time_constant=0.1)
        if lifts or drive == "mpc":
            R[U.uj] = 1000.0
        if drive == "mpc":
            Q[X.w] = 100.0
            return LegoWheelOCP(Q=Q, R=R, tire=tire, tire_model="saturating")
        return LegoWheelOCP(Q=Q, R=R, tire_model="linear")

    def _plan_terrain(self, terrain: Any) -> None:
        """Trajectory mode: plan the crossing of ``terrain`` straight ahead (cached on disk by the
        terrain's parameters; checked before it is ever tracked). A terrain it cannot cross raises
        :class:`~mpc_expert.planner.PlanInfeasible` with ``mode="trajectory"``; with ``"auto"`` it
        warns, keeps the reason in ``plan_error`` and drives in velocity mode (the plan is never
        executed) until a terrain it can cross."""
        u = self.env
        self.plan_options = resolve_plan_options(terrain, self.config.plan_options,
                                                 speed=float(getattr(u, "target_speed", PlanOptions.speed)))
        self._planned_terrain = terrain
        self.plan_error = None
        self.mode = "trajectory"
        try:
            self._base_plan = plan_for_terrain(terrain, self.plan_options)
        except PlanInfeasible as err:
            if not self._auto_mode:
                raise
            self._base_plan = None
            self.plan_error = str(err)
            warnings.warn(f"MPCExpert: no feasible plan for {terrain!r}: {err}; using velocity mode",
                          stacklevel=3)  # the caller of MPCExpert() or of reset()
            self.mode = "velocity"
        self.plan = self._base_plan

    @property
    def planned_terrain(self) -> Any:
        """The terrain (a :class:`legowheel_gym.terrain.Terrain`) whose crossing the expert planned
        last: the episode's after :meth:`reset` in trajectory mode (each reset re-plans a terrain
        that changed, e.g. one drawn from ranges); None where no terrain is planned (flat, slope)."""
        return self._planned_terrain

    @property
    def plan_reference(self) -> PlanReference | None:
        """The offline plan as the MPC tracks it, on the expert's clock: set at the hand-over at the
        plan's start line, kept until the next reset (None before the hand-over and in velocity mode)."""
        return self._plan_ref

    def reset(self) -> None:
        """Start an episode (call after ``env.reset()``): forget the plan and the warm start, in
        trajectory mode plan the episode's terrain where it changed (``env.unwrapped.terrain``,
        drawn per episode from ranges) and the crossing for the episode's heading (seconds per new
        terrain or heading, then cached on disk; measured for both plans: a new trench 3.1-3.3 s,
        new stairs 8-17 s, 15-30 ms when cached), and make the first MPC call from the current
        state. Called before ``env.reset()``, the first ``predict()`` notices the stale state and
        resets again; not called after a reset that drew a new terrain, the first ``predict()``
        notices the terrain and resets."""
        terrain = self.env.terrain
        if self._tracks_terrain and terrain is not self._planned_terrain:
            if terrain != self._planned_terrain:
                self._plan_terrain(terrain)
            self._planned_terrain = terrain  # an equal terrain drawn again: the same plan
        self._velocity_reference.turn_efficiency = self._velocity_reference.drive_efficiency = 1.0
        self.mpc.set_reference(self._velocity_reference)
        self.mpc.reset()
        self.mpc.schedule = self._user_schedule
        self._next_mpc = -1.0
        self._prepared: tuple[float, np.ndarray] | None = None  # (time, state) of the plan made at reset
        self._plan_t = 0.0
        self._ground = None
        self._plan_ref: PlanReference | None = None
        self._velocity_ref_state = None  # (time, reference state) of the last MPC call
        self.plan = self._base_plan
        self.phase = "approach" if self.mode == "trajectory" else "velocity"
        self._warned_trot_turn = self._warned_trot_speed = False
        self._trot_yaw: float | None = None  # the trot's heading reference (balance on)
        self._trot_speed_integral = 0.0  # m, of the speed error over the trot (balance on the plan)
        self._plan_node_cache: _PlanNodes | None = None  # the current plan's nodes, for the trot's balance
        if self.balance is not None:
            self.balance.reset()
        if self.anti_slip is not None:
            self.anti_slip.reset()
        if self.torque_observer is not None:
            self.torque_observer.reset()
        if self.mode == "trajectory":
            # plan ahead for this episode's heading (seconds, once per 5 mrad of heading, then
            # cached on disk): the hand-over at the start line only looks the plan up
            heading, error = prepare_start_plans(self.env.terrain, self.plan_options, float(self.env.roll_pitch_yaw()[2]))
            self._prepared_headings = () if heading is None else (heading,)
            if error is not None:
                warnings.warn(f"MPCExpert: no plan for this episode's heading ({error}); the straight-ahead "
                              "plan will be tracked", stacklevel=2)
        self._plan_now()

    def _plan_now(self) -> None:
        """The first MPC call, from the current state, now: its cold start (20 iterations, and in
        a new process the loading of the compiled kernels) took 0.1-0.6 s inside the first
        ``predict()``. That call uses this plan if the environment has not moved since; else it
        plans afresh, as without this."""
        u = self.env
        t = u.time_s
        if not u.has_reset:  # nothing to plan from yet (the model's qpos0, in the ground): at the first predict
            self._prepared = (math.nan, None, None)
            return
        if self.mode == "trajectory":
            self._update_phase(t)
        self._mpc_tick(t, timed=False)
        self.reset_solves += 1
        self._prepared = (t, self._read_state(u.data), self._command())

    def _update_phase(self, t: float) -> None:
        """Trajectory mode: hand over to the plan at its start point, back to velocity mode after."""
        u = self.env
        if self.phase == "approach":
            front_x = float(u.wheel_positions()[:2, 0].mean())
            if front_x >= self.plan.start_front_x:
                # the plan for the heading actually reached, prepared at reset (planner.plan_at_start_line;
                # the student's PlanFeatures hands over the same way)
                yaw = float(u.roll_pitch_yaw()[2])
                self.plan, t0, error = plan_at_start_line(u.terrain, self.plan_options, self._base_plan, yaw, t,
                                                          front_x, compute=False, prepared=self._prepared_headings)
                if error is not None:  # the straight-ahead plan checked at construction
                    self.replan_failures += 1
                    warnings.warn(f"MPCExpert: no plan for the heading reached ({yaw:.3f} rad): {error}; "
                                  "tracking the nearest of the plans prepared and the straight-ahead one", stacklevel=2)
                com_y = float(u.data.subtree_com[u.trunk_id][1])
                self._plan_ref = PlanReference(self.plan, t0, y_offset=com_y - float(self.plan.x_ref[0, X.p_y]))
                self.mpc.set_reference(self._plan_ref)
                self.mpc.schedule = self._plan_ref.schedule()
                self.phase = "plan"
        elif self.phase == "plan" and t >= self._plan_ref.t_end:
            self.mpc.set_reference(self._velocity_reference)
            self.mpc.schedule = ModeSchedule.stance()
            self.phase = "velocity"

    # -- command -----------------------------------------------------------------------------
    def _command(self) -> tuple[float, float]:
        u = self.env
        if self.phase == "approach":  # drive straight at the plan's speed, heading along +x
            return float(self.plan.options.speed), float(-self.config.heading_gain * u.roll_pitch_yaw()[2])
        cmd = u.command_vector()
        if cmd.size == 2:
            return float(cmd[0]), float(cmd[1])
        dx, dy, speed = cmd
        if dx <= 0.0:  # at or past the goal: stop there (the episode runs on to its time limit)
            return 0.0, 0.0
        # slow down over the last metre (the stairs' landing ends 1.2 m past the goal)
        return float(speed * min(1.0, dx / self.config.goal_slowdown_m)), float(self.config.heading_gain * np.arctan2(dy, dx))

    # -- policy ------------------------------------------------------------------------------
    def predict(self, obs: Any = None, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Action for the environment's current (privileged) state; ``obs`` is not needed."""
        u = self.env
        m, d = u.model, u.data
        t = u.time_s
        if self._prepared is not None and not self._prepared_for(t):
            self.reset()  # the environment moved, or the command changed, since the expert's reset
        elif self._tracks_terrain and u.terrain is not self._planned_terrain:
            self.reset()  # an environment reset drew a new terrain, and the expert was not reset
        self._prepared = None
        if self.mode == "trajectory":
            self._update_phase(t)
        if t >= self._next_mpc - 1e-9:
            self._mpc_tick(t)
        plan = self.mpc.plan
        tp = t - self._plan_t + plan.times[0]
        xs = plan.state_at(tp)
        us = plan.input_at(tp)
        start = time.perf_counter()
        wheels = self._plan_ref.wheels_at(tp) if self.phase == "plan" else None  # planned wheel paths
        if self.phase == "plan" and self.track_plan_in_wbc:
            xs = self._offline_plan_state(tp, wheels)
        elif self.wheel_contact == "slip" and self.drive == "wbc" and self._velocity_ref_state is not None:
            xs, us = self._velocity_reference_targets(xs, us, tp)
        # the measured state, read once per tick for the balance and the anti-slip
        x_now = self._read_state(d) if self.balance is not None or self.anti_slip is not None else None
        if self.balance is not None:
            xs = self._balance_pose(xs, x_now)
        target = self.wbc_target(xs, us, tp, wheels)
        if self.balance is not None:
            vx_cmd, wz_cmd = self._command()
            planned = None
            if self.balance.applies(target.stance):
                self._warn_trot_command(vx_cmd, wz_cmd)
                planned = self._planned_support(tp) if self.balance.tracks_plan else None
            target = self.balance.apply(target, x_now, u.wheel_positions(), vx_cmd, self._dt, u.tires.fy, planned)
        q, v = self.wbc.robot.from_mujoco(m, d)
        tau = self._torques(q, v, target, x_now, t, self.wbc, self.anti_slip, self.torque_observer)
        self.timing.wbc.add(time.perf_counter() - start)
        if u.control_mode == "pd":
            return self._pd_targets(tau), state
        return (tau / u.info.torque_limit_Nm).astype(np.float32), state

    def _warn_trot_command(self, vx_cmd: float, wz_cmd: float) -> None:
        """Once per episode each: a command on a diagonal pair that the trot's settings do not
        follow (docs/wbc.md, "Trot"): a turn, or with the plan's balance a speed beyond the
        0.3 m/s measured (0.4 tipped at 9.3 s, 0.5 at 5.4 s, 0.8 at 1.9 s; the law trotted 0.8)."""
        if (self.balance.tracks_plan and abs(vx_cmd) > PLAN_TROT_SPEED + 1e-9 and not self._warned_trot_speed):
            warnings.warn(f"MPCExpert: the trot balanced by the MPC's plan (BalanceGains(target='plan')) was measured "
                          f"stable up to {PLAN_TROT_SPEED:g} m/s; at {vx_cmd:.2f} m/s it may tip; "
                          "BalanceGains(target='law') trotted 0.8 m/s", stacklevel=3)
            self._warned_trot_speed = True
        if abs(wz_cmd) > 0.05 and not self._warned_trot_turn:
            self._warn_trot_turn(wz_cmd)

    def _warn_trot_turn(self, wz_cmd: float) -> None:
        """A yaw-rate command on a diagonal pair that the trot's settings do not follow."""
        gains = self.balance.gains
        if gains.lateral == "no_slip":  # on two wheels the lateral no-slip rows leave no way to yaw
            warnings.warn(f"MPCExpert: with BalanceGains(lateral='no_slip') the trot does not turn; the "
                          f"yaw-rate command ({wz_cmd:.2f} rad/s) is not followed on a diagonal pair", stacklevel=4)
        elif gains.target == "plan":  # the plan's linear tire cannot slide the pair round
            warnings.warn(f"MPCExpert: the trot is the MPC plan's (BalanceGains(target='plan')), which does not turn "
                          f"on a diagonal pair: a yaw-rate command ({wz_cmd:.2f} rad/s) rolls the trunk and may tip "
                          "it; BalanceGains(target='law') turns while trotting", stacklevel=4)
        else:
            return
        self._warned_trot_turn = True

    def _torques(self, q: np.ndarray, v: np.ndarray, target: WbcTarget, x_now: np.ndarray | None, t: float,
                 wbc: WholeBodyController, anti_slip: AntiSlip | None, observer: TorqueObserver | None) -> np.ndarray:
        """The motor torques for ``target`` from these parts: the observer's estimate of the last
        control step's disturbance, the WBC's QP, Eq. (35)'s anti-slip on the wheels, the
        observer's compensation."""
        u, d = self.env, self.env.data
        if observer is not None:  # the last control step's disturbance, from the tick remembered below
            tires = u.tires
            observer.estimate(v, t, d.qfrc_actuator, d.qfrc_constraint, np.stack([tires.fx, tires.fy], axis=1),
                              tires.contact_normal)
        tau = wbc.compute(q, v, target, u.tire_params.mu)
        if anti_slip is not None:
            wheels = slice(u.n_leg, None)  # the actuators: legs, then wheels
            tau[wheels] = self._anti_slip_torques(tau[wheels], x_now, target, anti_slip)
        if observer is not None:
            observer.remember(wbc.last_kinematics, v, t)
            tau = observer.compensated(tau, u.info.torque_limit_Nm)
        return tau

    def _offline_plan_state(self, tp: float, wheels: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        """Trajectory mode: the WBC tracks the offline plan's pose and posture at plan time ``tp``
        (the MPC supplies forces and torques); its rolling wheels the planned speed plus a
        correction of each wheel's position error from the planned paths ``wheels`` (the WBC's
        wheel-speed task outweighs a wheel-position task by 1 / r^2)."""
        xs = self._plan_ref.state_at(tp)
        pos = wheels[0]
        heading = np.array([math.cos(xs[X.yaw]), math.sin(xs[X.yaw])])
        err = heading @ (pos[:2] - self.env.wheel_positions()[:, :2].T)
        xs[X.w] += self.config.wheel_position_gain * err / self.mpc.ocp.params.wheel_radius
        return xs

    def _velocity_reference_targets(self, xs: np.ndarray, us: np.ndarray, tp: float) -> tuple[np.ndarray, np.ndarray]:
        """Sliding wheels with ``drive="wbc"``: the plan's state ``xs`` and input ``us`` at plan
        time ``tp`` with the velocity reference's height, attitude, yaw (rate), posture and
        slip-compensated Eq. (22) wheel speeds; the MPC supplies the normal forces (the
        tangential ones are the tires')."""
        t_ref, xr = self._velocity_ref_state
        xs, us = xs.copy(), us.copy()
        for part in (X.v_z, X.omega, X.p_z, X.roll_pitch, X.q, X.w):
            xs[part] = xr[part]
        xs[X.yaw] = xr[X.yaw] + xr[X.yaw_rate] * (tp - t_ref)
        # and none of the MPC's joint-velocity and wheel-acceleration plan: tracked, they drove
        # a 1.5 Hz surge of +-0.1 m/s at 0.5 m/s (the plan's tire cannot slide)
        us[U.uj] = us[U.a] = 0.0
        return xs, us

    def _balance_pose(self, xs: np.ndarray, x_now: np.ndarray) -> np.ndarray:
        """The balance's pose target: the plan's state ``xs`` with the reference height, a level
        trunk, and the reference's yaw and yaw rate (the plan's first node is the measured pose
        ``x_now``, and the MPC's rolling tire cannot plan a turn)."""
        xs = xs.copy()
        xs[X.p_z] = self._velocity_reference.com_height
        xs[X.roll_pitch] = 0.0
        xs[X.omega_xy] = 0.0
        if self._velocity_ref_state is not None:
            # the heading integrates the yaw-rate command (re-anchoring it to the measured yaw
            # at every MPC call, as the velocity reference does, left the turn 5-10 % short),
            # held within 0.1 rad of the measured yaw
            wz_ref = float(self._velocity_ref_state[1][X.yaw_rate])
            yaw = float(x_now[X.yaw])
            if self._trot_yaw is None:
                self._trot_yaw = yaw
            self._trot_yaw += wz_ref * self._dt
            self._trot_yaw = yaw + float(np.clip(math.remainder(self._trot_yaw - yaw, 2 * math.pi), -0.1, 0.1))
            xs[X.yaw_rate] = wz_ref
            xs[X.yaw] = self._trot_yaw
        return xs

    def _planned_support(self, tp: float) -> PlannedSupport:
        """The MPC plan's CoM and wheel centres at plan time ``tp`` (between its nodes, with the
        node interval's velocities) and its wheel centres the balance's ``placement_lookahead_s``
        later: what the trot's balance tracks (``target="plan"``)."""
        plan = self.mpc.plan
        nodes = self._plan_nodes(plan)
        k, dt = self._plan_interval(plan, tp)
        centres = nodes.wheels[k] + dt * nodes.wheel_slopes[k]
        lookahead = self.balance.gains.placement_lookahead_s
        kl, dtl = self._plan_interval(plan, tp + lookahead)
        landing = nodes.wheels[kl] + dtl * nodes.wheel_slopes[kl]
        return PlannedSupport(com=nodes.com[k] + dt * nodes.com_slopes[k], com_velocity=nodes.com_slopes[k],
                              wheels=centres, wheel_velocities=nodes.wheel_slopes[k], landing=landing,
                              landing_velocities=(landing - centres) / lookahead if lookahead > 0
                              else nodes.wheel_slopes[kl])

    def _plan_nodes(self, plan: Any) -> _PlanNodes:
        """The plan's nodes' CoM and wheel centres (world x-y) and their slopes, computed once per
        plan (one mapped call for the wheels) and kept until the next."""
        if self._plan_node_cache is None or self._plan_node_cache.plan is not plan:
            centres = self._node_wheel_centres(plan.x.ravel())[0]  # (3, 4 (N+1)): the nodes' wheels side by side
            wheels = centres.reshape(3, 4, -1, order="F")[:2].transpose(2, 1, 0).copy()  # the buffer is reused
            com = plan.x[:, X.p_xy]
            h = np.diff(plan.times)
            self._plan_node_cache = _PlanNodes(plan, com, np.diff(com, axis=0) / h[:, None], wheels,
                                               np.diff(wheels, axis=0) / h[:, None, None])
        return self._plan_node_cache

    @staticmethod
    def _plan_interval(plan: Any, t: float) -> tuple[int, float]:
        """The plan's node interval holding ``t`` and the time into it (at most its length)."""
        k = plan.interval_at(t)
        return k, min(t - plan.times[k], plan.times[k + 1] - plan.times[k])

    def _trot_speed_command(self, vx: float, x: np.ndarray, t: float) -> float:
        """The MPC's speed command in the plan-carried trot: the command raised by the integral
        of the measured speed error over the diagonal phases (offset-free tracking: the plan's
        speed lags its reference on two wheels), within ``max_speed_boost``."""
        gains = self.balance.gains
        if not self.balance.applies(self.mpc.schedule.flags_at(t)):
            return vx  # all wheels down: the command as it is (the integral is kept for the next two-wheel phase)
        self._trot_speed_integral += (vx - forward_speed(x)) * self.mpc_period
        boost = gains.speed_ki * self._trot_speed_integral
        if abs(boost) > gains.max_speed_boost:  # no wind-up beyond the bound
            boost = math.copysign(gains.max_speed_boost, boost)
            self._trot_speed_integral = boost / gains.speed_ki
        return vx + boost

    def _mpc_tick(self, t: float, timed: bool = True) -> None:
        """One MPC call at time ``t``: the command, the measured state, the plan (solved or
        frozen) and the velocity reference's state at ``t`` for the WBC targets. ``timed``: count
        it in :attr:`timing` (the call at reset, with its cold start, is not a control call)."""
        d = self.env.data
        start = time.perf_counter()
        x = self._read_state(d)
        if isinstance(self.mpc.reference, VelocityReference):
            vx, wz = self._command()
            if self.balance is not None and self.balance.tracks_plan and timed:
                vx = self._trot_speed_command(vx, x, t)
            self.mpc.set_command(vx, wz)
        by_reference = self.wheel_contact == "slip" and self.drive == "wbc"
        if by_reference and isinstance(self.mpc.reference, VelocityReference):
            self._adapt_slip(x)
        if self.plan_source == "frozen" or (self.plan_source == "frozen_crossing" and self.phase == "plan"):
            self.mpc.hold(x, t)
        else:
            self.mpc.solve(x, t)
        wants_reference = by_reference or self.balance is not None
        if wants_reference and isinstance(self.mpc.reference, VelocityReference):
            # the reference at this call (attitude level on flat ground, parallel to the
            # estimated ground plane; yaw and yaw rate), for the WBC targets below
            xr = self.mpc.reference.states(np.array([t, t + self.mpc.ocp.dt]), x)
            self._velocity_ref_state = (t, xr[0].copy())
        self._plan_t = t
        # next call on the fixed grid k * period (no drift when period is not a whole
        # number of control steps); below mpc_rate of control, that is every step
        self._next_mpc = (math.floor(t / self.mpc_period + 1e-9) + 1) * self.mpc_period
        if timed:
            self.timing.mpc.add(time.perf_counter() - start)

    def _anchored_to_command(self) -> bool:
        """Whether the anti-slip's anchor is the command's steady wheel speeds: with ``drive="mpc"``
        in velocity mode (the plan starts at the measured state, a spinning wheel included; and the
        reference's ramp is held near the measured speed, so its current wheel speeds lag an
        acceleration: with them as the anchor a 1.5 m/s step on ice stalled at 1.44 m/s). Else the
        anchor is the WBC's target (the reference's, the terrain plan's, or the balance's)."""
        return self.drive == "mpc" and self.phase == "velocity" and isinstance(self.mpc.reference, VelocityReference)

    def _anti_slip_torques(self, wheel_torque: np.ndarray, x: np.ndarray, target: WbcTarget,
                           anti_slip: AntiSlip) -> np.ndarray:
        """Eq. (35) on the torques of the wheels in the ``target``'s stance, given the measured state
        ``x``, for each one's slip beyond its anchor (the wheel centres' speeds along their
        headings from the measured state; a lifted wheel has no slip).

        Anchored to the command, a wheel rolling through a planned speed change is off its anchor
        too (behind it while speeding up, ahead of it while slowing down): there the law acts only
        on slip in the direction of the wheel's torque, a wheel spun ahead by a driving torque or
        dragged behind by a braking one. Fig. 9's step: without that rule the law pushed
        planned-rolling wheels by up to 2.1 N m each. The WBC's target moves with the plan, so
        there either sign is slip the plan did not ask for."""
        u = self.env
        to_command = self._anchored_to_command()
        anchor = self.mpc.reference.steady_state()[0] if to_command else target.wheel_speed
        sv = self._slip_velocities(x, self._read_state.leg_velocities(u.data), self.mpc.ground_normal)[0]
        slip = unplanned_slip(x[X.w], anchor, sv[0], u.info.wheel_radius_m, anti_slip.gains.min_speed)
        acting = target.stance & (slip * wheel_torque > 0.0) if to_command else target.stance
        return anti_slip.apply(wheel_torque, np.where(acting, slip, 0.0), self._dt, u.info.torque_limit_Nm)

    def _prepared_for(self, t: float) -> bool:
        """Whether the plan made at reset is for this time, state and command (no step since)."""
        t0, x0, command = self._prepared
        return (abs(t - t0) < 1e-12 and np.array_equal(self._read_state(self.env.data), x0)
                and self._command() == command)

    def _adapt_slip(self, x: np.ndarray) -> None:
        """Eq. (8)'s ``1 - s``, adapted online so that the measured yaw rate and speed meet the command.

        A skid-steer turn slides: with Eq. (22)'s no-slip wheel speeds the vehicle turns at about
        half the command (measured: 1.03 rad/s for 2.5 with the scripted driver), and a fast turn
        drags the forward speed down with it. The velocity reference divides the turning and the
        forward part of Eq. (22) by ``turn_efficiency`` and ``drive_efficiency``; the inverse of
        each integrates the relative error of its rate (gain ``1 / slip_time_constant``), within
        [1, 5], held while its command is below 0.02 (rad/s, m/s); the forward one only while
        turning (|wz| >= 0.2 rad/s), relaxing back to 1 otherwise.
        """
        ref = self._velocity_reference
        v_heading = float(forward_speed(x))
        rate = self.mpc_period / self.config.slip_time_constant
        turning = abs(ref.wz) >= 0.2
        for attr, cmd, measured in (("turn_efficiency", ref.wz, float(x[X.yaw_rate])),
                                    ("drive_efficiency", ref.vx, v_heading)):
            gain = 1.0 / getattr(ref, attr)
            if attr == "drive_efficiency" and not turning:
                # driving straight the wheels barely slip: back to 1 (adapting there wound up
                # during every acceleration and overshot: 0 -> 1 m/s settled in 0.80 s, not 0.29)
                gain = 1.0 + (gain - 1.0) * (1.0 - rate)
            elif abs(cmd) >= 0.02:
                err = (cmd - measured) / max(abs(cmd), 0.1) * math.copysign(1.0, cmd)
                gain = float(np.clip(gain + rate * err, 1.0, 5.0))
            setattr(ref, attr, 1.0 / gain)

    def _pd_targets(self, tau: np.ndarray) -> np.ndarray:
        """PD targets whose PD torque, at this instant, is the WBC's ``tau``.

        Legs: ``q* = q + (tau + kd qd) / kp``; wheels: ``w* = w + tau / kd_wheel``. The environment's
        PD loop then starts the step with the WBC's torques and stiffens around them. A leg target
        beyond the action range (``action_scale_rad`` around the standing posture) is clipped and
        its torque is then not the WBC's; ``stats()["pd_clipped_fraction"]`` counts them (stairs at
        the default 0.5 rad: the reconfigured legs plus ``tau / kp`` exceed it, and seed 0 tipped
        at 30 s; with ``action_scale_rad=1.0`` it climbs).
        """
        u, d = self.env, self.env.data
        q, qd = d.qpos[u.leg_qadr], d.qvel[u.leg_dadr]
        w = d.qvel[u.wheel_dadr]
        a = np.zeros(12)
        a[:8] = (q + (tau[:8] + u.kd_joint * qd) / u.kp_joint - u.info.default_leg_qpos) / u.action_scale_rad
        a[8:] = (w + tau[8:] / u.kd_wheel) / u.max_wheel_speed
        self.pd_targets += 8
        self.pd_clipped += int(np.count_nonzero(np.abs(a[:8]) > 1.0))
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def wbc_target(self, xs: np.ndarray, us: np.ndarray, t: float,
                   wheels: tuple[np.ndarray, np.ndarray] | None = None) -> WbcTarget:
        """The WBC's target for the plan's state ``xs`` and input ``us`` at plan time ``t`` (with
        ``wheels``, the planned wheel centres and velocities, (3, 4) each): what ``predict`` hands
        the WBC before the balance edits it."""
        u, d, P = self.env, self.env.data, self.mpc.ocp.params
        trunk = u.trunk_id
        sliding = self.wheel_contact == "slip"
        com_offset = d.subtree_com[trunk] - d.xpos[trunk]
        lam = us[U.lam].reshape(4, 3).T
        stance = self.mpc.schedule.flags_at(t)
        base_acc = P.gravity + lam.sum(axis=1) / P.total_mass
        if self._ground is None:
            self._ground = float(np.min(u.wheel_positions()[:, 2])) - P.wheel_radius
        sched = self.mpc.schedule
        swing_x = swing_vx = None
        if wheels is not None:  # trajectory mode: the planned wheel paths (world)
            pos, vel = wheels
            swing_x, swing_vx, swing_z, swing_vz = pos[0], vel[0], pos[2], vel[2]
        else:
            heights, swing_vz = sched.swing_targets(t)
            swing_z = self._ground + P.wheel_radius + heights
        return WbcTarget(
            base_pos=xs[X.p] - com_offset, base_vel=xs[X.v], base_acc=base_acc,
            base_rpy=xs[X.theta], base_omega=xs[X.omega], base_omega_dot=self._planned_angular_acceleration(t),
            q=xs[X.q], qd=us[U.uj], wheel_speed=xs[X.w], wheel_acc=us[U.a],
            forces=lam, wheel_torque=us[U.T], stance=stance, swing_z=swing_z, swing_vz=swing_vz,
            swing_x=swing_x, swing_vx=swing_vx,
            # sliding wheels: drive="mpc" pins the plan's tangential forces, "wbc" the tires' current ones
            tire_forces=np.stack([u.tires.fx, u.tires.fy], axis=1) if sliding and self.drive == "wbc" else None,
            pin_forces=sliding and self.drive == "mpc",
            contact_normals=u.tires.contact_normal)

    def _planned_angular_acceleration(self, t: float) -> np.ndarray:
        """The MPC plan's angular acceleration at plan time ``t`` (world): the slope of its
        angular velocity over the node interval holding ``t``, or zero where
        :attr:`angular_feedforward` is off (see :class:`~mpc_expert.config.ExpertConfig`)."""
        if not self.angular_feedforward:
            return np.zeros(3)
        plan = self.mpc.plan
        k = plan.interval_at(t)
        return (plan.x[k + 1, X.omega] - plan.x[k, X.omega]) / (plan.times[k + 1] - plan.times[k])

    # -- figures -----------------------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        """Per-call timing (median over the last calls and maximum, ms) and solver status counts."""
        return {**self.timing.stats(),
                "mpc_status": dict(self.mpc.status_counts), "wbc_failures": self.wbc.failures,
                "replan_failures": self.replan_failures,
                "balance_ticks": 0 if self.balance is None else self.balance.active_ticks,
                "anti_slip_ticks": 0 if self.anti_slip is None else self.anti_slip.active_ticks,
                "observer_updates": 0 if self.torque_observer is None else self.torque_observer.updates,
                "reset_solves": self.reset_solves,
                "pd_clipped_fraction": self.pd_clipped / self.pd_targets if self.pd_targets else 0.0}
