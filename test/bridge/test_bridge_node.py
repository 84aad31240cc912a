"""hardware_bridge in-process: the test plays the target on a loopback socket and the chain on
ROS topics. What goes out on each side is checked against values computed here."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from hydroarm_control.model import load_config
from hydroarm_control.model.cylinders import CylinderGeometry
from hydroarm_control.nodes.hardware_bridge import HardwareBridgeNode
from hydroarm_msgs_py import qos, topics
from hydroarm_msgs_py import udp_codec as c
from hydroarm_msgs_py.convert import HpsState, JointSample, health_values
from test.bridge.conftest import Peer, free_udp_port

# Wall-clock timeouts of 50-100 ms: one rerun absorbs a scheduling stall of the 2-core machine;
# a genuine failure fails twice (pytest-rerunfailures).
pytestmark = [pytest.mark.ros, pytest.mark.flaky(reruns=1)]
NAMES = [f"joint{i}" for i in range(1, 8)]
NULL = (0.0,) * 7
ERROR = int.from_bytes(DiagnosticStatus.ERROR, "little")
SLACK = 0.15  # [s] scheduling slack allowed on timing bounds (other test processes share 2 cores)


class Chain(Node):
    """Stands in for the control chain: records the bridge's topics, publishes commands."""

    def __init__(self, context: rclpy.Context) -> None:
        super().__init__("fake_chain", context=context)
        self.lock = threading.Lock()
        self.js: list[tuple[float, JointState]] = []
        self.cp: list[JointState] = []
        self.hps: list[DiagnosticArray] = []
        self.diag: list[tuple[float, dict[str, str], int]] = []
        self.create_subscription(JointState, topics.JOINT_STATES.resolve(), self._on_js,
                                 qos.profile(topics.JOINT_STATES))
        self.create_subscription(JointState, topics.CHAMBER_PRESSURES.resolve(),
                                 self._keep(self.cp), qos.profile(topics.CHAMBER_PRESSURES))
        self.create_subscription(DiagnosticArray, topics.HPS_STATE.resolve(),
                                 self._keep(self.hps), qos.profile(topics.HPS_STATE))
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag,
                                 qos.profile(topics.DIAGNOSTICS))
        self.valves = self.create_publisher(JointState, topics.VALVE_COMMAND.resolve(),
                                            qos.profile(topics.VALVE_COMMAND))
        self.setpoints = self.create_publisher(JointState, topics.JOINT_SETPOINT.resolve(),
                                               qos.profile(topics.JOINT_SETPOINT))

    def _keep(self, store: list) -> Callable[[object], None]:
        def cb(msg: object) -> None:
            with self.lock:
                store.append(msg)
        return cb

    def _on_js(self, msg: JointState) -> None:
        with self.lock:
            self.js.append((time.monotonic(), msg))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name.endswith("hardware_bridge"):
                level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                with self.lock:
                    self.diag.append((time.monotonic(), health_values(msg, st.name) or {},
                                      level))

    def command(self, valves: tuple[float, ...], stamp_ns: int,
                names: list[str] | None = None) -> None:
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.name = names or NAMES
        msg.effort = [float(v) for v in valves]
        self.valves.publish(msg)

    def setpoint(self, q: tuple[float, ...] | None, qd: tuple[float, ...],
                 stamp_ns: int) -> None:
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        msg.name = NAMES
        if q is not None:
            msg.position = [float(v) for v in q]
        msg.velocity = [float(v) for v in qd]
        self.setpoints.publish(msg)


def _q() -> np.ndarray:
    return np.radians([5.0, -30.0, 10.0, 60.0, -5.0, 3.0, 20.0])


class Rig:
    """The bridge node and the fake chain on one executor; the test's socket is the target."""

    def __init__(self, peer: Peer, **params: object) -> None:
        self.peer = peer
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        # active from the start unless a test says otherwise (test_bridge_lifecycle drives the
        # transitions); the rig starts its state stream only after the node exists
        params = {"autostart": True, "peer_check_timeout_s": 0.0, **params}
        self.local_port = free_udp_port()
        overrides = [Parameter("local_port", value=self.local_port),
                     Parameter("peer_port", value=peer.port)]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        self.bridge = HardwareBridgeNode(context=self.context, parameter_overrides=overrides)
        self.chain = Chain(self.context)
        # One executor thread: a Python MultiThreadedExecutor busy-waits and, with the GIL,
        # starved the test's 100 Hz state stream to ~5 Hz on an idle 2-core box.
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.bridge)
        self.executor.add_node(self.chain)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()
        self.seq = 0
        self.seq_lock = threading.Lock()

    @property
    def address(self) -> tuple[str, int]:
        return ("127.0.0.1", self.local_port)

    def state(self, q: np.ndarray, *, seq: int | None = None, stamp: int | None = None,
              supply: float = 1.2e7, flow: float = 2e-4,
              chambers: np.ndarray | None = None) -> bytes:
        if seq is None:
            with self.seq_lock:
                self.seq += 1
                seq = self.seq
        cp = chambers if chambers is not None else np.full((7, 2), 5e6)
        return c.encode(c.TargetState(
            seq, time.monotonic_ns() if stamp is None else stamp, tuple(q), tuple(0.1 * q),
            supply, flow, 1e-6, 1.2e7, 4.4e-4, tuple(map(tuple, cp)), c.TargetStatus.ENABLED,
            0))

    def send(self, data: bytes) -> None:
        self.peer.send(data, self.address)

    def stream(self, q: np.ndarray, period: float = 0.01) -> Stream:
        """Send states every `period` from a thread (the target's 100 Hz) while in the block."""
        return Stream(self, q, period)

    def wait(self, pred: Callable[[], bool], timeout: float = 3.0) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.chain.lock:
                if pred():
                    return True
            time.sleep(0.002)
        return False

    def clear(self) -> None:
        with self.chain.lock:
            for store in (self.chain.js, self.chain.cp, self.chain.hps, self.chain.diag):
                store.clear()

    def stamp(self) -> int:
        """The stamp of the newest joint state (what the chain stamps its command with)."""
        assert self.wait(lambda: bool(self.chain.js))
        with self.chain.lock:
            return JointSample.from_msg(self.chain.js[-1][1], NAMES).stamp_ns

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=2.0)
        self.bridge.destroy_node()
        self.chain.destroy_node()
        rclpy.shutdown(context=self.context)


class Stream:
    def __init__(self, rig: Rig, q: np.ndarray, period: float) -> None:
        self.rig, self.q, self.period = rig, q, period
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self.stop.is_set():
            self.rig.send(self.rig.state(self.q))
            self.stop.wait(self.period)

    def __enter__(self) -> Stream:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join(1.0)


@pytest.fixture
def rig_factory(peer: Peer):
    rigs: list[Rig] = []

    def make(**params: object) -> Rig:
        r = Rig(peer, **params)
        rigs.append(r)
        # discovery: stream states until every topic of the bridge reached the chain and the
        # chain's command publishers matched the bridge; then start from a clean record
        with r.stream(_q()):
            assert r.wait(lambda: bool(r.chain.js and r.chain.cp and r.chain.hps
                                       and r.chain.diag), 10.0)
            pub = r.chain.valves if r.bridge.config.mode == "valve" else r.chain.setpoints
            deadline = time.monotonic() + 5.0
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.1)
        r.clear()
        return r

    yield make
    for r in rigs:
        r.close()


def _after(rig: Rig, action: Callable[[], None], wait: float = 0.06) -> list[c.Message]:
    """The datagrams the target receives within `wait` [s] after `action`."""
    rig.peer.drain()
    action()
    time.sleep(wait)
    return [c.decode(d) for d in rig.peer.drain()]


def _until(rig: Rig, action: Callable[[], None], done: Callable[[list[c.Message]], bool],
           timeout: float = 3.0) -> list[c.Message]:
    """The datagrams the target receives after `action`, until `done(received)` holds."""
    rig.peer.drain()
    action()
    got: list[c.Message] = []
    end = time.monotonic() + timeout
    while time.monotonic() < end and not done(got):
        data = rig.peer.recv(0.05)
        if data is not None:
            got.append(c.decode(data))
    return got


def _valves(msgs: list[c.Message]) -> list[tuple[float, ...]]:
    return [m.valves for m in msgs if isinstance(m, c.ValveCommand)]


def test_a_target_state_becomes_joint_states_chamber_pressures_and_hps_state(rig_factory) -> None:
    rig = rig_factory()
    q = _q()
    rng = np.random.default_rng(0)
    chambers = rng.uniform(1e6, 1e7, size=(7, 2))
    rig.send(rig.state(q, chambers=chambers, supply=1.19e7, flow=3e-4))

    def mine() -> tuple[JointState, JointState, DiagnosticArray] | None:
        """The three messages of our state (a late warm-up message may precede them)."""
        cps = [m for m in rig.chain.cp if m.effort[0] == chambers[0, 0]]
        hpss = [m for m in rig.chain.hps if HpsState.from_msg(m).supply_pressure == 1.19e7]
        if not cps or not hpss:
            return None
        jss = [m for _t, m in rig.chain.js if m.header.stamp == cps[0].header.stamp]
        return (jss[0], cps[0], hpss[0]) if jss else None

    assert rig.wait(lambda: mine() is not None)
    with rig.chain.lock:
        found = mine()
    assert found is not None
    js_msg, cp, hps_msg = found
    js = JointSample.from_msg(js_msg, NAMES)
    np.testing.assert_array_equal(js.position, q)
    np.testing.assert_array_equal(js.velocity, 0.1 * q)
    # effort: cylinder force times dl/dq (virtual work), dl/dq by central differences of eq 4
    geo = CylinderGeometry.from_config(load_config())
    h = 1e-6
    dl = (geo.lengths(q + h) - geo.lengths(q - h)) / (2 * h)
    force = geo.area_extend * chambers[:, 0] - geo.area_retract * chambers[:, 1]
    assert js.effort is not None
    np.testing.assert_allclose(js.effort, dl * force, rtol=1e-6)
    assert list(cp.name) == [f"{j}/{s}" for j in NAMES for s in ("a", "b")]
    np.testing.assert_array_equal(np.array(cp.effort), chambers.reshape(-1))
    hps = HpsState.from_msg(hps_msg)
    assert (hps.supply_pressure, hps.pump_flow, hps.relief_flow) == (1.19e7, 3e-4, 1e-6)
    assert (hps.pressure_setpoint, hps.q_max) == (1.2e7, 4.4e-4)
    # the stamp is this host's clock at reception (wall time, no /clock from the bridge)
    assert abs(js.stamp_ns - time.time_ns()) < 2e9


def test_energy_is_the_trapezoid_of_pressure_times_flow(rig_factory) -> None:
    rig = rig_factory(max_state_age_s=2.0)
    time.sleep(1.1)  # a gap over 1 s is not integrated: start from the warm-up's total
    e0 = rig.bridge._energy.energy
    samples = []
    for k in range(5):
        stamp, p, qf = time.monotonic_ns(), 1.2e7 + 1e5 * k, 1e-4 * (1 + k)
        samples.append((stamp, p, qf))
        rig.send(rig.state(_q(), stamp=stamp, supply=p, flow=qf))
        time.sleep(0.01)
    last_p = samples[-1][1]
    assert rig.wait(lambda: any(HpsState.from_msg(m).supply_pressure == last_p
                                for m in rig.chain.hps))
    assert rig.bridge.core.status().states_accepted >= 5
    expected = sum(0.5 * (p0 * q0 + p1 * q1) * (t1 - ta) * 1e-9
                   for (ta, p0, q0), (t1, p1, q1) in zip(samples, samples[1:], strict=False))
    energy = next(h.energy for h in map(HpsState.from_msg, rig.chain.hps)
                  if h.supply_pressure == last_p)
    assert energy - e0 == pytest.approx(expected, rel=1e-9)


def test_valve_commands_reach_the_target_and_bad_ones_become_null(rig_factory) -> None:
    # long timeouts: this test is about what is forwarded, not about the watchdogs
    rig = rig_factory(state_timeout_s=2.0, command_timeout_s=2.0, max_state_age_s=2.0)
    u = (0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7)

    def has_u(got: list[c.Message]) -> bool:
        return u in _valves(got)

    with rig.stream(_q()):
        assert has_u(_until(rig, lambda: rig.chain.command(u, rig.stamp()), has_u))
        # joint order follows the names, not the position in the message
        assert has_u(_until(rig, lambda: rig.chain.command(
            tuple(reversed(u)), rig.stamp(), names=list(reversed(NAMES))), has_u))
        bad: list[tuple[Callable[[], None], str]] = [
            (lambda: rig.chain.command((math.nan,) + u[1:], rig.stamp()), "non_finite"),
            (lambda: rig.chain.command((math.inf,) + u[1:], rig.stamp()), "non_finite"),
            (lambda: rig.chain.command((1.5,) + u[1:], rig.stamp()), "out_of_range"),
            (lambda: rig.chain.command(u, rig.stamp(), names=NAMES[:6] + ["elbow"]), "names"),
            (lambda: rig.chain.command(u[:6], rig.stamp(), names=NAMES[:6]), "names"),
            (lambda: rig.chain.command(u, rig.stamp() - 3_000_000_000), "stamp"),  # 3 s old
            (lambda: rig.chain.command(u, time.time_ns() + 10**9), "stamp"),  # from the future
        ]
        for action, reason in bad:
            assert has_u(_until(rig, lambda: rig.chain.command(u, rig.stamp()), has_u))
            before = rig.bridge.core.status()
            got = _until(rig, action, lambda got, b=before, r=reason: bool(got)
                         and _valves(got)[-1] == NULL
                         and rig.bridge.core.status().rejected[r] > b.rejected[r])
            assert got and all(v == NULL for v in _valves(got)), reason
            after = rig.bridge.core.status()
            assert after.rejected[reason] == before.rejected[reason] + 1, reason
            assert after.commands_forwarded == before.commands_forwarded, reason


def test_ros_commands_stopping_yields_null_valves_at_the_target_within_the_timeout(
        rig_factory) -> None:
    rig = rig_factory(command_timeout_s=0.1, state_timeout_s=2.0, max_state_age_s=2.0)
    u = (0.2,) * 7
    with rig.stream(_q()):
        end = time.monotonic() + 5.0
        while rig.bridge.core.status().commands_forwarded < 10 and time.monotonic() < end:
            rig.chain.command(u, rig.stamp())
            time.sleep(0.01)
        assert rig.bridge.core.status().commands_forwarded >= 10, repr(rig.bridge.core.status())
        rig.peer.drain()  # the warm-up's keep-alive nulls and the forwarded commands
        first_null = None
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            data = rig.peer.recv(0.5)
            if data is not None:
                m = c.decode(data)
                if isinstance(m, c.ValveCommand) and m.valves == NULL:
                    first_null = time.monotonic_ns()
                    break
        assert first_null is not None
        last_valid = rig.bridge.core.last_command_ns  # when the last command reached the bridge
        assert last_valid is not None
        # bound: the command deadline (one missed command, issue 12) + scheduling slack (a
        # loaded 2-core box; typically well under a ms, see docs/hardware_bridge.md)
        deadline = rig.bridge.config.command_deadline
        assert deadline <= (first_null - last_valid) * 1e-9 <= deadline + SLACK
        time.sleep(0.1)
        assert all(v == NULL for v in _valves([c.decode(d) for d in rig.peer.drain()]))
    assert rig.bridge.core.status().command_timeouts >= 1


def test_a_silent_target_yields_the_stale_status_within_the_timeout(rig_factory) -> None:
    rig = rig_factory(state_timeout_s=0.05)
    with rig.stream(_q()):
        time.sleep(0.2)
    silent = time.monotonic()  # the last state was sent at most one period before this
    assert rig.wait(lambda: any(lvl == ERROR and t > silent for t, _v, lvl in rig.chain.diag))
    with rig.chain.lock:
        t_err, values, _ = next(d for d in rig.chain.diag if d[2] == ERROR and d[0] > silent)
    assert t_err - silent <= 0.05 + 0.005 + SLACK  # timeout + watchdog + delivery/scheduling
    assert values["state_fresh"] == "false"
    time.sleep(0.1)  # messages already in flight when it went stale
    with rig.chain.lock:
        n_js = len(rig.chain.js)
    time.sleep(0.2)
    with rig.chain.lock:
        assert len(rig.chain.js) == n_js  # no joint_states while stale
    # and every command is held at null while stale
    got = _valves(_after(rig, lambda: rig.chain.command((0.5,) * 7, time.time_ns())))
    assert got and all(v == NULL for v in got)


def test_hostile_datagrams_are_dropped_counted_and_never_published(rig_factory) -> None:
    rig = rig_factory(state_timeout_s=5.0)
    rig.send(rig.state(_q()))
    time.sleep(0.05)
    moved = _q() + 0.3
    good = rig.state(moved)
    stranger = Peer()  # the right address, another source port
    try:
        stranger.send(good, rig.address)
    finally:
        stranger.close()
    bad = bytearray(good)
    bad[50] ^= 0x04
    for data in (b"\xff" * 200, good[:60], good + b"\0", bytes(bad),
                 rig.state(moved, seq=1),  # replayed sequence number
                 rig.state(moved, stamp=time.monotonic_ns() - 10**9)):  # 1 s old
        rig.send(data)
    time.sleep(0.3)
    with rig.chain.lock:  # none of them became a joint state: the arm never "moved" to them
        assert rig.chain.js
        assert not any(np.array_equal(np.array(m.position), moved) for _t, m in rig.chain.js)
    drops = rig.bridge.core.status().drops
    for reason in ("source", "long", "short", "checksum", "sequence", "stale"):
        assert drops[reason] >= 1, reason
    assert drops["magic"] >= 1  # the 0xff garbage
    # and they are on /diagnostics
    rig.bridge._health.publish()
    assert rig.wait(lambda: any(v.get("dropped/stale", "0") != "0" for _t, v, _l in
                                rig.chain.diag))


def test_setpoint_mode_forwards_setpoints_and_holds(rig_factory) -> None:
    rig = rig_factory(mode="setpoint", state_timeout_s=2.0, command_timeout_s=2.0,
                      max_state_age_s=2.0)
    q = tuple(float(v) for v in _q())
    qd = (0.01,) * 7

    def has_sp(got: list[c.Message]) -> bool:
        return any(isinstance(m, c.Setpoint) and m.positions == q and m.velocities == qd
                   for m in got)

    def null_last(got: list[c.Message]) -> bool:
        return bool(got) and isinstance(got[-1], c.ValveCommand) and got[-1].valves == NULL

    with rig.stream(_q()):
        assert has_sp(_until(rig, lambda: rig.chain.setpoint(q, qd, rig.stamp()), has_sp))
        forwarded = rig.bridge.core.status().commands_forwarded
        # paused optimizer: a hold setpoint (no positions) puts null valves on the wire
        got = _until(rig, lambda: rig.chain.setpoint(None, NULL, rig.stamp()),
                     lambda g: null_last(g) and rig.bridge.core.status().commands_forwarded
                     > forwarded)
        assert null_last(got) and not any(isinstance(m, c.Setpoint) for m in got)
        assert has_sp(_until(rig, lambda: rig.chain.setpoint(q, qd, rig.stamp()), has_sp))
        far = (q[0] + 1.0,) + q[1:]  # beyond joint1's +45 deg limit
        got = _until(rig, lambda: rig.chain.setpoint(far, qd, rig.stamp()),
                     lambda g: null_last(g) and rig.bridge.core.status().rejected[
                         "out_of_range"] == 1)
        assert null_last(got) and not any(isinstance(m, c.Setpoint) for m in got)
    assert rig.bridge.core.status().rejected["out_of_range"] == 1
