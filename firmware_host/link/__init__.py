"""Link transports: a URL picks the backend, every backend moves whole packets.

========================================  ====================================================
``serial:///dev/ttyUSB0?baud=19200``      pyserial, COBS + CRC-16 framing, drop-oldest queue
``udp://HOST:PORT``                       send datagrams to HOST:PORT (replies come back)
``udp://@:PORT``                          bind PORT and receive (replies to the last sender)
``loop://?stream=1&loss=0.1&ber=1e-4``    in-memory echo with impairments (tests)
``file:///path?mode=w``                   record / play back the framed byte stream
========================================  ====================================================

Packets are bytes from :class:`vsynth.codec.Sender` (signed if a key is configured);
:func:`default_auth` says whether a URL should require a key.
"""

from __future__ import annotations

from firmware_host.link.base import Link, LinkError, LinkURL, default_auth, parse_url
from firmware_host.link.impair import Impairment
from firmware_host.link.loop import LoopLink, loop_pair

__all__ = ["open_link", "Link", "LinkError", "LinkURL", "parse_url", "default_auth",
           "Impairment", "LoopLink", "loop_pair"]


def open_link(url: str) -> Link:
    """Open the link named by ``url`` (see the module docstring)."""
    u = parse_url(url)
    if u.scheme == "serial":
        from firmware_host.link.serial_link import SerialLink
        return SerialLink(u)
    if u.scheme == "udp":
        from firmware_host.link.udp import UdpLink
        return UdpLink(u, url)
    if u.scheme == "loop":
        return LoopLink.echo(u)
    if u.scheme == "file":
        from firmware_host.link.file import FileLink
        return FileLink(u)
    raise LinkError(f"unknown link scheme {u.scheme!r} in {url!r} "
                    "(serial://, udp://, loop://, file://)")
