"""Long sessions: held-out clips of one speaker back to back, every byte counted.

The stream side (:func:`stream_session`): one authenticated sender session over the whole
session, as the capture box runs it -- HELLO, the receiver's CHALLENGE and the HELLO that
answers it, FRAMES at the shipped bundle, keepalives (none while frames flow), the
KEYFRAME_REQUESTs the receiver sends back, the closing STATUS -- each packet with its tag
and serial framing (COBS + CRC-16 + delimiter); ``serial_bits`` adds the 8N1 start and
stop bits (10 line bits a byte).  The receiver's decoded frames are what is shown (frames
before the session was accepted show the first decoded frame).

The video-codec side (:func:`codec_session`): the session's frames encoded as one group of
pictures (one keyframe), measured clip by clip in each clip's face and mouth boxes (mouth
motion within clips only, not across the joins).  The joins are hard cuts that cost a
codec part of a keyframe each, so :func:`cut_free` estimates a continuous call from the
clips encoded one by one: the first clip's keyframe plus every clip's inter frames,
spread over the session's frames, at the clips' pooled quality.
"""

from __future__ import annotations

import numpy as np

from vsynth.codec import Authenticator, Depacketiser, FramesEvent, Packetiser, frame
from vsynth.evaluate.stream.compare import pool
from vsynth.evaluate.stream.metrics import box_psnr, mask_psnr, mouth_motion
from vsynth.evaluate.stream.videocodec import CodecSetting, encode_clip_detail, source_luma

__all__ = ["stream_session", "codec_session", "cut_free", "split"]


def split(x: np.ndarray, lengths: list[int]) -> list[np.ndarray]:
    """``x`` cut into consecutive pieces of ``lengths``."""
    return np.split(x, np.cumsum(lengths)[:-1])


def stream_session(table, z: np.ndarray, key: bytes | None, bundle: int,
                   hello_interval: float = 2.0) -> dict:
    """Send a whole session through an authenticated Packetiser -> Depacketiser pair.

    Parameters
    ----------
    table : CodecTable
    z : ndarray, shape (n_frames, n_params)
        The session's frames in codec coordinates.
    key : bytes or None
    bundle : int
    hello_interval : float

    Returns
    -------
    dict
        ``forward_bytes`` (framed packets sender -> receiver), ``wire_bits`` (x 8),
        ``serial_bits`` (x 10, 8N1), ``back_bytes`` (framed receiver -> sender),
        ``payload_bytes``, ``packets``, ``frames``, ``start_frames_missing`` and
        ``shown`` (n_frames, n_params) float32: the frames the receiver decoded.
    """
    t = [0.0]
    clock = lambda: t[0]  # noqa: E731
    s = Packetiser(table, auth=Authenticator(key, "sender") if key else None, bundle=bundle,
                   hello_interval=hello_interval, clock=clock)
    r = Depacketiser(table, auth=Authenticator(key, "receiver") if key else None, clock=clock)
    fwd = back = 0
    got: dict[int, np.ndarray] = {}
    replies: list[bytes] = []

    def deliver(packets):
        nonlocal fwd
        for p in packets:
            f = frame(p)
            fwd += len(f)
            for ev in r.feed(f):
                if isinstance(ev, FramesEvent):
                    for i, g in enumerate(ev.frames):
                        got[ev.first_index + i] = g

    n = len(z)
    for i in range(n + 2):
        t[0] += 1.0 / table.fps
        out = [q for p in replies for q in s.handle(p)]   # replies arrive a frame later
        out += s.push(z[i]) if i < n else (s.flush() if i == n else
                                             [s.status("sender_stopping", "capture stopped")])
        out += s.poll()
        deliver(out)
        replies = r.replies()
        back += sum(len(frame(p)) for p in replies)
    first = min(got) if got else n
    shown = np.empty((n, table.n_params), np.float32)
    last = got.get(first, table.mean)
    for k in range(n):
        last = got.get(k, last)
        shown[k] = last
    return {"forward_bytes": fwd, "wire_bits": 8 * fwd, "serial_bits": 10 * fwd,
            "back_bytes": back, "payload_bytes": s.stats["payload_bytes"],
            "packets": s.stats["packets"], "frames": n, "start_frames_missing": first,
            "hellos": s.stats["hellos"], "challenges": s.stats["challenges"],
            "keyframe_requests": s.stats["keyframe_requests"], "shown": shown}


def codec_session(clips_bgr: list[np.ndarray], boxes: list[tuple], setting: CodecSetting,
                  quality: int, masks: list[np.ndarray] | None = None) -> dict:
    """Encode the clips back to back as one group of pictures and measure each clip.

    Parameters
    ----------
    clips_bgr : list of ndarray, each (n_i, H, W, 3) uint8
    boxes : list of (mouth_box, face_box)
    setting : CodecSetting
    quality : int
    masks : list of ndarray, each (n_i, H, W) bool, optional
        The model's face region per clip: face PSNR is measured there (else the box).

    Returns
    -------
    dict
        ``bits``, ``frames``, ``key_bits``, ``psnr_face_db`` and ``psnr_mouth_db`` (means
        over the clips), ``motion`` / ``source_motion`` (per transition within clips).
    """
    frames = np.concatenate(clips_bgr)
    bits, y, key = encode_clip_detail(frames, setting, quality)
    src = source_luma(frames)
    lengths = [len(c) for c in clips_bgr]
    face, mouth, mo, smo = [], [], [], []
    masks = masks or [None] * len(boxes)
    for yc, sc, (mb, fb), m in zip(split(y, lengths), split(src, lengths), boxes, masks,
                                   strict=True):
        face.append(box_psnr(yc, sc, fb) if m is None else mask_psnr(yc, sc, m))
        mouth.append(box_psnr(yc, sc, mb))
        mo += mouth_motion(yc, mb).tolist()
        smo += mouth_motion(sc, mb).tolist()
    return {"bits": int(bits), "frames": int(len(y)), "key_bits": int(key),
            "psnr_face_db": float(np.mean(face)), "psnr_mouth_db": float(np.mean(mouth)),
            "motion": mo, "source_motion": smo}


def cut_free(rows: list[dict], fps: float = 25.0) -> dict:
    """A continuous call estimated from clips encoded one by one (each a keyframe first).

    ``rows`` are :func:`~vsynth.evaluate.stream.compare.measure_encoding` results with
    ``key_bits``, in session order; the rate counts the first clip's keyframe and every
    clip's other frames over all the frames; the quality is the clips' pooled one.
    """
    p = pool(rows, fps)
    bits = rows[0]["key_bits"] + sum(r["bits"] - r["key_bits"] for r in rows)
    p["bps"] = bits / sum(r["frames"] for r in rows) * fps
    return p
