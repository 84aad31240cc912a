"""Flow optimizer core: endpoint velocity + joint state -> joint setpoint and flow estimate.

For the command stamped t it takes the joint state of the same stamp (the planner stamps its
command with the joint state it used), resolves the joint velocities with the selected method
(`hydroarm_control.resolution`: eq 14, eqs 20-24, eq 34, Figure 5, or the optimal method), and
publishes, stamped t:

- a joint setpoint: velocity q_dot [rad/s] and the position integrated over one control step,
  q_set(t + T) = q_set(t) + q_dot T, from the optimizer's own previous setpoint (so the PID gets
  a smooth reference rather than the noisy measurement). The setpoint is initialised from the
  measured position and re-synchronised to it after a pause or when the two differ by more
  than `resync_threshold` on some joint (a method change keeps integrating). The resolution
  holds the joint limits at q_set (less `limit_margin`) itself, task-consistently (issue 11,
  `hydroarm_control.resolution.limit_handling`): q_dot is not clipped here, which would turn the
  endpoint off its commanded direction. A last-resort guard replaces a non-finite q_dot or one
  outside `joint_velocity_bounds` by zero and counts it ("limit_guard"); it never fires;
- a flow estimate (per-joint flows, eq 19; demand before/after eqs 20-22; Q_f, Q_max, Q_l, k_n,
  saturated, method, compute time);
- a status code (`hydroarm_msgs_py.status.Status`, the most severe that holds).

Below `halt_manipulability` (sqrt(det(J J^T)) [m^3]) the arm is halted (zero velocity). Paused
(the pause service), the setpoint is a hold: the valve controller puts the valves to null; on
resume the command ramps in from zero at planner.max_acceleration_m_s2 (issue 12 item 6), and
after a gap in the command stream (more than `GAP_RESYNC_STEPS` missed steps: a planner
restart) it ramps in the same way from the tool's measured velocity J(q) q_dot: a restarted
planner's first commands can be lost to discovery while its own ramp goes on and the plant
nulls the valves, so its command may be far from what the arm does when it first arrives.
A joint whose valve is at full opening slows the whole task (`chain/pace.py`, issue 11). Under
teleop (`set_teleop`) with `pump_pace`, every joint is slowed alike to the pump's flow (eqs 20-24
after any method, `chain/pace.py`), so that a method that asks for more than Q_max keeps the
commanded direction.
A command that cannot be paired exactly is dropped and counted ("unpaired_command").
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from hydroarm_base.errors import InputRejected
from hydroarm_control.chain.counters import Counters
from hydroarm_control.chain.errors import SettingsError
from hydroarm_control.chain.pace import ValvePace, paced_factor, pump_factor
from hydroarm_control.chain.stamps import StampPairer, StampPolicy
from hydroarm_control.chain.teleop import limit_acceleration
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.planning.planner import PotentialFieldPlanner
from hydroarm_control.resolution import Resolution, ResolutionParams, Resolver
from hydroarm_control.resolution.joint_limits import joint_velocity_bounds
from hydroarm_control.resolution.preview import Preview, preview_reach
from hydroarm_control.valve_control import JointPid
from hydroarm_msgs_py.convert import (
    EndpointVelocity,
    FlowEstimate,
    JointSample,
    JointSetpoint,
    ns_to_seconds,
)
from hydroarm_msgs_py.preview import TargetPreview
from hydroarm_msgs_py.status import Status

GUARD_TOL = 1e-9  # [rad/s] round-off the last-resort limit guard tolerates
# Missed steps [control periods] after which the next step starts from the measured joint
# velocity and position (the command stream stopped, e.g. a planner restart; the valve
# controller has nulled the valves by then: its setpoint timeout is 10 periods). After fewer a
# real-time link that lost a few states keeps its command: restarting from the lagging, jittered
# measurement there destabilises the loop (test_end_to_end, 5 % loss and 20 ms jitter).
GAP_RESYNC_STEPS = 4.0
# Teleop pump pace (chain/pace.py): at most this many solves at the pump's pace per step (each
# a PI/FO step, ~0.1 ms); then the rest of eq 20's factor scales q_dot uniformly (within the
# acceleration limits). PUMP_TOL: a factor this close to 1 is 1.
PUMP_SOLVES = 3
PUMP_TOL = 1e-6


@dataclass(frozen=True)
class OptimizerSettings:
    """Optimizer parameters in SI: period [s], angles [rad], manipulability [m^3], times [ns]."""

    period: float  # control period T used to integrate the setpoint
    resync_threshold: float  # |q_set - q| above this on any joint re-synchronises q_set to q
    limit_margin: float  # setpoints stay this far inside the joint limits
    halt_manipulability: float  # below this: HALTED_AT_SINGULARITY, zero velocity
    joint_state_timeout_ns: int  # a paired joint state older than this (node clock) is stale
    command_timeout_ns: int  # no command for this long: STALE_COMMAND (status only)
    stamps: StampPolicy
    valve_pace: bool = True  # issue 11: slow the task to a saturated valve (chain/pace.py)
    # issue 11: under teleop, scale q_dot by eq 20's k_n of its own flows (chain/pace.py)
    pump_pace: bool = False


@dataclass(frozen=True)
class OptimizerOutput:
    setpoint: JointSetpoint
    estimate: FlowEstimate
    status: Status
    resolution: Resolution | None  # None for hold / halted / stale steps


class OptimizerCore:
    """Event-driven redundancy resolution with setpoint integration (module docstring)."""

    def __init__(self, model: ArmModel, method: str, params: ResolutionParams,
                 settings: OptimizerSettings) -> None:
        if not settings.period > 0.0:
            raise SettingsError("period", settings.period, "> 0 [s]")
        self.model = model
        self.names = model.joint_names
        # The setpoint's limit margin is the one the resolution holds (one value, the node's).
        params = replace(params, limit_margin=settings.limit_margin)
        self.params = params
        self.settings = settings
        self.resolver = Resolver(model, method, params)
        # issue 11: time scaling to a valve at full opening (chain/pace.py), with the valve
        # controller's own law (config `pid:`) predicting which valves are
        self.pace = ValvePace(JointPid.from_config(model.config, model)) \
            if settings.valve_pace else None
        self._pump_short = False  # the last step's method demand exceeded Q_max
        self._teleop = False  # the commands are teleop (set_teleop): the pump pace applies
        self._resume_xdot: np.ndarray | None = None  # the ramped command after a resume [m/s]
        self._reseed = True  # the next step starts from the measured joint velocity
        self.counters = Counters("steps", "rejected", "resyncs", "unpaired_commands",
                                 "stale_joint_states", "limit_active", "limit_guard",
                                 "preview_missing", "pump_paced_steps")
        self.events: list[str] = []
        # Commands paired with the joint state of their stamp (one waits in lock-step; a few
        # under load).
        self._pairs: StampPairer[JointSample, EndpointVelocity, OptimizerOutput] = \
            StampPairer(settings.stamps, self.counters, "unpaired_commands")
        self._q_set: np.ndarray | None = None
        self._t_set: int | None = None  # stamp [ns] of the step that produced _q_set
        self._paused = False
        self._last_command_ns: int | None = None  # node clock at the last command received
        # The preview method's input (issue 17): the newest target_preview, rolled through
        # eq 37 (the config's planner gains) from the measured endpoint at each step.
        self._target_preview: TargetPreview | None = None
        self._field = PotentialFieldPlanner.from_config(model.config.planner)
        self._rejected_since_step = False
        self.last_status = Status.OK

    # ---- configuration ---------------------------------------------------------------------

    @property
    def method(self) -> str:
        return self.resolver.method

    def set_method(self, name: str) -> None:
        """Switch the resolution method (UnknownMethodError lists the available ones)."""
        self.resolver.method = name
        self.resolver.reset()  # no warm start across methods; the setpoint integrates on
        self._reseed = True
        self.events.append(f"method set to {name}")

    def set_supply(self, *, q_f: float | None = None, q_max: float | None = None) -> None:
        changes: dict[str, Any] = {k: v for k, v in (("q_f", q_f), ("q_max", q_max))
                                   if v is not None}
        self.params = replace(self.params, **changes)
        self.resolver.params = self.params

    def set_teleop(self, active: bool) -> None:
        """Whether the next commands come from teleop (`chain.pace.TeleopSpan` of the planner's
        steps): with `pump_pace` their joint velocities are scaled to the pump's flow."""
        if active != self._teleop and self.settings.pump_pace:
            self.events.append("teleop: joint velocities scaled to the pump's flow Q_f (eq 20) "
                               "where the method asks for more" if active else
                               "teleop ended: the method's joint velocities unscaled")
        self._teleop = active

    @property
    def teleop(self) -> bool:
        return self._teleop

    @property
    def paused(self) -> bool:
        return self._paused

    def pause(self, paused: bool) -> str:
        """The pause service: hold the arm still (valves to null) until resumed."""
        if paused == self._paused:
            return "already paused" if paused else "not paused"
        self._paused = paused
        self._q_set = None  # resume from the measured position
        self.resolver.reset()
        self._reseed = True
        # Resumed: the command (eq 37 went on while the arm was held) ramps in from zero at
        # planner.max_acceleration_m_s2, as the planner ramps a resumed target stream (issue
        # 12 item 6); the planner does not know about the pause.
        self._resume_xdot = None if paused else np.zeros(3)
        if self.pace is not None:
            self.pace.reset()
        self.events.append("paused: holding the arm still" if paused else "resumed")
        return "paused" if paused else "resumed"

    # ---- inputs ---------------------------------------------------------------------------

    def reject(self, topic: str, err: InputRejected) -> None:
        self.counters.reject(topic, err.reason)
        self._rejected_since_step = True

    def on_joint_state(self, sample: JointSample, now_ns: int | None) -> OptimizerOutput | None:
        try:
            if self._pairs.state_seen(sample.stamp_ns, now_ns):
                return None  # a re-sent step: the command for it answers from the cache
        except InputRejected as err:
            self.reject("joint_states", err)
            return None
        command = self._pairs.add_state(sample.stamp_ns, sample)
        return None if command is None else self._step(command, sample, now_ns)

    def on_command(self, command: EndpointVelocity, now_ns: int | None
                   ) -> OptimizerOutput | None:
        try:
            repeat = self._pairs.input_seen(command.stamp_ns, now_ns)
        except InputRejected as err:
            self.reject("ee_velocity_cmd", err)
            return None
        self._last_command_ns = now_ns
        if repeat:
            return self._pairs.answer_for(command.stamp_ns)
        sample = self._pairs.add_input(command.stamp_ns, command)
        return None if sample is None else self._step(command, sample, now_ns)

    def idle_status(self, now_ns: int | None) -> Status | None:
        """Status for the node's timer when no step happens: PAUSED or STALE_COMMAND, or None."""
        if self._paused:
            return Status.PAUSED
        if now_ns is None or self._last_command_ns is None:
            return None
        if now_ns - self._last_command_ns > self.settings.command_timeout_ns:
            return Status.STALE_COMMAND
        return None

    # ---- the step -------------------------------------------------------------------------

    def _step(self, command: EndpointVelocity, sample: JointSample, now_ns: int | None
              ) -> OptimizerOutput:
        t = command.stamp_ns
        q = np.asarray(sample.position)
        codes: set[Status] = set()
        if self._rejected_since_step:
            codes.add(Status.INPUT_REJECTED)
            self._rejected_since_step = False
        if self._paused:
            out = self._hold_output(t, q, Status.PAUSED, codes)
            self._reseed = True
            return self._remember(out)
        if now_ns is not None and now_ns - t > self.settings.joint_state_timeout_ns:
            self.counters.inc("stale_joint_states")
            codes.add(Status.STALE_JOINT_STATE)
            self._reseed = True
            return self._remember(self._still_output(t, q, codes))
        # Steps this core did not answer since its last setpoint (issue 12 item 6): after a stop
        # of the command stream (a planner restart) neither the last command nor the old
        # setpoint is what the arm does: both restart from the measurement.
        missed = 0.0 if self._t_set is None else \
            (t - self._t_set) * 1e-9 / self.settings.period - 1.0
        gap = missed > GAP_RESYNC_STEPS
        if gap:
            self._q_set = None
            self._resume_xdot = self._measured_xdot(sample)  # ramp in (module docstring)
        q_set = self._reference(q)
        if self._reseed or gap:  # (gap: the command stream stopped, e.g. a planner restart)
            # A (re)start, resume, hold, resync or method change: the step's "previous joint
            # velocity" (the warm start, the smoothing and any acceleration limit relative to
            # it) is the arm's measured velocity, never a stale command (issue 12, item 6).
            self.resolver.previous = np.array(sample.velocity, dtype=float)
            self._reseed = False
            if self.pace is not None:
                self.pace.reset()
        pace = 1.0 if self.pace is None else \
            self.pace.update(np.asarray(sample.velocity, dtype=float), self._pump_short)
        previous = self.resolver.previous
        xdot = self._resumed(np.asarray(command.linear, dtype=float), t)
        result = self.resolver.step(q, xdot, q_set, preview=self._ahead(t, q))
        # the method's own demand above Q_max: the valve pace holds off (chain/pace.py), under
        # the pump pace too, as for the anti-saturating methods (the same eqs 20-21 then)
        self._pump_short = bool(result.saturated)
        pump = 1.0
        if self._teleop and self.settings.pump_pace:
            result, pump, slowed = self._pump_paced(result, q, xdot, q_set, previous)
            if slowed:
                self.counters.inc("pump_paced_steps")
        qdot = np.array(result.qdot, dtype=float)
        if min(pace, pump) < 1.0:  # time scaling (chain/pace.py): direction kept
            k = paced_factor(qdot, previous, min(pace, pump),
                             self.model.acceleration_limits * self.settings.period)
            qdot = qdot * k
            if pace < 1.0:
                self.counters.inc("paced_steps")
        if result.saturated or result.flow_scale < 1.0 or pump < 1.0:
            codes.add(Status.FLOW_SATURATED)
        if result.near_limit:
            codes.add(Status.JOINT_NEAR_LIMIT)
        if result.damped:
            codes.add(Status.APPROACHING_SINGULARITY)
        if result.manipulability < self.settings.halt_manipulability:
            codes.add(Status.HALTED_AT_SINGULARITY)
            qdot[:] = 0.0
        if result.limit_active:
            self.counters.inc("limit_active")
            codes.add(Status.JOINT_NEAR_LIMIT)
        # Last resort (never expected to fire): no NaN and nothing beyond the one-step limits
        # reaches the setpoint. Zero is always within them. Not a clip: a clip changes direction.
        bounds = joint_velocity_bounds(self.model, q_set, self.settings.period,
                                       self.settings.limit_margin)
        if not (np.all(np.isfinite(qdot)) and bounds.contains(qdot, GUARD_TOL)):
            if self.counters.inc("limit_guard") == 1:
                self.events.append(f"limit guard: q_dot {qdot.tolist()} outside the joint "
                                   "limits or not finite; holding (please report)")
            qdot = np.zeros_like(qdot)
        self.resolver.previous = qdot.copy()  # what was commanded (acceleration limits)
        clipped = qdot
        new_set = np.clip(q_set + clipped * self._horizon(t), self.model.lower,
                          self.model.upper)
        self._q_set = new_set
        self._t_set = t
        if self.pace is not None:
            self.pace.after_step(new_set, clipped, q, np.asarray(sample.velocity, dtype=float))
        flows = result.joint_flows if np.array_equal(clipped, result.qdot) else \
            self.model.joint_flows(q, clipped)
        estimate = self._estimate(t, result, flows, float(np.sum(flows)) + self.params.q_leak)
        status = max(codes, default=Status.OK)
        self.counters.inc("steps")
        return self._remember(OptimizerOutput(
            JointSetpoint(t, self.names, new_set, clipped), estimate, status, result))

    def _pump_paced(self, result: Resolution, q: np.ndarray, xdot: np.ndarray,
                    q_set: np.ndarray, previous: np.ndarray | None
                    ) -> tuple[Resolution, float, bool]:
        """Teleop at the pump's pace (chain/pace.py): while the method's joint flows exceed Q_f,
        the task is solved again at s xdot, s the product of eq 20's k_n so far (a method's
        flows are about linear in xdot, so the first re-solve mostly lands on Q_f), so that
        the resolution itself holds the acceleration, braking and position limits at the
        slower pace. Returns the resolution (its demand_flow_before and `saturated` the
        method's own, at xdot; its scales relative to xdot), the eq 20 factor still left for
        the uniform scaling of its q_dot, and whether the task was slowed."""
        own = result
        pump = pump_factor(result.joint_flows, self.params.q_f)
        scale = 1.0
        for _ in range(PUMP_SOLVES):
            if pump > 1.0 - PUMP_TOL or self.resolver.uses_preview:
                break  # (a receding-horizon method's memory is not re-run within a step)
            scale *= pump
            self.resolver.previous = previous
            result = self.resolver.step(q, scale * xdot, q_set)
            pump = pump_factor(result.joint_flows, self.params.q_f)
        if pump > 1.0 - PUMP_TOL:
            pump = 1.0  # (eqs 20-21 already applied: Q_n is Q_f to round-off)
        if scale < 1.0:
            result = replace(result, demand_flow_before=own.demand_flow_before,
                             saturated=own.saturated, flow_scale=scale * result.flow_scale,
                             scale=scale * result.scale)
        return result, pump, scale < 1.0 or pump < 1.0

    def _resumed(self, xdot: np.ndarray, t: int) -> np.ndarray:
        """The commanded endpoint velocity, ramped in after a resume until caught up."""
        ramp = self._resume_xdot
        if ramp is None:
            return xdot
        dt = 0.0 if self._t_set is None else ns_to_seconds(t - self._t_set)
        out = limit_acceleration(ramp, xdot, self.model.config.planner.max_acceleration,
                                 dt if dt > 0.0 else self.settings.period)
        self._resume_xdot = None if np.array_equal(out, xdot) else out
        if self._resume_xdot is not None:
            self.counters.inc("resume_ramped_steps")
        return out

    def _measured_xdot(self, sample: JointSample) -> np.ndarray:
        """The tool's measured velocity J(q) q_dot (eq 13) [m/s]; zero without a usable one."""
        qdot = np.asarray(sample.velocity, dtype=float)
        if qdot.shape != (self.model.n,) or not np.all(np.isfinite(qdot)):
            return np.zeros(3)
        v = self.model.position_jacobian(sample.position) @ qdot
        return v if np.all(np.isfinite(v)) else np.zeros(3)

    def on_target_preview(self, preview: TargetPreview) -> None:
        """Keep the newest target_preview (the points ahead, for the preview method)."""
        last = self._target_preview
        if last is None or preview.stamp_ns >= last.stamp_ns:
            self._target_preview = preview

    def _ahead(self, t: int, q: np.ndarray) -> Preview | None:
        """The endpoint path eq 37 commands from the measured endpoint along the target points
        from stamp t on, as far as the method looks (`kinematic_loop.run_circle` does the
        same); None for methods without foresight, or when no preview covers the step."""
        if not self.resolver.uses_preview:
            return None
        dt = self.settings.period
        count = int(math.ceil(preview_reach(self.model, dt) / dt - 1e-9))
        held = self._target_preview
        targets = None if held is None else held.window(t, count, round(dt * 1e9))
        if targets is None:
            if self.counters.inc("preview_missing") == 1:
                self.events.append("preview: no target_preview covers this step (start "
                                   "target_generator with preview_s >= the method's horizon); "
                                   "stepping as optimal until one does")
            return None
        times = np.asarray(dt * np.arange(1, count + 1), dtype=np.float64)
        positions = self._field.predict(targets, self.model.tool_position(q), dt)
        return Preview(times=times, positions=positions)

    def _horizon(self, t: int) -> float:
        """Time [s] the setpoint advances: one period, plus the states missed since the last
        step (up to four periods), so that lost or late joint states on a real-time link do not
        slow the arm down. In lock-step it is exactly one period."""
        period = self.settings.period
        if self._t_set is None or t <= self._t_set:
            return period
        missed = (t - self._t_set) * 1e-9 - period
        return period + min(max(missed, 0.0), 4.0 * period)

    def _reference(self, q: np.ndarray) -> np.ndarray:
        """The setpoint to integrate from: the previous one, or q when absent or diverged."""
        if self._q_set is None:
            self._q_set = np.array(q, dtype=float)
            self._t_set = None
            return self._q_set
        error = float(np.max(np.abs(self._q_set - q)))
        if error > self.settings.resync_threshold:
            if self.counters.inc("resyncs") == 1:
                self.events.append(
                    f"setpoint re-synchronised to the measured position (|q_set - q| = "
                    f"{math.degrees(error):.1f} deg > "
                    f"{math.degrees(self.settings.resync_threshold):.1f} deg)")
            self._q_set = np.array(q, dtype=float)
            self._t_set = None
            self._reseed = True
        return self._q_set

    def _estimate(self, t: int, result: Resolution, flows: np.ndarray, after: float
                  ) -> FlowEstimate:
        p = self.params
        return FlowEstimate.from_resolution(
            result, stamp_ns=t, q_f=p.q_f, q_max=p.q_max, q_leak=p.q_leak,
            joint_names=self.names, joint_flows=flows, demand_flow_after=after)

    def _zero_estimate(self, t: int, compute_time: float = 0.0) -> FlowEstimate:
        p = self.params
        return FlowEstimate.idle(stamp_ns=t, method=self.method, q_f=p.q_f, q_max=p.q_max,
                                 q_leak=p.q_leak, joint_names=self.names,
                                 compute_time=compute_time)

    def _hold_output(self, t: int, q: np.ndarray, code: Status, codes: set[Status]
                     ) -> OptimizerOutput:
        codes.add(code)
        return OptimizerOutput(JointSetpoint.hold_at(t, self.names), self._zero_estimate(t),
                               max(codes), None)

    def _still_output(self, t: int, q: np.ndarray, codes: set[Status]) -> OptimizerOutput:
        """Zero velocity at the current setpoint (or the measured position)."""
        start = time.perf_counter()
        q_set = self._q_set if self._q_set is not None else np.array(q, dtype=float)
        return OptimizerOutput(
            JointSetpoint(t, self.names, q_set, np.zeros(len(self.names))),
            self._zero_estimate(t, time.perf_counter() - start), max(codes), None)

    def _remember(self, out: OptimizerOutput) -> OptimizerOutput:
        self._pairs.remember(out.setpoint.stamp_ns, out)
        self.last_status = out.status
        if out.status is not Status.OK:
            self.counters.inc(f"status/{out.status.name.lower()}")
        return out


def describe(out: OptimizerOutput) -> str:
    """One line for logs: stamp, status, demand flow in L/min."""
    e = out.estimate
    return (f"t={ns_to_seconds(out.setpoint.stamp_ns):.3f} s {out.status.name} "
            f"{e.method} Q_d={e.demand_flow_before * 60_000.0:.2f} L/min k_n={e.k_n:.3f}")
