"""In-process links for tests: ``loop://`` (what is sent comes back, like pyserial's) and
:meth:`LoopLink.pair` (two connected ends; :func:`firmware_host.link.loop_pair` by URL).

Options: ``stream`` (0; 1 frames packets onto a byte stream with COBS + CRC and delivers
them through a :class:`~vsynth.codec.Deframer`), ``loss``, ``burst``, ``ber`` (bit errors,
stream mode only), ``seed`` -- see :class:`~firmware_host.link.impair.Impairment`;
``queue`` (packets buffered, 1024, oldest dropped); ``repeat`` (send each packet this many
times, each copy impaired independently).
"""

from __future__ import annotations

import collections
import threading

from firmware_host.link.base import Link, LinkError
from firmware_host.link.impair import Impairment
from firmware_host.urls import DeviceURL, Spec
from vsynth.codec import Deframer, frame

__all__ = ["LoopLink"]


class _Pipe:
    """One direction: impairments, then a queue of packets (or of stream bytes)."""

    def __init__(self, o: dict, seed_offset: int) -> None:
        self.stream = o["stream"]
        self.imp = Impairment(o["loss"], o["burst"], o["ber"], o["seed"] + seed_offset)
        if self.imp.ber > 0 and not self.stream:
            raise LinkError("loop:// ber needs stream=1 (datagrams have no bit errors here)")
        self.q: collections.deque = collections.deque(maxlen=o["queue"])
        self.cv = threading.Condition()
        self.deframer = Deframer() if self.stream else None
        self.repeat = o["repeat"]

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
    """One end of an in-memory link: ``LoopLink(url)`` hears what it sends;
    :meth:`pair` makes two connected ends."""

    FORM = "loop://"
    OPTIONS = {"stream": Spec(bool, False, "frame packets onto a byte stream"),
               "loss": Spec(float, 0.0, "fraction of packets lost", minval=0, below=1),
               "burst": Spec(float, 1.0, "mean length of a loss burst", minval=1),
               "ber": Spec(float, 0.0, "bit error rate (stream only)", minval=0, below=1),
               "seed": Spec(int, 0, "random seed"),
               "queue": Spec(int, 1024, "packets buffered", minval=1),
               "repeat": Spec(int, 1, "copies of every packet", minval=1)}

    def __init__(self, url: DeviceURL, pipes: tuple[_Pipe, _Pipe] | None = None) -> None:
        super().__init__()
        if pipes is None:
            p = _Pipe(url.read(self.OPTIONS), 0)
            pipes = (p, p)
        self._tx, self._rx = pipes
        self.stream = self._tx.stream

    @classmethod
    def pair(cls, url: DeviceURL) -> tuple[LoopLink, LoopLink]:
        """Two connected ends; the options of ``url`` apply to both directions."""
        o = url.read(cls.OPTIONS)
        ab, ba = _Pipe(o, 0), _Pipe(o, 1)
        return cls(url, (ab, ba)), cls(url, (ba, ab))

    @property
    def deframer(self) -> Deframer | None:
        """The receiving side's deframer (stream mode), for its error counters."""
        return self._rx.deframer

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
