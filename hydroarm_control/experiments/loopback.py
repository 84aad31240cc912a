"""The DDS environment of hydroarm's processes: loopback only, with the shipped Fast DDS profile.

`loopback_variables()` is what a process of a test, an experiment run or a benchmark gets:

- always `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` (the project's rule for every test and CI
  run), and with rmw_fastrtps_cpp and config/fastdds_loopback.xml present and well-formed also
  `FASTRTPS_DEFAULT_PROFILES_FILE` (Fast DDS 2.x; `FASTDDS_DEFAULT_PROFILES_FILE` for 3.x) =
  that file. rmw_fastrtps keeps the profile's announcement timing under LOCALHOST, so
  processes started together match within ~0.1 s instead of 3 s (the file says why; `python
  -m bench.bench_discovery --env FASTRTPS_DEFAULT_PROFILES_FILE=...`: max 0.45 s, 0 of 45 over
  1 s, under load). Under LOCALHOST rmw_fastrtps also adds its own UDPv4 transport beside the
  profile's, which binds 0.0.0.0 and an output socket per interface; discovery still goes to
  127.0.0.1 only.
- `strict=True` (`--strict` for a shell): with the profile, `ROS_AUTOMATIC_DISCOVERY_RANGE=
  SYSTEM_DEFAULT`, which leaves transports and locators to the profile: every socket on
  127.0.0.1 (UDPv4 whitelist, shared memory, unicast discovery to 127.0.0.1;
  test/nodes/test_loopback_sockets.py). Without a loadable profile it is LOCALHOST too, never
  SYSTEM_DEFAULT, which would be Fast DDS's multicast on every interface.

`ROS_STATIC_PEERS` and the deprecated `ROS_LOCALHOST_ONLY` are removed either way (docs/
DEVELOPING.md, "DDS on loopback"). For a shell: `eval "$(python -m
hydroarm_control.experiments.loopback)"` (or `... loopback --strict)"`).
"""

from __future__ import annotations

import os
import shlex
import sys
import xml.etree.ElementTree as ET
from collections.abc import Mapping, MutableMapping
from pathlib import Path

from hydroarm_control.model.config import config_dir

PROFILE_FILE = "fastdds_loopback.xml"
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
_FASTRTPS = "rmw_fastrtps_cpp"
_NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def profile_path() -> Path | None:
    """The shipped profile if it is there and is a Fast DDS profile with a default participant
    (a file Fast DDS could not load would leave its defaults in force), else None."""
    try:
        path = config_dir() / PROFILE_FILE
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError, ValueError):
        return None
    defaults = [p for p in root.iter(f"{_NS}participant")
                if p.get("is_default_profile") == "true"]
    return path.resolve() if root.tag == f"{_NS}dds" and len(defaults) == 1 else None


def loopback_variables(rmw: str | None = None, *, strict: bool = False) -> dict[str, str]:
    """The variables to set (see the module docstring); `rmw` defaults to RMW_IMPLEMENTATION,
    itself defaulting to rmw_fastrtps_cpp (Jazzy's default)."""
    rmw = rmw or os.environ.get("RMW_IMPLEMENTATION") or _FASTRTPS
    profile = profile_path() if rmw == _FASTRTPS else None
    if profile is None:
        return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    return {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT" if strict else "LOCALHOST",
            **{name: str(profile) for name in PROFILE_VARIABLES},
            # Fast DDS would also load a DEFAULT_FASTRTPS_PROFILES.xml of the working directory
            "SKIP_DEFAULT_XML_FILE": "1"}


def apply_loopback(env: MutableMapping[str, str], *, strict: bool = False
                   ) -> MutableMapping[str, str]:
    """Make `env` loopback-only in place (and return it)."""
    env.setdefault("RMW_IMPLEMENTATION", _FASTRTPS)
    for name in ("ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY", *PROFILE_VARIABLES,
                 "SKIP_DEFAULT_XML_FILE"):
        env.pop(name, None)
    env.update(loopback_variables(env["RMW_IMPLEMENTATION"], strict=strict))
    return env


def loopback_environment(base: Mapping[str, str] | None = None, *, strict: bool = False
                         ) -> dict[str, str]:
    """A copy of `base` (default: os.environ) made loopback-only."""
    env = dict(os.environ if base is None else base)
    apply_loopback(env, strict=strict)
    return env


def main(argv: list[str] | None = None) -> int:
    """`eval "$(python -m hydroarm_control.experiments.loopback [--strict])"`: the same
    variables for a shell that starts nodes by hand."""
    args = sys.argv[1:] if argv is None else argv
    if any(a != "--strict" for a in args):
        print("usage: python -m hydroarm_control.experiments.loopback [--strict]",
              file=sys.stderr)
        return 2
    variables = loopback_variables(strict="--strict" in args)
    for name in ("ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY", *PROFILE_VARIABLES,
                 "SKIP_DEFAULT_XML_FILE"):
        if name not in variables:
            print(f"unset {name}")
    for name, value in variables.items():
        print(f"export {name}={shlex.quote(value)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
