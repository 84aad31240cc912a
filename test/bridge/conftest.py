"""Shared pieces of the bridge tests: configs on loopback with free ports, a fake peer socket."""

from __future__ import annotations

import dataclasses
import socket

import pytest

from hydroarm_control.bridge import (
    BridgeConfig,
    CommandLimits,
    LinkConfig,
    load_bridge_config,
)
from hydroarm_control.model import load_config

LOOPBACK = "127.0.0.1"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def link(peer_port: int, local_port: int = 0, **changes: object) -> LinkConfig:
    base = LinkConfig(local_address=LOOPBACK, local_port=local_port, peer_address=LOOPBACK,
                      peer_port=peer_port, max_age=0.05, clock="relative", clock_window=2.0,
                      resync_after=1.0)
    return dataclasses.replace(base, **changes)


def bridge_config(peer_port: int, **changes: object) -> BridgeConfig:
    cfg = load_bridge_config()
    link_changes = {k: changes.pop(k) for k in list(changes)
                    if k in LinkConfig.__dataclass_fields__}
    return dataclasses.replace(cfg, link=link(peer_port, **link_changes), **changes)


@pytest.fixture(scope="session")
def limits() -> CommandLimits:
    cfg = load_bridge_config()
    return CommandLimits.from_config(load_config(), cfg.setpoint_position_margin,
                                     cfg.setpoint_velocity_scale)


class Peer:
    """A raw loopback UDP socket playing the other end (sends whatever the test crafts)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((LOOPBACK, 0))
        self.sock.settimeout(1.0)

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def send(self, data: bytes, to: tuple[str, int]) -> None:
        self.sock.sendto(data, to)

    def recv(self, timeout: float = 1.0) -> bytes | None:
        self.sock.settimeout(timeout)
        try:
            return self.sock.recvfrom(65536)[0]
        except TimeoutError:
            return None

    def drain(self) -> list[bytes]:
        out = []
        self.sock.setblocking(False)
        try:
            while True:
                out.append(self.sock.recvfrom(65536)[0])
        except BlockingIOError:
            pass
        finally:
            self.sock.setblocking(True)
        return out

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def peer():
    p = Peer()
    yield p
    p.close()


def fake_target_config(peer_port: int, local_port: int = 0, **changes: object):
    """The shipped fake_target section on loopback with the given ports (and changes)."""
    from hydroarm_control.bridge import load_fake_target_config

    cfg = load_fake_target_config()
    link_changes = {k: changes.pop(k) for k in list(changes)
                    if k in LinkConfig.__dataclass_fields__}
    lk = dataclasses.replace(cfg.link, local_address=LOOPBACK, local_port=local_port,
                             peer_address=LOOPBACK, peer_port=peer_port, **link_changes)
    return dataclasses.replace(cfg, link=lk, **changes)
