"""Settings of the UDP link (config/bridge.yaml), validated into frozen SI records.

The file is a ROS params file (`<node>: ros__parameters: ...`), so `hardware_bridge` can take it
with `--params-file`. This module reads what both ends of the link share: one end's `LinkConfig`,
the fake target's section and its network impairments; `hydroarm_control.bridge.config` reads the
bridge's own section with the same helpers. Errors are `ConfigError`s naming key, value and
expectation.
"""

from __future__ import annotations

import ipaddress
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from hydroarm_control.model.config import Section, config_dir, read_yaml

ClockMode = Literal["relative", "synchronized"]
ImpairDirection = Literal["both", "state", "command"]
TargetTrigger = Literal["period", "command"]

FAKE_TARGET = "fake_target"


def default_bridge_config_path() -> Path:
    return config_dir() / "bridge.yaml"


def _address(sec: Section, name: str) -> str:
    value = sec.raw(name)
    try:
        addr = ipaddress.IPv4Address(str(value))
    except ValueError:
        raise sec.error(name, value, "an IPv4 address such as 127.0.0.1") from None
    if addr.is_unspecified or addr.is_multicast or addr == ipaddress.IPv4Address(
            "255.255.255.255"):
        raise sec.error(name, value, "one unicast interface address (not 0.0.0.0, "
                                     "multicast or broadcast): the link binds to one address only")
    return str(addr)


def _port(sec: Section, name: str, *, allow_zero: bool) -> int:
    return sec.integer(name, lo=0 if allow_zero else 1, hi=65535)


@dataclass(frozen=True)
class LinkConfig:
    """One end of the link: where it binds, whom it accepts, how it checks freshness."""

    local_address: str
    local_port: int  # 0 = any free port (tests); read the bound port back from the endpoint
    peer_address: str
    peer_port: int
    max_age: float  # [s] a datagram whose sender timestamp is older than this is stale
    clock: ClockMode
    clock_window: float  # [s] window of the clock-offset (minimum delay) estimate
    resync_after: float  # [s] silence after which a new sequence baseline is accepted

    @property
    def local(self) -> tuple[str, int]:
        return (self.local_address, self.local_port)

    @property
    def peer(self) -> tuple[str, int]:
        return (self.peer_address, self.peer_port)


def parse_link(sec: Section, age_key: str) -> LinkConfig:
    return LinkConfig(
        local_address=_address(sec, "local_address"),
        local_port=_port(sec, "local_port", allow_zero=True),
        peer_address=_address(sec, "peer_address"),
        peer_port=_port(sec, "peer_port", allow_zero=False),
        max_age=sec.number(age_key, lo=0.0, lo_open=True, hi=10.0),
        clock=sec.choice("clock", ("relative", "synchronized"), "relative"),
        clock_window=sec.number("clock_window_s", 2.0, lo=0.0, lo_open=True, hi=3600.0),
        resync_after=sec.number("resync_after_s", 1.0, lo=0.0, lo_open=True, hi=3600.0),
    )


@dataclass(frozen=True)
class ImpairmentConfig:
    """Network faults the fake target injects (seeded): probabilities per datagram, delays [s]."""

    direction: ImpairDirection = "both"
    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    seed: int = 0

    @property
    def active(self) -> bool:
        return any((self.drop, self.duplicate, self.reorder, self.corrupt, self.delay,
                    self.jitter))


def parse_impairments(sec: Section) -> ImpairmentConfig:
    return ImpairmentConfig(
        direction=sec.choice("direction", ("both", "state", "command"), "both"),
        drop=sec.number("drop", 0.0, lo=0.0, hi=1.0),
        duplicate=sec.number("duplicate", 0.0, lo=0.0, hi=1.0),
        reorder=sec.number("reorder", 0.0, lo=0.0, hi=1.0),
        corrupt=sec.number("corrupt", 0.0, lo=0.0, hi=1.0),
        delay=sec.number("delay_s", 0.0, lo=0.0, hi=10.0),
        jitter=sec.number("jitter_s", 0.0, lo=0.0, hi=10.0),
        seed=sec.integer("seed", 0, lo=0),
    )


@dataclass(frozen=True)
class FakeTargetConfig:
    """The `fake_target` section, SI."""

    link: LinkConfig
    period: float  # [s] control and state period
    command_timeout: float  # [s] the target's own watchdog
    impairments: ImpairmentConfig
    trigger: TargetTrigger = "period"  # "command": also a state in reply to every command
    source: str = field(default="", compare=False)


def parse_fake_target_config(sec: Section) -> FakeTargetConfig:
    imp = sec.section("impairments", {})
    return FakeTargetConfig(
        link=parse_link(sec, "max_command_age_s"),
        period=sec.number("period_s", lo=1e-4, hi=1.0),
        command_timeout=sec.number("command_timeout_s", lo=0.0, lo_open=True, hi=10.0),
        impairments=parse_impairments(imp),
        trigger=sec.choice("trigger", ("period", "command"), "period"),
        source=sec.source,
    )


def node_section(root: Section, node: str) -> Section:
    """`/**/<node>` (any namespace, as a params file for namespaced nodes says it) or `<node>`."""
    key = node if root.has(node) and not root.has(f"/**/{node}") else f"/**/{node}"
    return root.section(key).section("ros__parameters")


def load_fake_target_config(path: str | os.PathLike[str] | None = None) -> FakeTargetConfig:
    """The `fake_target` section of config/bridge.yaml (or `path`)."""
    root = read_yaml(path if path is not None else default_bridge_config_path())
    return parse_fake_target_config(node_section(root, FAKE_TARGET))
