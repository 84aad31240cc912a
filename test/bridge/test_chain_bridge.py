"""hardware_bridge composed with the chain (`control_chain --bridge`): a state datagram in gives
the chain's valve datagram out, with no DDS between, and the bridge's own safety is unchanged.

This test plays the target on loopback: it sends STATE datagrams at 100 Hz to the composed
process (the three chain nodes and the bridge in this process's executor, the bridge's UDP
thread running the chain's step) and reads the VALVE_COMMAND datagrams. Checked: the commands
are the chain's (the same openings the valve_command topic carries, for observers), nobody
subscribes valve_command inside the process, and when the states stop the bridge's core goes
stale and sends null valves, as the separate bridge does.
"""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from hydroarm_control.model import ArmModel
from hydroarm_msgs_py import topics
from hydroarm_msgs_py import udp_codec as c
from hydroarm_msgs_py.convert import ValveCommand
from test.bridge.conftest import LOOPBACK, free_udp_port
from test.nodes.harness import ros_session

pytestmark = [pytest.mark.ros]


def _state(seq: int, q: np.ndarray, ack: int) -> bytes:
    return c.encode(c.TargetState(seq, time.monotonic_ns(), tuple(q), (0.0,) * 7, 1.2e7, 1e-4,
                                  0.0, 1.2e7, 4.4e-4, ((6e6, 6e6),) * 7,
                                  c.TargetStatus.ENABLED, ack))


def test_state_datagrams_get_the_chains_valve_datagrams_and_silence_gets_nulls(
        arm: ArmModel) -> None:
    from hydroarm_control.nodes.control_chain import with_bridge

    host, target = free_udp_port(), free_udp_port()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((LOOPBACK, target))
    sock.settimeout(0.002)
    params = {"local_address": LOOPBACK, "local_port": host, "peer_address": LOOPBACK,
              "peer_port": target, "autostart": True, "peer_check_timeout_s": 0.0}
    with ros_session() as ros:
        probe = ros.probe()
        valve_topic = probe.subscribe(topics.VALVE_COMMAND, JointState)
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        chain = with_bridge(context=ros.context, parameter_overrides=overrides)
        try:
            for node in (chain, *chain.companions):
                ros.add(node)
            assert probe.node.count_subscribers(
                topics.VALVE_COMMAND.resolve("/hydroarm")) == 1  # the probe only
            q = np.array(arm.config.planner.start_joints)
            seq, ack = c.initial_sequence(time.time_ns()), 0
            commands: list[tuple[float, ...]] = []
            start = time.monotonic()
            k = 0
            while time.monotonic() - start < 2.0:
                due = start + k * 0.01
                while time.monotonic() < due:
                    try:
                        data, _ = sock.recvfrom(4096)
                    except TimeoutError:
                        continue
                    msg = c.decode(data)
                    if isinstance(msg, c.ValveCommand):
                        ack = msg.sequence
                        commands.append(msg.valves)
                seq += 1
                sock.sendto(_state(seq, q + 0.002 * np.sin(k / 10.0), ack), (LOOPBACK, host))
                k += 1
            answered = [v for v in commands if any(v)]
            assert len(answered) > 0.3 * k, (len(answered), k)
            steps = chain.controller_node.core.counters["steps_timed"]
            probe.wait_until(lambda: len(probe.get(valve_topic)) >= steps, 10.0,
                             "every valve command on the valve_command topic")
            published = {tuple(ValveCommand.from_msg(m, arm.joint_names).opening.tolist())
                         for m in probe.get(valve_topic)}
            # every non-null datagram carries the openings the chain computed and published,
            # but for those the bridge's safety envelope rate-limited (counted by its core)
            limited = chain.bridge_node.core.status().valve_rate_limited
            foreign = [v for v in answered if v not in published]
            assert len(foreign) <= limited, (len(foreign), limited)
            assert len(answered) - len(foreign) > 0.2 * k
            assert all(np.all(np.abs(v) <= 1.0) for v in answered)
            assert steps >= len(answered)
            # silence: the bridge's state goes stale; it sends null valves, the chain is idle
            nulls = 0
            quiet_start = time.monotonic()
            while time.monotonic() - quiet_start < 1.0:
                try:
                    data, _ = sock.recvfrom(4096)
                except TimeoutError:
                    continue
                msg = c.decode(data)
                if isinstance(msg, c.ValveCommand) and time.monotonic() - quiet_start > 0.3:
                    assert not any(msg.valves), msg.valves  # only nulls once stale
                    nulls += 1
            assert nulls >= 10
            assert chain.controller_node.core.counters["steps_timed"] <= steps + 2
        finally:
            sock.close()
            chain.close()


def test_setpoint_mode_is_refused_with_the_chain() -> None:
    from hydroarm_control.model.errors import HydroarmError
    from hydroarm_control.nodes.control_chain import with_bridge

    with ros_session() as ros, pytest.raises(HydroarmError, match="valve with control_chain"):
        with_bridge(context=ros.context, parameter_overrides=[
            Parameter("mode", value="setpoint"),
            Parameter("local_port", value=free_udp_port()),
            Parameter("peer_port", value=free_udp_port())])
    # (the chain's nodes go with the session's context)
