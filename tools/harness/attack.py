"""Attacking a running receiver over real UDP: the bench's and the tests' hostile peer.

:class:`PacedSender` is a capture box's packetiser (:class:`vsynth.codec.Packetiser`) on a
real UDP socket, sending frames at 25 fps and answering the receiver, keeping every datagram it
sent (what a wiretap records).  :func:`attack_receiver` runs ``vsynth-receive``'s
pipeline in-process on a UDP port and measures, with packets from another socket:

``forged_accepted``
    packets accepted (verified under the session) out of forged HELLO / FRAMES / STATUS
    packets with a wrong key, bit-flipped genuine packets and random datagrams, sent
    after the genuine sender stopped (so any accepted packet is a forged one);
``reply_hijacked``
    times the receiver's reply address was seen (checked after every attack packet)
    anywhere but the genuine sender, plus KEYFRAME_REQUESTs the attacker received;
``replayed_accepted``
    packets accepted out of the whole recorded session replayed twice to the running
    receiver and to a restarted one;
``clock_step_recovery_s``
    seconds from the start of a new sender, whose clock (the monotonic clock the codec
    reads, which also stamps its FRAMES) is 60 s behind the previous sender's, to the
    receiver decoding frames of its new session: a restarted box (whose clock starts again
    from boot) is accepted whatever its clock, because sessions are random ids with
    counters from zero and the tags cover nothing else.
"""

from __future__ import annotations

import os
import socket
import threading
import time

import numpy as np

from firmware_host.link import open_link
from vsynth.codec import Authenticator, Kind, Packetiser, peek

__all__ = ["PacedSender", "attack_receiver"]


class PacedSender(threading.Thread):
    """Frames at ``fps`` from a :class:`~vsynth.codec.Packetiser` over UDP to
    ``127.0.0.1:port``."""

    def __init__(self, table, port: int, key: bytes, fps: float = 25.0, bundle: int = 6,
                 clock=time.monotonic, timestamps: bool = False):
        super().__init__(daemon=True)
        self.clock = clock
        self.packetiser = Packetiser(table, auth=Authenticator(key, "sender"), bundle=bundle,
                                     clock=clock, timestamps=timestamps)
        self.link = open_link(f"udp://127.0.0.1:{port}?bind=127.0.0.1")
        self.address = self.link.address   # bound now: where the receiver sees us
        self.fps = fps
        self.sent: list[bytes] = []
        self.stop = threading.Event()
        rng = np.random.default_rng(0)
        self.frames = table.mean + 0.3 * table.clip * np.sin(
            np.arange(400)[:, None] / 7.0 + rng.uniform(0, 6, table.n_params))

    def send(self, packets) -> None:
        for p in packets:
            self.sent.append(p)
            self.link.send(p)

    def run(self) -> None:
        t0, i = time.monotonic(), 0
        while not self.stop.is_set():
            self.send(self.packetiser.push(self.frames[i % len(self.frames)], self.clock()))
            i += 1
            while time.monotonic() < t0 + i / self.fps:
                for p in self.link.recv(0.005):
                    self.send(self.packetiser.handle(p))

    def close(self) -> None:
        self.stop.set()
        self.join(2)
        self.link.close()


def _wait(pred, timeout: float, step: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step)
    return pred()


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _flip(p: bytes, rng) -> bytes:
    b = bytearray(p)
    i = int(rng.integers(len(b)))
    b[i] ^= 1 << int(rng.integers(8))
    return bytes(b)


def restart_with_clock_behind(pipe, table, port: int, key: bytes, behind: float = 60.0,
                              bundle: int = 6, timeout: float = 10.0) -> dict:
    """A sender runs, stops, and a new one starts whose clock is ``behind`` s behind the
    first's (timestamps on, so the clock reaches the wire); seconds until ``pipe`` (a
    running receive pipeline on ``port``) decodes frames of the new session.

    Returns ``{"recovery_s": seconds or None, "sessions": (first id, second id),
    "first_index": the second session's first frame index decoded}``.
    """
    first = PacedSender(table, port, key, bundle=bundle, timestamps=True)
    first.start()
    try:
        if not _wait(lambda: pipe.depacketiser.session == first.packetiser.session
                     and pipe.stats["frames_received"] > 10, 30):
            raise RuntimeError("the first sender never got through")
    finally:
        first.close()
    got = pipe.stats["frames_received"]
    second = PacedSender(table, port, key, bundle=bundle, timestamps=True,
                         clock=lambda: time.monotonic() - behind)
    t0 = time.monotonic()
    second.start()
    try:
        ok = _wait(lambda: pipe.depacketiser.session == second.packetiser.session
                   and pipe.stats["frames_received"] > got, timeout)
        took = time.monotonic() - t0 if ok else None
    finally:
        second.close()
    return {"recovery_s": took,
            "sessions": (first.packetiser.session, second.packetiser.session)}


def attack_receiver(start_receiver, table, key: bytes, n_forged: int = 300,
                    bundle: int = 6) -> dict:
    """Measure the four attack figures against receivers from ``start_receiver(port)``.

    ``start_receiver(port) -> (pipe, stop)`` starts a receive pipeline listening on
    ``udp://127.0.0.1:port?listen=1`` in a thread; ``stop()`` stops it. The genuine
    senders bundle ``bundle`` frames a packet.
    """
    port = _free_port()
    rng = np.random.default_rng(1)
    pipe, stop = start_receiver(port)
    tx = PacedSender(table, port, key, bundle=bundle)
    tx.start()
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker.bind(("127.0.0.1", 0))
    attacker.settimeout(0.02)
    res = {"forged_accepted": 0, "replayed_accepted": 0, "reply_hijacked": 0,
           "clock_step_recovery_s": None, "forged_sent": 0, "replayed_sent": 0}
    try:
        if not _wait(lambda: pipe.stats["frames_received"] > 25, 30):
            raise RuntimeError("the genuine sender never got through")
        link = pipe.link.link

        def check_reply():
            if link.peer != tx.address:
                res["reply_hijacked"] += 1

        forger = Packetiser(table, auth=Authenticator(b"\x5a" * 32, "sender"), bundle=1)

        def forged(i):
            genuine = tx.sent[-1 - i % min(len(tx.sent), 20)]
            return forger.push(tx.frames[i % len(tx.frames)]) + [
                forger.hello(), forger.status("no_camera", "forged"), _flip(genuine, rng),
                os.urandom(int(rng.integers(2, 60)))]

        def send_forgeries(pause):
            for i in range(n_forged // 2):
                for p in forged(i):
                    attacker.sendto(p, ("127.0.0.1", port))
                    res["forged_sent"] += 1
                time.sleep(pause)
                check_reply()

        # 1. Forgeries while the genuine sender runs: the reply address must not move.
        send_forgeries(0.003)
        tx.close()
        time.sleep(0.3)
        check_reply()
        # 2. Forgeries after it stopped: every accepted packet would be a forged one.
        before = pipe.depacketiser.stats["packets"]
        send_forgeries(0.002)
        time.sleep(0.3)
        res["forged_accepted"] = pipe.depacketiser.stats["packets"] - before
        # 3. Replay the recorded session to the running receiver ...
        recorded = list(tx.sent)
        before = pipe.depacketiser.stats["packets"]
        for p in recorded * 2:
            attacker.sendto(p, ("127.0.0.1", port))
            res["replayed_sent"] += 1
            time.sleep(0.0005)
        time.sleep(0.3)
        res["replayed_accepted"] += pipe.depacketiser.stats["packets"] - before
        check_reply()
        heard = []
        while True:
            try:
                heard.append(attacker.recv(4096))
            except OSError:
                break
        res["attacker_heard_challenges"] = sum(peek(p)[0] == Kind.CHALLENGE for p in heard)
        res["reply_hijacked"] += sum(peek(p)[0] == Kind.KEYFRAME_REQUEST for p in heard)
    finally:
        tx.close()
        stop()
    # ... and to a restarted receiver (no memory of the session).
    pipe, stop = start_receiver(port)
    try:
        for p in recorded * 2:
            attacker.sendto(p, ("127.0.0.1", port))
            res["replayed_sent"] += 1
            time.sleep(0.0005)
        time.sleep(0.5)
        res["replayed_accepted"] += pipe.depacketiser.stats["packets"]
        if pipe.depacketiser.reply_to is not None:
            res["reply_hijacked"] += 1
        # 4. A new sender whose clock is 60 s behind the previous one's (a restarted box).
        res["clock_step_recovery_s"] = restart_with_clock_behind(
            pipe, table, port, key, bundle=bundle)["recovery_s"]
    finally:
        stop()
        attacker.close()
    return res
