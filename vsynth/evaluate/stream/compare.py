"""The stream against real video codecs: floors, mouth motion, rates for equal quality.

For each :class:`~vsynth.evaluate.stream.videocodec.CodecSetting` the clips are encoded
at every value of its quality sweep (and once in average-bitrate mode with a 1 kbit/s
target); each encoding is measured against the source video (face-box and mouth-box
PSNR, mouth motion; :mod:`vsynth.evaluate.stream.metrics`).  Per setting and quality the
clips are pooled: rate = total bits over total frames (bit/s at 25 fps), PSNR = mean of
the clips' PSNRs, motion ratio and frozen share pooled over all transitions.

Derived per setting:

``floor_bps``
    The lowest pooled rate among its operating points (maximum ``crf``, or ABR mode).
``mouth_alive_bps``
    The lowest rate whose frozen share is at most 5%: among all its operating points
    (the ``crf`` sweep and the ABR run, ordered by rate), the first point at or below 5%
    and its predecessor, interpolated linearly in ``log(rate)`` on the frozen share.
``bps_for_our_mouth_psnr``
    The rate at which the setting's mouth-box PSNR equals the stream's, interpolated the
    same way (``None`` when the sweep does not bracket it).
"""

from __future__ import annotations

import numpy as np

from vsynth.evaluate.stream.metrics import box_psnr, mask_psnr, motion_summary, mouth_motion
from vsynth.evaluate.stream.videocodec import CodecSetting, encode_clip_detail, source_luma

__all__ = ["measure_encoding", "pool", "summarise_setting", "interpolate_rate",
           "FROZEN_TARGET", "ABR_TARGET"]

FROZEN_TARGET = 0.05
ABR_TARGET = 1000


def measure_encoding(frames_bgr: np.ndarray, setting: CodecSetting, mouth_box, face_box,
                     quality: int | None = None, bit_rate: int | None = None, fps: int = 25,
                     face_mask: np.ndarray | None = None) -> dict:
    """Encode one clip at one operating point and measure it (a JSON-able dict).

    Returns
    -------
    dict
        ``bits``, ``frames``, ``key_bits`` (the first packet), ``psnr_face_db``,
        ``psnr_mouth_db``, ``motion`` and ``source_motion`` (lists, per transition).
        With ``face_mask`` (n_frames, H, W) bool -- the model's face region, as the
        stream's face PSNR uses -- ``psnr_face_db`` is measured in it (``psnr_facebox_db``
        keeps the box).
    """
    src = source_luma(frames_bgr)
    bits, y, key = encode_clip_detail(frames_bgr, setting, quality, bit_rate, fps)
    box = box_psnr(y, src, face_box)
    return {"bits": int(bits), "frames": int(len(y)), "key_bits": int(key),
            "psnr_face_db": box if face_mask is None else mask_psnr(y, src, face_mask),
            "psnr_facebox_db": box,
            "psnr_mouth_db": box_psnr(y, src, mouth_box),
            "motion": mouth_motion(y, mouth_box).tolist(),
            "source_motion": mouth_motion(src, mouth_box).tolist()}


def pool(rows: list[dict], fps: float = 25.0) -> dict:
    """Pool :func:`measure_encoding` results of the clips at one operating point."""
    bits = sum(r["bits"] for r in rows)
    frames = sum(r["frames"] for r in rows)
    out = {"bps": bits / frames * fps, "clips": len(rows),
           "psnr_face_db": float(np.mean([r["psnr_face_db"] for r in rows])),
           "psnr_mouth_db": float(np.mean([r["psnr_mouth_db"] for r in rows]))}
    out.update(motion_summary([r["motion"] for r in rows], [r["source_motion"] for r in rows]))
    return out


def interpolate_rate(points: list[dict], key: str, target: float, above: bool) -> float | None:
    """Rate where ``points[key]`` crosses ``target``, log-linear between sweep points.

    Parameters
    ----------
    points : list of dict
        Pooled operating points with ``bps`` and ``key``.
    key : str
    target : float
    above : bool
        True: the first rate where ``key >= target`` (e.g. PSNR); False: where
        ``key <= target`` (e.g. frozen share).

    Returns
    -------
    float or None
        ``None`` when no point meets the target; the lowest point's rate when it does.
    """
    pts = sorted(points, key=lambda p: p["bps"])

    def ok(p):
        return p[key] >= target if above else p[key] <= target

    for i, p in enumerate(pts):
        if ok(p):
            if i == 0:
                return float(p["bps"])
            q = pts[i - 1]
            if p[key] == q[key]:
                return float(p["bps"])
            t = (target - q[key]) / (p[key] - q[key])
            t = min(max(t, 0.0), 1.0)
            return float(np.exp(np.log(q["bps"]) + t * (np.log(p["bps"]) - np.log(q["bps"]))))
    return None


def summarise_setting(sweep: list[dict], abr: dict | None, our_mouth_psnr: float) -> dict:
    """Floor, mouth-alive rate and equal-mouth-PSNR rate of one setting.

    Parameters
    ----------
    sweep : list of dict
        :func:`pool` results along the quality sweep (each with its ``quality``).
    abr : dict, optional
        :func:`pool` result of the ABR run.
    our_mouth_psnr : float
        The stream's mouth-box PSNR against the source.
    """
    candidates = list(sweep) + ([dict(abr, quality="abr")] if abr else [])
    floor = min(candidates, key=lambda p: p["bps"])
    return {"floor_bps": floor["bps"], "floor_mode": str(floor.get("quality")),
            "floor_psnr_face_db": floor["psnr_face_db"],
            "floor_psnr_mouth_db": floor["psnr_mouth_db"],
            "mouth_motion_ratio": floor["mouth_motion_ratio"],
            "mouth_frozen_frac": floor["mouth_frozen_frac"],
            "mouth_alive_bps": interpolate_rate(candidates, "mouth_frozen_frac",
                                                FROZEN_TARGET, above=False),
            "bps_for_our_mouth_psnr": interpolate_rate(candidates, "psnr_mouth_db",
                                                       our_mouth_psnr, above=True),
            "sweep": sweep, "abr": abr}
