"""config/bridge.yaml: every value validated with an error naming key, value and expectation;
the same file starts the node as a ROS params file."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pytest
import yaml

from hydroarm_control.bridge import load_bridge_config, load_fake_target_config
from hydroarm_control.bridge.config import default_bridge_config_path
from hydroarm_control.model import ConfigError
from test.nodes.harness import BIN
from test.ros_env import fresh_domain_environment

BAD_BRIDGE = [
    ("mode", "torque"), ("local_address", "0.0.0.0"), ("local_address", "my-host"),
    ("local_port", 70000), ("local_port", "25001"), ("peer_address", "224.1.1.1"),
    ("peer_port", 0), ("state_timeout_s", 0.0), ("state_timeout_s", -1.0),
    ("command_timeout_s", ".nan"), ("max_state_age_s", 100.0), ("clock", "gps"),
    ("null_period_s", 0.0), ("setpoint_velocity_scale", 0.0), ("watchdog_period_s", 0.2),
]


def _write(tmp: Path, section: str, key: str, value: object) -> Path:
    data = yaml.safe_load(default_bridge_config_path().read_text())
    if isinstance(value, str) and value == ".nan":
        value = float("nan")
    data[section]["ros__parameters"][key] = value
    path = tmp / "bridge.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("key,value", BAD_BRIDGE)
def test_a_bad_bridge_value_names_its_key(tmp_path: Path, key: str, value: object) -> None:
    with pytest.raises(ConfigError) as err:
        load_bridge_config(_write(tmp_path, "/**/hardware_bridge", key, value))
    assert err.value.key.endswith(key)


@pytest.mark.parametrize("key,value", [("period_s", 0.0), ("command_timeout_s", 0.0),
                                       ("trigger", "sometimes"), ("peer_address", "0.0.0.0")])
def test_a_bad_fake_target_value_names_its_key(tmp_path: Path, key: str, value: object) -> None:
    with pytest.raises(ConfigError) as err:
        load_fake_target_config(_write(tmp_path, "fake_target", key, value))
    assert err.value.key.endswith(key)


def test_a_bad_impairment_names_its_key(tmp_path: Path) -> None:
    data = yaml.safe_load(default_bridge_config_path().read_text())
    data["fake_target"]["ros__parameters"]["impairments"]["drop"] = 1.5
    path = tmp_path / "bridge.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="impairments.drop"):
        load_fake_target_config(path)


def test_the_shipped_file_starts_the_node_as_a_ros_params_file() -> None:
    argv = [str(BIN / "hardware_bridge"), "--ros-args", "--params-file",
            str(default_bridge_config_path()), "-p", "local_port:=0", "-p", "mode:=setpoint",
            "-p", "autostart:=true", "-p", "peer_check_timeout_s:=0.0"]
    proc = subprocess.Popen(argv, env=fresh_domain_environment(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30.0
        line = ""
        assert proc.stdout is not None
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if "mode: UDP" in line or not line:
                break
        assert "setpoint mode: UDP 127.0.0.1:" in line, line
        assert "target 127.0.0.1:25000" in line and "state timeout 50 ms" in line
    finally:
        proc.terminate()
        proc.wait(10.0)


@pytest.mark.parametrize("args,key", [
    (["-p", "local_address:=0.0.0.0"], "local_address"),
    (["-p", "state_timeout_s:=20.0"], "state_timeout_s"),
    (["-p", "mode:=torque"], "mode"),
    (["-p", "use_sim_time:=true"], "use_sim_time"),
])
def test_bad_node_parameters_exit_with_a_clear_error(args: list[str], key: str) -> None:
    proc = subprocess.run([str(BIN / "hardware_bridge"), "--ros-args", "-p", "local_port:=0",
                           *args], env=fresh_domain_environment(), capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "ERROR" in proc.stderr and key in proc.stderr, proc.stderr
