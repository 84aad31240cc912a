"""The control chain in one call: planner -> flow optimizer -> valve controller, no DDS.

`ComposedChain` wires the three ROS-free cores exactly as the node graph wires them over topics
(docs/lockstep.md, docs/nodes.md), so one joint state in gives the valve command out, plus every
intermediate the separate nodes would have published:

    chain = ComposedChain.build(ChainParameters(method="anti_saturation", q_max_lpm=17.0))
    chain.on_schedule(target_core.schedule())       # lock-step target window (optional)
    step = chain.on_joint_state(sample, now_ns, target=target_point)
    step.valve_command, step.ee_velocity_cmd, step.joint_setpoint, step.flow_estimate,
    step.status

The hand-off is the one the topics make: the joint state of stamp t goes to all three cores
(they keep it by stamp); the planner's endpoint velocity stamped t (eq 37, or teleop) goes to
the optimizer, which pairs it with the joint state of the same stamp (eqs 14-34, setpoint
integration); its joint setpoint goes to the controller, which pairs it likewise (Table 3 PID).
Every output carries the stamp t. A step whose scheduled target point has not arrived yet
returns None from `on_joint_state`; `on_target` (or `on_wait_timeout`) completes it later, as
the planner node does. Repeated stamps (the plant re-sending a step) are answered from the
cores' caches. Timers stay with the caller: `check_stale` (controller) and `idle_status`
(optimizer) are the cores' own.

`ChainParameters` holds the nodes' parameters under the nodes' own names and defaults (the
`parameter_specs()` of nodes/planner.py, flow_optimizer.py, valve_controller.py, whose values
come from config/hydroarm.yaml; test/chain/test_composed.py checks they agree), so the chain
built here is the chain the nodes build.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from hydroarm_control.chain.controller_core import (
    ControllerCore,
    ControllerOutput,
    ControllerSettings,
)
from hydroarm_control.chain.optimizer_core import (
    OptimizerCore,
    OptimizerOutput,
    OptimizerSettings,
)
from hydroarm_control.chain.pace import TeleopSpan
from hydroarm_control.chain.planner_core import PlannerCore, PlannerOutput, PlannerSettings
from hydroarm_control.chain.stamps import StampPolicy
from hydroarm_control.chain.teleop import TeleopWindow
from hydroarm_control.model import LPM, ArmModel, load_config
from hydroarm_control.model.config import HydroarmConfig, flow_threshold_problem
from hydroarm_control.model.errors import ConfigError
from hydroarm_control.resolution import ResolutionParams
from hydroarm_control.valve_control import JointPid
from hydroarm_msgs_py.convert import (
    EndpointVelocity,
    FlowEstimate,
    JointSample,
    JointSetpoint,
    TargetPoint,
    TargetSchedule,
    ValveCommand,
    seconds_to_ns,
)
from hydroarm_msgs_py.status import Status

_FROM_CONFIG = None  # a ChainParameters field left at this takes config/hydroarm.yaml's value


@dataclass(frozen=True)
class ChainParameters:
    """The chain nodes' parameters (same names, units and defaults as the nodes').

    Fields left None take the shipped config's value (like the nodes' defaults do).
    """

    # shared
    control_period_s: float | None = _FROM_CONFIG
    stamp_max_future_s: float = 0.5
    stamp_max_age_s: float = 1.0
    # planner
    k_v: float | None = _FROM_CONFIG
    max_speed_m_s: float | None = _FROM_CONFIG
    teleop_timeout_s: float = 0.75
    teleop_stream_timeout_s: float = 0.2
    teleop_stamp_max_age_s: float = 1.0
    teleop_stamp_max_future_s: float = 0.5
    target_timeout_s: float = 0.0  # 0: 3 control periods
    frame_id: str | None = _FROM_CONFIG
    # flow_optimizer
    method: str | None = _FROM_CONFIG
    q_f_lpm: float | None = _FROM_CONFIG
    q_max_lpm: float | None = _FROM_CONFIG
    q_leak_lpm: float | None = _FROM_CONFIG
    k: float | None = _FROM_CONFIG
    k_m: float | None = _FROM_CONFIG
    optimal_time_budget_ms: float | None = _FROM_CONFIG
    limit_handling: bool | None = _FROM_CONFIG  # issue 11: SNS after every method
    pump_pace: bool | None = _FROM_CONFIG  # issue 11: teleop scaled to the pump (chain/pace.py)
    resync_threshold_deg: float = 10.0
    limit_margin_deg: float = 0.5
    halt_manipulability: float = 1e-4
    joint_state_timeout_s: float = 0.05
    command_timeout_s: float = 0.2
    # valve_controller
    max_gap_s: float = 0.0  # 0: 5 control periods
    stale_timeout_s: float = 0.05
    setpoint_timeout_s: float = 0.1
    extra: Mapping[str, Any] = field(default_factory=dict, compare=False)

    def resolved(self, cfg: HydroarmConfig) -> ChainParameters:
        """Every None filled in from `cfg` (what the nodes' defaults are)."""
        h, r = cfg.hydraulics, cfg.resolution
        defaults: dict[str, Any] = {
            "control_period_s": cfg.planner.control_period,
            "k_v": cfg.planner.k_v, "max_speed_m_s": cfg.planner.max_speed,
            "frame_id": cfg.base_frame, "method": r.method,
            "q_f_lpm": h.q_f / LPM, "q_max_lpm": h.q_max / LPM, "q_leak_lpm": h.q_leak / LPM,
            "k": r.k, "k_m": r.k_m, "optimal_time_budget_ms": cfg.optimal.time_budget * 1e3,
            "limit_handling": r.limit_handling, "pump_pace": r.teleop_pump_pace,
        }
        return replace(self, **{k: v for k, v in defaults.items() if getattr(self, k) is None})

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls) if f.name != "extra")


def _stamps(p: ChainParameters) -> StampPolicy:
    return StampPolicy(seconds_to_ns(p.stamp_max_future_s), seconds_to_ns(p.stamp_max_age_s))


def planner_core(model: ArmModel, p: ChainParameters) -> PlannerCore:
    """The planner node's core for these parameters (nodes/planner.py)."""
    assert p.control_period_s is not None and p.k_v is not None and p.max_speed_m_s is not None
    target_timeout = p.target_timeout_s or 3.0 * p.control_period_s
    return PlannerCore(model, PlannerSettings(
        k_v=p.k_v, max_speed=p.max_speed_m_s,
        teleop_timeout_ns=seconds_to_ns(p.teleop_timeout_s),
        target_timeout_ns=seconds_to_ns(target_timeout), stamps=_stamps(p),
        frame_id=p.frame_id or model.config.base_frame,
        teleop_stream_timeout_ns=seconds_to_ns(p.teleop_stream_timeout_s),
        teleop_window=TeleopWindow(seconds_to_ns(p.teleop_stamp_max_age_s),
                                   seconds_to_ns(p.teleop_stamp_max_future_s)),
        max_acceleration=model.config.planner.max_acceleration))


def optimizer_core(model: ArmModel, p: ChainParameters) -> OptimizerCore:
    """The flow_optimizer node's core for these parameters (nodes/flow_optimizer.py)."""
    cfg = model.config
    assert p.q_f_lpm is not None and p.q_max_lpm is not None and p.q_leak_lpm is not None
    assert p.control_period_s is not None and p.method is not None
    assert p.k is not None and p.k_m is not None and p.optimal_time_budget_ms is not None
    q_f, q_max, q_leak = p.q_f_lpm * LPM, p.q_max_lpm * LPM, p.q_leak_lpm * LPM
    problem = flow_threshold_problem(p.q_f_lpm, p.q_leak_lpm, p.q_max_lpm)
    if problem is not None:
        raise ConfigError("q_f_lpm", p.q_f_lpm, problem, source="ChainParameters")
    optimal = replace(cfg.optimal, time_budget=p.optimal_time_budget_ms * 1e-3)
    params = replace(ResolutionParams.from_config(cfg), k=p.k, k_m=p.k_m, q_f=q_f, q_max=q_max,
                     q_leak=q_leak, dt=p.control_period_s, optimal=optimal,
                     limit_handling=bool(p.limit_handling))
    return OptimizerCore(model, p.method, params, OptimizerSettings(
        period=p.control_period_s,
        resync_threshold=math.radians(p.resync_threshold_deg),
        limit_margin=math.radians(p.limit_margin_deg),
        halt_manipulability=p.halt_manipulability,
        joint_state_timeout_ns=seconds_to_ns(p.joint_state_timeout_s),
        command_timeout_ns=seconds_to_ns(p.command_timeout_s),
        stamps=_stamps(p), pump_pace=bool(p.pump_pace)))


def controller_core(model: ArmModel, p: ChainParameters) -> ControllerCore:
    """The valve_controller node's core for these parameters (nodes/valve_controller.py)."""
    assert p.control_period_s is not None
    period = p.control_period_s
    return ControllerCore(model.joint_names, JointPid.from_config(model.config, model),
                          ControllerSettings(
        period=period, max_gap=p.max_gap_s or 5.0 * period,
        stale_timeout_ns=seconds_to_ns(p.stale_timeout_s),
        setpoint_timeout_ns=seconds_to_ns(p.setpoint_timeout_s), stamps=_stamps(p)))


@dataclass(frozen=True)
class ChainStep:
    """Everything one step of the chain produced, all stamped with the joint state's stamp.

    `optimizer` / `controller` are None when that core rejected its input (counted on its
    counters) and so produced nothing; then there is no valve command for this step.
    """

    sample: JointSample
    planner: PlannerOutput
    optimizer: OptimizerOutput | None
    controller: ControllerOutput | None

    @property
    def stamp_ns(self) -> int:
        return self.planner.command.stamp_ns

    @property
    def ee_velocity_cmd(self) -> EndpointVelocity:
        return self.planner.command

    @property
    def joint_setpoint(self) -> JointSetpoint | None:
        return None if self.optimizer is None else self.optimizer.setpoint

    @property
    def flow_estimate(self) -> FlowEstimate | None:
        return None if self.optimizer is None else self.optimizer.estimate

    @property
    def status(self) -> Status | None:
        return None if self.optimizer is None else self.optimizer.status

    @property
    def valve_command(self) -> ValveCommand | None:
        return None if self.controller is None else self.controller.command


class ComposedChain:
    """Planner, optimizer and controller cores handing off by direct calls (module docstring).

    The cores are public (`planner`, `optimizer`, `controller`): their counters, events,
    `set_method`, `pause` and `set_supply` are used directly.
    """

    def __init__(self, planner: PlannerCore, optimizer: OptimizerCore,
                 controller: ControllerCore) -> None:
        self.planner = planner
        self.optimizer = optimizer
        self.controller = controller
        # Joint states whose planner step is still waiting for its target, by stamp (one in
        # lock-step; the planner keeps only its newest waiting step, so this stays tiny).
        self._waiting: dict[int, JointSample] = {}
        self._teleop = TeleopSpan()  # the planner's steps that are teleop (the pump pace)

    @classmethod
    def build(cls, params: ChainParameters | None = None, model: ArmModel | None = None
              ) -> ComposedChain:
        """The three cores the nodes would build for `params` (default: the nodes' defaults)."""
        model = model if model is not None else ArmModel(load_config())
        p = (params or ChainParameters()).resolved(model.config)
        return cls(planner_core(model, p), optimizer_core(model, p), controller_core(model, p))

    # ---- inputs ---------------------------------------------------------------------------

    def on_joint_state(self, sample: JointSample, now_ns: int | None, *,
                       target: TargetPoint | None = None,
                       schedule_expected: bool = False) -> ChainStep | None:
        """The step for `sample` (None while the planner waits for its target point).

        `target`, if given, is offered to the planner first (the target point of this step,
        as target_generator publishes it). The optimizer and controller get the joint state
        before any command of its stamp, as the topics deliver it in lock-step.
        """
        if target is not None:
            self.planner.on_target(target, now_ns)
        self.on_sample(sample, now_ns)
        out = self.planner.on_joint_state(sample, now_ns, schedule_expected=schedule_expected)
        if out is None:
            if self.planner.waiting:
                self._waiting = {sample.stamp_ns: sample}
            return None
        return self._hand_off(out, sample, now_ns)

    def on_target(self, target: TargetPoint, now_ns: int | None) -> ChainStep | None:
        """A target point; completes the step waiting for exactly this stamp."""
        return self._continue(self.planner.on_target(target, now_ns), now_ns)

    def on_schedule(self, schedule: TargetSchedule, now_ns: int | None = None
                    ) -> ChainStep | None:
        """The target generator's schedule; completes a step that waited for it."""
        return self._continue(self.planner.on_schedule(schedule), now_ns)

    def on_wait_timeout(self, now_ns: int | None) -> ChainStep | None:
        """The wall-time wait for a scheduled target expired: the step with zero velocity."""
        return self._continue(self.planner.on_wait_timeout(), now_ns)

    def on_teleop(self, command: EndpointVelocity, now_ns: int, *, stamped: bool,
                  topic: str = "cmd_twist") -> None:
        self.planner.on_teleop(command, now_ns, stamped=stamped, topic=topic)

    @property
    def waiting(self) -> bool:
        return self.planner.waiting

    # ---- hand-off -------------------------------------------------------------------------

    def _continue(self, out: PlannerOutput | None, now_ns: int | None) -> ChainStep | None:
        if out is None:
            return None
        sample = self._waiting.pop(out.command.stamp_ns, None)
        self._waiting.clear()
        if sample is None:  # cannot happen: the planner only answers steps it was given
            return None
        return self._hand_off(out, sample, now_ns)

    def hand_off(self, out: PlannerOutput, now_ns: int | None
                 ) -> tuple[OptimizerOutput | None, ControllerOutput | None]:
        """The planner's output down the chain: optimizer, then controller (both already hold
        the joint state of its stamp). For node shells that drive the planner themselves."""
        self.optimizer.set_teleop(self._teleop.update(out.source, self.planner.ramping))
        opt = self.optimizer.on_command(out.command, now_ns)
        ctl = None if opt is None else self.controller.on_setpoint(opt.setpoint, now_ns)
        return opt, ctl

    def on_sample(self, sample: JointSample, now_ns: int | None) -> None:
        """Give a joint state to the optimizer and controller (before the planner's step)."""
        self.optimizer.on_joint_state(sample, now_ns)
        self.controller.on_joint_state(sample, now_ns)

    def _hand_off(self, out: PlannerOutput, sample: JointSample, now_ns: int | None
                  ) -> ChainStep:
        opt, ctl = self.hand_off(out, now_ns)
        return ChainStep(sample, out, opt, ctl)
