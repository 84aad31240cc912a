"""fake_target in-process (ticked by the test) and as the executable: what it accepts, what it
sends, its watchdog and its PID mode, with the simulated plant behind it."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from hydroarm_control.model import load_config
from hydroarm_control.valve_control import JointPid
from hydroarm_msgs_py import udp_codec as c
from hydroarm_sim.fake_target import FakeTarget
from hydroarm_sim.plant import HydraulicArmPlant
from test.bridge.conftest import LOOPBACK, Peer, fake_target_config, free_udp_port
from test.ros_env import fresh_domain_environment

MS = 1_000_000
PERIOD = 10 * MS


@pytest.fixture(scope="module")
def plant() -> HydraulicArmPlant:
    return HydraulicArmPlant.from_config()


class Host:
    """The test plays the bridge: crafted commands from its socket, a clock it controls."""

    def __init__(self, peer: Peer, plant: HydraulicArmPlant, **changes: object) -> None:
        self.peer = peer
        self.now = 10**12
        cfg = fake_target_config(peer.port, **changes)
        self.target = FakeTarget(cfg, plant, pid_factory=lambda: JointPid.from_config(),
                                 clock_ns=lambda: self.now)
        self.seq = 0

    @property
    def address(self) -> tuple[str, int]:
        return self.target.endpoint.local

    def valves(self, u, **kw) -> bytes:
        return self._msg(lambda s, t: c.ValveCommand(s, t, tuple(u)), **kw)

    def setpoint(self, q, qd, **kw) -> bytes:
        return self._msg(lambda s, t: c.Setpoint(s, t, tuple(q), tuple(qd)), **kw)

    def _msg(self, build, seq: int | None = None, stamp: int | None = None) -> bytes:
        if seq is None:
            self.seq += 1
            seq = self.seq
        return c.encode(build(seq, self.now if stamp is None else stamp))

    def send(self, data: bytes, via: Peer | None = None) -> None:
        (via or self.peer).send(data, self.address)
        time.sleep(0.002)  # loopback delivery

    def tick(self, n: int = 1) -> c.TargetState:
        for _ in range(n):
            self.target.receive(self.now / 1e9)
            msg = self.target.tick()
            self.now += PERIOD
        return msg

    def states(self) -> list[c.TargetState]:
        return [c.decode(d) for d in self.peer.drain()]  # type: ignore[misc]


@pytest.fixture
def host(peer: Peer, plant: HydraulicArmPlant):
    hosts = []

    def make(**changes: object) -> Host:
        h = Host(peer, plant, **changes)
        hosts.append(h)
        return h

    yield make
    for h in hosts:
        h.target.finish()


def test_states_carry_the_plant_measurements(host, plant) -> None:
    h = host()
    msg = h.tick()
    sent = h.states()
    assert sent and sent[-1] == msg
    s = plant.reset()  # the state the target started from
    assert msg.positions == tuple(s.measured.q) and msg.velocities == tuple(s.measured.qdot)
    assert msg.supply_pressure == s.measured.supply_pressure
    assert msg.pump_flow == s.measured.pump_flow
    assert np.array_equal(np.array(msg.chamber_pressures), s.measured.chamber_pressures)
    assert msg.pressure_setpoint == pytest.approx(12e6) and msg.q_max == pytest.approx(
        26.5e-3 / 60)
    assert msg.status & c.TargetStatus.COMMAND_TIMEOUT  # no command yet: valves null


def test_valid_valve_commands_move_the_arm_and_are_acked(host) -> None:
    h = host()
    h.tick()
    q0 = np.array(h.target.state.q)
    u = np.zeros(7)
    u[0] = 0.3  # joint 1 swings positive
    for _ in range(20):
        h.send(h.valves(u))
        last = h.tick()
    assert last.status & c.TargetStatus.ENABLED and last.ack_sequence == h.seq
    assert h.target.stats.last_valves == list(u)
    assert h.target.state.q[0] - q0[0] > 1e-3


def test_hostile_commands_are_dropped_counted_and_the_arm_does_not_move_on_them(
        host, plant) -> None:
    h = host()
    u = np.full(7, 0.5)
    h.send(h.valves(np.zeros(7)))  # a valid null: the baseline sequence and clock
    h.tick()
    stranger = Peer()
    good = h.valves(u)
    bad = bytearray(good)
    bad[30] ^= 0x01
    hostile = [
        (good, stranger),  # the right address, another source port
        (b"\x00" * 90, None),  # garbage
        (good[:40], None),  # truncated
        (good + b"\x00" * 300, None),  # too long
        (bytes(bad), None),  # corrupted
        (h.valves(u, seq=1), None),  # replayed sequence number
        (h.valves(u, stamp=h.now - 10**9), None),  # 1 s old
        (c.encode(c.TargetState(99, h.now, (0.0,) * 7, (0.0,) * 7, 0, 0, 0, 0, 0,
                                ((0, 0),) * 7, c.TargetStatus.NONE, 0)), None),  # wrong way
    ]
    try:
        for data, via in hostile:
            h.send(data, via)
            h.tick()
    finally:
        stranger.close()
    assert h.target.stats.max_abs_valve == 0.0  # never a non-null valve
    drops = h.target.filter.counters.snapshot()
    for reason in ("source", "magic", "short", "long", "checksum", "sequence", "stale", "type"):
        assert drops[reason] == 1, reason
    # and the arm held exactly as a plant given null valves throughout
    ref = HydraulicArmPlant.from_config()
    s = ref.reset()
    for _ in range(len(hostile)):  # one 10 ms step per tick after the first
        s = ref.step(np.zeros(7), 0.01)
    np.testing.assert_array_equal(h.target.state.q, s.q)


def test_the_target_watchdog_nulls_the_valves_after_its_timeout(host) -> None:
    h = host(command_timeout=0.05)
    u = np.full(7, 0.2)
    h.send(h.valves(u))
    h.tick()
    ticks = []
    for _ in range(10):
        msg = h.tick()
        ticks.append((msg.status, list(h.target.stats.last_valves)))
    # commands are fresh for 50 ms (5 ticks after the one that took it), then null + flag
    fresh = [st & c.TargetStatus.ENABLED for st, _ in ticks]
    assert all(fresh[:4]) and not any(fresh[6:])
    assert all(v == [0.0] * 7 for st, v in ticks if st & c.TargetStatus.COMMAND_TIMEOUT)
    assert h.target.stats.command_timeouts == 1


def test_setpoint_mode_runs_the_pid_towards_the_setpoint(host) -> None:
    h = host()
    h.tick()
    q0 = np.array(h.target.state.q)
    goal = q0.copy()
    goal[3] += np.radians(5.0)  # elbow up 5 degrees
    h.send(h.setpoint(goal, np.zeros(7)))
    sent = h.tick()
    # the PID it runs is hydroarm's Table 3 PID: its first command, on the state just sent
    pid = JointPid.from_config(load_config())
    expected = pid.update(goal, np.zeros(7), np.array(sent.positions), np.array(sent.velocities),
                          0.01)
    np.testing.assert_array_equal(h.target.stats.last_valves, expected)
    assert expected[3] > 0.0
    for _ in range(150):
        h.send(h.setpoint(goal, np.zeros(7)))
        last = h.tick()
    assert last.status & c.TargetStatus.SETPOINT_MODE
    err = abs(h.target.state.q[3] - goal[3])
    assert err < np.radians(0.5), np.degrees(err)


def test_the_executable_runs_plays_faults_and_writes_its_counters(tmp_path, peer: Peer) -> None:
    stats = tmp_path / "stats.json"
    port = free_udp_port()
    proc = subprocess.run(
        [sys.executable, "-m", "hydroarm_sim.fake_target_main", "--local-port", str(port),
         "--peer-port", str(peer.port), "--duration", "1.5", "--drop", "0.5", "--seed", "3",
         "--stats", str(stats)],
        env=fresh_domain_environment(), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    got = [c.decode(d) for d in peer.drain()]
    data = json.loads(stats.read_text())
    assert data["ticks"] >= 20 and data["states_sent"] == data["ticks"]  # ~150 unloaded
    lost = data["impairments"]["state"]["dropped"]
    assert len(got) == data["ticks"] - lost  # exactly the ones not dropped reached us
    n = data["ticks"]
    assert abs(lost - 0.5 * n) <= 5 * (0.25 * n) ** 0.5  # binomial(n, 0.5), 5 sigma
    assert all(isinstance(m, c.TargetState) for m in got)


def test_the_executable_refuses_bad_options(tmp_path) -> None:
    for args in (["--drop", "1.5"], ["--local-address", "0.0.0.0"], ["--period", "0"]):
        proc = subprocess.run([sys.executable, "-m", "hydroarm_sim.fake_target_main", *args],
                              env=fresh_domain_environment(), capture_output=True, text=True,
                              timeout=60)
        assert proc.returncode == 1 and "ERROR" in proc.stderr, args
    _ = LOOPBACK


def test_a_valve_command_acts_the_moment_it_arrives(host, peer: Peer) -> None:
    h = host()
    h.tick()  # the plant's clock starts here, t0
    t0 = h.now - PERIOD
    u = np.zeros(7)
    u[3] = 0.4
    # the command arrives 3 ms after the tick: 12 sub-steps of null valves, then u for 28
    assert h.target.handle(h.valves(u, stamp=t0 + 3 * MS), (LOOPBACK, peer.port),
                           now_ns=t0 + 3 * MS)
    h.target.tick(t0 + PERIOD)
    ref = HydraulicArmPlant.from_config()
    ref.reset()
    ref.step(np.zeros(7), 12 * 250_000 / 1e9)
    s = ref.step(u, 28 * 250_000 / 1e9)
    np.testing.assert_array_equal(h.target.state.q, s.q)
    np.testing.assert_array_equal(h.target.state.chamber_pressures, s.chamber_pressures)
