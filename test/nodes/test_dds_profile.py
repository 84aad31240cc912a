"""The Fast DDS profile every hydroarm process uses (config/fastdds.xml, docs/lockstep.md).

Reliable writers heartbeat every 50 ms instead of Fast DDS's 3 s (in config/fastdds.xml, which
run_node applies to a node started on its own, and in config/fastdds_loopback.xml, which tests,
experiments and benchmarks set): a restarted node's first
samples, dropped while its reader had not matched the writer yet, held every later one back
until the next heartbeat, and the lock-step chain stalled for 3.0-3.7 s after a restart
(test/safety/test_restart_multiprocess.py; with an empty profile instead, its planner case fails
again). Checked here: run_node's choice of profile, that Fast DDS loads the shipped file without
a parse error (a broken copy gives one: the check can fail), and that the heartbeat is shorter
than the plant's re-send period, so a gap is repaired before a step is re-sent.
"""

from __future__ import annotations

import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from hydroarm_control.experiments.loopback import PROFILE_VARIABLES
from hydroarm_control.model.config import config_dir
from hydroarm_control.nodes.common import DDS_PROFILE_ENV, use_dds_profile
from hydroarm_control.nodes.sim_plant import parameter_specs
from test.ros_env import fresh_domain_environment

pytestmark = [pytest.mark.ros]

NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"
PROFILE = config_dir() / "fastdds.xml"  # run_node's, for a node started on its own
LOOPBACK = config_dir() / "fastdds_loopback.xml"  # tests, experiments, benchmarks
_PUBLISH = """
import rclpy
from rclpy.node import Node
from std_msgs.msg import String
rclpy.init()
node = Node("profile_check")
node.create_publisher(String, "profile_check", 10)
node.destroy_node()
rclpy.shutdown()
print("built")
"""


def _heartbeat_s(path: Path) -> float:
    root = ET.parse(path).getroot()
    (writer,) = [w for w in root.iter(f"{NS}data_writer")
                 if w.get("is_default_profile") == "true"]
    hb = writer.find(f"{NS}times/{NS}heartbeatPeriod")
    assert hb is not None
    return int(hb.findtext(f"{NS}sec", "0")) + int(hb.findtext(f"{NS}nanosec", "0")) * 1e-9


def _fast_dds_errors(profile: Path) -> str:
    env = fresh_domain_environment()
    for name in PROFILE_VARIABLES:
        env[name] = str(profile)
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    if profile.name != LOOPBACK.name:  # without the loopback profile's transports: LOCALHOST
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    run = subprocess.run([sys.executable, "-c", _PUBLISH], env=env, capture_output=True,
                         text=True, timeout=60)
    assert "built" in run.stdout, run.stderr
    out = run.stdout + run.stderr  # Fast DDS logs to stdout
    return "\n".join(line for line in out.splitlines() if "XMLPARSER" in line)


def test_run_node_uses_the_shipped_profile_unless_one_is_named(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(DDS_PROFILE_ENV, raising=False)
    monkeypatch.delenv("RMW_IMPLEMENTATION", raising=False)
    assert use_dds_profile() == str(PROFILE)
    monkeypatch.setenv(DDS_PROFILE_ENV, "/somewhere/own.xml")  # the user's own file wins
    assert use_dds_profile() == "/somewhere/own.xml"
    monkeypatch.delenv(DDS_PROFILE_ENV)
    monkeypatch.setenv("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")  # not Fast DDS: untouched
    assert use_dds_profile() is None
    assert DDS_PROFILE_ENV not in __import__("os").environ


def test_fast_dds_loads_the_shipped_profiles_without_a_parse_error(tmp_path: Path) -> None:
    assert _fast_dds_errors(PROFILE) == ""
    assert _fast_dds_errors(LOOPBACK) == ""
    broken = tmp_path / "broken.xml"
    broken.write_text(PROFILE.read_text().replace("<heartbeatPeriod>", "<heartbeatPeriodX>")
                      .replace("</heartbeatPeriod>", "</heartbeatPeriodX>"))
    assert "heartbeatPeriodX" in _fast_dds_errors(broken)  # the check sees a bad profile


@pytest.mark.parametrize("profile", [PROFILE, LOOPBACK], ids=lambda p: p.name)
def test_the_heartbeat_is_shorter_than_the_plants_re_send_period(profile: Path) -> None:
    step_timeout = next(s.default for s in parameter_specs() if s.name == "step_timeout_s")
    heartbeat = _heartbeat_s(profile)
    assert 0.0 < heartbeat <= 0.05
    # a gap repaired within a heartbeat and its answer comes before the plant re-sends the
    # step, at the default (1 s) and at the 0.1 s the restart test runs with
    assert heartbeat < 0.1 < step_timeout
