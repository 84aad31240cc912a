"""Clean process life: every node stops on SIGINT and on SIGTERM with exit code 0 and no
traceback, while the loop is running flat out (the moment a callback is publishing is when the
old shutdown printed `[FATAL] ... publisher's context is invalid`), and the nodes that command
valves leave them at null:

- on wall time, the real-arm side in /real: the test plays the target on a loopback socket
  and publishes joint setpoints away from the measured pose, so valve_controller commands
  non-null valves that hardware_bridge forwards until the signal; then valve_controller's last
  valve_command is all zeros and the bridge's last datagram to the target is a null
  VALVE_COMMAND. (On sim time the plant nulls an unanswered step itself, docs/lockstep.md.)
"""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from hydroarm_msgs_py import topics
from hydroarm_msgs_py import udp_codec as c
from hydroarm_msgs_py.convert import JointSample, JointSetpoint
from test.bridge.conftest import Peer, free_udp_port
from test.nodes.harness import Chain, ros_session

pytestmark = [pytest.mark.ros, pytest.mark.flaky(reruns=1)]

CHAIN = ("target_generator", "planner", "flow_optimizer", "valve_controller")
NAMES = [f"joint{i}" for i in range(1, 8)]
BAD = ("Traceback", "FATAL", "context is invalid", "Exception in")


Q0 = np.radians([0.0, -30.0, 0.0, 60.0, 0.0, 0.0, 0.0])


def _target_states(peer: Peer, bridge_port: int, stop: threading.Event) -> None:
    """The target's 100 Hz state stream (the arm standing at Q0)."""
    q = Q0
    seq = 0
    while not stop.is_set():
        seq += 1
        peer.send(c.encode(c.TargetState(
            seq, time.monotonic_ns(), tuple(q), (0.0,) * 7, 1.2e7, 2e-4, 0.0, 1.2e7, 4.4e-4,
            tuple((5e6, 5e6) for _ in range(7)), c.TargetStatus.ENABLED, 0)),
                  ("127.0.0.1", bridge_port))
        stop.wait(0.01)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_every_node_stops_cleanly_and_leaves_the_valves_at_null(tmp_path: Path,
                                                                 sig: signal.Signals) -> None:
    ch = Chain(tmp_path)
    peer = Peer()
    bridge_port = free_udp_port()
    stop_target = threading.Event()
    target = threading.Thread(target=_target_states, args=(peer, bridge_port, stop_target),
                              daemon=True)
    target.start()
    try:
        for name in CHAIN:
            ch.start(name, {"use_sim_time": True})
        # lock-step as fast as the chain answers: something is always being published
        ch.start("sim_plant", {"use_sim_time": True, "wait_for_subscribers": 4})
        # the real-arm side, in its own namespace on the same domain
        ch.start("hardware_bridge", {"local_port": bridge_port, "peer_port": peer.port,
                                     "autostart": True, "command_timeout_s": 1.0},
                 ros_args=["-r", "__ns:=/real"])
        ch.start("valve_controller", {}, name="real_valve_controller",
                 ros_args=["-r", "__ns:=/real"])
        ch.start("bag_recorder", {"output": str(tmp_path / "bag"), "use_sim_time": True})
        with ros_session(ch.domain) as session:
            probe = session.probe()
            js = probe.subscribe(topics.JOINT_STATES, JointState)
            vc = probe.subscribe(topics.VALVE_COMMAND, JointState, prefix="/real")
            real_js = probe.subscribe(topics.JOINT_STATES, JointState, prefix="/real")
            setpoints = probe.publisher(topics.JOINT_SETPOINT, JointState, prefix="/real")
            probe.wait_until(lambda: len(probe.get(js)) > 200 and bool(probe.get(real_js)),
                             120.0, f"the loop running and the bridge active\n{ch.logs()}")

            def command() -> None:
                """A setpoint 0.1 rad from where the arm stands, stamped with the newest joint
                state (as flow_optimizer stamps it, so the controller pairs the two): the PID
                opens the valves."""
                states = probe.get(real_js)
                if not states:
                    return
                stamp = JointSample.from_msg(states[-1], NAMES).stamp_ns
                sp = JointSetpoint(stamp, tuple(NAMES), Q0 + 0.1, np.zeros(7))
                setpoints.publish(sp.to_msg())

            end = time.monotonic() + 20.0  # the bridge forwards the controller's commands
            while time.monotonic() < end:
                command()
                data = peer.recv(0.02)
                if data is not None and any(getattr(c.decode(data), "valves", (0.0,))):
                    break
            else:
                raise AssertionError(f"no non-null valves reached the target\n{ch.logs()}")

            peer.drain()
            for proc in ch.procs.values():
                proc.send_signal(sig)
            codes: dict[str, int] = {}
            datagrams: list[c.Message] = []
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline and len(codes) < len(ch.procs):
                command()  # the setpoints keep coming while everything stops
                datagrams += [c.decode(d) for d in peer.drain()]
                for key, proc in ch.procs.items():
                    if key not in codes and proc.poll() is not None:
                        codes[key] = proc.returncode
                time.sleep(0.01)
            time.sleep(0.3)
            vcs = probe.get(vc)
        stop_target.set()
        target.join(2.0)
        datagrams += [c.decode(d) for d in peer.drain()]
    finally:
        stop_target.set()
        ch.stop_all()
        peer.close()
    logs = {k: ch.log(k) for k in ch.procs}
    assert codes == dict.fromkeys(ch.procs, 0), f"{codes}\n{ch.logs()}"
    for key, text in logs.items():
        assert not any(b in text for b in BAD), f"{key}:\n{text[-3000:]}"
    # valve_controller was commanding (non-null) until the signal; its last word is null valves
    assert any(np.any(np.array(m.effort)) for m in vcs), "the PID never opened a valve"
    assert not np.any(np.array(vcs[-1].effort)), vcs[-1]
    # and so is the bridge's last datagram to the target
    commands = [m for m in datagrams if isinstance(m, c.ValveCommand)]
    assert commands and commands[-1].valves == (0.0,) * 7, commands[-3:]
