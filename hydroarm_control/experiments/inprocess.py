"""One lock-step run in one process, no DDS: simulated plant + composed chain + target generator.

    from hydroarm_control.experiments.inprocess import InProcessRun, run_inprocess
    result = run_inprocess(InProcessRun(duration_s=12.0, method="anti_saturation",
                                        q_max_lpm=17.0, q_f_lpm=15.0, target_start_s=2.0))
    result.q, result.endpoint, result.pump_flow, result.valve   # arrays, one row per step

It steps exactly like the node graph of docs/lockstep.md: the plant (`hydroarm_sim.plant` through
`hydroarm_sim.lockstep.PlantStepper`, the same object sim_plant uses) publishes step k stamped
t_k = k T; the target core gives the target point of t_k (eq 36, or any path); the composed
chain (`hydroarm_control.chain.composed`) answers with the valve command stamped t_k; the plant
steps with it. Every core gets the sim time t_k as its clock, as the nodes do under
use_sim_time. So a run here gives the node graph's numbers (test/experiments/test_inprocess.py
compares the two bags message by message), without any process start-up or DDS round trip.

Inputs (`InProcessRun`, all optional but `duration_s`):
- start pose `start_joints` [rad], control period, supply: `q_max_lpm` (plant and optimizer),
  `q_f_lpm`, `supply_pressure_mpa`;
- target: the eq 36 circle of config (default), a `CircleTarget`, or any path function
  x_t(t) [m] of the algorithm time t = sim time - `target_start_s`, for
  `target_duration_s` (None: to the end); `no_target=True`: no target generator at all (the
  planner commands zero velocity unless teleop says otherwise);
- teleop: `teleop(t) -> (vx, vy, vz) | None` [m/s, base frame] of sim time t [s]; a vector is
  sent as a stamped twist (cmd_twist) at that step, None sends nothing (the planner's teleop
  timeout then applies);
- method and every chain node parameter (`chain`: `ChainParameters`, node names and units);
- plant overrides: `sim_config` (a `SimConfig`, e.g. `dataclasses.replace` of
  `load_sim_config()`, or a path) and `plant_config` (the plant's `HydroarmConfig`: masses,
  cylinders, ... may differ from the controller's `chain_config`);
- `bag`: a directory to write the run to, with the node graph's topics and stamps (below).

`InProcessResult` holds one row per step (stamps 0, T, ..., duration): sim time, measured joint
positions/velocities, endpoint path (forward kinematics of the measured joints), target, the
endpoint velocity command, joint setpoints, flows (eq 19 per joint, demand before/after eqs
20-22, measured pump flow and supply pressure), valve commands, status codes, plus each core's
counters and the wall time.

The bag holds the topics the recorder writes for the node graph, each message built by the same
`to_msg()` the nodes publish, log time = header stamp: /clock, joint_states, hps_state,
chamber_pressures, target_schedule (once, at start), target_point, cmd_twist (teleop runs),
ee_velocity_cmd, joint_setpoint, flow_estimate, status, valve_command. Not /diagnostics (the
nodes' 1 Hz wall-clock health has no lock-step counterpart).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hydroarm_base.typing import FloatArray
from hydroarm_control.bags import encode
from hydroarm_control.bags.writer import BagWriter
from hydroarm_control.chain.composed import ChainParameters, ComposedChain
from hydroarm_control.chain.target_core import TargetCore, TargetSettings
from hydroarm_control.model import LPM, MPA, ArmModel, load_config
from hydroarm_control.model.config import HydroarmConfig
from hydroarm_control.model.errors import HydroarmError
from hydroarm_control.planning.planner import CircleTarget
from hydroarm_control.resolution.preview import preview_reach
from hydroarm_msgs_py import topics
from hydroarm_msgs_py.convert import (
    EndpointVelocity,
    ValveCommand,
    clock_msg,
    ns_to_seconds,
    seconds_to_ns,
    status_msg,
)
from hydroarm_sim.config import SimConfig, load_sim_config
from hydroarm_sim.lockstep import LockstepSettings, PlantStepper
from hydroarm_sim.plant import HydraulicArmPlant

PathFn = Callable[[float], Sequence[float] | FloatArray]
TeleopFn = Callable[[float], Sequence[float] | FloatArray | None]


class InProcessError(HydroarmError):
    """A run could not be made (bad settings, or the simulation diverged)."""


@dataclass(frozen=True)
class InProcessRun:
    """One run's settings (module docstring). SI unless the name says otherwise."""

    duration_s: float
    method: str | None = None  # None: config/hydroarm.yaml's resolution.method
    q_max_lpm: float | None = None  # plant and optimizer (None: config)
    q_f_lpm: float | None = None  # optimizer (None: config)
    supply_pressure_mpa: float | None = None  # plant (None: config)
    start_joints: Sequence[float] | None = None  # [rad] (None: config planner.start_joints)
    control_period_s: float | None = None  # None: config
    target: CircleTarget | PathFn | None = None  # None: the config's eq 36 circle
    no_target: bool = False  # no target generator at all (teleop / hold runs)
    target_start_s: float = 0.0  # sim time of the algorithm's t = 0
    target_duration_s: float | None = None  # None: until the end of the run
    teleop: TeleopFn | None = None
    chain: ChainParameters = field(default_factory=ChainParameters)
    chain_config: HydroarmConfig | None = None  # the controller's arm (None: shipped config)
    plant_config: HydroarmConfig | None = None  # the plant's arm (None: chain_config)
    sim_config: SimConfig | str | os.PathLike[str] | None = None  # None: config/sim.yaml
    bag: str | os.PathLike[str] | None = None
    run_info: Mapping[str, Any] | None = None  # the bag's run information


@dataclass(frozen=True)
class InProcessResult:
    """One row per step (stamps 0, T, ..., duration); see the module docstring."""

    t: FloatArray  # sim time [s] (N,)
    q: FloatArray  # measured joint positions [rad] (N, 7)
    qdot: FloatArray  # measured joint velocities [rad/s] (N, 7)
    endpoint: FloatArray  # tool position of q [m] (N, 3)
    target: FloatArray  # target point [m] (N, 3), NaN where the step had none
    ee_velocity_cmd: FloatArray  # planner output [m/s] (N, 3)
    q_set: FloatArray  # joint setpoint positions [rad] (N, 7), NaN on hold steps
    qdot_set: FloatArray  # joint setpoint velocities [rad/s] (N, 7)
    joint_flows: FloatArray  # eq 19 per joint [m^3/s] (N, 7)
    demand_flow_before: FloatArray  # Q_d, eq 17 [m^3/s] (N,)
    demand_flow_after: FloatArray  # Q_kn, eq 22 [m^3/s] (N,)
    k_n: FloatArray  # eq 20 correction (N,)
    saturated: NDArray[np.bool_]  # demand before correction above Q_max (N,)
    pump_flow: FloatArray  # measured pump outlet flow [m^3/s] (N,)
    supply_pressure: FloatArray  # [Pa] (N,)
    valve: FloatArray  # valve openings in [-1, 1] (N, 7)
    status: NDArray[np.int8]  # flow_optimizer status codes (N,)
    counters: Mapping[str, Mapping[str, int]]  # by node: planner, ..., sim_plant
    wall_time: float  # [s]
    bag: Path | None = None

    @property
    def steps(self) -> int:
        return len(self.t)


class _PathTarget:
    """A path function with CircleTarget's `point(t)` interface (for TargetCore)."""

    def __init__(self, fn: PathFn) -> None:
        self._fn = fn

    def point(self, t: float) -> FloatArray:
        x = np.asarray(self._fn(t), dtype=float)
        if x.shape != (3,) or not np.all(np.isfinite(x)):
            raise InProcessError(f"the target path gave {x!r} at t = {t:.3f} s; expected 3 "
                                 "finite coordinates [m]")
        return x


# ---- bag encoding: the nodes' own messages, as CDR -----------------------------------------


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def cdr(msg: Any) -> bytes:
    """CDR bytes of one contract message object (what a node publishes), as the middleware
    serialises it: bags.encode's CDR, padded to a multiple of 4 bytes like Fast DDS pads it."""
    raw = _cdr(msg)
    return raw + b"\x00" * (-len(raw) % 4)


def _cdr(msg: Any) -> bytes:
    kind = type(msg).__name__
    if kind == "JointState":
        return encode.joint_state(_stamp(msg.header), list(msg.name), msg.position,
                                  msg.velocity, msg.effort, msg.header.frame_id)
    if kind == "DiagnosticArray":
        return encode.diagnostic_array(_stamp(msg.header), [
            (ord(st.level), st.name, st.message, st.hardware_id,
             [(kv.key, kv.value) for kv in st.values]) for st in msg.status],
            msg.header.frame_id)
    if kind == "TwistStamped":
        lin, ang = msg.twist.linear, msg.twist.angular
        return encode.twist_stamped(_stamp(msg.header), (lin.x, lin.y, lin.z),
                                    (ang.x, ang.y, ang.z), msg.header.frame_id)
    if kind == "PointStamped":
        p = msg.point
        return encode.point_stamped(_stamp(msg.header), (p.x, p.y, p.z), msg.header.frame_id)
    if kind == "Float64MultiArray":
        return encode.float64_multiarray(
            [(d.label, d.size, d.stride) for d in msg.layout.dim], msg.data,
            msg.layout.data_offset)
    if kind == "Int8":
        return encode.int8(int(msg.data))
    if kind == "Clock":
        return encode.clock(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)
    raise TypeError(f"no CDR encoder for {kind}")


class _Bag:
    TOPICS = (topics.CLOCK, topics.JOINT_STATES, topics.HPS_STATE, topics.CHAMBER_PRESSURES,
              topics.TARGET_SCHEDULE, topics.TARGET_POINT, topics.CMD_TWIST,
              topics.EE_VELOCITY_CMD, topics.JOINT_SETPOINT, topics.FLOW_ESTIMATE,
              topics.STATUS, topics.VALVE_COMMAND, topics.HPS_VALUES, topics.JOINT_FLOWS,
              topics.FLOW_VALUES)

    def __init__(self, path: Path, run_info: Mapping[str, Any] | None, prefix: str) -> None:
        self.writer = BagWriter(path, run_info=dict(run_info) if run_info else None).open()
        self._ids: dict[str, int] = {}
        self._topics = {t.name: t for t in self.TOPICS}
        self._prefix = prefix

    def write(self, topic: topics.Topic, log_ns: int, msg: Any) -> None:
        cid = self._ids.get(topic.name)
        if cid is None:  # channels appear as their first message does, like the recorder's
            cid = self.writer.add_topic(topic.resolve(self._prefix), topic.msg_type)
            self._ids[topic.name] = cid
        self.writer.write(cid, log_ns, cdr(msg))

    def close(self) -> None:
        self.writer.close()


# ---- the run --------------------------------------------------------------------------------


def _plant(run: InProcessRun, cfg: HydroarmConfig) -> HydraulicArmPlant:
    model = ArmModel(run.plant_config or cfg)
    sim = run.sim_config
    if not isinstance(sim, SimConfig):
        sim = load_sim_config(sim, model.joint_names)
    plant = HydraulicArmPlant(model, sim)
    q_max = run.q_max_lpm * LPM if run.q_max_lpm is not None else None
    pressure = run.supply_pressure_mpa * MPA if run.supply_pressure_mpa is not None else \
        cfg.hydraulics.supply_pressure
    plant.set_supply(q_max=q_max if q_max is not None else cfg.hydraulics.q_max,
                     pressure=pressure)
    return plant


def chain_parameters(run: InProcessRun, period: float) -> ChainParameters:
    """The chain's parameters for `run`: its own `chain` with the run's method and supply."""
    changes: dict[str, Any] = {"control_period_s": period}
    if run.method is not None:
        changes["method"] = run.method
    if run.q_max_lpm is not None:
        changes["q_max_lpm"] = run.q_max_lpm
    if run.q_f_lpm is not None:
        changes["q_f_lpm"] = run.q_f_lpm
    if run.chain.optimal_time_budget_ms is None:  # lock-step: no CPU budget (graph.py)
        changes["optimal_time_budget_ms"] = 0.0
    return replace(run.chain, **changes)


def run_inprocess(run: InProcessRun) -> InProcessResult:
    """Make one run (module docstring); InProcessError on bad settings or divergence."""
    started = time.perf_counter()
    cfg = run.chain_config or load_config()
    model = ArmModel(cfg)
    period = run.control_period_s if run.control_period_s is not None else \
        cfg.planner.control_period
    if not run.duration_s > 0.0:
        raise InProcessError(f"duration_s must be > 0, got {run.duration_s}")
    period_ns = seconds_to_ns(period)
    chain = ComposedChain.build(chain_parameters(run, period), model)
    plant = _plant(run, cfg)
    q0 = np.array(run.start_joints if run.start_joints is not None else
                  cfg.planner.start_joints, dtype=float)
    if not plant.model.within_limits(q0):
        raise InProcessError(f"start_joints {q0.tolist()} rad are outside the joint limits")
    stepper = PlantStepper(plant, model.joint_names,
                           LockstepSettings(period_ns, seconds_to_ns(run.duration_s)), q0,
                           pressure_setpoint=plant.pressure_setpoint, q_max=plant.q_max)
    target_core: TargetCore | None = None
    if not run.no_target:
        path: Any = run.target if isinstance(run.target, CircleTarget) else (
            CircleTarget.from_config(cfg.planner) if run.target is None
            else _PathTarget(run.target))
        target_core = TargetCore(TargetSettings(
            path, seconds_to_ns(run.target_start_s),
            None if run.target_duration_s is None else seconds_to_ns(run.target_duration_s),
            cfg.base_frame))
    bag = _Bag(Path(run.bag), run.run_info, topics.DEFAULT_PREFIX) if run.bag else None
    preview_ns = seconds_to_ns(preview_reach(model, period)) + 5 * period_ns
    n_steps = int(round(run.duration_s / period)) + 1
    rows = _Rows(n_steps, model.n)
    names = model.joint_names
    try:
        if target_core is not None:
            schedule = target_core.schedule()
            chain.on_schedule(schedule)
            if bag is not None:
                bag.write(topics.TARGET_SCHEDULE, 0, schedule.to_msg())
        while not stepper.finished:
            out = stepper.current
            t = out.stamp_ns
            if bag is not None:
                bag.write(topics.CLOCK, t, clock_msg(t))
                bag.write(topics.JOINT_STATES, t, out.joint_state.to_msg())
                bag.write(topics.HPS_STATE, t, out.hps.to_msg())
                bag.write(topics.HPS_VALUES, t, out.hps.to_values_msg())
                bag.write(topics.CHAMBER_PRESSURES, t, out.chambers.to_msg())
            target = target_core.on_tick(t) if target_core is not None else None
            if target is not None and chain.optimizer.resolver.uses_preview:
                # the preview method's input, in-process (target_preview in the node graph)
                ahead = target_core.preview(t, preview_ns, period_ns)  # type: ignore[union-attr]
                if ahead is not None:
                    chain.optimizer.on_target_preview(ahead)
            if target is not None and bag is not None:
                bag.write(topics.TARGET_POINT, t, target.to_msg())
            if run.teleop is not None:
                v = run.teleop(ns_to_seconds(t))
                if v is not None:
                    twist = EndpointVelocity(t, np.asarray(v, dtype=float), cfg.base_frame)
                    chain.on_teleop(twist, t, stamped=True)
                    if bag is not None:
                        bag.write(topics.CMD_TWIST, t, twist.to_msg())
            step = chain.on_joint_state(out.joint_state, t, target=target)
            if step is None:  # waiting for a target that this loop did not give: none comes
                step = chain.on_wait_timeout(t)
            valve = step.valve_command if step is not None else None
            if valve is None:
                valve = ValveCommand.null(t, names)
            if bag is not None and step is not None:
                bag.write(topics.EE_VELOCITY_CMD, t, step.ee_velocity_cmd.to_msg())
                if step.optimizer is not None:
                    bag.write(topics.JOINT_SETPOINT, t, step.optimizer.setpoint.to_msg())
                    bag.write(topics.FLOW_ESTIMATE, t, step.optimizer.estimate.to_msg())
                    estimate = step.optimizer.estimate
                    bag.write(topics.JOINT_FLOWS, t,
                              estimate.to_joint_flows_msg(step.optimizer.setpoint.velocity))
                    bag.write(topics.FLOW_VALUES, t, estimate.to_values_msg())
                    bag.write(topics.STATUS, t, status_msg(step.optimizer.status))
                if step.controller is not None:
                    bag.write(topics.VALVE_COMMAND, t, valve.to_msg())
            if stepper.k < n_steps:
                rows.put(stepper.k, model, out, target, step, valve)
            if not np.all(np.isfinite(out.joint_state.position)):
                raise InProcessError(f"the simulation diverged at t = {ns_to_seconds(t):.3f} s")
            stepper.on_command(valve)
    finally:
        if bag is not None:
            bag.close()
    counters = {"planner": chain.planner.counters.snapshot(),
                "flow_optimizer": chain.optimizer.counters.snapshot(),
                "valve_controller": chain.controller.counters.snapshot(),
                "sim_plant": stepper.counters.snapshot()}
    return rows.result(counters, time.perf_counter() - started,
                       Path(run.bag) if run.bag else None)


class _Rows:
    """Preallocated result arrays, one row per step."""

    def __init__(self, n: int, joints: int) -> None:
        nan = np.nan
        self.n = 0
        self.t = np.full(n, nan)
        self.q = np.full((n, joints), nan)
        self.qdot = np.full((n, joints), nan)
        self.endpoint = np.full((n, 3), nan)
        self.target = np.full((n, 3), nan)
        self.xdot = np.full((n, 3), nan)
        self.q_set = np.full((n, joints), nan)
        self.qdot_set = np.full((n, joints), nan)
        self.flows = np.full((n, joints), nan)
        self.before = np.full(n, nan)
        self.after = np.full(n, nan)
        self.k_n = np.full(n, nan)
        self.saturated = np.zeros(n, dtype=bool)
        self.pump = np.full(n, nan)
        self.pressure = np.full(n, nan)
        self.valve = np.full((n, joints), nan)
        self.status = np.zeros(n, dtype=np.int8)

    def put(self, k: int, model: ArmModel, out: Any, target: Any, step: Any,
            valve: ValveCommand) -> None:
        js = out.joint_state
        self.t[k] = ns_to_seconds(out.stamp_ns)
        self.q[k] = js.position
        self.qdot[k] = js.velocity
        self.endpoint[k] = model.tool_position(js.position)
        self.pump[k] = out.hps.pump_flow
        self.pressure[k] = out.hps.supply_pressure
        self.valve[k] = valve.opening
        if target is not None:
            self.target[k] = target.position
        if step is not None:
            self.xdot[k] = step.ee_velocity_cmd.linear
            opt = step.optimizer
            if opt is not None:
                if opt.setpoint.position is not None:
                    self.q_set[k] = opt.setpoint.position
                self.qdot_set[k] = opt.setpoint.velocity
                e = opt.estimate
                self.flows[k] = e.joint_flows
                self.before[k] = e.demand_flow_before
                self.after[k] = e.demand_flow_after
                self.k_n[k] = e.k_n
                self.saturated[k] = e.saturated
                self.status[k] = int(opt.status)
        self.n = max(self.n, k + 1)

    def result(self, counters: Mapping[str, Mapping[str, int]], wall: float,
               bag: Path | None) -> InProcessResult:
        n = self.n
        return InProcessResult(
            self.t[:n], self.q[:n], self.qdot[:n], self.endpoint[:n], self.target[:n],
            self.xdot[:n], self.q_set[:n], self.qdot_set[:n], self.flows[:n], self.before[:n],
            self.after[:n], self.k_n[:n], self.saturated[:n], self.pump[:n], self.pressure[:n],
            self.valve[:n], self.status[:n], counters, wall, bag)
