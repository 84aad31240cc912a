"""The real-arm launch file, as shipped, against fake_target on loopback: `hydroarm-launch
real.launch.xml autostart:=true record:=true` brings the managed bridge up (it configures once
the target answers, then activates), the chain closes the loop through it, the recorder writes
the run, and SIGINT stops everything with exit code 0, no traceback, and a bag that holds the
arm's joint states and valve commands."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from sensor_msgs.msg import JointState

from hydroarm_control.bags.reader import Bag
from hydroarm_control.model.config import config_dir
from hydroarm_msgs_py import topics
from test.bridge.conftest import free_udp_port
from test.nodes.harness import BIN, quiet_domain_environment, ros_session

pytestmark = [pytest.mark.ros, pytest.mark.flaky(reruns=1)]
NS = "/rl"
BAD = ("Traceback", "FATAL", "context is invalid")


def test_the_real_arm_launch_runs_through_the_bridge_and_records(tmp_path: Path) -> None:
    env = quiet_domain_environment()
    env["PYTHONUNBUFFERED"] = "1"
    host, target_port = free_udp_port(), free_udp_port()
    data = yaml.safe_load((config_dir() / "bridge.yaml").read_text())
    section = data["/**/hardware_bridge"]["ros__parameters"]
    section.update(local_port=host, peer_port=target_port)
    bridge_yaml = tmp_path / "bridge.yaml"
    bridge_yaml.write_text(yaml.safe_dump(data))
    bag = tmp_path / "bag"
    log = tmp_path / "launch.log"
    target = subprocess.Popen(
        [sys.executable, "-m", "hydroarm_sim.fake_target_main", "--local-port", str(target_port),
         "--peer-port", str(host)], env=env, stdout=subprocess.DEVNULL,
        stderr=open(tmp_path / "target.log", "wb"), stdin=subprocess.DEVNULL)  # noqa: SIM115
    with open(log, "wb") as out:
        launcher = subprocess.Popen(
            [str(BIN / "hydroarm-launch"), "real.launch.xml", f"namespace:={NS}",
             "autostart:=true", "record:=true", f"bag:={bag}", f"bridge_config:={bridge_yaml}"],
            env=env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
            start_new_session=True)
    try:
        with ros_session(int(env["ROS_DOMAIN_ID"])) as session:
            probe = session.probe()
            js = probe.subscribe(topics.JOINT_STATES, JointState, prefix=NS)
            vc = probe.subscribe(topics.VALVE_COMMAND, JointState, prefix=NS)
            probe.wait_until(lambda: len(probe.get(js)) > 300 and len(probe.get(vc)) > 300,
                             180.0, f"the loop through the bridge\n{log.read_text()[-4000:]}")
        launcher.send_signal(signal.SIGINT)
        code = launcher.wait(60.0)
    finally:
        if launcher.poll() is None:
            launcher.kill()
        target.send_signal(signal.SIGINT)
        target.wait(20.0)
    text = log.read_text(errors="replace")
    assert code == 0, text[-4000:]
    assert not any(b in text for b in BAD), text[-4000:]
    assert "active: forwarding valve_command" in text
    with Bag(bag) as recorded:
        counts = {name: t.count for name, t in recorded.topics.items()}
    # the recorder starts with the others and may match the topics later than the probe did
    assert counts.get(f"{NS}/joint_states", 0) > 100, counts
    assert counts.get(f"{NS}/valve_command", 0) > 100, counts
    assert not any(name.startswith("/hydroarm/") for name in counts), counts  # its own arm only
