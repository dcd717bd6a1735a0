"""The transport interface every link implements, and its error."""

from __future__ import annotations

from abc import ABC, abstractmethod

from firmware_host.urls import Backend

__all__ = ["LinkError", "Link"]


class LinkError(OSError):
    """A link cannot be opened or used (bad URL, missing device, closed link)."""


class Link(Backend, ABC):
    """A packet transport, constructed from its parsed URL as ``Link(url)``.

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
