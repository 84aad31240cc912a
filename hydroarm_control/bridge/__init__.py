"""The UDP hardware bridge, ROS-free: config, inbound filter, socket, command checks, the core.

`hardware_bridge` (hydroarm_control/nodes/hardware_bridge.py) is the thin node over `BridgeCore`;
`fake_target` (hydroarm_sim/fake_target.py) plays the real-time target with the same link
pieces, which live in `hydroarm_link` (settings, inbound filter, socket, impairments) and are
re-exported here.
The datagram format is `hydroarm_msgs_py.udp_codec` (docs/hardware_bridge.md).
"""

from hydroarm_control.bridge.commands import CommandLimits, check_setpoint, check_valves
from hydroarm_control.bridge.config import (
    BridgeConfig,
    FakeTargetConfig,
    ImpairmentConfig,
    LinkConfig,
    default_bridge_config_path,
    load_bridge_config,
    load_fake_target_config,
    parse_bridge_config,
    parse_fake_target_config,
)
from hydroarm_control.bridge.core import BridgeCore, BridgeStatus, SendResult, TimeoutEvents
from hydroarm_control.bridge.errors import COMMAND_REJECT_REASONS, BridgeError, CommandRejected
from hydroarm_link.impair import ImpairedSender
from hydroarm_link.link import (
    DROP_REASONS,
    Accepted,
    ClockOffset,
    DropCounters,
    Dropped,
    InboundFilter,
)
from hydroarm_link.transport import UdpEndpoint

__all__ = [
    "COMMAND_REJECT_REASONS", "DROP_REASONS", "Accepted", "BridgeConfig", "BridgeCore",
    "BridgeError", "BridgeStatus", "ClockOffset", "CommandLimits", "CommandRejected",
    "DropCounters", "Dropped", "FakeTargetConfig", "ImpairedSender", "ImpairmentConfig",
    "InboundFilter", "LinkConfig", "SendResult", "TimeoutEvents", "UdpEndpoint",
    "check_setpoint", "check_valves", "default_bridge_config_path", "load_bridge_config",
    "load_fake_target_config", "parse_bridge_config", "parse_fake_target_config",
]
