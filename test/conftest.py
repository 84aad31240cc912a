"""Shared test setup: ROS traffic stays on loopback, each test process on its own domain."""

from __future__ import annotations

import os

import pytest

from test.ros_env import clear_foreign_dds_variables, ros_environment

# Set before anything imports rclpy: loopback only (the Fast DDS profile
# config/fastdds_loopback.xml), and a domain of this process's own.
clear_foreign_dds_variables()
os.environ.update(ros_environment())
# Without the loopback profile (another RMW aside) the nodes' own config/fastdds.xml, as run_node
# sets it (both carry the 50 ms writer heartbeat): Fast DDS reads it once, at the first
# participant
from hydroarm_control.nodes.common import use_dds_profile  # noqa: E402

use_dds_profile()


@pytest.fixture(scope="session")
def arm():
    """The arm built from the shipped config (one per test session; do not share across
    threads)."""
    from hydroarm_control.model import ArmModel

    return ArmModel.from_config()
