"""BridgeCore against a fake target socket on loopback: forwarding, drops, timeouts, nulls."""

from __future__ import annotations

import math
import threading
import time

import pytest

from hydroarm_control.bridge import BridgeCore, TimeoutEvents, load_bridge_config
from hydroarm_control.bridge.config import parse_bridge_config
from hydroarm_control.model import ConfigError
from hydroarm_control.model.config import Section
from hydroarm_msgs_py import udp_codec as c
from test.bridge.conftest import LOOPBACK, Peer, bridge_config, free_udp_port

NULL = (0.0,) * 7
SLACK = 0.1  # [s] scheduling slack on timing bounds (other test processes share 2 cores)


class Target:
    """The test's target: crafted states from the peer socket; reads the bridge's commands."""

    def __init__(self, peer: Peer, core: BridgeCore) -> None:
        self.peer = peer
        self.core = core
        self.seq = 0

    def state(self, q: float = 0.1, *, seq: int | None = None, stamp: int | None = None,
              ack: int = 0) -> bytes:
        if seq is None:
            self.seq += 1
            seq = self.seq
        st = c.TargetState(seq, time.monotonic_ns() if stamp is None else stamp, (q,) * 7,
                           (0.0,) * 7, 1.2e7, 2e-4, 0.0, 1.2e7, 4.4e-4, ((3e6, 1e6),) * 7,
                           c.TargetStatus.ENABLED, ack)
        return c.encode(st)

    def send_state(self, **kw: object) -> None:
        self.peer.send(self.state(**kw), self.core.local)  # type: ignore[arg-type]

    def command(self, timeout: float = 1.0) -> c.Message:
        data = self.peer.recv(timeout)
        assert data is not None, "no command from the bridge"
        return c.decode(data)


@pytest.fixture
def setup(peer: Peer, limits):
    made = []

    def make(**changes: object) -> tuple[BridgeCore, Target]:
        core = BridgeCore(bridge_config(peer.port, **changes), limits)
        made.append(core)
        return core, Target(peer, core)

    yield make
    for core in made:
        core.close()


def _accept_one(core: BridgeCore, target: Target, **kw: object) -> None:
    target.send_state(**kw)
    assert len(core.poll(1.0)) == 1


def test_binds_only_to_the_configured_address_and_port(peer: Peer, limits) -> None:
    port = free_udp_port()
    core = BridgeCore(bridge_config(peer.port, local_port=port), limits)
    try:
        assert core.local == (LOOPBACK, port)
    finally:
        core.close()
    for addr in ("0.0.0.0", "224.0.0.1", "255.255.255.255", "localhost", ""):
        raw = {"mode": "valve", "local_address": addr, "local_port": 1, "peer_address": LOOPBACK,
               "peer_port": 2, "state_timeout_s": 0.05, "command_timeout_s": 0.1,
               "max_state_age_s": 0.05}
        with pytest.raises(ConfigError, match="local_address"):
            parse_bridge_config(Section(raw, "hardware_bridge"))


def test_the_shipped_config_is_loopback_with_the_documented_timeouts() -> None:
    cfg = load_bridge_config()
    assert cfg.link.local_address == LOOPBACK and cfg.link.peer_address == LOOPBACK
    assert cfg.state_timeout == pytest.approx(0.05)
    assert cfg.mode == "valve"


def test_states_from_the_peer_are_accepted_and_decoded(setup) -> None:
    core, target = setup()
    target.send_state(q=0.25)
    got = core.poll(1.0)
    assert len(got) == 1
    assert got[0].message.positions == (0.25,) * 7
    assert core.state_fresh and core.status().states_accepted == 1


def test_hostile_datagrams_are_dropped_and_counted_and_never_become_states(setup) -> None:
    core, target = setup()
    _accept_one(core, target, q=0.1)
    good = target.state(q=0.5)
    stranger = Peer()  # same address, another source port
    try:
        stranger.send(good, core.local)
    finally:
        stranger.close()
    target.peer.send(b"\x00" * 100, core.local)  # garbage
    target.peer.send(good[:60], core.local)  # truncated
    target.peer.send(good + good, core.local)  # too long
    target.peer.send(target.state(q=0.5, seq=1), core.local)  # replayed sequence number
    target.peer.send(target.state(q=0.5, stamp=time.monotonic_ns() - 10**9), core.local)  # stale
    bad = bytearray(good)
    bad[100] ^= 0x10
    target.peer.send(bytes(bad), core.local)  # corrupted
    time.sleep(0.05)
    assert core.poll(0.5) == []
    s = core.status()
    assert s.drops["source"] == 1 and s.drops["magic"] == 1 and s.drops["short"] == 1
    assert s.drops["long"] == 1 and s.drops["sequence"] == 1 and s.drops["stale"] == 1
    assert s.drops["checksum"] == 1
    assert core.last_state is not None and core.last_state.positions == (0.1,) * 7


def test_valve_commands_are_forwarded_only_once_a_state_is_fresh(setup) -> None:
    core, target = setup()
    u = (0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.8)  # (0.8: the valve rate limit's first step)
    r = core.submit_valves(u)  # no state yet: held at null
    assert not r.forwarded and r.reason == "state_stale"
    assert target.command().valves == NULL  # type: ignore[union-attr]
    _accept_one(core, target)
    r = core.submit_valves(u)
    assert r.forwarded
    msg = target.command()
    assert isinstance(msg, c.ValveCommand) and msg.valves == u


@pytest.mark.parametrize("bad,reason", [
    ((math.nan,) + (0.0,) * 6, "non_finite"),
    ((0.0,) * 6 + (math.inf,), "non_finite"),
    ((0.0,) * 6 + (1.01,), "out_of_range"),
    ((-3.0,) + (0.0,) * 6, "out_of_range"),
    ((0.0,) * 6, "length"),
    (("a",) * 7, "malformed"),
])
def test_bad_valve_commands_are_never_sent_null_goes_instead(setup, bad, reason) -> None:
    core, target = setup()
    _accept_one(core, target)
    core.submit_valves((0.3,) * 7)
    assert target.command().valves == (0.3,) * 7  # type: ignore[union-attr]
    r = core.submit_valves(bad)
    assert not r.forwarded and r.reason == reason
    msg = target.command()
    assert isinstance(msg, c.ValveCommand) and msg.valves == NULL
    assert core.status().rejected[reason] == 1


def test_setpoint_mode_forwards_setpoints_within_limits_only(setup, limits) -> None:
    core, target = setup(mode="setpoint")
    _accept_one(core, target)
    q = tuple((lo + hi) / 2 for lo, hi in zip(limits.lower, limits.upper, strict=True))
    qd = tuple(0.5 * v for v in limits.max_velocity)
    assert core.submit_setpoint(q, qd).forwarded
    msg = target.command()
    assert isinstance(msg, c.Setpoint) and msg.positions == q and msg.velocities == qd
    beyond = (limits.upper[0] + 1e-3,) + q[1:]
    assert core.submit_setpoint(beyond, qd).reason == "out_of_range"
    assert target.command().valves == NULL  # type: ignore[union-attr]
    fast = qd[:3] + (limits.max_velocity[3] * 1.001,) + qd[4:]
    assert core.submit_setpoint(q, fast).reason == "out_of_range"
    assert target.command().valves == NULL  # type: ignore[union-attr]
    assert core.submit_valves((0.0,) * 7).reason == "mode"  # the other mode's topic
    assert target.command().valves == NULL  # type: ignore[union-attr]


class Loop:
    """The core's receive loop in a thread, recording when each event happened."""

    def __init__(self, core: BridgeCore) -> None:
        self.core = core
        self.stop = threading.Event()
        self.events: list[tuple[float, TimeoutEvents]] = []
        self.thread = threading.Thread(target=core.run, args=(self.stop, lambda a: None,
                                                              self._on_events), daemon=True)

    def _on_events(self, ev: TimeoutEvents) -> None:
        self.events.append((time.monotonic(), ev))

    def __enter__(self) -> Loop:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(2.0)


def test_commands_stopping_yields_null_valves_within_the_deadline(setup) -> None:
    core, target = setup(command_timeout=0.1, state_timeout=5.0)
    _accept_one(core, target)
    with Loop(core):
        for _ in range(5):
            time.sleep(0.01)
            core.submit_valves((0.4,) * 7)
        last_cmd = time.monotonic()
        target.peer.drain()
        first_null = None
        while time.monotonic() - last_cmd < 1.0:
            data = target.peer.recv(0.5)
            if data is not None and c.decode(data).valves == NULL:  # type: ignore[union-attr]
                first_null = time.monotonic()
                break
        assert first_null is not None
        # within the command deadline (one missed command, issue 12) + scheduling slack of a
        # loaded 2-core box; test/bridge/test_nulls_on_time.py measures it at the target
        deadline = core.config.command_deadline
        assert first_null - last_cmd <= deadline + SLACK
        assert first_null - last_cmd >= deadline - 0.005
        # and it keeps sending nulls, about every null_period
        time.sleep(0.1)
        nulls = [c.decode(d) for d in target.peer.drain()]
        assert len(nulls) >= 5 and all(m.valves == NULL for m in nulls)  # type: ignore[union-attr]
    assert core.status().command_timeouts == 1 and core.status().missed_commands == 1


def test_a_silent_target_yields_the_stale_status_within_the_timeout(setup) -> None:
    core, target = setup(state_timeout=0.05)
    with Loop(core) as loop:
        for _ in range(5):
            target.send_state()
            time.sleep(0.01)
        last_state = time.monotonic()
        deadline = last_state + 1.0
        while not loop.events and time.monotonic() < deadline:
            time.sleep(0.001)
        assert loop.events and loop.events[0][1].state_went_stale
        assert loop.events[0][0] - last_state <= 0.05 + core.config.watchdog_period + SLACK
        assert not core.state_fresh
        s = core.status()
        assert s.level == "ERROR" and "stale" in s.message and s.state_timeouts == 1
        # held at null while stale, whatever ROS sends
        target.peer.drain()
        assert not core.submit_valves((0.5,) * 7).forwarded
        assert all(c.decode(d).valves == NULL for d in target.peer.drain())  # type: ignore[union-attr]
        # the target comes back: fresh again, commands flow
        target.send_state()
        end = time.monotonic() + 1.0  # (the receive thread's turn on a loaded 2-core box)
        while not core.state_fresh and time.monotonic() < end:
            time.sleep(0.005)
        assert core.state_fresh


def test_round_trip_is_measured_from_the_ack_sequence(setup) -> None:
    core, target = setup()
    _accept_one(core, target)
    r = core.submit_valves((0.0,) * 7)
    assert r.sent is not None
    target.command()
    _accept_one(core, target, ack=r.sent.sequence)
    rtt = core.status().last_round_trip
    assert rtt is not None and 0.0 < rtt < 1.0


def test_the_status_level_follows_the_freshness(setup) -> None:
    core, target = setup()
    assert core.status().level == "ERROR"
    _accept_one(core, target)
    assert core.status().level == "WARN"  # no ROS command yet: holding null
    core.submit_valves(NULL)
    assert core.status().level == "OK"


def test_a_restarted_bridge_is_accepted_by_the_target_at_once(peer: Peer, limits) -> None:
    """Sequence numbers start at the wall clock in ms: a restart continues after the old run."""
    from hydroarm_control.bridge import InboundFilter
    from test.bridge.conftest import link

    port = free_udp_port()
    target_filter = InboundFilter(link(port), frozenset({c.MessageType.VALVE_COMMAND}))
    for _run in range(2):
        core = BridgeCore(bridge_config(peer.port, local_port=port), limits)
        try:
            for _ in range(10):  # commands at 100 Hz, below the one per millisecond it needs
                time.sleep(0.01)
                core.submit_valves(NULL)
                data = peer.recv(1.0)
                assert data is not None
                result = target_filter.filter(data, (LOOPBACK, port), time.monotonic_ns())
                assert result.__class__.__name__ == "Accepted", result
        finally:
            core.close()
    assert target_filter.resyncs == 0
