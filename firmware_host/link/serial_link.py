"""Serial links through pyserial: ``serial:///dev/ttyUSB0?baud=19200``.

Options: ``baud`` (19200), ``write_timeout`` (seconds, 1.0; always set, so a stuck line
cannot hang the writer), ``queue`` (packets waiting to be written, 16; the oldest is
dropped when full so a slow line never stalls the tracker), ``max_packet`` (1024),
``rtscts`` (0), ``repeat`` (1; 2 sends every packet twice: a noisy line's packet loss p
becomes about p^2 at twice the line rate; receivers drop the duplicates).  Packets are
framed with COBS (:func:`vsynth.codec.frame`), with a CRC-16 unless the packets are
authenticated (``crc``: their tags check them); a zero byte is sent first, and again after
a write timeout, so the far end resynchronises.
"""

from __future__ import annotations

import collections
import os
import select
import stat
import threading

import serial

from firmware_host.link.base import Link, LinkError
from firmware_host.urls import DeviceURL, Spec
from vsynth.codec import MAX_PACKET, Deframer, frame

__all__ = ["SerialLink"]


class SerialLink(Link):
    """A framed packet link over a serial port (writer thread, drop-oldest queue)."""

    FORM = "serial:///dev/ttyUSB0"
    OPTIONS = {"baud": Spec(int, 19200, "line rate", minval=50, maxval=4_000_000),
               "write_timeout": Spec(float, 1.0, "a write's timeout", above=0, unit="s"),
               "queue": Spec(int, 16, "packets waiting to be written", minval=1, maxval=4096),
               "max_packet": Spec(int, MAX_PACKET, "largest packet", minval=16, maxval=65536),
               "rtscts": Spec(bool, False, "hardware flow control"),
               "repeat": Spec(int, 1, "copies of every packet", minval=1, maxval=4)}
    stream = True

    @classmethod
    def check(cls, url: DeviceURL, deep: bool = False) -> None:
        """A device path; with ``deep``, a character device there (at start a missing
        adapter is waited for instead)."""
        if not url.path:
            raise LinkError("serial:// link needs a device path, e.g. serial:///dev/ttyUSB0")
        if not deep:
            return
        try:
            mode = os.stat(url.path).st_mode
        except OSError as e:
            raise LinkError(f"serial device {url.path}: {e.strerror or e}") from None
        if not stat.S_ISCHR(mode):
            raise LinkError(f"{url.path} is not a character device")

    def __init__(self, url: DeviceURL, crc: bool = True) -> None:
        super().__init__()
        s = url.read(self.OPTIONS)
        self.check(url)
        self.baud, self.max_packet, self.repeat = s["baud"], s["max_packet"], s["repeat"]
        self.crc = crc
        try:
            self.port = serial.Serial(url.path, baudrate=self.baud, timeout=0,
                                      write_timeout=s["write_timeout"], rtscts=s["rtscts"])
        except (serial.SerialException, ValueError) as e:
            raise LinkError(f"cannot open serial port {url.path}: {e}") from e
        self.deframer = Deframer(self.max_packet, crc)
        self._queue: collections.deque[bytes] = collections.deque(maxlen=s["queue"])
        self._cv = threading.Condition()
        self._resync = True
        self.stats.update(write_timeouts=0, write_errors=0, crc_errors=0, cobs_errors=0,
                          oversize=0, short=0, bytes_discarded=0)
        self._writer = threading.Thread(target=self._write_loop, name=f"serial-tx {url.path}",
                                        daemon=True)
        self._writer.start()

    def send(self, packet: bytes) -> None:
        self._check_open()
        data = frame(packet, self.max_packet, self.crc) * self.repeat
        with self._cv:
            if len(self._queue) == self._queue.maxlen:
                self.stats["dropped"] += 1
            self._queue.append(data)
            self._cv.notify()

    def _write_loop(self) -> None:
        while True:
            with self._cv:
                while not self._queue and not self.closed:
                    self._cv.wait(0.5)
                if self.closed:
                    return
                data = self._queue.popleft()
            if self._resync:
                data = b"\x00" + data
            try:
                self.port.write(data)
                self._resync = False
                self.stats["sent"] += 1
            except serial.SerialTimeoutException:
                self.stats["write_timeouts"] += 1
                self._resync = True
            except (serial.SerialException, OSError):
                if self.closed:
                    return
                self.stats["write_errors"] += 1
                self._resync = True
                threading.Event().wait(0.1)

    def recv(self, timeout: float = 0.0) -> list[bytes]:
        self._check_open()
        try:
            if timeout > 0 and not self.port.in_waiting:
                select.select([self.port.fileno()], [], [], timeout)
            data = self.port.read(max(1, self.port.in_waiting))
        except (serial.SerialException, OSError, ValueError) as e:
            raise LinkError(f"serial read failed: {e}") from e
        if not data:
            return []
        out = self.deframer.feed(data)
        self.stats["received"] += len(out)
        for k in ("crc_errors", "cobs_errors", "oversize", "short", "bytes_discarded"):
            self.stats[k] = self.deframer.stats.get(k, 0)   # framing errors, in the stats
        return out

    def pending(self) -> int:
        """Packets queued and not yet written."""
        with self._cv:
            return len(self._queue)

    def close(self) -> None:
        if self.closed:
            return
        with self._cv:
            self.closed = True
            self._cv.notify_all()
        self._writer.join(timeout=2.0)
        try:
            self.port.close()
        except (serial.SerialException, OSError):
            pass
