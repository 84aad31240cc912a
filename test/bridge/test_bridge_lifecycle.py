"""hardware_bridge as a managed node, driven the way `ros2 lifecycle set/get` drives it: through
its `change_state` and `get_state` services. The test plays the target on a loopback socket and
checks, on the wire and on the topics, what each state lets through:

- unconfigured: no socket (the port is free), nothing sent;
- configure: fails (socket closed again) when the peer is silent, succeeds when it streams;
- inactive: null valves go to the target, ROS commands are ignored, data topics are silent;
- active: commands are forwarded, joint_states flow;
- deactivate: null valves at once (well before the command timeout), commands ignored again;
- cleanup: socket closed, nothing sent; shutdown: finalized.
"""

from __future__ import annotations

import socket
import time

import pytest
from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState

from hydroarm_msgs_py import udp_codec as c
from test.bridge.conftest import LOOPBACK, Peer
from test.bridge.test_bridge_node import NULL, Rig, _q, _until, _valves

pytestmark = [pytest.mark.ros, pytest.mark.flaky(reruns=1)]
NODE = "/hydroarm/hardware_bridge"
U = (0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7)


class Lifecycle:
    """`ros2 lifecycle` in a few lines: service clients on the rig's fake chain node."""

    def __init__(self, rig: Rig) -> None:
        node = rig.chain
        self.change = node.create_client(ChangeState, f"{NODE}/change_state")
        self.get = node.create_client(GetState, f"{NODE}/get_state")
        self.transitions = node.create_client(GetAvailableTransitions,
                                              f"{NODE}/get_available_transitions")
        for client in (self.change, self.get, self.transitions):
            assert client.wait_for_service(timeout_sec=10.0), client.srv_name

    @staticmethod
    def _call(client, request, timeout: float = 10.0):
        future = client.call_async(request)
        end = time.monotonic() + timeout
        while not future.done() and time.monotonic() < end:
            time.sleep(0.005)
        assert future.done(), f"{client.srv_name}: no answer in {timeout} s"
        return future.result()

    def set(self, transition_id: int) -> bool:
        return bool(self._call(self.change, ChangeState.Request(
            transition=Transition(id=transition_id))).success)

    def set_label(self, label: str) -> bool:
        return bool(self._call(self.change, ChangeState.Request(
            transition=Transition(label=label))).success)

    def state(self) -> int:
        return int(self._call(self.get, GetState.Request()).current_state.id)

    def available(self) -> set[str]:
        got = self._call(self.transitions, GetAvailableTransitions.Request())
        return {t.transition.label for t in got.available_transitions}


def _port_is_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((LOOPBACK, port))
        except OSError:
            return False
        return True


@pytest.fixture
def managed(peer: Peer):
    # command timeout 2 s: any null within it after deactivate comes from the transition itself
    rig = Rig(peer, autostart=False, peer_check_timeout_s=0.5, command_timeout_s=2.0,
              state_timeout_s=2.0, max_state_age_s=2.0)
    try:
        yield rig, Lifecycle(rig)
    finally:
        rig.close()


def _commanding(rig: Rig, seconds: float = 1.0) -> list[c.Message]:
    """What the target receives while ROS sends valve commands `U` for up to `seconds` (ends
    early once one is forwarded)."""
    got: list[c.Message] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end and U not in _valves(got):
        got += _until(rig, lambda: rig.chain.command(U, time.time_ns()),
                      lambda g: U in _valves(g), timeout=0.1)
    return got


def _forwarded(rig: Rig) -> bool:
    return U in _valves(_commanding(rig))


def test_the_managed_bridge_walks_the_lifecycle_and_each_state_lets_through_what_it_should(
        managed) -> None:
    rig, lc = managed
    assert lc.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert {"configure", "shutdown"} <= lc.available()
    assert _port_is_free(rig.local_port)  # unconfigured: no socket
    assert rig.peer.recv(0.2) is None  # and nothing on the wire

    # configure with a silent target fails and leaves nothing open
    assert not lc.set(Transition.TRANSITION_CONFIGURE)
    assert lc.state() == State.PRIMARY_STATE_UNCONFIGURED
    assert _port_is_free(rig.local_port)

    with rig.stream(_q()):
        assert lc.set(Transition.TRANSITION_CONFIGURE)
        assert lc.state() == State.PRIMARY_STATE_INACTIVE
        assert not _port_is_free(rig.local_port)
        # inactive: null valves keep going to the target; ROS commands are ignored
        got = _commanding(rig)
        assert len(_valves(got)) >= 10 and all(v == NULL for v in _valves(got))
        assert rig.bridge.core.status().commands_forwarded == 0
        with rig.chain.lock:
            assert not rig.chain.js and not rig.chain.hps and not rig.chain.cp  # topics silent

        assert lc.set_label("activate")  # `ros2 lifecycle set ... activate` sends the label
        assert lc.state() == State.PRIMARY_STATE_ACTIVE
        assert rig.wait(lambda: bool(rig.chain.js and rig.chain.hps and rig.chain.cp))
        assert _forwarded(rig)

        # deactivate: null valves at once, far sooner than the 2 s command timeout
        rig.peer.drain()
        t0 = time.monotonic()
        assert lc.set(Transition.TRANSITION_DEACTIVATE)
        first = None
        while first is None and time.monotonic() < t0 + 1.0:
            data = rig.peer.recv(0.05)
            if data is not None:
                first = c.decode(data)
        assert isinstance(first, c.ValveCommand) and first.valves == NULL, first
        assert time.monotonic() - t0 < 1.0
        assert lc.state() == State.PRIMARY_STATE_INACTIVE
        assert not _forwarded(rig)
        rig.clear()
        time.sleep(0.2)
        with rig.chain.lock:
            assert not rig.chain.js  # joint_states stop with deactivate

        assert lc.set(Transition.TRANSITION_CLEANUP)
        assert lc.state() == State.PRIMARY_STATE_UNCONFIGURED
        assert _port_is_free(rig.local_port)
        time.sleep(0.05)
        rig.peer.drain()
        assert rig.peer.recv(0.2) is None  # link closed: nothing sent any more

        # configure again (entities re-created), activate, then shut down from active
        assert lc.set(Transition.TRANSITION_CONFIGURE)
        assert lc.set(Transition.TRANSITION_ACTIVATE)
        assert _forwarded(rig)
        rig.peer.drain()
        assert lc.set(Transition.TRANSITION_ACTIVE_SHUTDOWN)
        assert lc.state() == State.PRIMARY_STATE_FINALIZED
        got = [c.decode(d) for d in rig.peer.drain()]
        assert got and _valves(got)[-1] == NULL  # the last word to the target is null
        assert _port_is_free(rig.local_port)


def test_a_port_in_use_fails_configure_with_the_node_still_unconfigured(managed) -> None:
    rig, lc = managed
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind((LOOPBACK, rig.local_port))
        assert not lc.set(Transition.TRANSITION_CONFIGURE)
        assert lc.state() == State.PRIMARY_STATE_UNCONFIGURED
    with rig.stream(_q()):
        assert lc.set(Transition.TRANSITION_CONFIGURE)  # the same node recovers once it is free
        assert lc.state() == State.PRIMARY_STATE_INACTIVE
