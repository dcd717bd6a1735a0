"""Link transports: a URL picks the backend, every backend moves whole packets.

========================================  ====================================================
``serial:///dev/ttyUSB0?baud=19200``      pyserial, COBS + CRC-16 framing, drop-oldest queue
``udp://HOST:PORT``                       send datagrams to HOST:PORT (replies come back)
``udp://@:PORT``                          bind PORT and receive (replies to the last sender)
``loop://?stream=1&loss=0.1&ber=1e-4``    in-memory echo with impairments (tests)
``file:///path?mode=w``                   record / play back the framed byte stream
========================================  ====================================================

:data:`LINKS` maps each scheme to its class, which declares its options (``OPTIONS``).
Packets are bytes from :class:`vsynth.codec.Packetiser` (signed when a key is
configured). :class:`~firmware_host.link.keeper.LinkKeeper` keeps a link open, reopening
it after a loss.
"""

from __future__ import annotations

from firmware_host.link.base import Link, LinkError
from firmware_host.link.file import FileLink
from firmware_host.link.impair import Impairment
from firmware_host.link.loop import LoopLink
from firmware_host.link.serial_link import SerialLink
from firmware_host.link.udp import UdpLink
from firmware_host.urls import Registry

__all__ = ["open_link", "loop_pair", "LINKS", "Link", "LinkError", "Impairment", "LoopLink"]

#: URL scheme -> link class.
LINKS = Registry("link", LinkError,
                 {"serial": SerialLink, "udp": UdpLink, "loop": LoopLink, "file": FileLink})


def open_link(url: str, crc: bool = True) -> Link:
    """Open the link named by ``url`` (see the module docstring); a byte stream frames
    its packets with a CRC-16 unless ``crc`` is false (authenticated packets)."""
    cls, u = LINKS.backend(url)
    return cls(u, crc=crc) if cls.stream and cls is not LoopLink else cls(u)


def loop_pair(url: str = "loop://") -> tuple[LoopLink, LoopLink]:
    """Two connected in-memory ends; options of ``url`` apply to both directions."""
    cls, u = LINKS.backend(url)
    if cls is not LoopLink:
        raise LinkError(f"loop_pair needs a loop:// URL, got {url!r}")
    return LoopLink.pair(u)
