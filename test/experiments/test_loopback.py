"""The DDS variables of hydroarm's processes (hydroarm_control.experiments.loopback): the Fast DDS
loopback profile with rmw_fastrtps_cpp under LOCALHOST (SYSTEM_DEFAULT only in strict mode, and
only with the profile), and LOCALHOST, never Fast DDS's defaults, without it.

That the strict mode really keeps every socket on loopback is test/nodes/test_loopback_sockets.py.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from hydroarm_control.experiments import loopback
from hydroarm_control.model.config import config_dir


def _config_copy(tmp_path: Path, profile: str | None) -> Path:
    shutil.copytree(config_dir(), tmp_path / "config")
    target = tmp_path / "config" / loopback.PROFILE_FILE
    if profile is None:
        target.unlink()
    else:
        target.write_text(profile)
    return tmp_path / "config"


def test_with_fastrtps_the_shipped_profile_is_used_under_localhost() -> None:
    v = loopback.loopback_variables("rmw_fastrtps_cpp")
    path = Path(v["FASTRTPS_DEFAULT_PROFILES_FILE"])
    assert path == config_dir().resolve() / "fastdds_loopback.xml" and path.is_file()
    assert v["FASTDDS_DEFAULT_PROFILES_FILE"] == str(path)  # the Fast DDS 3 name
    assert v["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"  # the rule for tests and CI


def test_strict_leaves_transports_to_the_profile() -> None:
    # LOCALHOST makes rmw_fastrtps add a UDPv4 transport without whitelist; SYSTEM_DEFAULT
    # leaves every socket to the profile (test/nodes/test_loopback_sockets.py)
    v = loopback.loopback_variables("rmw_fastrtps_cpp", strict=True)
    assert v["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    assert Path(v["FASTRTPS_DEFAULT_PROFILES_FILE"]).is_file()


@pytest.mark.parametrize("profile", [None, "<dds><profiles>", "<dds/>",
                                     '<dds xmlns="http://www.eprosima.com/XMLSchemas/'
                                     'fastRTPS_Profiles"><profiles/></dds>'])
def test_without_a_loadable_profile_discovery_stays_localhost(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, profile: str | None) -> None:
    """Missing, malformed, not Fast DDS's, no default participant: SYSTEM_DEFAULT would then be
    Fast DDS's multicast on every interface, so the RMW's own LOCALHOST mode is used."""
    monkeypatch.setenv("HYDROARM_CONFIG_DIR", str(_config_copy(tmp_path, profile)))
    assert loopback.profile_path() is None
    for strict in (False, True):
        assert loopback.loopback_variables("rmw_fastrtps_cpp", strict=strict) == {
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def test_another_rmw_gets_localhost_not_the_fast_dds_profile() -> None:
    assert loopback.loopback_variables("rmw_cyclonedds_cpp", strict=True) == {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


def test_static_peers_and_a_foreign_profile_are_dropped() -> None:
    env = loopback.loopback_environment({
        "ROS_STATIC_PEERS": "192.0.2.1", "ROS_LOCALHOST_ONLY": "0", "PATH": "/bin",
        "FASTRTPS_DEFAULT_PROFILES_FILE": "/elsewhere.xml",
        "RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"})
    assert env == {"PATH": "/bin", "RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp",
                   "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
