"""The UDP link to the real-time target, shared by both of its ends, ROS-free.

`hardware_bridge` (the host side, `hydroarm_control.bridge`) and `fake_target` (the simulated
target, `hydroarm_sim.fake_target`) use the same pieces: the link settings (`config`), the
inbound filter (`link`), the bound socket (`transport`) and the seeded network impairments
(`impair`). It stands on the datagram format (`hydroarm_msgs_py.udp_codec`), the config reader
(`hydroarm_control.model.config.Section`) and `hydroarm_base`, and imports neither the controller's
algorithms nor the simulator (docs/hardware_bridge.md).
"""

from hydroarm_link.config import FakeTargetConfig, ImpairmentConfig, LinkConfig
from hydroarm_link.errors import LinkError
from hydroarm_link.impair import ImpairedSender
from hydroarm_link.link import NS, Accepted, InboundFilter
from hydroarm_link.transport import UdpEndpoint

__all__ = [
    "NS", "Accepted", "FakeTargetConfig", "ImpairedSender", "ImpairmentConfig", "InboundFilter",
    "LinkConfig", "LinkError", "UdpEndpoint",
]
