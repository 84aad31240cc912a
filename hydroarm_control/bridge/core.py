"""The host side of the UDP link, ROS-free: what `hardware_bridge` does, minus the topics.

Data flow (paper Figure 6): ROS commands -> `submit_valves` / `submit_setpoint` -> one datagram to
the target each; target states -> `poll` -> accepted `TargetState`s for publication.

Safety behaviour (docs/hardware_bridge.md, "Safety"):

- Datagrams are filtered by `InboundFilter` (peer address and port, codec checks, sequence,
  timestamp age, the replay rule after a silence: a new session must acknowledge a command this
  core sent since the silence began); every drop is counted by reason. An accepted state must
  also be plausible (the safety envelope, `hydroarm_control.safety.StateCheck`): else it is
  dropped as ``implausible`` and never published.
- No accepted state for `state_timeout`: the state is *stale*. The node then stops publishing
  joint states (it only ever publishes states it accepted) and reports ERROR on /diagnostics; the
  core forwards no command while the state is stale and sends null valves instead.
- A missed command (none for `command_deadline`, 1.5 control periods, after the previous one):
  null valves at once, then every `null_period` on a fixed grid, until a valid command comes.
  No valid ROS command for `command_timeout`: the commands are reported stale (WARN).
- Valve commands are rate-limited (`safety.valve_rate_per_s`); setpoints must pass the
  envelope's rate check (reachable from the previous setpoint or from the measured state).
- A command that is non-finite, out of range, of the wrong length or for the other mode is never
  sent: it is rejected and counted, and null valves are sent in its place.

Null valves are a VALVE_COMMAND of zeros in both modes (a target in setpoint mode treats it as
"stop, valves centred" until the next SETPOINT). Thread-safe: `poll`/`check_timeouts` run in the
node's receive thread while ROS callbacks call `submit_*`.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

from hydroarm_control.bridge.commands import CommandLimits, check_setpoint, check_valves
from hydroarm_control.bridge.config import BridgeConfig
from hydroarm_control.bridge.errors import (
    COMMAND_REJECT_REASONS,
    BridgeArgumentError,
    CommandRejected,
)
from hydroarm_control.safety import (
    EnvelopeLimits,
    EnvelopeViolation,
    SetpointCheck,
    StateCheck,
    ValveRateLimiter,
)
from hydroarm_link.link import NS, Accepted, InboundFilter
from hydroarm_link.transport import UdpEndpoint
from hydroarm_msgs_py.udp_codec import (
    SEQUENCE_MODULO,
    Message,
    MessageType,
    Setpoint,
    TargetState,
    TargetStatus,
    ValveCommand,
    encode,
    initial_sequence,
)

_T = TypeVar("_T")

_RTT_MEMORY = 256  # outbound send times remembered for the ack round trip


@dataclass(frozen=True)
class SendResult:
    """What one `submit_*` call put on the wire."""

    sent: Message | None  # the datagram's message (None if the kernel refused it)
    forwarded: bool  # True when the command itself went out (False: null sent instead)
    reason: str  # "" when forwarded; else the reject reason, "state_stale" or "send_error"


@dataclass(frozen=True)
class TimeoutEvents:
    """Transitions found by one `check_timeouts` call."""

    state_went_stale: bool = False
    commands_went_stale: bool = False
    null_sent: bool = False
    command_missed: bool = False  # no command within command_deadline: nulls started


@dataclass(frozen=True)
class BridgeStatus:
    """A snapshot for /diagnostics. Times [s]; counters since start."""

    mode: str
    local: tuple[str, int]
    peer: tuple[str, int]
    state_fresh: bool
    commands_fresh: bool
    state_age: float | None  # since the last accepted state [s]; None before the first
    command_age: float | None  # since the last valid ROS command [s]
    target_status: TargetStatus | None
    drops: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    states_accepted: int = 0
    commands_forwarded: int = 0
    nulls_sent: int = 0
    held_for_stale_state: int = 0
    missed_commands: int = 0
    valve_rate_limited: int = 0
    state_timeouts: int = 0
    command_timeouts: int = 0
    send_errors: int = 0
    resyncs: int = 0
    callback_errors: int = 0
    last_round_trip: float | None = None  # command sent -> state acking it [s]

    @property
    def level(self) -> str:
        """"ERROR" when the state is stale, "WARN" when holding null or the target flags
        trouble, "OK" otherwise (diagnostic_msgs levels)."""
        if not self.state_fresh:
            return "ERROR"
        bad = TargetStatus.COMMAND_TIMEOUT | TargetStatus.FAULT | TargetStatus.ESTOP
        if not self.commands_fresh or (self.target_status is not None
                                       and self.target_status & bad):
            return "WARN"
        return "OK"

    @property
    def message(self) -> str:
        if not self.state_fresh:
            if self.state_age is None:
                return "no valid state from the target yet: joint_states not published"
            return (f"target state stale ({self.state_age * 1e3:.0f} ms): joint_states not "
                    "published, null valves sent")
        if not self.commands_fresh:
            return "no valid command from ROS: null valves sent"
        if self.target_status is not None:
            for flag in (TargetStatus.ESTOP, TargetStatus.FAULT, TargetStatus.COMMAND_TIMEOUT):
                if self.target_status & flag:
                    return f"target reports {flag.name}"
        return "ok"


class BridgeCore:
    """Host end of the link; `open` binds the socket (or pass an `endpoint`)."""

    def __init__(self, config: BridgeConfig, limits: CommandLimits, *,
                 clock_ns: Callable[[], int] | None = None,
                 endpoint: UdpEndpoint | None = None,
                 envelope: EnvelopeLimits | None = None) -> None:
        """`envelope` None: the shipped config/hydroarm.yaml's `safety:` envelope."""
        self.config = config
        self.limits = limits
        if clock_ns is None:
            clock_ns = time.time_ns if config.link.clock == "synchronized" else time.monotonic_ns
        self._now = clock_ns
        self._endpoint = endpoint if endpoint is not None else UdpEndpoint(config.link.local,
                                                                           config.link.peer)
        self._filter = InboundFilter(config.link, frozenset({MessageType.STATE}),
                                     handshake=self._acks_a_fresh_command)
        if envelope is None:
            from hydroarm_control.model.config import load_config

            envelope = EnvelopeLimits.from_config(load_config())
        horizon = int(5 * config.command_deadline * NS)
        self._state_check = StateCheck(envelope, horizon, config.null_period)
        self._setpoint_check = SetpointCheck(envelope, horizon)
        self._valves = ValveRateLimiter(len(limits.lower), envelope.valve_rate)
        self._implausible: EnvelopeViolation | None = None  # the first, for the log
        self._implausible_logged = False
        self._lock = threading.Lock()
        self._sequence = initial_sequence(time.time_ns())
        self._state_timeout = int(config.state_timeout * NS)
        self._command_timeout = int(config.command_timeout * NS)
        self._command_deadline = int(config.command_deadline * NS)
        self._null_period = int(config.null_period * NS)
        self._next_null_ns: int | None = None  # the grid of periodic nulls
        self._commands_live = False  # a valid command within command_deadline
        self._last_forward_ns: int | None = None
        self._last_sent_ns: int | None = None
        self._missed = 0
        self._last_state_ns: int | None = None
        self._last_state: TargetState | None = None
        self._last_command_ns: int | None = None
        self._last_null_ns: int | None = None
        self._state_fresh = False
        self._commands_fresh = False
        self._sent_at: OrderedDict[int, int] = OrderedDict()
        self._last_rtt_ns: int | None = None
        self._rejected = dict.fromkeys(COMMAND_REJECT_REASONS, 0)
        self._forwarded = 0
        self._nulls = 0
        self._held = 0
        self._state_timeouts = 0
        self._command_timeouts = 0
        self._callback_errors = 0
        self.last_callback_error = ""

    # ---------------------------------------------------------------- plumbing

    @property
    def endpoint(self) -> UdpEndpoint:
        return self._endpoint

    @property
    def local(self) -> tuple[str, int]:
        return self._endpoint.local

    def close(self) -> None:
        self._endpoint.close()

    def __enter__(self) -> BridgeCore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _next_sequence(self) -> int:
        seq = self._sequence
        self._sequence = (seq + 1) % SEQUENCE_MODULO
        return seq

    def _send(self, build: Callable[[int, int], Message], now: int) -> Message | None:
        msg = build(self._next_sequence(), now)
        if not self._endpoint.send(encode(msg)):
            return None
        self._sent_at[msg.sequence] = now
        self._last_sent_ns = now
        if len(self._sent_at) > _RTT_MEMORY:
            self._sent_at.popitem(last=False)
        return msg

    def _send_null(self, now: int) -> Message | None:
        msg = self._send(ValveCommand.null, now)
        due = self._next_null_ns
        # Periodic nulls keep a fixed grid (due + period), not "period after a late one".
        self._next_null_ns = due + self._null_period if due is not None and \
            0 <= now - due < self._null_period else now + self._null_period
        self._last_null_ns = now
        self._valves.reset()
        if msg is not None:
            self._nulls += 1
        return msg

    def _acks_a_fresh_command(self, msg: Message, now_ns: int) -> bool:
        """The replay rule's handshake: after a silence a new session must acknowledge a
        command this core sent after the last accepted state (a captured old state acks an
        old command). Runs under the lock, from the filter."""
        if not isinstance(msg, TargetState):
            return False
        sent = self._sent_at.get(msg.ack_sequence)
        since = self._filter.last_accepted_ns
        return sent is not None and (since is None or sent > since) and sent <= now_ns

    def _state_is_fresh(self, now: int) -> bool:
        return self._last_state_ns is not None and now - self._last_state_ns <= self._state_timeout

    # ---------------------------------------------------------------- ROS side

    def _submit(self, build: Callable[[int, int], Message] | None, reason: str) -> SendResult:
        with self._lock:
            now = self._now()
            if build is None:
                self._rejected[reason] += 1
                return SendResult(self._send_null(now), False, reason)
            self._last_command_ns = now
            self._commands_fresh = True
            self._commands_live = True
            if not self._state_is_fresh(now):
                self._held += 1
                return SendResult(self._send_null(now), False, "state_stale")
            msg = self._send(build, now)
            if msg is None:
                return SendResult(None, False, "send_error")
            self._last_forward_ns = now
            self._next_null_ns = None
            self._forwarded += 1
            return SendResult(msg, True, "")

    def submit_valves(self, valves: Sequence[float]) -> SendResult:
        """Forward valve openings [-1, 1] (valve mode); anything invalid sends null instead."""
        try:
            if self.config.mode != "valve":
                raise CommandRejected("mode", "valve command received in setpoint mode")
            u = check_valves(valves)
        except CommandRejected as err:
            return self._submit(None, err.reason)

        def build(seq: int, now: int) -> Message:
            # dt since the last command sent (a null included), at least one control period:
            # each command moves a valve by at most valve_rate x max(dt, period).
            last = self._last_sent_ns
            dt = 0.0 if last is None else (now - last) / NS
            limited = self._valves.limit(u, max(dt, self.config.null_period))
            return ValveCommand(seq, now, tuple(float(x) for x in limited))

        return self._submit(build, "")

    def submit_setpoint(self, positions: Sequence[float],
                        velocities: Sequence[float]) -> SendResult:
        """Forward joint setpoints [rad], [rad/s] (setpoint mode); invalid -> null instead."""
        try:
            if self.config.mode != "setpoint":
                raise CommandRejected("mode", "setpoint received in valve mode")
            q, qd = check_setpoint(positions, velocities, self.limits)
            with self._lock:
                now = self._now()
                state = self._last_state
                measured = None if state is None or self._last_state_ns is None else \
                    (now, state.positions)
                self._setpoint_check.check(now, q, qd, measured, self.config.null_period)
                self._setpoint_check.commit(now, q)
        except CommandRejected as err:
            return self._submit(None, err.reason)
        except EnvelopeViolation:
            return self._submit(None, "out_of_range")
        return self._submit(lambda seq, now: Setpoint(seq, now, q, qd), "")

    def submit_hold(self) -> SendResult:
        """A valid "hold still" from ROS (a paused optimizer's hold setpoint): null valves are
        sent and the command counts as fresh."""
        with self._lock:
            self._setpoint_check.reset()
            self._valves.reset()
        return self._submit(ValveCommand.null, "")

    def stop_commanding(self) -> Message | None:
        """ROS commanding ends (the node is deactivated or shut down): null valves go out now,
        and, the commands being stale, every `null_period` after (`check_timeouts`)."""
        with self._lock:
            self._commands_fresh = False
            self._commands_live = False
            return self._send_null(self._now())

    def reject(self, reason: str) -> SendResult:
        """A ROS message the node could not even convert (names, lengths): count, send null."""
        if reason not in COMMAND_REJECT_REASONS:
            raise BridgeArgumentError(f"unknown reject reason {reason!r}")
        return self._submit(None, reason)

    # ---------------------------------------------------------------- network side

    def handle_datagram(self, data: bytes, source: tuple[str, int],
                        now_ns: int | None = None) -> Accepted | None:
        """Filter one datagram (as `poll` does); returns it if accepted."""
        with self._lock:
            now = self._now() if now_ns is None else now_ns
            result = self._filter.filter(data, source, now)
            if not isinstance(result, Accepted):
                return None
            state = result.message
            assert isinstance(state, TargetState)
            try:
                self._state_check.check(state.stamp_ns, state.positions, state.velocities)
            except EnvelopeViolation as err:
                self._filter.counters.add("implausible")
                if self._implausible is None and not self._implausible_logged:
                    self._implausible = err
                return None
            self._state_check.commit(state.stamp_ns, state.positions)
            self._last_state_ns = now
            self._last_state = state
            self._state_fresh = True
            sent = self._sent_at.get(state.ack_sequence)
            if sent is not None:
                self._last_rtt_ns = now - sent
            return result

    def poll(self, timeout_s: float) -> list[Accepted]:
        """Wait up to `timeout_s` for datagrams, then read all pending; the accepted states."""
        out: list[Accepted] = []
        if not self._endpoint.wait(timeout_s):
            return out
        while True:
            got = self._endpoint.recv()
            if got is None:
                return out
            accepted = self.handle_datagram(*got)
            if accepted is not None:
                out.append(accepted)

    def check_timeouts(self) -> TimeoutEvents:
        """Apply the two timeouts; call at least every `watchdog_period`."""
        with self._lock:
            now = self._now()
            went_stale = False
            if self._state_fresh and not self._state_is_fresh(now):
                self._state_fresh = False
                self._state_timeouts += 1
                went_stale = True
            cmd_stale = False
            if self._commands_fresh and (self._last_command_ns is None
                                         or now - self._last_command_ns > self._command_timeout):
                self._commands_fresh = False
                self._command_timeouts += 1
                cmd_stale = True
            missed = False
            if self._commands_live and (self._last_command_ns is None
                                        or now - self._last_command_ns > self._command_deadline):
                self._commands_live = False
                self._missed += 1
                missed = True
            null = False
            if (not self._commands_live or not self._state_fresh) and (
                    self._next_null_ns is None or now >= self._next_null_ns
                    or missed or went_stale):
                null = self._send_null(now) is not None
            return TimeoutEvents(went_stale, cmd_stale, null, missed)

    def run(self, stop: threading.Event, on_state: Callable[[Accepted], object],
            on_events: Callable[[TimeoutEvents], object] | None = None) -> None:
        """The receive loop (the node runs it in a thread): wait for states until the next
        deadline, hand each accepted one to `on_state`, apply the timeouts; until `stop` is set."""
        while not stop.is_set():
            for accepted in self.poll(self.seconds_to_next_deadline()):
                self._call(on_state, accepted)
            events = self.check_timeouts()
            if on_events is not None and (events.state_went_stale or events.commands_went_stale):
                self._call(on_events, events)

    def _call(self, callback: Callable[[_T], object], arg: _T) -> None:
        """A failing callback (e.g. publishing while ROS shuts down) must not end the loop that
        applies the timeouts: it is counted and remembered, and the loop goes on."""
        try:
            callback(arg)
        except Exception as err:  # noqa: BLE001  (the watchdog loop must survive)
            with self._lock:
                self._callback_errors += 1
                self.last_callback_error = f"{type(err).__name__}: {err}"

    def seconds_to_next_deadline(self) -> float:
        """Time until a timeout could fire, bounded by the watchdog period [s]."""
        with self._lock:
            now = self._now()
            wait = self.config.watchdog_period
            if self._state_fresh and self._last_state_ns is not None:
                wait = min(wait, (self._last_state_ns + self._state_timeout - now) / NS)
            if self._commands_fresh and self._last_command_ns is not None:
                wait = min(wait, (self._last_command_ns + self._command_timeout - now) / NS)
            if self._commands_live and self._last_command_ns is not None:
                wait = min(wait, (self._last_command_ns + self._command_deadline - now) / NS)
            if (not self._commands_live or not self._state_fresh) and \
                    self._next_null_ns is not None:
                wait = min(wait, (self._next_null_ns - now) / NS)
            return max(0.0, wait) + 2e-5

    # ---------------------------------------------------------------- status

    @property
    def state_fresh(self) -> bool:
        return self._state_fresh

    def take_implausible(self) -> EnvelopeViolation | None:
        """The first state the envelope refused, once (for the node's one log line)."""
        with self._lock:
            err, self._implausible = self._implausible, None
            if err is not None:
                self._implausible_logged = True
            return err

    @property
    def last_command_ns(self) -> int | None:
        """Core clock [ns] at the newest valid ROS command (None before the first)."""
        return self._last_command_ns

    @property
    def last_state(self) -> TargetState | None:
        return self._last_state

    def status(self) -> BridgeStatus:
        with self._lock:
            now = self._now()
            f = self._filter
            return BridgeStatus(
                mode=self.config.mode,
                local=self._endpoint.local,
                peer=self.config.link.peer,
                state_fresh=self._state_fresh,
                commands_fresh=self._commands_fresh,
                state_age=None if self._last_state_ns is None
                else (now - self._last_state_ns) / NS,
                command_age=None if self._last_command_ns is None
                else (now - self._last_command_ns) / NS,
                target_status=None if self._last_state is None else self._last_state.status,
                drops=f.counters.snapshot(),
                rejected=dict(self._rejected),
                states_accepted=f.accepted,
                commands_forwarded=self._forwarded,
                nulls_sent=self._nulls,
                held_for_stale_state=self._held,
                missed_commands=self._missed,
                valve_rate_limited=self._valves.limited,
                state_timeouts=self._state_timeouts,
                command_timeouts=self._command_timeouts,
                send_errors=self._endpoint.send_errors,
                resyncs=f.resyncs,
                callback_errors=self._callback_errors,
                last_round_trip=None if self._last_rtt_ns is None else self._last_rtt_ns / NS,
            )
