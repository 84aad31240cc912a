"""A UDP socket bound to exactly one local address and port, sending to one peer.

The socket is not `connect()`ed: the kernel would then silently discard datagrams from other
sources, and the bridge must see and count them (`InboundFilter`, reason ``source``). Receiving is
non-blocking after an optional wait; datagrams are read into a buffer larger than any valid one, so
an oversized datagram is seen as ``long`` rather than silently truncated into a valid-looking one.
"""

from __future__ import annotations

import select
import socket
from types import TracebackType

from hydroarm_link.errors import LinkError
from hydroarm_msgs_py.udp_codec import MAX_DATAGRAM_SIZE

RECV_BUFFER = 4 * MAX_DATAGRAM_SIZE
Address = tuple[str, int]


class UdpEndpoint:
    """One bound UDP socket. Use as a context manager, or call `close()`."""

    def __init__(self, local: Address, peer: Address, *, rcvbuf: int = 1 << 18) -> None:
        self.peer: Address = (str(peer[0]), int(peer[1]))
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
            sock.bind((str(local[0]), int(local[1])))
        except OSError as err:
            sock.close()
            raise LinkError(f"cannot bind UDP {local[0]}:{local[1]}: {err.strerror or err}") \
                from err
        sock.setblocking(False)
        self._sock = sock
        self.send_errors = 0
        self.last_send_error = ""

    @property
    def local(self) -> Address:
        host, port = self._sock.getsockname()[:2]
        return (str(host), int(port))

    def fileno(self) -> int:
        return self._sock.fileno()

    def send(self, data: bytes) -> bool:
        """Send one datagram to the peer; False (and counted) if the kernel refuses it."""
        try:
            self._sock.sendto(data, self.peer)
            return True
        except OSError as err:
            self.send_errors += 1
            self.last_send_error = str(err)
            return False

    def wait(self, timeout_s: float) -> bool:
        """Wait up to `timeout_s` for a datagram; True when one is ready."""
        try:
            ready, _, _ = select.select([self._sock], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):  # closed underneath us
            return False
        return bool(ready)

    def recv(self) -> tuple[bytes, Address] | None:
        """One pending datagram and its source, or None when none is pending."""
        try:
            data, addr = self._sock.recvfrom(RECV_BUFFER)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:  # e.g. ICMP errors reported on the socket, or closed
            return None
        return data, (str(addr[0]), int(addr[1]))

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> UdpEndpoint:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
