"""ROS environment for tests: loopback discovery and a distinct ROS_DOMAIN_ID per process.

`ros_environment()` gives this test process's domain; `fresh_domain_environment()` gives a new
domain for each multi-process test, so leftovers of one test never talk to the next.
"""

from __future__ import annotations

import itertools
import os

_counter = itertools.count()


def _domain(offset: int) -> int:
    # Domains 1..100 are safe on Linux (DDS port arithmetic); spread by pid so that parallel
    # test processes (and CI next to a developer's shell) do not meet.
    return 1 + (os.getpid() * 7 + offset) % 100


def ros_environment() -> dict[str, str]:
    return {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(_domain(0)),
        "RMW_IMPLEMENTATION": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
    }


def fresh_domain_environment() -> dict[str, str]:
    """A full environment (os.environ copy) on a domain not used before by this process."""
    env = dict(os.environ)
    env.update(ros_environment())
    env["ROS_DOMAIN_ID"] = str(_domain(1 + next(_counter)))
    return env
