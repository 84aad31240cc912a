"""Planner core: joint state (+ target point or teleop) -> endpoint velocity (eq 37).

For each joint state of stamp t it produces one endpoint velocity stamped t:

1. teleop: while a teleop twist is in force (`TeleopHold`, node clock), its linear part,
   clipped to `max_speed`, overrides everything else. When teleop stops, the core says so once
   (`events`) and falls back to 3 (or to 2 when a target stream is running). TwistStamped stamps
   are judged by `TeleopWindow` (a zero stamp is now), not by the joint states' `StampGuard`.
2. target: eq 37, xdot = k_v (x_t(t) - x_c(t)) with x_c the tool position of the measured joints
   (forward kinematics, eq 3) and x_t the target point stamped t; norm clipped to `max_speed`.
   With a target schedule (target_generator publishes one, docs/lockstep.md) a step inside the
   schedule waits for its target: `on_joint_state` returns None and the output follows from
   `on_target` (or `on_wait_timeout`, which commands zero velocity and counts it). Without a
   schedule the newest target not older than `target_timeout` is used (real-time streams).
   In lock-step, while a target publisher is known but its (latched) schedule has not arrived,
   a step waits for the schedule, so the first steps do not race the discovery.
3. idle: zero velocity (the optimizer then holds the arm).

A repeat of the last joint-state stamp (the plant re-sending a step) returns the cached output.

Ramps: from the first teleop step until the output has caught up with the source it falls
back to, the output changes by at most `max_acceleration` dt per step (`limit_acceleration`):
ramp-ups, changes of the twist, the ramp to zero and the blend back to the eq 37 target stream.
The same limit engages on every interruption of the target stream (issue 12 item 6,
`Interruptions`): the stream lost inside its schedule (target_generator stopped: a ramp to zero,
not a step), the stream resumed (target_generator restarted: a blend from the output so far),
and a fresh planner (restarted) whose first step lies inside a running schedule (without a
schedule a restart cannot be told from a start: both start from rest, under the resolution's
joint acceleration limits). A ramp that starts without a recent output of this core (a fresh
core, a gap of more than `target_timeout` in the joint states, a new run) starts from the
tool's measured velocity J(q) q_dot (eq 13): a planner restarted within a few lock-step steps
finds the arm still moving (the plant waits for the step, it does not stop the arm), and a
ramp from zero would be a step to rest; after a longer outage the null valves have stopped the
arm and the measurement is near zero. Once caught up, eq 37 is passed through unchanged (the
paper's law). Not ramped: the planned
start of a schedule (the Section 4 runs start there from rest; the resolution's joint
acceleration limits act) and its planned end.

The first rejection of each (topic, reason) is said once (`warnings`) with a hint of what to send;
every rejection is counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from hydroarm_base.errors import InputRejected
from hydroarm_control.chain.counters import Counters
from hydroarm_control.chain.stamps import StampBuffer, StampGuard, StampPolicy
from hydroarm_control.chain.teleop import TeleopHold, TeleopWindow, limit_acceleration
from hydroarm_control.model.arm import ArmModel
from hydroarm_control.planning.planner import PotentialFieldPlanner, clip_speed
from hydroarm_msgs_py.convert import (
    ConversionError,
    EndpointVelocity,
    JointSample,
    TargetPoint,
    TargetSchedule,
    ns_to_seconds,
)

Source = Literal["teleop", "target", "idle", "wait_timeout"]
RAMP_NOTICE = 1e-3  # [m/s] an interruption ramp that changes the output by more is counted


@dataclass(frozen=True)
class PlannerSettings:
    """Planner parameters in SI ([1/s], [m/s], times [ns])."""

    k_v: float
    max_speed: float
    teleop_timeout_ns: int
    target_timeout_ns: int  # freshness of a target without a schedule
    stamps: StampPolicy
    frame_id: str = "base_link"
    # Once twists come as a stream, each holds this long (None: `teleop_timeout_ns`).
    teleop_stream_timeout_ns: int | None = None
    # Accepted TwistStamped stamps (None: the `stamps` limits); a zero stamp is always now.
    teleop_window: TeleopWindow | None = None
    # Endpoint acceleration limit of teleop ramps and the blend back [m/s^2] (inf: steps).
    max_acceleration: float = math.inf


@dataclass(frozen=True)
class PlannerOutput:
    command: EndpointVelocity
    source: Source
    target: TargetPoint | None = None
    ramped: bool = False  # the acceleration limit changed this step's velocity


class PlannerCore:
    """Event-driven eq 37 planner with teleop override (see the module docstring)."""

    def __init__(self, model: ArmModel, settings: PlannerSettings) -> None:
        self.model = model
        self.settings = settings
        self.field = PotentialFieldPlanner(k_v=settings.k_v, max_speed=settings.max_speed)
        self.counters = Counters("steps", "rejected", "target_wait_timeouts", "teleop_timeouts")
        self.events: list[str] = []  # one-time log lines for the node to print
        self.warnings: list[str] = []  # one-time warnings (first rejection per topic, reason)
        self.schedule: TargetSchedule | None = None
        self._targets: StampBuffer[TargetPoint] = StampBuffer(256)
        self._js_guard = StampGuard(settings.stamps)
        self._target_guard = StampGuard(settings.stamps)
        self.teleop_window = settings.teleop_window or TeleopWindow(
            settings.stamps.max_age_ns, settings.stamps.max_future_ns)
        stream = settings.teleop_stream_timeout_ns
        self.teleop_hold = TeleopHold(settings.teleop_timeout_ns,
                                      settings.teleop_timeout_ns if stream is None else stream)
        self._teleop: tuple[np.ndarray, int, int] | None = None  # (linear, receipt, hold) [ns]
        self._last_twist_ns: int | None = None  # receipt of the previous twist
        self._teleop_active = False
        self._ramping = False  # the acceleration limit is engaged (teleop and its blend out)
        self._interruptions = Interruptions(settings.target_timeout_ns)
        self._said: set[str] = set()  # interruption kinds already said
        self._pending: JointSample | None = None
        self._waiting_for_schedule = False  # the pending step waits for the schedule itself
        self._schedule_given_up = False  # a target source without a schedule: use it as a stream
        self._last: PlannerOutput | None = None

    # ---- inputs ---------------------------------------------------------------------------

    def reject(self, topic: str, err: InputRejected, hint: str | None = None) -> None:
        """Count a rejected input; the first of each (topic, reason) is also said once."""
        if self.counters.reject(topic, err.reason) == 1:
            self.warnings.append(
                f"rejected {topic}: {err} -- {hint or _hint(err.reason, self.settings)}. Counted "
                f"as rejected/{topic}/{err.reason} on /diagnostics; said once.")

    def on_schedule(self, schedule: TargetSchedule) -> PlannerOutput | None:
        """Store the target schedule; answers a step that was waiting for it."""
        self.schedule = schedule
        pending = self._pending
        if pending is None or not self._waiting_for_schedule:
            return None
        self._pending = None
        self._waiting_for_schedule = False
        return self._decide(pending)

    def forget_schedule(self) -> None:
        """The target publisher went away: stop waiting for targets."""
        self.schedule = None

    def on_teleop(self, command: EndpointVelocity, now_ns: int, *, stamped: bool,
                  topic: str = "cmd_twist") -> None:
        """A teleop twist received at `now_ns`; stamped ones (TwistStamped) are judged by the
        teleop stamp window (a zero stamp is now)."""
        if stamped:
            try:
                self.teleop_window.accept(command.stamp_ns, now_ns)
            except InputRejected as err:
                self.reject(topic, err, self.teleop_window.hint())
                return
        if command.frame_id != self.settings.frame_id:
            self.reject(topic, ConversionError(
                "wrong_frame", f"frame_id {command.frame_id!r}, expected "
                f"{self.settings.frame_id!r}"))
            return
        previous, self._last_twist_ns = self._last_twist_ns, now_ns
        gap = None if previous is None else now_ns - previous
        self._teleop = (np.array(command.linear), now_ns, self.teleop_hold.hold_ns(gap))
        if not self._teleop_active:
            self.events.append("teleop active: endpoint velocity from "
                               f"{topic} overrides the target stream")
        self._teleop_active = True

    def on_target(self, target: TargetPoint, now_ns: int | None) -> PlannerOutput | None:
        """Store a target point; completes a step waiting for exactly this stamp."""
        try:
            self._target_guard.check(target.stamp_ns, now_ns)
        except InputRejected as err:
            self.reject("target_point", err)
            return None
        self._targets.put(target.stamp_ns, target)
        pending = self._pending
        if pending is not None and pending.stamp_ns == target.stamp_ns:
            self._pending = None
            return self._finish(pending, self._velocity(pending, target), "target", target)
        return None

    def on_joint_state(self, sample: JointSample, now_ns: int | None, *,
                       schedule_expected: bool = False) -> PlannerOutput | None:
        """The step for `sample`; None while it waits for its scheduled target point.

        `schedule_expected`: a target publisher is there (lock-step, sim time) but its schedule
        has not arrived yet; the step waits for the schedule (once: if it never comes, within
        the wait timeout, the targets are used as a stream from then on).
        """
        try:
            repeat = self._js_guard.check(sample.stamp_ns, now_ns)
        except InputRejected as err:
            self.reject("joint_states", err)
            return None
        if repeat:
            last = self._last
            return last if last is not None and last.command.stamp_ns == sample.stamp_ns \
                else None
        if self._pending is not None:  # a newer state supersedes a step still waiting
            self.counters.inc("target_wait_superseded")
            self._pending = None
            self._waiting_for_schedule = False
        teleop = self._teleop_velocity(now_ns)
        if teleop is not None:
            return self._finish(sample, teleop, "teleop")
        if self.schedule is None and schedule_expected and not self._schedule_given_up:
            self._pending = sample
            self._waiting_for_schedule = True
            return None
        return self._decide(sample)

    def _decide(self, sample: JointSample) -> PlannerOutput | None:
        """Target, wait for the scheduled target, or zero velocity (module docstring, 2-3)."""
        t = sample.stamp_ns
        target = self._targets.get(t)
        if target is not None:
            return self._finish(sample, self._velocity(sample, target), "target", target)
        if self.schedule is not None:
            if self.schedule.contains(t):
                self._pending = sample
                return None
            return self._finish(sample, np.zeros(3), "idle")
        latest = self._targets.latest_at_or_before(t)
        if latest is not None and t - latest[0] <= self.settings.target_timeout_ns:
            return self._finish(sample, self._velocity(sample, latest[1]), "target", latest[1])
        return self._finish(sample, np.zeros(3), "idle")

    def on_wait_timeout(self) -> PlannerOutput | None:
        """The node's wall-time wait for a scheduled target expired: zero velocity, counted."""
        pending = self._pending
        if pending is None:
            return None
        self._pending = None
        if self._waiting_for_schedule:
            self._waiting_for_schedule = False
            self._schedule_given_up = True
            self.counters.inc("schedule_wait_timeouts")
            self.events.append("the target publisher sent no target_schedule: using its target "
                               "points as a stream (not lock-step deterministic)")
            return self._decide(pending)
        if self.counters.inc("target_wait_timeouts") == 1:
            self.events.append(
                f"no target point for stamp {ns_to_seconds(pending.stamp_ns):.3f} s inside the "
                "target schedule: commanding zero velocity (counted on /diagnostics)")
        return self._finish(pending, np.zeros(3), "wait_timeout")

    def expects_schedule(self, *, target_publishers: int, expect_targets: bool) -> bool:
        """Lock-step: does a step wait for a target schedule that has not arrived? With
        `expect_targets` always; else while a target publisher is known (its latched schedule
        is on its way), unless this core has followed a target stream already and lost it: a
        target generator restarted mid-run sends its schedule only once it hears the plant (its
        start-up and discovery, 0.45 s measured, longer than a short plant re-send budget), and
        holding the step for it would stall the loop while the arm ramps down. Those steps go on
        (idle, the ramp to rest) until the schedule comes; the stream then resumes, ramped."""
        if self.schedule is not None:
            return False
        return expect_targets or (target_publishers > 0 and not self._interruptions.followed)

    @property
    def waiting_for_schedule(self) -> bool:
        """The pending step waits for the target schedule itself (not for a target point)."""
        return self._pending is not None and self._waiting_for_schedule

    @property
    def waiting(self) -> bool:
        return self._pending is not None

    @property
    def teleop_active(self) -> bool:
        return self._teleop_active

    @property
    def ramping(self) -> bool:
        """Teleop or its blend out is under the acceleration limit."""
        return self._ramping

    # ---- internals ------------------------------------------------------------------------

    def _teleop_velocity(self, now_ns: int | None) -> np.ndarray | None:
        if self._teleop is None:
            return None
        linear, received, hold = self._teleop
        fresh = now_ns is None or now_ns - received <= hold
        if fresh:
            return self._clip(linear)
        self._teleop = None
        self._teleop_active = False
        self.counters.inc("teleop_timeouts")
        ramp = "" if math.isinf(self.settings.max_acceleration) else \
            f", ramped at <= {self.settings.max_acceleration:g} m/s^2"
        self.events.append(
            f"teleop command timed out ({ns_to_seconds(hold):.3f} s without a twist): back to "
            f"the target stream or zero velocity{ramp}")
        return None

    def _clip(self, v: np.ndarray) -> np.ndarray:
        return clip_speed(v, self.settings.max_speed)

    def _velocity(self, sample: JointSample, target: TargetPoint) -> np.ndarray:
        """Eq 37 at the measured joints: k_v (x_t - x_c), clipped to max_speed [m/s]."""
        current = self.model.tool_position(sample.position)
        return self.field.velocity(target.position, current)

    def _measured_velocity(self, sample: JointSample) -> np.ndarray:
        """The tool's measured velocity J(q) q_dot (eq 13) [m/s], clipped to `max_speed`; zero
        when the joint state has no usable velocity."""
        qdot = np.asarray(sample.velocity, dtype=float)
        if qdot.shape != (self.model.n,) or not np.all(np.isfinite(qdot)):
            return np.zeros(3)
        v = self.model.position_jacobian(sample.position) @ qdot
        return self._clip(v) if np.all(np.isfinite(v)) else np.zeros(3)

    def _finish(self, sample: JointSample, v: np.ndarray, source: Source,
                target: TargetPoint | None = None) -> PlannerOutput:
        if not np.all(np.isfinite(v)):  # cannot happen with validated inputs; never publish it
            self.counters.inc("non_finite_output")
            v, source = np.zeros(3), "idle"
        v, ramped = self._ramp(sample, v, source)
        out = PlannerOutput(EndpointVelocity(sample.stamp_ns, v, self.settings.frame_id),
                            source, target, ramped)
        self.counters.inc("steps")
        self.counters.inc(f"source/{source}")
        if ramped:
            self.counters.inc("ramped_steps")
        self._last = out
        return out

    def _ramp(self, sample: JointSample, v: np.ndarray, source: Source
              ) -> tuple[np.ndarray, bool]:
        """The acceleration limit, engaged from the first teleop step or an interruption of the
        target stream until the output has caught up with its source again (module
        docstring)."""
        a_max = self.settings.max_acceleration
        stamp_ns = sample.stamp_ns
        last = self._last
        fresh = last is None or stamp_ns < last.command.stamp_ns or \
            stamp_ns - last.command.stamp_ns > self.settings.target_timeout_ns
        interruption = self._interruptions.check(
            stamp_ns, source, None if fresh or last is None else last.source, self.schedule,
            lockstep_stream=self._schedule_given_up)
        if math.isinf(a_max) or not (self._ramping or source == "teleop" or interruption):
            return v, False
        if fresh:  # no recent output of ours: start from what the arm does (module docstring)
            previous, dt = self._measured_velocity(sample), 0.0
        else:
            assert last is not None
            previous = np.array(last.command.linear)
            dt = ns_to_seconds(stamp_ns - last.command.stamp_ns)
        out = limit_acceleration(previous, v, a_max, dt)
        ramped = bool(np.any(out != v))
        if interruption and not self._ramping and source != "teleop" and \
                float(np.linalg.norm(out - v)) > RAMP_NOTICE:
            self.counters.inc("resume_ramps")
            if interruption not in self._said:  # each kind said once
                self._said.add(interruption)
                self.events.append(
                    f"{interruption}: endpoint velocity ramped at <= {a_max:g} m/s^2 "
                    "(each such ramp counted as resume_ramps on /diagnostics; said once)")
        was = self._ramping
        self._ramping = ramped or source == "teleop"
        if was and not self._ramping:
            self.events.append(f"ramp finished: following the {source} source again")
        return out, ramped


@dataclass
class Interruptions:
    """Which steps interrupt the target stream (issue 12 item 6; module docstring, Ramps).

    `check(stamp, source, previous_source, schedule)` names the interruption, or "" for none.
    `previous_source` is None for a step without a recent output (a fresh or restarted core);
    `lockstep_stream`: the planner gave up waiting for the schedule of a lock-step target stream.
    The planned start and end of a schedule are no interruption: the Section 4 runs start and
    end there exactly as the paper's eq 37 gives them. A start is planned when the previous step
    lay before the schedule's start (or, for a fresh core, when this step is within `grace_ns`
    of it: the plant's first stamp at or after a start that is no multiple of the period).
    """

    grace_ns: int
    followed: bool = False  # this core has followed a target
    _last_ns: int | None = None

    def check(self, stamp_ns: int, source: Source, previous: Source | None,
              schedule: TargetSchedule | None, *, lockstep_stream: bool = False) -> str:
        was_following, self.followed = self.followed, self.followed or source == "target"
        last_ns, self._last_ns = self._last_ns, stamp_ns
        if source == "teleop" or previous == "teleop":
            return ""  # teleop has its own ramps
        if schedule is None:
            planned = False
        elif previous is None or last_ns is None:
            planned = schedule.start_ns <= stamp_ns <= schedule.start_ns + self.grace_ns
        else:
            planned = last_ns < schedule.start_ns <= stamp_ns
        if previous is None:  # a fresh core: restarted into a running schedule?
            if source == "target":
                # Without a schedule a start cannot be told from a restart: both start from
                # rest, and the resolution's joint acceleration limits act, as at a start. In
                # lock-step a target stream without a schedule (it did not come in time, e.g.
                # under load after a restart) is taken as a running one.
                if schedule is None:
                    return "planner started into a running target stream" \
                        if lockstep_stream else ""
                return "" if planned else "planner started into a running target schedule"
            return "planner started"
        if previous == "target" and source != "target":
            if schedule is None or schedule.contains(stamp_ns):
                return "target stream lost"
            return ""  # the schedule's planned end
        if previous != "target" and source == "target":
            if was_following or not planned:
                return "target stream resumed"
        return ""


def _hint(reason: str, settings: PlannerSettings) -> str:
    """What to send instead, for the first rejection of a joint state or target point."""
    if reason in ("stamp_past", "stamp_future"):
        return ("stamps must be within "
                f"[-{ns_to_seconds(settings.stamps.max_age_ns):g}, "
                f"+{ns_to_seconds(settings.stamps.max_future_ns):g}] s of the planner's clock "
                "and not older than the last accepted one; run every node with the same "
                "use_sim_time")
    if reason == "wrong_frame":
        return f"send frame_id {settings.frame_id!r} or an empty one"
    return "see docs/nodes.md, Bad input and health"
