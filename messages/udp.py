"""UDP for `messages.connection.Connection` without `pymavlink.mavutil`: the `udpin:`, `udpout:` and `udp:` connection
strings, with the semantics of pymavlink's `mavudp` (the only parts of it the connection uses: recv, write, select,
close).

`mavutil` is a 2 900-line module that imports the ardupilotmega dialect (and with it common.xml's) at import, ~14 MB
of a process that speaks only the remus dialect over UDP (issue 16). Every other connection string (tcp, serial,
udpbcast, multicast, websockets) still goes through mavutil.
"""

from __future__ import annotations

import errno
import select
import socket
from typing import Final

UDP_MAX_PACKET_LEN: Final = 65535
_QUIET: Final = frozenset({errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED})

PREFIXES: Final = ("udpin:", "udpout:", "udp:")
"""The connection strings `open_udp` serves; `udp:` listens, as pymavlink's legacy default (input=True)."""


class UdpSocket:
    """A non-blocking UDP socket as pymavlink's `mavudp(timeout=0)`: a listening one (`udpin:HOST:PORT`) binds,
    remembers every peer it heard from and sends each datagram to all of them (mute until one is heard); a sending
    one (`udpout:HOST:PORT`) sends to HOST:PORT (resolved at the first send) from an ephemeral port. Send errors
    are swallowed, as pymavlink does (a lossy radio)."""

    def __init__(self, address: str, listen: bool) -> None:
        parts = address.split(":")
        if len(parts) != 2:
            raise ValueError("UDP ports must be specified as host:port")
        host, port = parts[0], int(parts[1])
        self.port = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # not inherited by children (PEP 446)
        self.listen = listen
        self.clients: set[tuple[str, int]] = set()
        self._host, self._port = host, port
        self._destination: tuple[str, int] | None = None
        if listen:
            try:
                self.port.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.port.bind((host, port))
            except BaseException:
                self.port.close()
                raise
        self.port.setblocking(False)
        self.fd = self.port.fileno()

    def recv(self, n: int = UDP_MAX_PACKET_LEN) -> bytes:
        """One datagram, b"" when none waits (or the peer's port was closed: ECONNREFUSED)."""
        try:
            data, addr = self.port.recvfrom(n)
        except OSError as exc:
            if exc.errno in _QUIET:
                return b""
            raise
        if self.listen:
            self.clients.add(addr)
        return data

    def write(self, buf: bytes) -> None:
        try:
            if self.listen:
                for addr in self.clients:
                    self.port.sendto(buf, addr)
            else:
                if self._destination is None:  # resolved once, at the first send (as pymavlink)
                    self._destination = (socket.gethostbyname(self._host), self._port)
                self.port.sendto(buf, self._destination)
        except OSError:
            pass

    def select(self, timeout: float) -> bool:
        """Wait up to `timeout` s for a datagram; True when one is there."""
        try:
            ready, _, _ = select.select([self.fd], [], [], timeout)
        except (OSError, ValueError):
            return False
        return bool(ready)

    def close(self) -> None:
        self.port.close()


def open_udp(conn_str: str) -> UdpSocket | None:
    """The UdpSocket of a `udpin:`, `udpout:` or `udp:` connection string, None for any other."""
    for prefix in PREFIXES:
        if conn_str.startswith(prefix):
            return UdpSocket(conn_str.removeprefix(prefix), listen=prefix != "udpout:")
    return None
