"""Settings of the hardware bridge (the `hardware_bridge` section of config/bridge.yaml).

The link settings both ends share (`LinkConfig`, the fake target's section, the impairments) are
read by `hydroarm_link.config`, re-exported here. Errors are `ConfigError`s naming key, value and
expectation.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from hydroarm_control.model.config import Section, read_yaml
from hydroarm_link.config import (
    FAKE_TARGET,
    ClockMode,
    FakeTargetConfig,
    ImpairDirection,
    ImpairmentConfig,
    LinkConfig,
    TargetTrigger,
    default_bridge_config_path,
    load_fake_target_config,
    node_section,
    parse_fake_target_config,
    parse_impairments,
    parse_link,
)

# The shared link settings live in hydroarm_link.config; re-exported for the bridge's users.
__all__ = [
    "BRIDGE_NODE", "FAKE_TARGET", "BridgeConfig", "BridgeMode", "ClockMode", "FakeTargetConfig",
    "ImpairDirection", "ImpairmentConfig", "LinkConfig", "TargetTrigger",
    "bridge_parameter_defaults", "default_bridge_config_path", "load_bridge_config",
    "load_fake_target_config", "parse_bridge_config", "parse_fake_target_config",
    "parse_impairments",
]

BridgeMode = Literal["valve", "setpoint"]

BRIDGE_NODE = "hardware_bridge"


@dataclass(frozen=True)
class BridgeConfig:
    """The `hardware_bridge` section, SI."""

    mode: BridgeMode
    link: LinkConfig
    state_timeout: float  # [s]
    command_timeout: float  # [s]
    null_period: float  # [s]
    setpoint_position_margin: float  # [rad]
    setpoint_velocity_scale: float  # [-]
    watchdog_period: float  # [s]
    diagnostics_period: float  # [s]
    command_deadline: float = 0.015  # [s] no command this long after the last: null at once
    source: str = field(default="", compare=False)


def parse_bridge_config(sec: Section) -> BridgeConfig:
    cfg = BridgeConfig(
        mode=sec.choice("mode", ("valve", "setpoint")),
        link=parse_link(sec, "max_state_age_s"),
        state_timeout=sec.number("state_timeout_s", lo=0.0, lo_open=True, hi=10.0),
        command_timeout=sec.number("command_timeout_s", lo=0.0, lo_open=True, hi=10.0),
        null_period=sec.number("null_period_s", 0.01, lo=1e-4, hi=1.0),
        setpoint_position_margin=math.radians(
            sec.number("setpoint_position_margin_deg", 1.0, lo=0.0, hi=30.0)),
        setpoint_velocity_scale=sec.number("setpoint_velocity_scale", 1.5, lo=0.0, lo_open=True,
                                           hi=10.0),
        watchdog_period=sec.number("watchdog_period_s", 0.005, lo=1e-4, hi=0.1),
        diagnostics_period=sec.number("diagnostics_period_s", 1.0, lo=0.01, hi=60.0),
        command_deadline=sec.number("command_deadline_s", 0.015, lo=1e-3, hi=10.0),
        source=sec.source,
    )
    if cfg.command_deadline > cfg.command_timeout:
        raise sec.error("command_deadline_s", cfg.command_deadline, "at most command_timeout_s")
    if cfg.watchdog_period > min(cfg.state_timeout, cfg.command_timeout):
        raise sec.error("watchdog_period_s", cfg.watchdog_period,
                        "at most state_timeout_s and command_timeout_s")
    return cfg


def load_bridge_config(path: str | os.PathLike[str] | None = None) -> BridgeConfig:
    """The `hardware_bridge` section of config/bridge.yaml (or `path`)."""
    root = read_yaml(path if path is not None else default_bridge_config_path())
    return parse_bridge_config(node_section(root, BRIDGE_NODE))


def bridge_parameter_defaults(path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """The raw `hardware_bridge` parameters of the shipped file (node parameter defaults)."""
    root = read_yaml(path if path is not None else default_bridge_config_path())
    data = node_section(root, BRIDGE_NODE).data
    return dict(data) if isinstance(data, Mapping) else {}
