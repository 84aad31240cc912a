"""The bridge's link safety of issue 12, measured at the target side of a loopback UDP link.

- Nulls on time: when the commands stop, the first null reaches the target within 15 ms of the
  missed command (the one due a control period after the last), and nulls then follow at the
  control period (median interval within 10 % of it). Today: 100 ms, then every 13.4 ms.
- Replay after silence: fifty state datagrams captured from the target and re-sent 2.7 s later,
  after a pause, are all dropped; no joint state is published from them and no command is
  forwarded on their account. Today: all fifty accepted as current.
- An absurd sequence jump (+2^31 - 1) from the target's address is dropped; the real stream
  goes on without a single stale period. Today: a 1 s stale outage.
- An implausible state (1e300 rad) that passes the codec is dropped as `implausible`.
"""

from __future__ import annotations

import statistics
import threading
import time

import pytest

from hydroarm_control.bridge import BridgeCore
from hydroarm_msgs_py import udp_codec as c
from test.bridge.conftest import Peer, bridge_config

pytestmark = [pytest.mark.flaky(reruns=1)]  # real-time on a shared 2-core machine

NULL = (0.0,) * 7
PERIOD = 0.01


class TargetSide:
    """The target's end: states every period (acking the newest command), every command
    datagram recorded with its arrival time (time.monotonic)."""

    def __init__(self, peer: Peer, core: BridgeCore) -> None:
        self.peer = peer
        self.core = core
        self.seq = 1000
        self.ack = 0
        self.received: list[tuple[float, c.Message]] = []
        self.sent: list[bytes] = []
        self.stop = threading.Event()
        self.states = True
        self.lock = threading.Lock()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def state(self, *, q: float = 0.1, seq: int | None = None) -> bytes:
        if seq is None:
            self.seq += 1
            seq = self.seq
        return c.encode(c.TargetState(seq, time.monotonic_ns(), (q,) * 7, (0.0,) * 7, 1.2e7,
                                      2e-4, 0.0, 1.2e7, 4.4e-4, ((3e6, 1e6),) * 7,
                                      c.TargetStatus.ENABLED, self.ack))

    def _run(self) -> None:
        nxt = time.monotonic()
        while not self.stop.is_set():
            now = time.monotonic()
            if self.states and now >= nxt:
                data = self.state()
                with self.lock:
                    self.sent.append(data)
                self.peer.send(data, self.core.local)
                nxt += PERIOD
            data = self.peer.recv(max(0.0005, min(nxt - time.monotonic(), PERIOD)))
            if data is not None:
                msg = c.decode(data)
                with self.lock:
                    self.received.append((time.monotonic(), msg))
                self.ack = msg.sequence

    def __enter__(self) -> TargetSide:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(2.0)


class Loop:
    def __init__(self, core: BridgeCore) -> None:
        self.core = core
        self.stop = threading.Event()
        self.accepted: list[c.Message] = []
        self.thread = threading.Thread(target=core.run, args=(self.stop, self._on_state),
                                       daemon=True)

    def _on_state(self, accepted) -> None:
        self.accepted.append(accepted.message)

    def __enter__(self) -> Loop:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(2.0)


@pytest.fixture
def core(peer: Peer, limits):
    made = BridgeCore(bridge_config(peer.port, null_period=PERIOD), limits)
    yield made
    made.close()


def test_a_missed_command_is_nulled_within_15_ms_and_nulls_follow_at_the_period(
        core: BridgeCore, peer: Peer) -> None:
    with TargetSide(peer, core) as target, Loop(core):
        time.sleep(0.1)  # states flow: fresh
        u = (0.3, -0.3, 0.2, -0.2, 0.1, -0.1, 0.05)
        nxt = time.monotonic()
        for _ in range(50):
            nxt += PERIOD
            time.sleep(max(0.0, nxt - time.monotonic()))
            assert core.submit_valves(u).forwarded
        last = time.monotonic()
        time.sleep(0.4)
        with target.lock:
            after = [(t, m) for t, m in target.received if t > last]
    while after and after[0][1].valves != NULL:  # type: ignore[union-attr]
        after.pop(0)  # the last command, still on its way when the loop ended
    nulls = [t for t, m in after if isinstance(m, c.ValveCommand) and m.valves == NULL]
    assert nulls and len(nulls) == len(after)  # nothing but nulls once they started
    missed_due = last + PERIOD
    first = nulls[0] - missed_due
    intervals = [b - a for a, b in zip(nulls, nulls[1:], strict=False)]
    median = statistics.median(intervals)
    print(f"first null {first * 1e3:.2f} ms after the missed command; null interval median "
          f"{median * 1e3:.2f} ms over {len(intervals)}")
    assert first <= 0.015
    assert abs(median - PERIOD) <= 0.1 * PERIOD
    assert core.status().missed_commands == 1


def test_captured_states_resent_after_a_pause_are_dropped_and_nothing_is_forwarded(
        core: BridgeCore, peer: Peer) -> None:
    with TargetSide(peer, core) as target, Loop(core) as loop:
        time.sleep(0.6)  # 60 states: capture fifty of them
        with target.lock:
            captured = list(target.sent[5:55])
        target.states = False  # the target pauses (silence past resync_after_s)
        time.sleep(2.7 - 0.55)
        accepted_before = len(loop.accepted)
        forwarded_before = core.status().commands_forwarded
        for data in captured:  # the attacker re-sends them, paced like the target
            peer.send(data, core.local)
            assert not core.submit_valves((0.5,) * 7).forwarded  # stale: null instead
            time.sleep(PERIOD)
        time.sleep(0.05)
        s = core.status()
        assert len(loop.accepted) == accepted_before  # none published as current
        assert s.commands_forwarded == forwarded_before
        assert s.drops["sequence"] + s.drops["stale"] == len(captured)
        # the real target comes back (it acks the bridge's fresh nulls): accepted again
        target.states = True
        time.sleep(0.2)
        assert core.state_fresh and core.submit_valves((0.1,) * 7).forwarded


def test_an_absurd_sequence_jump_does_not_take_the_link_down(
        core: BridgeCore, peer: Peer) -> None:
    with TargetSide(peer, core) as target, Loop(core) as loop:
        time.sleep(0.2)
        assert core.state_fresh
        forged = target.state(q=0.2, seq=(target.seq + 2**31 - 1) % 2**32)
        peer.send(forged, core.local)
        n = len(loop.accepted)
        time.sleep(0.5)
        s = core.status()
        assert s.drops["sequence"] == 1 and s.state_timeouts == 0 and core.state_fresh
        assert len(loop.accepted) - n >= 40  # the real stream went on (100 Hz)
        assert all(m.positions == (0.1,) * 7 for m in loop.accepted)


def test_a_state_that_passes_the_codec_but_not_the_envelope_is_dropped(
        core: BridgeCore, peer: Peer) -> None:
    with TargetSide(peer, core) as target, Loop(core) as loop:
        time.sleep(0.1)
        peer.send(target.state(q=1e300), core.local)
        peer.send(target.state(q=0.1 + 0.5), core.local)  # a 29 deg jump in one period
        time.sleep(0.1)
        assert core.status().drops["implausible"] == 2
        assert all(m.positions == (0.1,) * 7 for m in loop.accepted)
        err = core.take_implausible()
        assert err is not None and err.reason == "state_position"
        assert core.take_implausible() is None  # logged once
