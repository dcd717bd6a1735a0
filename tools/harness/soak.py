"""Soak test: run a track through Packetiser -> link -> Depacketiser -> PlayoutBuffer.

Used by the loss and corruption tests and by ``tools/bench/codec_loss.py``; works with any
link pair (``loop_pair("loop://?stream=1&ber=1e-3")``, a pty serial pair, UDP sockets).
Every frame the receiver hands out as decoded is compared bit for bit with what the
sender's encoder reconstructed for that frame index: ``wrong_frames`` must be 0.
"""

from __future__ import annotations

import time

import numpy as np

from firmware_host.link.base import Link
from vsynth.codec import (
    Authenticator,
    CodecTable,
    Depacketiser,
    FramesEvent,
    Packetiser,
    PlayoutBuffer,
)

__all__ = ["run_soak"]


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def run_soak(table: CodecTable, track: np.ndarray, tx: Link, rx: Link, bundle: int = 1,
             key: bytes | None = None, depth: int | None = None,
             recv_timeout: float = 0.0, real_time: bool = False) -> dict:
    """Send ``track`` (n_frames, n_params) from ``tx`` to ``rx``; return statistics.

    The clock is simulated (one frame period per frame) unless ``real_time``, in which
    case frames are produced at ``table.fps`` in real time.  Replies
    (KEYFRAME_REQUEST) travel back from ``rx`` to ``tx``.

    Returns
    -------
    dict
        ``frames``, ``decoded`` (frames decoded by the receiver), ``wrong_frames``
        (decoded frames that differ from the sender's reconstruction: must be 0),
        ``identical`` (bool: every frame from the first decoded one on decoded and
        equal), ``start_frames_lost`` (frames before the session started), playout state
        counts,
        receiver / deframer / link statistics, ``payload_bits_per_frame`` and
        ``wire_bits_per_frame`` (packets including headers, tags and framing).
    """
    clock = _Clock() if not real_time else time.monotonic
    s = Packetiser(table, auth=Authenticator(key, "sender") if key else None, bundle=bundle,
               clock=clock)
    r = Depacketiser(table, auth=Authenticator(key, "receiver") if key else None, clock=clock)
    play = PlayoutBuffer(table.mean, table.fps, bundle=bundle, depth=depth or 0)
    refs: dict[int, np.ndarray] = {}
    got: dict[int, np.ndarray] = {}
    wrong = 0
    wire_bytes = 0
    dt = 1.0 / table.fps

    def deliver(packets):
        nonlocal wrong
        for p, source in packets:
            evs = r.feed_datagram(p, source)
            if source is not None and r.reply_to == source:
                rx.set_peer(source)
            for ev in evs:
                if isinstance(ev, FramesEvent):
                    for i, f in enumerate(ev.frames):
                        idx = ev.first_index + i
                        ref = refs.get(idx)
                        if ref is None or not np.array_equal(ref, f):
                            wrong += 1
                        got[idx] = f
                    play.push(ev.first_index, ev.frames)

    def send(packets):
        nonlocal wire_bytes
        for p in packets:
            wire_bytes += len(p) + (len(p) // 254 + 4 if tx.stream else 0)
            if s.last_decoded is not None:
                for i, f in enumerate(s.last_decoded):
                    refs[s.last_first_index + i] = f
            tx.send(p)

    x = np.asarray(track, dtype=np.float32)
    t0 = time.monotonic()
    for i in range(len(x) + 10):
        if not real_time:
            clock.t += dt
        else:   # pace the producer at the frame rate, like a camera
            time.sleep(max(0.0, t0 + i * dt - time.monotonic()))
        if i < len(x):
            out = s.push(x[i])
        else:
            out = s.flush() if i == len(x) else []
        send(out)
        deliver(rx.recv_from(recv_timeout if out else 0.0))
        for p, to in r.challenges():
            rx.send_to(p, to)
        for p in r.replies():
            rx.send(p)
        for p in tx.recv(0.0):
            send(s.handle(p))
        play.pop()
    if real_time:
        deliver(rx.recv_from(0.5))
    # With a key the session starts one challenge round trip after the first packets:
    # the frames before it are not decoded (``start_frames_lost``).
    start = min(got) if got else len(x)
    identical = wrong == 0 and len(got) == len(x) - start and all(
        np.array_equal(got[k], refs[k]) for k in range(start, len(x)))
    return {"frames": len(x), "decoded": len(got), "wrong_frames": wrong,
            "start_frames_lost": start,
            "identical": identical, "playout": {k: v for k, v in play.stats.items()},
            "receiver": dict(r.stats), "sender": dict(s.stats),
            "payload_bits_per_frame": 8.0 * s.stats["payload_bytes"] / max(1, len(x)),
            "wire_bits_per_frame": 8.0 * wire_bytes / max(1, len(x))}
