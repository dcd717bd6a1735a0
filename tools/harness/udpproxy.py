"""An impaired UDP link for tests and benchmarks: a proxy between a sender and a receiver.

Datagrams from the sender to ``target`` are dropped at random (``loss``, seeded) or all
of them during an outage window (``outage = (start_s, length_s)`` from the proxy's start);
replies pass back untouched. Every datagram and byte is counted both ways.
"""

from __future__ import annotations

import socket
import threading
import time

import numpy as np

__all__ = ["UdpProxy"]


class UdpProxy:
    """Forward UDP datagrams sender -> ``target_port`` on 127.0.0.1 with impairments.

    Attributes
    ----------
    url : str
        Where the sender sends (``udp://127.0.0.1:PORT``).
    stats : dict
        ``forwarded``, ``dropped``, ``bytes`` (forwarded), ``back`` and ``back_bytes``.
    t0 : float
        ``time.monotonic()`` at start (the outage window counts from it).
    """

    def __init__(self, target_port: int, loss: float = 0.0, outage=None, seed: int = 0):
        self.rng = np.random.default_rng(seed)
        self.loss, self.outage = loss, outage
        self.target = ("127.0.0.1", target_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.out.bind(("127.0.0.1", 0))
        self.out.settimeout(0.05)
        self.url = f"udp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.stats = {"forwarded": 0, "dropped": 0, "bytes": 0, "back": 0, "back_bytes": 0}
        self.client = None
        self.t0 = time.monotonic()
        self._stop = threading.Event()
        self._ts = [threading.Thread(target=self._fwd, daemon=True),
                    threading.Thread(target=self._back, daemon=True)]
        for t in self._ts:
            t.start()

    def _blocked(self) -> bool:
        if self.outage is not None:
            start, length = self.outage
            if 0 <= time.monotonic() - self.t0 - start < length:
                return True
        return self.loss > 0 and self.rng.random() < self.loss

    def _fwd(self):
        while not self._stop.is_set():
            try:
                data, self.client = self.sock.recvfrom(65536)
            except OSError:
                continue
            if self._blocked():
                self.stats["dropped"] += 1
                continue
            self.stats["forwarded"] += 1
            self.stats["bytes"] += len(data)
            self.out.sendto(data, self.target)

    def _back(self):
        while not self._stop.is_set():
            try:
                data, _ = self.out.recvfrom(65536)
            except OSError:
                continue
            if self.client is not None:
                self.stats["back"] += 1
                self.stats["back_bytes"] += len(data)
                self.sock.sendto(data, self.client)

    def close(self):
        self._stop.set()
        for t in self._ts:
            t.join(1)
        self.sock.close()
        self.out.close()
