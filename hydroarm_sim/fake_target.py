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
messages) it runs the PID of hydroarm_control.valve_control (Table 3 gains); a VALVE_COMMAND
(the host's null) always overrides it until the next SETPOINT.

Network faults (drop, delay, jitter, duplicate, reorder, corrupt) are injected by
`hydroarm_control.bridge.impair.ImpairedSender` with a seeded RNG, on the states it sends and/or
the commands it receives. This module is a top-layer tool: it composes the plant (hydroarm_sim)
and the controller's PID and link pieces (hydroarm_control); it imports no ROS package.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from hydroarm_base.errors import HydroarmError
from hydroarm_base.typing import FloatArray
from hydroarm_control.bridge.config import (
    FakeTargetConfig,
    ImpairmentConfig,
    default_bridge_config_path,
    load_fake_target_config,
)
from hydroarm_control.bridge.impair import ImpairedSender
from hydroarm_control.bridge.link import NS, Accepted, InboundFilter
from hydroarm_control.bridge.transport import UdpEndpoint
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


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fake_target",
        description="Play the real-time target of the hydraulic arm on loopback: the simulated "
                    "plant behind hydroarm's UDP datagrams, with optional network faults.")
    p.add_argument("--config", type=Path, default=None,
                   help="bridge config (default: config/bridge.yaml), section fake_target")
    p.add_argument("--sim-config", type=Path, default=None, help="plant config (config/sim.yaml)")
    p.add_argument("--arm-config", type=Path, default=None,
                   help="arm config (config/hydroarm.yaml)")
    g = p.add_argument_group("link (override the config)")
    g.add_argument("--local-address")
    g.add_argument("--local-port", type=int)
    g.add_argument("--peer-address")
    g.add_argument("--peer-port", type=int)
    g.add_argument("--period", type=float, help="control and state period [s]")
    g.add_argument("--command-timeout", type=float, help="target watchdog [s]")
    i = p.add_argument_group("network faults (override the config; seeded)")
    i.add_argument("--drop", type=float, help="probability a datagram is lost")
    i.add_argument("--duplicate", type=float, help="probability a datagram is sent twice")
    i.add_argument("--reorder", type=float, help="probability a datagram is held behind the next")
    i.add_argument("--corrupt", type=float, help="probability one byte is flipped")
    i.add_argument("--delay", type=float, help="fixed one-way delay [s]")
    i.add_argument("--jitter", type=float, help="extra delay uniform in [0, jitter] [s]")
    i.add_argument("--seed", type=int)
    i.add_argument("--impair", choices=("both", "state", "command"),
                   help="which direction the faults hit")
    g.add_argument("--trigger", choices=("period", "command"),
                   help="command: also send a state in reply to every accepted command")
    p.add_argument("--start-joints-deg", type=float, nargs=N_JOINTS, metavar="Q",
                   help="initial joint positions [deg] (default: planner.start_joints_deg)")
    p.add_argument("--duration", type=float, help="stop after this many seconds")
    p.add_argument("--stats", type=Path, help="write the run's counters here as JSON on exit")
    p.add_argument("--quiet", action="store_true")
    return p


def config_from_args(args: argparse.Namespace) -> FakeTargetConfig:
    """The fake_target config with the command-line overrides applied (validated again)."""
    cfg = load_fake_target_config(args.config if args.config is not None
                                  else default_bridge_config_path())
    link = cfg.link
    changes = {k: v for k, v in (("local_address", args.local_address),
                                 ("local_port", args.local_port),
                                 ("peer_address", args.peer_address),
                                 ("peer_port", args.peer_port)) if v is not None}
    link = dataclasses.replace(link, **changes)
    imp = cfg.impairments
    imp_changes = {k: v for k, v in (("drop", args.drop), ("duplicate", args.duplicate),
                                     ("reorder", args.reorder), ("corrupt", args.corrupt),
                                     ("delay", args.delay), ("jitter", args.jitter),
                                     ("seed", args.seed), ("direction", args.impair))
                   if v is not None}
    imp = dataclasses.replace(imp, **imp_changes)
    cfg = dataclasses.replace(
        cfg, link=link, impairments=imp,
        period=cfg.period if args.period is None else args.period,
        trigger=cfg.trigger if args.trigger is None else args.trigger,
        command_timeout=cfg.command_timeout if args.command_timeout is None
        else args.command_timeout)
    _revalidate(cfg)
    return cfg


def _revalidate(cfg: FakeTargetConfig) -> None:
    """Command-line values pass the same checks as the file's (reuse the parser on them)."""
    from hydroarm_control.bridge.config import parse_fake_target_config
    from hydroarm_control.model.config import Section

    link, imp = cfg.link, cfg.impairments
    raw = {
        "local_address": link.local_address, "local_port": link.local_port,
        "peer_address": link.peer_address, "peer_port": link.peer_port,
        "max_command_age_s": link.max_age, "clock": link.clock,
        "clock_window_s": link.clock_window, "resync_after_s": link.resync_after,
        "period_s": cfg.period, "command_timeout_s": cfg.command_timeout,
        "trigger": cfg.trigger,
        "impairments": {"direction": imp.direction, "drop": imp.drop,
                        "duplicate": imp.duplicate, "reorder": imp.reorder,
                        "corrupt": imp.corrupt, "delay_s": imp.delay, "jitter_s": imp.jitter,
                        "seed": imp.seed},
    }
    parse_fake_target_config(Section(raw, "fake_target", "command line"))


def _pid_factory(arm_config: Path | None) -> Callable[[], PidLike]:
    from hydroarm_control.model.config import load_config
    from hydroarm_control.valve_control import JointPid

    cfg = load_config(arm_config)

    def make() -> PidLike:
        return JointPid.from_config(cfg)

    return make


def _describe(cfg: FakeTargetConfig) -> str:
    imp: ImpairmentConfig = cfg.impairments
    faults = "none"
    if imp.active:
        faults = (f"{imp.direction}: drop {imp.drop:g}, duplicate {imp.duplicate:g}, reorder "
                  f"{imp.reorder:g}, corrupt {imp.corrupt:g}, delay {imp.delay * 1e3:g} ms, "
                  f"jitter {imp.jitter * 1e3:g} ms, seed {imp.seed}")
    return (f"fake_target: {cfg.link.local_address}:{cfg.link.local_port} <-> peer "
            f"{cfg.link.peer_address}:{cfg.link.peer_port}, period {cfg.period * 1e3:g} ms, "
            f"watchdog {cfg.command_timeout * 1e3:g} ms, network faults {faults}")


def command(argv: Sequence[str] | None = None) -> int:
    """Run the fake target; returns the exit code (errors print `ERROR: ...` and return 1)."""
    args = _parser().parse_args(argv)
    try:
        cfg = config_from_args(args)
        from hydroarm_sim.plant import HydraulicArmPlant

        plant = HydraulicArmPlant.from_config(args.sim_config, args.arm_config)
        q0 = None if args.start_joints_deg is None else [math.radians(v)
                                                         for v in args.start_joints_deg]
        target = FakeTarget(cfg, plant, pid_factory=_pid_factory(args.arm_config), q0=q0)
    except (HydroarmError, ValueError, OSError) as err:
        print(f"ERROR: {err}", file=sys.stderr)
        return 1
    stop = threading.Event()

    def _stop(_signum: int, _frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    if not args.quiet:
        print(_describe(cfg), file=sys.stderr, flush=True)
    try:
        target.run(stop, args.duration)
    finally:
        stats = target.finish()
        if args.stats is not None:
            args.stats.write_text(json.dumps(dataclasses.asdict(stats), indent=1),
                                  encoding="utf-8")
        if not args.quiet:
            dropped = {k: v for k, v in stats.drops.items() if v}
            print(f"fake_target: {stats.ticks} ticks, {stats.commands_accepted} commands "
                  f"accepted, drops {dropped or 'none'}, {stats.overruns} overruns",
                  file=sys.stderr, flush=True)
    return 0


def _interrupt(_signum: int, _frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `fake_target` executable. SIGINT/SIGTERM while it is still building
    its plant (numba compiles for a while) end it quietly with 0, like later ones."""
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        return command(argv)
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":
    sys.exit(main())
