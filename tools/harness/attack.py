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

:func:`flood` sends forged datagrams at a rate from one socket (``python -m
tools.harness.attack flood PORT RATE SECONDS`` runs it as a process of its own);
:func:`forgery_freeze` measures what one accepted forgery costs the picture, and
:func:`challenge_replay` what recorded CHALLENGEs replayed to a sender cost (both
in-process, with the real key, on a simulated clock).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import socket
import threading
import time

import numpy as np

from firmware_host.link import open_link
from tools.harness.ports import free_port
from vsynth.codec import (
    PACKET_VERSION,
    Authenticator,
    Depacketiser,
    Frames,
    FramesEvent,
    Kind,
    Packet,
    Packetiser,
    context,
    pack_packet,
    peek,
)

__all__ = ["PacedSender", "attack_receiver", "threaded_receiver", "flood", "forged_datagrams",
           "forgery_freeze", "challenge_replay"]


def threaded_receiver(cfg, port: int, key_file: str, join_s: float = 20.0):
    """``vsynth-receive``'s pipeline of settings ``cfg`` listening on UDP ``port`` with
    ``key_file``, run in a thread and drawing small frames into memory: ``(pipe, stop)``
    as :func:`attack_receiver` wants them."""
    # the receiver's daemon is imported here: the harness's senders need none of it
    from firmware_host.daemon.notify import Notifier
    from firmware_host.receive import daemon as receive
    from firmware_host.receive.sink import FrameSink
    cfg.link.url, cfg.link.key_file = f"udp://127.0.0.1:{port}?listen=1", key_file
    cfg.output.width, cfg.output.height = 180, 144
    halt = threading.Event()
    pipe = receive.build_pipeline(cfg, halt, Notifier({}), output=FrameSink())
    t = threading.Thread(target=pipe.run, daemon=True)
    t.start()

    def stop():
        halt.set()
        t.join(join_s)
        receive.finish(pipe, cfg)
    return pipe, stop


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
    port = free_port()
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


# --- floods --------------------------------------------------------------------------------

def forged_datagrams(table, n: int, seed: int = 0) -> list[bytes]:
    """``n`` datagrams an attacker without the key sends: wrong-key HELLO, FRAMES and
    STATUS, packets of another format version and random bytes, in turn."""
    rng = np.random.default_rng(seed)
    forger = Packetiser(table, auth=Authenticator(bytes(rng.bytes(32)), "sender"), bundle=1)
    other = bytes(((((PACKET_VERSION + 1) & 7) << 4) | int(Kind.STATUS), 0)) + b"\x82" * 8
    out: list[bytes] = []
    while len(out) < n:
        i = len(out)
        out += forger.push(table.mean) + [forger.hello(), forger.status("no_camera", "x"),
                                          other[:2 + i % 8],
                                          bytes(rng.bytes(int(rng.integers(2, 60))))]
    return out[:n]


def flood(port: int, rate: float, seconds: float, table=None, host: str = "127.0.0.1",
          datagrams: list[bytes] | None = None) -> int:
    """Send forged datagrams (:func:`forged_datagrams`) to ``host:port`` at ``rate`` a
    second for ``seconds`` from one socket; return how many were sent."""
    pool = datagrams if datagrams is not None else forged_datagrams(table, 4096)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setblocking(False)
    sent, t0 = 0, time.monotonic()
    try:
        while (now := time.monotonic()) < t0 + seconds:
            due = int((now - t0) * rate)
            while sent < due:
                try:
                    s.sendto(pool[sent % len(pool)], (host, port))
                except (BlockingIOError, ConnectionRefusedError):
                    pass
                sent += 1
            time.sleep(0.002)
    finally:
        s.close()
    return sent


# --- one lucky forgery -----------------------------------------------------------------

class _Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def _pair(table, key: bytes, clock, bundle: int):
    return (Packetiser(table, auth=Authenticator(key, "sender"), bundle=bundle, clock=clock),
            Depacketiser(table, auth=Authenticator(key, "receiver"), clock=clock))


def _forgery(s: Packetiser, table, key: bytes, how: str, ahead: int, rng) -> bytes:
    """A FRAMES packet of ``s``'s session signed with the real key: what a lucky 4-byte tag
    buys. ``how``: ``"keyframe"`` (a valid keyframe of a wrong face), ``"delta"`` (frames
    predicted from the sender's own state: they decode, wrongly), ``"junk"`` (random
    payload). It starts ``ahead`` frames after the sender's next frame."""
    wrong = np.repeat((table.mean + 0.3 * table.clip * rng.uniform(-1, 1, table.n_params))
                      [None], s.bundle, axis=0)
    if how == "delta":
        enc = copy.deepcopy(s.encoder)
        first = enc.next_index
        keymask, data, _ = enc.encode(wrong)
        back = enc.last_back
    else:
        enc = copy.deepcopy(s.encoder)
        enc.request_keyframe()
        first = enc.next_index + ahead
        keymask, data, _ = enc.encode(wrong)
        back = 0
        if how == "junk":
            data = bytes(rng.bytes(len(data)))
    pkt = Packet(Kind.FRAMES, first, Frames(first, s.bundle, keymask & 1, back, data))
    return Authenticator(key, "sender").sign(pack_packet(pkt), context(s.session, first))


def _run_forgery(table, key: bytes, how: str, ahead: int, bundle: int, seed: int) -> int:
    """Genuine frames (of the 100 after the forgery) not shown as sent: refused,
    undecodable, or replaced by the forged ones."""
    rng = np.random.default_rng(seed)
    clock = _Clock()
    s, r = _pair(table, key, clock, bundle)
    x = table.mean + 0.3 * table.clip * np.sin(np.arange(400)[:, None] / 7.0
                                                + rng.uniform(0, 6, table.n_params))
    sent: dict[int, np.ndarray] = {}
    shown: dict[int, np.ndarray] = {}       # the last frame decoded for an index wins

    def deliver(packets):
        while packets:
            nxt = []
            for p in packets:
                for ev in r.feed_datagram(p, "sender"):
                    if isinstance(ev, FramesEvent):
                        for i, f in enumerate(ev.frames):
                            shown[ev.first_index + i] = f
            for q in r.replies() + [c for c, _ in r.challenges()]:
                nxt += s.handle(q)
            packets = nxt

    forged_at, at = None, 150 + int(rng.integers(bundle))    # anywhere in a bundle
    for i in range(len(x)):
        clock.t += 0.04
        out = s.push(x[i])
        if s.last_decoded is not None:
            for j, f in enumerate(s.last_decoded):
                sent[s.last_first_index + j] = f
        if i == at:
            forged_at = s.encoder.next_index
            deliver([_forgery(s, table, key, how, ahead, rng)])
        deliver(out)
    window = range(forged_at, forged_at + 100)
    return sum(1 for k in window if k in sent
               and not (k in shown and np.array_equal(shown[k], sent[k])))


def forgery_freeze(table, key: bytes, bundle: int = 6, seeds: int = 3) -> dict:
    """Frames one accepted forgery costs (the worst over where it lands and what it
    carries): ``{"freeze_frames": max, "cases": {name: frames}}``."""
    cases = {}
    for how, ahead in [("keyframe", 0), ("delta", 0), ("junk", 0), ("keyframe", 1),
                       ("keyframe", 6), ("keyframe", 20), ("keyframe", 47),
                       ("keyframe", 127)]:
        cases[f"{how}+{ahead}"] = max(_run_forgery(table, key, how, ahead, bundle, seed)
                                      for seed in range(seeds))
    return {"freeze_frames": max(cases.values()), "cases": cases}


# --- recorded challenges replayed to a sender ----------------------------------------------

def challenge_replay(table, key: bytes, loss: float = 0.1, every_s: float = 0.35,
                     seconds: float = 30.0, bundle: int = 6, replay: bool = True,
                     seed: int = 0) -> dict:
    """A sender and a receiver over a link losing ``loss`` of the packets each way; the
    receiver restarts once (a new nonce); CHALLENGEs recorded from the receiver (before and
    after the restart) are replayed to the sender every ``every_s`` s (as an attacker
    who can send from the receiver's address would). Counts what the sender did with
    the receiver's genuine KEYFRAME_REQUESTs, the frames the receiver could not decode,
    HELLOs and bytes sent."""
    rng = np.random.default_rng(seed)
    clock = _Clock()
    s, r = _pair(table, key, clock, bundle)
    x = table.mean + 0.3 * table.clip * np.sin(np.arange(1000)[:, None] / 7.0
                                                + rng.uniform(0, 6, table.n_params))
    recorded: list[bytes] = []
    res = {"keyframe_requests_delivered": 0, "keyframe_requests_refused": 0,
           "decoded": 0, "undecodable": 0}
    next_replay = clock.t + every_s

    def to_sender(q: bytes) -> list[bytes]:
        genuine_request = peek(q)[0] == Kind.KEYFRAME_REQUEST
        bad = s.stats["bad_replies"]
        out = s.handle(q)
        if genuine_request:
            res["keyframe_requests_delivered"] += 1
            res["keyframe_requests_refused"] += s.stats["bad_replies"] - bad
        return out

    def exchange(packets):
        while packets:
            nxt = []
            for p in packets:
                if rng.random() >= loss:
                    for ev in r.feed_datagram(p, "sender"):
                        if isinstance(ev, FramesEvent):
                            res["decoded"] += len(ev.frames)
            back = r.replies() + [c for c, _ in r.challenges()]
            recorded.extend(q for q in back if peek(q)[0] == Kind.CHALLENGE)
            for q in back:
                if rng.random() >= loss:
                    nxt += to_sender(q)
            packets = nxt

    n = int(seconds * 25)
    for i in range(n):
        clock.t += 0.04
        if i == n // 3:                     # the receiver restarts: a new nonce
            res["undecodable"] += r.stats["undecodable"]
            r = Depacketiser(table, auth=Authenticator(key, "receiver"), clock=clock)
        exchange(s.push(x[i % len(x)]) + s.poll())
        if replay and recorded and clock.t >= next_replay:
            next_replay += every_s
            exchange(s.handle(recorded[int(rng.integers(len(recorded)))]))
    res["undecodable"] += r.stats["undecodable"]
    res.update(hellos=s.stats["hellos"], bytes_sent=s.stats["packet_bytes"],
               challenges_answered=s.stats["challenges"])
    return res


def main(argv: list[str] | None = None) -> int:
    """``python -m tools.harness.attack flood PORT RATE SECONDS``: a flood from a process of
    its own (the count sent is printed as JSON)."""
    from vsynth.codec import LINK_BITRATE, coding_for_model  # only the flood process needs a table
    from vsynth.model import load_model
    from vsynth.paths import default_model_path

    ap = argparse.ArgumentParser(prog="python -m tools.harness.attack")
    ap.add_argument("what", choices=["flood"])
    ap.add_argument("port", type=int)
    ap.add_argument("rate", type=float)
    ap.add_argument("seconds", type=float)
    a = ap.parse_args(argv)
    table = coding_for_model(load_model(default_model_path()), LINK_BITRATE).table
    print(json.dumps({"sent": flood(a.port, a.rate, a.seconds, table)}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
