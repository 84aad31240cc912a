"""The strict loopback mode (`hydroarm_control.experiments.loopback`, strict=True: the Fast DDS
profile with SYSTEM_DEFAULT): every socket the node processes bind is on a loopback address
(127.0.0.0/8, ::1), none on a wildcard (0.0.0.0 receives from every interface) or on another
interface's address (docs/DEVELOPING.md, "DDS on loopback"). The tests themselves run under
LOCALHOST (with the profile's timing), whose rmw-added UDPv4 transport binds 0.0.0.0.

The sockets are read from /proc (the process's socket inodes in /proc/<pid>/fd matched to
/proc/<pid>/net/{udp,udp6,tcp,tcp6}), so the check needs no tool and sees every socket, DDS's
input and output sockets alike. It first waits until the nodes and the probe have discovered
each other, so the sockets of a working participant are checked, not those of one starting up.
"""

from __future__ import annotations

import ipaddress
import os
import time
from pathlib import Path

import pytest

from hydroarm_control.experiments.loopback import apply_loopback
from test.nodes.harness import Chain, quiet_domain_environment, ros_session

pytestmark = [pytest.mark.ros]

_PROTOCOLS = ("udp", "udp6", "tcp", "tcp6")
_LISTEN_OR_UNCONNECTED = {"07", "0A"}  # UDP unconnected, TCP LISTEN


def _address(hex_address: str) -> tuple[ipaddress.IPv4Address | ipaddress.IPv6Address, int]:
    """/proc/net's `ADDR:PORT` (address in host byte order, per 32-bit word) as (address, port)."""
    addr, port = hex_address.split(":")
    words = [bytes.fromhex(addr[i:i + 8])[::-1] for i in range(0, len(addr), 8)]
    raw = b"".join(words)
    ip = ipaddress.IPv4Address(raw) if len(raw) == 4 else ipaddress.IPv6Address(raw)
    return ip, int(port, 16)


def socket_inodes(pid: int) -> set[str]:
    inodes = set()
    fd_dir = Path(f"/proc/{pid}/fd")
    for fd in fd_dir.iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            inodes.add(target[len("socket:["):-1])
    return inodes


def bound_sockets(pid: int, only: set[str] | None = None
                  ) -> list[tuple[str, ipaddress.IPv4Address | ipaddress.IPv6Address, int]]:
    """(protocol, local address, port) of every bound IP socket of `pid` (those whose inode is
    in `only`, if given)."""
    inodes = socket_inodes(pid)
    if only is not None:
        inodes &= only
    found = []
    for proto in _PROTOCOLS:
        table = Path(f"/proc/{pid}/net/{proto}")
        if not table.exists():
            continue
        for line in table.read_text().splitlines()[1:]:
            cols = line.split()
            if cols[9] in inodes:
                ip, port = _address(cols[1])
                if port != 0 or cols[3] in _LISTEN_OR_UNCONNECTED:
                    found.append((proto, ip, port))
    return found


def not_loopback(sockets: list[tuple[str, ipaddress.IPv4Address | ipaddress.IPv6Address, int]]
                 ) -> list[str]:
    return [f"{proto} {ip}:{port}" for proto, ip, port in sockets if not ip.is_loopback]


def _discovery_port(domain: int) -> int:
    return 7400 + 250 * domain  # RTPS port mapping: the domain's ports start here


def test_addresses_parse_as_proc_net_writes_them() -> None:
    # /proc/net/udp writes 127.0.0.1:7410 as 0100007F:1CF2 and [::1]:80 as 0..01000000:0050
    assert _address("0100007F:1CF2") == (ipaddress.IPv4Address("127.0.0.1"), 7410)
    assert _address("0202000C:0001") == (ipaddress.IPv4Address("12.0.2.2"), 1)
    assert _address("00000000000000000000000001000000:0050") == (ipaddress.IPv6Address("::1"), 80)


def test_node_processes_in_strict_mode_bind_loopback_addresses_only(tmp_path: Path) -> None:
    procs = Chain(tmp_path, apply_loopback(quiet_domain_environment(), strict=True))
    try:
        with ros_session(procs.domain) as ros:
            probe = ros.probe("loopback_probe")
            procs.start("control_chain", {"use_sim_time": True})
            procs.start("target_generator", {"use_sim_time": True})
            probe.wait_until(
                lambda: {"planner", "target_generator"} <= set(probe.node.get_node_names()),
                30.0, f"the nodes discovered by the probe\n{procs.logs()}")
            time.sleep(1.0)  # a few more announcements, any late sockets opened
            nodes = {key: bound_sockets(p.pid) for key, p in procs.procs.items()}
            assert all(procs.alive(k) for k in procs.procs), procs.logs()
    finally:
        procs.stop_all()
    low = _discovery_port(procs.domain)
    for key, sockets in nodes.items():
        # the participant is there: its discovery port of the domain is bound
        assert any(low <= port < low + 250 for _, _, port in sockets), (key, sockets)
        assert not_loopback(sockets) == [], f"{key} binds off loopback: {not_loopback(sockets)}"
