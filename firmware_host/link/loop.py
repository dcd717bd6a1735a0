"""In-process links for tests: ``loop://`` (what is sent comes back, like pyserial's) and
:func:`loop_pair` (two connected ends).

Options: ``stream`` (0; 1 frames packets onto a byte stream with COBS + CRC and delivers
them through a :class:`~vsynth.codec.Deframer`), ``loss``, ``burst``, ``ber`` (bit errors,
stream mode only), ``seed`` -- see :class:`~firmware_host.link.impair.Impairment`;
``queue`` (packets buffered, 1024, oldest dropped); ``repeat`` (send each packet this many
times, each copy impaired independently).
"""

from __future__ import annotations

import collections
import threading

from firmware_host.link.base import Link, LinkError, LinkURL, parse_url
from firmware_host.link.impair import Impairment
from vsynth.codec import Deframer, frame

__all__ = ["LoopLink", "loop_pair"]

_OPTIONS = {"stream", "loss", "burst", "ber", "seed", "queue", "repeat"}


class _Pipe:
    """One direction: impairments, then a queue of packets (or of stream bytes)."""

    def __init__(self, url: LinkURL, seed_offset: int) -> None:
        self.stream = url.option("stream", False, bool)
        self.imp = Impairment(url.option("loss", 0.0, float), url.option("burst", 1.0, float),
                              url.option("ber", 0.0, float),
                              url.option("seed", 0, int) + seed_offset)
        if self.imp.ber > 0 and not self.stream:
            raise LinkError("loop:// ber needs stream=1 (datagrams have no bit errors here)")
        self.q: collections.deque = collections.deque(maxlen=url.option("queue", 1024, int))
        self.cv = threading.Condition()
        self.deframer = Deframer() if self.stream else None
        self.repeat = url.option("repeat", 1, int)

    def put(self, packet: bytes) -> bool:
        sent = False
        for _ in range(self.repeat):
            if self.imp.drop():
                continue
            item = self.imp.corrupt(frame(packet)) if self.stream else bytes(packet)
            with self.cv:
                self.q.append(item)
                self.cv.notify()
            sent = True
        return sent

    def get(self, timeout: float) -> list[bytes]:
        with self.cv:
            if not self.q and timeout > 0:
                self.cv.wait(timeout)
            items = list(self.q)
            self.q.clear()
        if not self.stream:
            return items
        out = []
        for chunk in items:
            out.extend(self.deframer.feed(chunk))
        return out


class LoopLink(Link):
    """One end of an in-memory link."""

    def __init__(self, tx: _Pipe, rx: _Pipe) -> None:
        super().__init__()
        self._tx, self._rx = tx, rx
        self.stream = tx.stream

    @classmethod
    def echo(cls, url: LinkURL) -> LoopLink:
        url.check_options(_OPTIONS)
        p = _Pipe(url, 0)
        return cls(p, p)

    @property
    def deframer(self) -> Deframer | None:
        """The receiving side's deframer (stream mode), for its error counters."""
        return self._rx.deframer

    @property
    def impairment(self) -> Impairment:
        """The sending side's impairment, for its counters."""
        return self._tx.imp

    def send(self, packet: bytes) -> None:
        self._check_open()
        if self._tx.put(packet):
            self.stats["sent"] += 1
        else:
            self.stats["dropped"] += 1

    def recv(self, timeout: float = 0.0) -> list[bytes]:
        self._check_open()
        out = self._rx.get(timeout)
        self.stats["received"] += len(out)
        return out


def loop_pair(url: str = "loop://") -> tuple[LoopLink, LoopLink]:
    """Two connected in-memory ends; options of ``url`` apply to both directions."""
    u = parse_url(url)
    if u.scheme != "loop":
        raise LinkError(f"loop_pair needs a loop:// URL, got {url!r}")
    u.check_options(_OPTIONS)
    ab, ba = _Pipe(u, 0), _Pipe(u, 1)
    return LoopLink(ab, ba), LoopLink(ba, ab)
