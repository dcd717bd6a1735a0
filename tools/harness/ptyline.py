"""A real serial line for tests: two ptys joined by a relay paced at a baud rate.

The relay forwards master to master (8N1: 10 bit times a byte). It can flip bits
(``ber``), stop reading one direction (a peer that stops reading), and make end A vanish
and come back (the pty is closed and its stable symlink removed, then a new pty appears
under the same name), as an unplugged USB serial adapter does.
"""

from __future__ import annotations

import os
import select
import threading
import time

import numpy as np


class Line:
    def __init__(self, folder, baud: int = 19200, ber: float = 0.0, seed: int = 0) -> None:
        self.folder = str(folder)
        self.a_link = os.path.join(self.folder, "ttyCAP")
        self.b_link = os.path.join(self.folder, "ttyRX")
        self.byte_time = 10.0 / baud
        self.ber = ber
        self.rng = np.random.default_rng(seed)
        self.stop = threading.Event()
        self.paused = threading.Event()     # A -> B not read any more (peer stops reading)
        self.moved = [0, 0]
        self.flips = 0
        self._lock = threading.Lock()
        self.a_master = self.a_slave = None
        self._make_a()
        self.b_master, self.b_slave = os.openpty()
        if os.path.lexists(self.b_link):       # a link left by an earlier run in this folder
            os.unlink(self.b_link)
        os.symlink(os.ttyname(self.b_slave), self.b_link)
        self.threads = [threading.Thread(target=self._relay, args=(0,), daemon=True),
                        threading.Thread(target=self._relay, args=(1,), daemon=True)]
        for t in self.threads:
            t.start()

    def _make_a(self) -> None:
        m, s = os.openpty()
        with self._lock:
            self.a_master, self.a_slave = m, s
        if os.path.lexists(self.a_link):
            os.unlink(self.a_link)
        os.symlink(os.ttyname(s), self.a_link)

    def vanish(self) -> None:
        """End A disappears: its pty is closed and the device name removed."""
        with self._lock:
            m, s = self.a_master, self.a_slave
            self.a_master = self.a_slave = None
        os.unlink(self.a_link)
        os.close(m)
        os.close(s)

    def come_back(self) -> None:
        self._make_a()

    def _corrupt(self, chunk: bytes) -> bytes:
        if self.ber <= 0:
            return chunk
        bits = np.unpackbits(np.frombuffer(chunk, np.uint8))
        flip = self.rng.random(bits.size) < self.ber
        self.flips += int(flip.sum())
        return np.packbits(bits ^ flip).tobytes()

    def _relay(self, k: int) -> None:
        next_t = time.monotonic()
        while not self.stop.is_set():
            with self._lock:
                a = self.a_master
            if a is None or (k == 0 and self.paused.is_set()):
                time.sleep(0.02)
                continue
            src, dst = (a, self.b_master) if k == 0 else (self.b_master, a)
            try:
                r, _, _ = select.select([src], [], [], 0.05)
                if not r:
                    continue
                data = os.read(src, 256)
            except OSError:
                time.sleep(0.02)
                continue
            for i in range(0, len(data), 16):
                chunk = data[i:i + 16]
                next_t = max(next_t, time.monotonic()) + len(chunk) * self.byte_time
                time.sleep(max(0.0, next_t - time.monotonic()))
                try:
                    os.write(dst, self._corrupt(chunk) if k == 0 else chunk)
                except OSError:
                    break
                self.moved[k] += len(chunk)

    def close(self) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(1.0)
        for fd in (self.a_master, self.a_slave, self.b_master, self.b_slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
