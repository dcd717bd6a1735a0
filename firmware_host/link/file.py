"""File links: ``file:///path/to/capture.vsl?mode=w`` records the framed packet stream,
``mode=r`` (default) plays it back (every packet, as fast as :meth:`recv` is called).

The file format is exactly the serial byte stream (COBS frames, with a CRC-16 unless the
packets are authenticated), so a capture of a serial line can be replayed here and vice
versa.
"""

from __future__ import annotations

from firmware_host.link.base import Link, LinkError
from firmware_host.urls import DeviceURL, Spec
from vsynth.codec import Deframer, frame

__all__ = ["FileLink"]


class FileLink(Link):
    """Write or read a framed packet stream in a file."""

    FORM = "file:///PATH"
    OPTIONS = {"mode": Spec(str, "r", "read, write or append", choices=("r", "w", "a"))}
    stream = True

    def __init__(self, url: DeviceURL, crc: bool = True) -> None:
        super().__init__()
        self.crc = crc
        self.mode = url.read(self.OPTIONS)["mode"]
        if not url.path:
            raise LinkError("file:// link needs a path")
        try:
            self.f = open(url.path, "rb" if self.mode == "r" else self.mode + "b")  # noqa: SIM115
        except OSError as e:
            raise LinkError(f"cannot open {url.path}: {e}") from e
        self.deframer = Deframer(crc=crc)
        self.eof = False
        if self.mode != "r":
            self.f.write(b"\x00")

    def send(self, packet: bytes) -> None:
        self._check_open()
        if self.mode == "r":
            raise LinkError("file:// link opened for reading")
        self.f.write(frame(packet, crc=self.crc))
        self.f.flush()
        self.stats["sent"] += 1

    def recv(self, timeout: float = 0.0) -> list[bytes]:
        self._check_open()
        if self.mode != "r":
            return []
        out: list[bytes] = []
        while not out:
            chunk = self.f.read(4096)
            if not chunk:
                self.eof = True
                break
            out = self.deframer.feed(chunk)
        self.stats["received"] += len(out)
        return out

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.f.close()
