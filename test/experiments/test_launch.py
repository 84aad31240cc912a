"""The orchestrator starts, waits for the plant, stops with SIGINT and reports failures.

Fake executables (small Python scripts standing in for the nodes) make each behaviour certain.
"""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

import pytest

from hydroarm_control.experiments.launch import (
    DomainAllocator,
    LaunchPlan,
    NodeSpec,
    RunFailed,
    format_param,
    launch,
    run_environment,
)
from hydroarm_control.experiments.loopback import profile_path

PLANT_OK = """
import os, sys, time
open(os.path.join(os.environ["FAKE_DIR"], "plant.env"), "w").write(
    os.environ["ROS_DOMAIN_ID"] + " " + os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] + " "
    + os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", "-"))
open(os.path.join(os.environ["FAKE_DIR"], "plant.argv"), "w").write(" ".join(sys.argv[1:]))
time.sleep(0.3)
"""
RECORDER = """
import os, signal, sys, time
def stop(*_):
    open(os.path.join(os.environ["FAKE_DIR"], "recorder.closed"), "w").write(str(time.time()))
    sys.exit(0)
signal.signal(signal.SIGINT, stop)
while True:
    time.sleep(0.01)
"""
NODE = """
import os, signal, sys, time
def stop(*_):
    open(os.path.join(os.environ["FAKE_DIR"], os.path.basename(sys.argv[0]) + ".closed"),
         "w").write(str(time.time()))
    sys.exit(0)
signal.signal(signal.SIGINT, stop)
while True:
    time.sleep(0.01)
"""
CRASH = """
import sys, time
time.sleep(0.1)
print("line one\\nboom: parameter 'method' is invalid", file=sys.stderr)
sys.exit(3)
"""
HANG = """
import time
while True:
    time.sleep(0.05)
"""


def _bin(tmp_path: Path, scripts: dict[str, str]) -> Path:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for name, body in scripts.items():
        path = bin_dir / name
        path.write_text(f"#!{sys.executable}\n{body}")
        path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return bin_dir


def _plan(tmp_path: Path, names: list[str], timeout: float = 20.0) -> LaunchPlan:
    nodes = tuple(NodeSpec(n, {"use_sim_time": True, "x": 1.5}) for n in names)
    return LaunchPlan("p/run", nodes, plant="plant", recorder="recorder",
                      log_dir=tmp_path / "logs", timeout=timeout)


def _env(tmp_path: Path) -> dict[str, str]:
    return {**os.environ, "FAKE_DIR": str(tmp_path)}


def test_a_clean_run_stops_every_node_with_sigint_and_the_recorder_last(tmp_path: Path) -> None:
    bins = _bin(tmp_path, {"recorder": RECORDER, "chain": NODE, "plant": PLANT_OK})
    result = launch(_plan(tmp_path, ["recorder", "chain", "plant"]), domain_id=42,
                    bin_dir=bins, base_env=_env(tmp_path))
    assert result.return_codes == {"recorder": 0, "chain": 0, "plant": 0}
    assert float((tmp_path / "chain.closed").read_text()) <= float(
        (tmp_path / "recorder.closed").read_text())
    # the shipped Fast DDS loopback profile (hydroarm_control.experiments.loopback)
    assert (tmp_path / "plant.env").read_text() == f"42 LOCALHOST {profile_path()}"
    assert (tmp_path / "plant.argv").read_text() == "--ros-args -p use_sim_time:=true -p x:=1.5"


def test_a_node_that_dies_early_fails_the_run_with_its_stderr_tail(tmp_path: Path) -> None:
    bins = _bin(tmp_path, {"recorder": RECORDER, "chain": CRASH, "plant": HANG})
    with pytest.raises(RunFailed) as info:
        launch(_plan(tmp_path, ["recorder", "chain", "plant"]), domain_id=43, bin_dir=bins,
               base_env=_env(tmp_path))
    assert info.value.node == "chain"
    assert "exited with code 3" in str(info.value)
    assert "boom: parameter 'method' is invalid" in str(info.value)
    # nothing is left running: the recorder was stopped (it writes its marker on SIGINT)
    assert (tmp_path / "recorder.closed").exists()


def test_a_plant_that_never_finishes_times_out(tmp_path: Path) -> None:
    bins = _bin(tmp_path, {"recorder": RECORDER, "plant": HANG})
    with pytest.raises(RunFailed, match="did not finish within 1 s"):
        launch(_plan(tmp_path, ["recorder", "plant"], timeout=1.0), domain_id=44,
               bin_dir=bins, base_env=_env(tmp_path))


def test_a_failing_plant_fails_the_run(tmp_path: Path) -> None:
    bins = _bin(tmp_path, {"recorder": RECORDER, "plant": CRASH})
    with pytest.raises(RunFailed, match="plant exited with code 3") as info:
        launch(_plan(tmp_path, ["recorder", "plant"]), domain_id=45, bin_dir=bins,
               base_env=_env(tmp_path))
    assert "boom" in info.value.stderr_tail


def test_missing_executables_are_named(tmp_path: Path) -> None:
    bins = _bin(tmp_path, {"plant": PLANT_OK})
    with pytest.raises(RunFailed, match="executables not found .*recorder"):
        launch(_plan(tmp_path, ["recorder", "plant"]), domain_id=46, bin_dir=bins)


def test_parameters_are_written_as_ros_args_yaml() -> None:
    assert format_param(True) == "true"
    assert format_param(3) == "3"
    assert format_param(2.0) == "2.0"
    assert format_param(1e-5) == "1e-05"
    assert format_param([0.0, 1.4, 1.4]) == "[0.0, 1.4, 1.4]"
    assert format_param("flow_optimization") == "flow_optimization"
    # strings YAML would read as something else are quoted, so they stay strings
    assert format_param('{"window": [10, 40]}') == "'{\"window\": [10, 40]}'"
    assert format_param("true") == "'true'" and format_param("") == "''"
    assert format_param("it's") == "it's"
    import yaml
    for text in ('{"a": "it\'s"}', "12", "[1, 2]", "null", "x: y"):
        assert yaml.safe_load(format_param(text)) == text


def test_domains_are_fresh_per_run_in_the_safe_range_and_avoid_our_own(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from hydroarm_control.experiments import launch as launch_module

    # every domain counts as idle here (other processes of this machine may use some)
    monkeypatch.setattr(launch_module, "domain_in_use", lambda domain: False)
    own = int(os.environ["ROS_DOMAIN_ID"])  # set by test/conftest.py
    avoid = {1, 2, own}
    alloc = DomainAllocator(seed=0, avoid=[1, 2], lock_dir=tmp_path)
    got = [alloc.allocate() for _ in range(100 - len(avoid))]
    assert len(set(got)) == len(got) and all(1 <= d <= 100 for d in got)
    assert not avoid & set(got)
    with pytest.raises(RunFailed):
        alloc.allocate()


def test_a_domain_held_by_another_job_is_skipped_until_released(tmp_path: Path) -> None:
    # two jobs on one machine with the same seed: the second never gets the first's domains
    first = DomainAllocator(seed=5, lock_dir=tmp_path)
    second = DomainAllocator(seed=5, lock_dir=tmp_path)
    a = [first.allocate() for _ in range(3)]
    b = [second.allocate() for _ in range(3)]
    assert not set(a) & set(b)
    for d in a:
        first.release(d)
    third = DomainAllocator(seed=5, lock_dir=tmp_path)  # released: free for a new job
    assert third.allocate() == a[0]


def test_run_environment_is_loopback_only() -> None:
    env = run_environment(7, {"ROS_STATIC_PEERS": "192.0.2.1", "PATH": "/bin",
                              "FASTRTPS_DEFAULT_PROFILES_FILE": "/somewhere/else.xml"})
    assert env["ROS_DOMAIN_ID"] == "7"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(profile_path())
    assert env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    assert "ROS_STATIC_PEERS" not in env


def test_a_domain_with_dds_participants_is_skipped(tmp_path: Path) -> None:
    """A participant not holding the job's lock (a test process, a shell): its metatraffic
    port (RTPS port mapping) is bound, and the allocator passes its domain by."""
    import socket

    from hydroarm_control.experiments.launch import domain_in_use

    first = DomainAllocator(seed=40, lock_dir=tmp_path / "a").allocate()
    assert not domain_in_use(first)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("0.0.0.0", 7410 + 250 * first + 2 * 3))  # participant 3 of that domain
        assert domain_in_use(first)
        again = DomainAllocator(seed=40, lock_dir=tmp_path / "b").allocate()
    assert again != first
