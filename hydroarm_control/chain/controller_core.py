"""Valve controller core: joint setpoint + joint state -> servo valve commands in [-1, 1].

For the setpoint stamped t it takes the joint state of the same stamp and runs the per-joint PID
(`hydroarm_control.valve_control`, Table 3 gains, velocity feed-forward, anti-windup) with
dt = the stamp difference to the previous step (the nominal period on the first step or after a
gap). The valve command is stamped t. Valves go to null (0, closed centre: the cylinders hold):

- on a hold setpoint (the optimizer is paused), the PID is reset;
- when the joint state of a step is older than `stale_timeout` by the node clock, and from the
  node's timer (`check_stale`) when joint states stop arriving or setpoints stop arriving for
  `setpoint_timeout` after they had started; the reason is given once in `events` and counted;
- if the PID ever returned a non-finite value (counted; nothing non-finite leaves this core).

The safety envelope (`hydroarm_control.safety`, config/hydroarm.yaml `safety:`) is checked
before any stamp is accepted: an implausible joint state or a setpoint outside the limits or the
setpoint rate is rejected (counted as rejected/<topic>/<reason>, logged once per reason) and never
paired, so it can neither move the valves nor make the real message of its stamp look like a
repeat. A step without a valid pair gets no command: the plant's step timeout, this core's stale
timer and the bridge's watchdog null the valves. Every command leaves rate-limited
(`valve_rate_per_s`); null always passes at once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from hydroarm_base.errors import InputRejected
from hydroarm_control.chain.counters import Counters
from hydroarm_control.chain.stamps import StampPairer, StampPolicy
from hydroarm_control.safety import (
    EnvelopeLimits,
    EnvelopeViolation,
    SetpointCheck,
    StateCheck,
    ValveRateLimiter,
)
from hydroarm_msgs_py.convert import (
    JointSample,
    JointSetpoint,
    ValveCommand,
    ns_to_seconds,
)


class JointPidLike(Protocol):
    """What the controller needs of the PID (hydroarm_control.valve_control)."""

    def update(self, q_set: np.ndarray, qdot_set: np.ndarray, q: np.ndarray, qdot: np.ndarray,
               dt: float) -> np.ndarray: ...

    def reset(self) -> None: ...


@dataclass(frozen=True)
class ControllerSettings:
    period: float  # nominal control period [s]
    max_gap: float  # a stamp gap above this [s] resets the PID and uses `period`
    stale_timeout_ns: int  # joint state older than this (node clock): null valves
    setpoint_timeout_ns: int  # no setpoint for this long after the first one: null valves
    stamps: StampPolicy
    envelope: EnvelopeLimits | None = None  # None: the shipped config's `safety:` envelope


@dataclass(frozen=True)
class ControllerOutput:
    command: ValveCommand
    reason: str  # "pid", "hold", "stale_joint_state", "stale_setpoint", "non_finite", "fault"


class ControllerCore:
    """Event-driven PID valve controller with a stale-input null rule (module docstring)."""

    def __init__(self, names: Sequence[str], pid: JointPidLike, settings: ControllerSettings
                 ) -> None:
        self.names = tuple(names)
        self.pid = pid
        self.settings = settings
        self.counters = Counters("steps", "rejected", "null_commands", "stale_joint_states",
                                 "stale_setpoints", "unpaired_setpoints", "non_finite_outputs")
        self.events: list[str] = []
        # Setpoints paired with the joint state of their stamp.
        self._pairs: StampPairer[JointSample, JointSetpoint, ControllerOutput] = \
            StampPairer(settings.stamps, self.counters, "unpaired_setpoints")
        self._last_step_ns: int | None = None
        self._last_js_ns: int | None = None  # node clock at the newest joint state
        self._last_sp_ns: int | None = None  # node clock at the newest setpoint
        self._stale: str | None = None  # why the valves are nulled by the timer, if they are
        self._fault: str | None = None  # the node failed: every command null (latched)
        envelope = settings.envelope
        if envelope is None:
            from hydroarm_control.model.config import load_config

            envelope = EnvelopeLimits.from_config(load_config())
        self.envelope = envelope
        horizon = int(settings.max_gap * 1e9)
        self._state_check = StateCheck(envelope, horizon, settings.period)
        self._setpoint_check = SetpointCheck(envelope, horizon)
        self._valves = ValveRateLimiter(len(self.names), envelope.valve_rate)
        self._logged: set[str] = set()

    def reject(self, topic: str, err: InputRejected) -> None:
        self.counters.reject(topic, err.reason)
        key = f"{topic}/{err.reason}"
        if key in self._logged:
            return
        self._logged.add(key)
        by = "the safety envelope" if isinstance(err, EnvelopeViolation) else "the input checks"
        self.events.append(f"{topic} rejected by {by} ({err.reason}): {err.detail}; not used "
                           "(logged once per reason, counted)")

    # ---- inputs ---------------------------------------------------------------------------

    def on_joint_state(self, sample: JointSample, now_ns: int | None
                       ) -> ControllerOutput | None:
        try:
            self._state_check.check(sample.stamp_ns, sample.position, sample.velocity)
            if self._pairs.state_seen(sample.stamp_ns, now_ns):
                return None
        except InputRejected as err:
            self.reject("joint_states", err)
            return None
        self._state_check.commit(sample.stamp_ns, sample.position)
        self._last_js_ns = now_ns
        setpoint = self._pairs.add_state(sample.stamp_ns, sample)
        return None if setpoint is None else self._step(setpoint, sample, now_ns)

    def on_setpoint(self, setpoint: JointSetpoint, now_ns: int | None
                    ) -> ControllerOutput | None:
        try:
            if not setpoint.hold:
                assert setpoint.position is not None
                measured = self._pairs.latest_state_at_or_before(setpoint.stamp_ns)
                self._setpoint_check.check(
                    setpoint.stamp_ns, setpoint.position, setpoint.velocity,
                    None if measured is None else (measured[0], measured[1].position),
                    self.settings.period)
            repeat = self._pairs.input_seen(setpoint.stamp_ns, now_ns)
        except InputRejected as err:
            self.reject("joint_setpoint", err)
            return None
        if setpoint.hold:
            self._setpoint_check.reset()  # after a hold the next setpoint may start anywhere
        elif not repeat:
            assert setpoint.position is not None
            self._setpoint_check.commit(setpoint.stamp_ns, setpoint.position)
        self._last_sp_ns = now_ns
        if repeat:
            return self._pairs.answer_for(setpoint.stamp_ns)
        sample = self._pairs.add_input(setpoint.stamp_ns, setpoint)
        return None if sample is None else self._step(setpoint, sample, now_ns)

    def check_stale(self, now_ns: int | None) -> ControllerOutput | None:
        """Timer: null valves (stamped now) while joint states or setpoints have stopped."""
        if now_ns is None:
            return None
        reason = None
        if self._last_js_ns is not None and \
                now_ns - self._last_js_ns > self.settings.stale_timeout_ns:
            reason = "stale_joint_state"
            why = (f"no joint state for {ns_to_seconds(now_ns - self._last_js_ns):.3f} s "
                   f"(timeout {ns_to_seconds(self.settings.stale_timeout_ns):.3f} s)")
        elif self._last_sp_ns is not None and \
                now_ns - self._last_sp_ns > self.settings.setpoint_timeout_ns:
            reason = "stale_setpoint"
            why = (f"no joint setpoint for {ns_to_seconds(now_ns - self._last_sp_ns):.3f} s "
                   f"(timeout {ns_to_seconds(self.settings.setpoint_timeout_ns):.3f} s)")
        if reason is None:
            if self._stale is not None:
                self.events.append(f"inputs fresh again after {self._stale}: PID resumes")
            self._stale = None
            return None
        if self._stale != reason:
            self.counters.inc(f"{reason}s")
            self.events.append(f"valves to null: {why}")
            self.pid.reset()
            self._last_step_ns = None
        self._stale = reason
        return self._null(now_ns, reason)

    @property
    def stale_reason(self) -> str | None:
        return self._stale

    def fault(self, why: str, now_ns: int | None) -> ControllerOutput:
        """The node hit an unexpected error (a bug in one of its callbacks): valves to null
        now (stamped `now_ns`) and at every later step, latched until the node restarts; an
        unknown state never gets a PID command."""
        if self._fault is None:
            self.events.append(f"valves to null: {why}; latched until the node restarts")
        self._fault = self._fault or why
        self.pid.reset()
        self._last_step_ns = None
        return self._null(now_ns or 0, "fault")

    @property
    def fault_reason(self) -> str | None:
        return self._fault

    # ---- the step -------------------------------------------------------------------------

    def _step(self, setpoint: JointSetpoint, sample: JointSample, now_ns: int | None
              ) -> ControllerOutput:
        t = setpoint.stamp_ns
        if self._fault is not None:
            return self._remember(self._null(t, "fault"))
        if setpoint.hold:
            self.pid.reset()
            self._last_step_ns = None
            return self._remember(self._null(t, "hold"))
        if now_ns is not None and now_ns - sample.stamp_ns > self.settings.stale_timeout_ns:
            if self.counters.inc("stale_joint_states") == 1:
                self.events.append(
                    f"valves to null: joint state of the step is "
                    f"{ns_to_seconds(now_ns - sample.stamp_ns):.3f} s old (timeout "
                    f"{ns_to_seconds(self.settings.stale_timeout_ns):.3f} s)")
            self.pid.reset()
            self._last_step_ns = None
            return self._remember(self._null(t, "stale_joint_state"))
        dt = self.settings.period
        if self._last_step_ns is not None:
            gap = ns_to_seconds(t - self._last_step_ns)
            if 0.0 < gap <= self.settings.max_gap:
                dt = gap
            else:
                self.pid.reset()
        assert setpoint.position is not None
        u = np.asarray(self.pid.update(setpoint.position, setpoint.velocity, sample.position,
                                       sample.velocity, dt), dtype=float)
        if u.shape != (len(self.names),) or not np.all(np.isfinite(u)):
            if self.counters.inc("non_finite_outputs") == 1:
                self.events.append(f"PID returned {u.tolist()}: valves to null, PID reset")
            self.pid.reset()
            self._last_step_ns = None
            return self._remember(self._null(t, "non_finite"))
        self._last_step_ns = t
        self.counters.inc("steps")
        limited_before = self._valves.limited
        u = self._valves.limit(np.clip(u, -1.0, 1.0), dt)
        if self._valves.limited > limited_before:
            if self.counters.inc("valve_rate_limited") == 1:
                self.events.append(
                    f"valve command rate-limited to {self.envelope.valve_rate:g} /s "
                    "(safety.valve_rate_per_s; counted as valve_rate_limited, logged once)")
        return self._remember(ControllerOutput(ValveCommand(t, self.names, u), "pid"))

    def _null(self, stamp_ns: int, reason: str) -> ControllerOutput:
        self._valves.reset()
        self.counters.inc("null_commands")
        return ControllerOutput(ValveCommand.null(stamp_ns, self.names), reason)

    def _remember(self, out: ControllerOutput) -> ControllerOutput:
        self._pairs.remember(out.command.stamp_ns, out)
        return out
