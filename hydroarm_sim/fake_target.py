"""`fake_target`: the real-time target of the paper's rig (Section 4.1, Figure 6), on loopback.

The real target is an industrial computer under a Simulink real-time OS: it receives the host's
commands over UDP, drives the servo valves (running the PID of Table 3 itself when the host sends
joint setpoints), and sends back the encoders, the pump-outlet pressure sensor and flow meter and
the chamber pressures. This executable does the same around the simulated plant
(`hydroarm_sim.plant.HydraulicArmPlant`), speaking the datagrams of `hydroarm_msgs_py.udp_codec`,
so `hardware_bridge` can be tested and users can rehearse before touching a real arm:

    fake_target                                  # config/bridge.yaml, section fake_target
    fake_target --drop 0.05 --jitter 0.02 --seed 1 --duration 30 --stats /tmp/target.json

Every period (default 10 ms, the paper's sampling time) it sends the plant's state; a valve
command acts the moment it arrives (the plant is integrated in whole sub-steps up to that moment
with the previous one), as a real target's servo amplifier follows its input within its fast
inner period; in setpoint mode the PID runs once per period on the state just sent. The plant
runs at wall speed (real time).
It hardens its inbound side exactly as the bridge does (`InboundFilter`: peer address and port,
codec checks, sequence, age) and has its own watchdog: no valid command for `command_timeout`
puts the valves to null and sets COMMAND_TIMEOUT in the status word. In setpoint mode (SETPOINT
messages) it runs the PID it was given (the executable gives it hydroarm_control.valve_control's,
Table 3 gains); a VALVE_COMMAND
(the host's null) always overrides it until the next SETPOINT.

Network faults (drop, delay, jitter, duplicate, reorder, corrupt) are injected by
`hydroarm_link.impair.ImpairedSender` with a seeded RNG, on the states it sends and/or the
commands it receives. This module is the simulator's side of the link: it takes the plant and the
PID it is given (`pid_factory`, injected) and the link pieces of `hydroarm_link`, and imports
neither the controller nor any ROS package. The `fake_target` executable
(`hydroarm_sim.fake_target_main`) composes it with the controller's PID.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from hydroarm_base.errors import HydroarmError
from hydroarm_base.typing import FloatArray
from hydroarm_link.config import FakeTargetConfig
from hydroarm_link.impair import ImpairedSender
from hydroarm_link.link import NS, Accepted, InboundFilter
from hydroarm_link.transport import UdpEndpoint
from hydroarm_msgs_py.udp_codec import (
    N_JOINTS,
    SEQUENCE_MODULO,
    MessageType,
    Setpoint,
    TargetState,
    TargetStatus,
    ValveCommand,
    encode,
    initial_sequence,
)


class PlantLike(Protocol):
    """What the fake target needs of a plant (HydraulicArmPlant satisfies it)."""

    def reset(self, q0: object | None = None) -> Any: ...

    def step(self, valve_cmd: object, dt: float) -> Any: ...


class PidLike(Protocol):
    """What the fake target needs of the joint PID (hydroarm_control.valve_control)."""

    def update(self, q_set: FloatArray, qdot_set: FloatArray, q: FloatArray, qdot: FloatArray,
               dt: float) -> FloatArray: ...

    def reset(self) -> None: ...


@dataclass
class TargetStats:
    """Counters of one run (written as JSON by --stats)."""

    ticks: int = 0
    overruns: int = 0  # ticks that started more than one period late
    states_sent: int = 0
    commands_accepted: int = 0
    valve_commands: int = 0
    setpoints: int = 0
    timeout_ticks: int = 0  # ticks with valves at null because no valid command was fresh
    command_timeouts: int = 0  # transitions into the watchdog's null
    nonfinite_pid: int = 0  # PID outputs replaced by null (never seen unless the PID breaks)
    drops: dict[str, int] = field(default_factory=dict)
    impairments: dict[str, dict[str, int]] = field(default_factory=dict)
    max_abs_valve: float = 0.0
    last_valves: list[float] = field(default_factory=lambda: [0.0] * N_JOINTS)
    final_q: list[float] = field(default_factory=list)


def _vec(values: object) -> FloatArray:
    return np.asarray(values, dtype=np.float64).reshape(-1)


class FakeTarget:
    """The target's loop. `tick()` is one period; `run()` repeats it in real time."""

    def __init__(self, config: FakeTargetConfig, plant: PlantLike, *,
                 pid_factory: Callable[[], PidLike] | None = None,
                 q0: Sequence[float] | None = None,
                 clock_ns: Callable[[], int] | None = None,
                 endpoint: UdpEndpoint | None = None) -> None:
        self.config = config
        self.plant = plant
        self._pid_factory = pid_factory
        self._pid: PidLike | None = None
        if clock_ns is None:
            clock_ns = time.time_ns if config.link.clock == "synchronized" else time.monotonic_ns
        self._now = clock_ns
        self.endpoint = endpoint if endpoint is not None else UdpEndpoint(config.link.local,
                                                                          config.link.peer)
        self.filter = InboundFilter(config.link, frozenset({MessageType.VALVE_COMMAND,
                                                            MessageType.SETPOINT}))
        self._period_ns = int(round(config.period * NS))
        self._timeout_ns = int(config.command_timeout * NS)
        self._command: ValveCommand | Setpoint | None = None
        self._command_ns: int | None = None
        self._last_ack = 0
        self._reply_pending = False
        self._timed_out = True
        self._sequence = initial_sequence(time.time_ns())
        self._lock = threading.Lock()
        self.stats = TargetStats()
        self.state = plant.reset(None if q0 is None else np.asarray(q0, dtype=np.float64))
        self._u = np.zeros(N_JOINTS)
        self._plant_ns: int | None = None  # target clock of self.state (set at the first tick)
        self._substep_ns = max(1, int(round(float(getattr(plant, "substep", 2.5e-4)) * NS)))
        self._max_substeps = max(1, NS // self._substep_ns)  # at most 1 s per plant.step call
        imp = config.impairments
        root = np.random.SeedSequence(imp.seed)
        rng_state, rng_cmd = (np.random.default_rng(s) for s in root.spawn(2))
        self._out: ImpairedSender | None = None
        self._in: ImpairedSender | None = None
        if imp.active and imp.direction in ("both", "state"):
            self._out = ImpairedSender(lambda data, _m: self.endpoint.send(data), imp, rng_state)
        if imp.active and imp.direction in ("both", "command"):
            self._in = ImpairedSender(lambda data, src: self.handle(data, src), imp, rng_cmd)
        self.on_tick: Callable[[FakeTarget, FloatArray], object] | None = None

    # ---------------------------------------------------------------- the plant

    def _advance(self, to_ns: int) -> None:
        """Integrate the plant up to `to_ns` with the valves as they are (whole sub-steps)."""
        if self._plant_ns is None:
            self._plant_ns = to_ns
            return
        n = (to_ns - self._plant_ns) // self._substep_ns
        while n > 0:
            k = min(n, self._max_substeps)
            self.state = self.plant.step(self._u, k * self._substep_ns / NS)
            self._plant_ns += k * self._substep_ns
            n -= k

    def _set_valves(self, u: FloatArray) -> None:
        self._u = np.array(u, dtype=np.float64)
        self.stats.max_abs_valve = max(self.stats.max_abs_valve, float(np.max(np.abs(u))))
        self.stats.last_valves = [float(v) for v in u]

    # ---------------------------------------------------------------- inbound

    def handle(self, data: bytes, source: tuple[str, int], now_ns: int | None = None) -> bool:
        """Filter one command datagram; True when it was accepted as the newest command.

        A valve command acts at once (the plant is integrated up to now with the previous one),
        as the servo amplifier of a real target follows its input within a fast inner period;
        a setpoint is taken by the PID at the next tick.
        """
        with self._lock:
            now = self._now() if now_ns is None else now_ns
            result = self.filter.filter(data, source, now)
            if not isinstance(result, Accepted):
                return False
            msg = result.message
            assert isinstance(msg, (ValveCommand, Setpoint))
            if isinstance(msg, Setpoint) and (self._timed_out
                                              or not isinstance(self._command, Setpoint)):
                self._reset_pid()
            self._advance(now)
            self._command = msg
            self._command_ns = now
            self._timed_out = False
            self._last_ack = msg.sequence
            self._reply_pending = self.config.trigger == "command"
            self.stats.commands_accepted += 1
            if isinstance(msg, Setpoint):
                self.stats.setpoints += 1
            else:
                self.stats.valve_commands += 1
                self._set_valves(np.array(msg.valves))
            return True

    def _reset_pid(self) -> None:
        if self._pid_factory is None:
            return
        if self._pid is None:
            self._pid = self._pid_factory()
        else:
            self._pid.reset()

    def receive(self, now_s: float) -> None:
        """Read every pending datagram (through the inbound impairments if any)."""
        while True:
            got = self.endpoint.recv()
            if got is None:
                return
            data, src = got
            if self._in is not None:
                self._in.submit(data, now_s, src)
            else:
                self.handle(data, src)

    # ---------------------------------------------------------------- one period

    def _watchdog(self, now: int) -> None:
        """No valid command for `command_timeout`: valves to null from the moment it expired."""
        if self._timed_out or self._command_ns is None:
            return
        expiry = self._command_ns + self._timeout_ns
        if now <= expiry:
            return
        self._advance(expiry)
        self._set_valves(np.zeros(N_JOINTS))
        self._timed_out = True
        self.stats.command_timeouts += 1
        if self._pid is not None:
            self._pid.reset()

    def _pid_valves(self, cmd: Setpoint) -> FloatArray:
        if self._pid is None:
            self._reset_pid()
        if self._pid is None:
            raise HydroarmError("setpoint received but no PID configured")
        meas = self.state.measured
        u = _vec(self._pid.update(np.array(cmd.positions), np.array(cmd.velocities),
                                  _vec(meas.q), _vec(meas.qdot), self.config.period))
        if u.shape != (N_JOINTS,) or not np.all(np.isfinite(u)):
            self.stats.nonfinite_pid += 1
            return np.zeros(N_JOINTS)
        return np.clip(u, -1.0, 1.0)

    def _state_message(self, now: int, status: TargetStatus) -> TargetState:
        s = self.state
        m = s.measured
        seq = self._sequence
        self._sequence = (seq + 1) % SEQUENCE_MODULO
        cp = np.asarray(m.chamber_pressures, dtype=np.float64).reshape(N_JOINTS, 2)
        return TargetState(
            sequence=seq, stamp_ns=now, positions=tuple(_vec(m.q)),
            velocities=tuple(_vec(m.qdot)), supply_pressure=float(m.supply_pressure),
            pump_flow=float(m.pump_flow), relief_flow=float(s.relief_flow),
            pressure_setpoint=float(s.pressure_setpoint), q_max=float(s.q_max),
            chamber_pressures=tuple((float(a), float(b)) for a, b in cp),
            status=status, ack_sequence=self._last_ack)

    def tick(self, now_ns: int | None = None) -> TargetState:
        """One period: apply the watchdog, bring the plant to now, send its state, and in
        setpoint mode run the PID on it (its output holds until the next tick)."""
        with self._lock:
            now = self._now() if now_ns is None else now_ns
            self._reply_pending = False
            self._watchdog(now)
            self._advance(now)
            status = TargetStatus.RELIEF_FLOW_MEASURED
            cmd = self._command
            if self._timed_out:
                status |= TargetStatus.COMMAND_TIMEOUT
                self.stats.timeout_ticks += 1
            else:
                status |= TargetStatus.ENABLED
                if isinstance(cmd, Setpoint):
                    status |= TargetStatus.SETPOINT_MODE
            msg = self._state_message(now, status)
            data = encode(msg)
            if self._out is not None:
                self._out.submit(data, now / NS)
            else:
                self.endpoint.send(data)
            self.stats.states_sent += 1
            if not self._timed_out and isinstance(cmd, Setpoint):
                self._set_valves(self._pid_valves(cmd))
            self.stats.ticks += 1
            u = self._u.copy()
        if self.on_tick is not None:
            self.on_tick(self, u)
        return msg

    def flush(self, now_s: float) -> None:
        for ch in (self._out, self._in):
            if ch is not None:
                ch.flush(now_s)

    def _next_release(self) -> float | None:
        times = [t for ch in (self._out, self._in) if ch is not None
                 for t in (ch.next_release(),) if t is not None]
        return min(times) if times else None

    # ---------------------------------------------------------------- real-time loop

    def run(self, stop: threading.Event | None = None, duration: float | None = None) -> None:
        """Tick every period in real time until `stop` is set or `duration` [s] has passed.

        With `trigger: command` an accepted command is answered by a tick at once, and the
        periodic tick resumes one period after it (a keep-alive while no command comes)."""
        stop = stop if stop is not None else threading.Event()
        start = self._now()
        end = None if duration is None else start + int(duration * NS)
        next_tick = start
        while not stop.is_set():
            now = self._now()
            if end is not None and now >= end:
                break
            if now >= next_tick:
                self.tick(now)
                next_tick += self._period_ns
                if now - next_tick > self._period_ns:  # fell behind: do not burst to catch up
                    self.stats.overruns += 1
                    next_tick = now + self._period_ns
            wake = next_tick / NS
            release = self._next_release()
            if release is not None:
                wake = min(wake, release)
            self.endpoint.wait(max(0.0, wake - self._now() / NS))
            now_s = self._now() / NS
            self.receive(now_s)
            self.flush(now_s)
            if self._reply_pending:
                now = self._now()
                self.tick(now)
                next_tick = now + self._period_ns

    def finish(self) -> TargetStats:
        """Final counters (drops, impairments, final joints); closes the socket."""
        self.stats.drops = self.filter.counters.snapshot()
        self.stats.impairments = {name: ch.counts.as_dict() for name, ch in
                                  (("state", self._out), ("command", self._in)) if ch is not None}
        self.stats.final_q = [float(v) for v in _vec(self.state.q)]
        self.endpoint.close()
        return self.stats


# -------------------------------------------------------------------------------- CLI
