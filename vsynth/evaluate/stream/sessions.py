"""Long sessions: held-out clips of one speaker back to back.

The stream's side is measured on the shipped daemons' own pipelines
(``tools/harness/wire.py``, which this library cannot import).

The video-codec side (:func:`codec_session`): the session's frames encoded as one group of
pictures (one keyframe), measured clip by clip in each clip's face and mouth boxes (mouth
motion within clips only, not across the joins).  The joins are hard cuts that cost a
codec part of a keyframe each, so :func:`cut_free` estimates a continuous call from the
clips encoded one by one: the first clip's keyframe plus every clip's inter frames,
spread over the session's frames, at the clips' pooled quality.
"""

from __future__ import annotations

import numpy as np

from vsynth.evaluate.stream.compare import pool
from vsynth.evaluate.stream.metrics import box_psnr, mask_psnr, mouth_motion
from vsynth.evaluate.stream.videocodec import CodecSetting, encode_clip_detail, source_luma

__all__ = ["codec_session", "cut_free", "split"]


def split(x: np.ndarray, lengths: list[int]) -> list[np.ndarray]:
    """``x`` cut into consecutive pieces of ``lengths``."""
    return np.split(x, np.cumsum(lengths)[:-1])


def codec_session(clips_bgr: list[np.ndarray], boxes: list[tuple], setting: CodecSetting,
                  quality: int | None, masks: list[np.ndarray] | None = None,
                  bit_rate: int | None = None) -> dict:
    """Encode the clips back to back as one group of pictures and measure each clip.

    Parameters
    ----------
    clips_bgr : list of ndarray, each (n_i, H, W, 3) uint8
    boxes : list of (mouth_box, face_box)
    setting : CodecSetting
    quality : int or None
        Value of ``setting.quality`` (constant quality), or None with ``bit_rate``.
    masks : list of ndarray, each (n_i, H, W) bool, optional
        The model's face region per clip: face PSNR is measured there (else the box).
    bit_rate : int, optional
        A rate target in bit/s instead of ``quality`` (x264's ABR, SVT-AV1's VBR).

    Returns
    -------
    dict
        ``bits``, ``frames``, ``key_bits``, ``psnr_face_db`` and ``psnr_mouth_db`` (means
        over the clips), ``motion`` / ``source_motion`` (per transition within clips).
    """
    frames = np.concatenate(clips_bgr)
    bits, y, key = encode_clip_detail(frames, setting, quality, bit_rate)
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
