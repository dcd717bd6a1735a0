"""The transport interface every link implements, and URL parsing."""

from __future__ import annotations

import ipaddress
import socket
from abc import ABC, abstractmethod
from dataclasses import dataclass

from firmware_host.urls import convert_option, refuse_unknown, split_url

__all__ = ["LinkError", "Link", "LinkURL", "parse_url", "default_auth"]


class LinkError(OSError):
    """A link cannot be opened or used (bad URL, missing device, closed link)."""


@dataclass(frozen=True)
class LinkURL:
    """A parsed link URL: ``scheme://host:port/path?key=value``."""

    scheme: str
    host: str
    port: int | None
    path: str
    options: dict[str, str]

    def option(self, name: str, default, typ=str):
        """Option ``name`` converted by ``typ`` (``LinkError`` naming it if unparsable)."""
        return convert_option(self.options, name, default, typ, "link", LinkError)

    def check_options(self, allowed: set[str]) -> None:
        """Refuse unknown options (a typo must not silently change behaviour)."""
        refuse_unknown(self.options, allowed, f"{self.scheme}:// link", LinkError)


def parse_url(url: str) -> LinkURL:
    """Split a link URL (``serial:///dev/ttyUSB0?baud=19200``, ``udp://host:5005``, ...)."""
    u, opts = split_url(url, "link", "serial://, udp://, loop://, file://", LinkError)
    try:
        port = u.port
    except ValueError as e:
        raise LinkError(f"link URL {url!r}: bad port") from e
    return LinkURL(u.scheme.lower(), u.hostname or "", port, u.path, opts)


def default_auth(url: str) -> bool:
    """Whether packets on ``url`` should be authenticated when no setting says otherwise.

    Off for a point-to-point serial line, loop and file links; on for UDP unless the peer
    (or bind address) is loopback.
    """
    u = parse_url(url)
    if u.scheme != "udp":
        return False
    host = u.host or "0.0.0.0"
    try:
        return not ipaddress.ip_address(host).is_loopback
    except ValueError:
        try:
            return not ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
        except OSError:
            return True


class Link(ABC):
    """A packet transport.

    ``send`` never blocks the caller for long (stream links queue and drop the oldest
    packet when the line is slower than the producer); ``recv`` waits at most ``timeout``
    seconds and returns whole packets (CRC-checked on byte streams).

    Attributes
    ----------
    stats : dict of str to int
    """

    stream = False  # True when the link frames packets onto a byte stream

    def __init__(self) -> None:
        self.stats: dict[str, int] = {"sent": 0, "received": 0, "dropped": 0}
        self.closed = False

    @abstractmethod
    def send(self, packet: bytes) -> None:
        """Send one packet (a datagram, or a frame on a byte stream)."""

    @abstractmethod
    def recv(self, timeout: float = 0.0) -> list[bytes]:
        """Packets that arrived within ``timeout`` seconds (possibly none)."""

    def recv_from(self, timeout: float = 0.0) -> list[tuple[bytes, object]]:
        """Like :meth:`recv`, each packet with its source address (None on a
        point-to-point link)."""
        return [(p, None) for p in self.recv(timeout)]

    def send_to(self, packet: bytes, address) -> None:
        """Send one packet to ``address`` without changing the reply address
        (point-to-point links have one peer: :meth:`send`)."""
        self.send(packet)

    def set_peer(self, address) -> None:  # noqa: B027 - a no-op for point-to-point links
        """Make ``address`` the reply address (only after it proved itself: an
        authenticated packet); point-to-point links ignore it."""

    def close(self) -> None:
        self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _check_open(self) -> None:
        if self.closed:
            raise LinkError(f"{type(self).__name__} is closed")
