"""ROS environment for tests: loopback-only DDS and a distinct ROS_DOMAIN_ID per process.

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
    """This process's domain and the loopback DDS variables (hydroarm_control.experiments.
    loopback: the Fast DDS profile config/fastdds_loopback.xml, every socket on 127.0.0.1)."""
    from hydroarm_control.experiments.loopback import loopback_variables

    rmw = os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    return {
        **loopback_variables(rmw),
        "ROS_DOMAIN_ID": str(_domain(0)),
        "RMW_IMPLEMENTATION": rmw,
    }


def clear_foreign_dds_variables() -> None:
    """Drop variables that could take this process's DDS traffic off loopback (a developer's
    shell may have them); `ros_environment()` then sets the loopback ones."""
    for name in ("ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY", "FASTRTPS_DEFAULT_PROFILES_FILE",
                 "FASTDDS_DEFAULT_PROFILES_FILE", "SKIP_DEFAULT_XML_FILE"):
        os.environ.pop(name, None)


_HELD = 4  # domains a test process keeps reserved: its newest fresh ones
_reserved: list[tuple[object, int]] = []


def fresh_domain_environment() -> dict[str, str]:
    """A full environment (os.environ copy) on a domain not used before by this process,
    reserved as the experiments reserve a run's (hydroarm_control.experiments.launch.
    DomainAllocator: skipped if another job holds it or DDS participants are on it), so the
    processes of a test never meet an experiment run or another test on one domain. The
    newest few stay reserved while this process lives."""
    from hydroarm_control.experiments.launch import DomainAllocator, RunFailed

    env = dict(os.environ)
    env.update(ros_environment())
    own = int(env["ROS_DOMAIN_ID"])
    for _ in range(2):
        allocator = DomainAllocator(seed=_domain(1 + next(_counter)) - 1, avoid=[own])
        try:
            domain = allocator.allocate()
            break
        except RunFailed:  # every domain busy or held: fall back to the plain choice
            continue
    else:
        domain = _domain(1 + next(_counter))
        allocator = None
    if allocator is not None:
        _reserved.append((allocator, domain))
        while len(_reserved) > _HELD:
            old, d = _reserved.pop(0)
            old.release(d)  # type: ignore[attr-defined]
    env["ROS_DOMAIN_ID"] = str(domain)
    return env
