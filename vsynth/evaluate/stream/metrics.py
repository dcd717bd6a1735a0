"""Image measures shared by the stream and the video-codec comparison.

All measures work on BT.601 luma (:func:`~vsynth.render.sensitivity.luma`,
grey levels 0-255, float32) of frames ``(n_frames, H, W)``.

Boxes are ``(x0, y0, x1, y1)`` integer pixel bounds (``x1``, ``y1`` exclusive), fixed
for a clip: the mouth box is the bounding box of landmarks 48-67 over every frame of the
clip's track, widened by a margin; the face box the same over all 68 landmarks.

Mouth motion (for a decoded video ``D`` against its source ``S``, both in the mouth box):
``m_t = mean |X_t - X_{t-1}|`` over the box, per transition ``t``;

* motion ratio = ``sum_t m_t(D) / sum_t m_t(S)`` (1: as lively as the source; a frozen
  mouth gives 0);
* frozen share = fraction of the *moving* source transitions (``m_t(S) > 2`` grey
  levels) where the decoded mouth barely changes (``m_t(D) < 0.25``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MOUTH", "box_from_points", "mouth_box", "face_box", "psnr", "box_psnr",
           "mask_psnr", "mouth_motion", "motion_summary", "FROZEN_BELOW", "MOVING_ABOVE"]

MOUTH = np.arange(48, 68)       # iBUG 68: outer and inner lips
FROZEN_BELOW = 0.25             # grey levels, mean |dY| of a frozen decoded transition
MOVING_ABOVE = 2.0              # grey levels, mean |dY| of a moving source transition


def box_from_points(points: np.ndarray, size: tuple[int, int], margin: float = 0.15,
                    min_margin: int = 4) -> tuple[int, int, int, int]:
    """Bounding box of ``points`` (..., n, 2) widened by ``margin`` of its size.

    Parameters
    ----------
    points : ndarray, shape (..., n_points, 2)
        ``(x, y)`` pixels; every leading index (frames) is included.
    size : (H, W)
        The image size (the box is clipped to it).
    margin : float
        Fraction of the box's width/height added on each side.
    min_margin : int
        At least this many pixels on each side.

    Returns
    -------
    (x0, y0, x1, y1) : ints, ``x1`` and ``y1`` exclusive.
    """
    p = np.asarray(points, np.float64).reshape(-1, 2)
    lo, hi = p.min(0), p.max(0)
    m = np.maximum(margin * (hi - lo), min_margin)
    x0, y0 = np.floor(lo - m).astype(int)
    x1, y1 = np.ceil(hi + m).astype(int) + 1
    H, W = size
    return max(0, int(x0)), max(0, int(y0)), min(W, int(x1)), min(H, int(y1))


def mouth_box(landmarks: np.ndarray, size: tuple[int, int], margin: float = 0.15
              ) -> tuple[int, int, int, int]:
    """The clip's mouth box from its track landmarks (n_frames, 68, 2)."""
    return box_from_points(np.asarray(landmarks)[..., MOUTH, :], size, margin)


def face_box(landmarks: np.ndarray, size: tuple[int, int], margin: float = 0.05
             ) -> tuple[int, int, int, int]:
    """The clip's face box from its track landmarks (n_frames, 68, 2)."""
    return box_from_points(landmarks, size, margin)


def psnr(mse: float, peak: float = 255.0) -> float:
    """PSNR in dB of a mean squared error (inf for 0)."""
    return float("inf") if mse <= 0 else float(10.0 * np.log10(peak ** 2 / mse))


def box_psnr(a: np.ndarray, b: np.ndarray, box: tuple[int, int, int, int]) -> float:
    """PSNR of luma videos ``a``, ``b`` (n, H, W) inside ``box``, over all frames."""
    x0, y0, x1, y1 = box
    d = np.asarray(a, np.float32)[:, y0:y1, x0:x1] - np.asarray(b, np.float32)[:, y0:y1, x0:x1]
    return psnr(float(np.mean(d.astype(np.float64) ** 2)))


def mask_psnr(a: np.ndarray, b: np.ndarray, masks: np.ndarray) -> float:
    """PSNR of luma videos ``a``, ``b`` (n, H, W) over per-frame boolean ``masks``."""
    d = np.asarray(a, np.float32) - np.asarray(b, np.float32)
    m = np.asarray(masks, bool)
    return psnr(float(np.mean(d[m].astype(np.float64) ** 2)))


def mouth_motion(y: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """Mean absolute frame-to-frame luma change inside ``box``: (n_frames - 1,)."""
    x0, y0, x1, y1 = box
    v = np.asarray(y, np.float32)[:, y0:y1, x0:x1]
    return np.abs(np.diff(v, axis=0)).mean(axis=(1, 2)).astype(np.float64)


def motion_summary(decoded: list[np.ndarray], source: list[np.ndarray]) -> dict:
    """Pooled motion ratio and frozen share over clips.

    Parameters
    ----------
    decoded, source : list of ndarray, each (n_frames - 1,)
        :func:`mouth_motion` of each clip's decoded and source video.

    Returns
    -------
    dict
        ``mouth_motion_ratio``, ``mouth_frozen_frac``, ``moving_transitions``.
    """
    d = np.concatenate([np.asarray(x, np.float64) for x in decoded])
    s = np.concatenate([np.asarray(x, np.float64) for x in source])
    moving = s > MOVING_ABOVE
    n = int(moving.sum())
    frozen = float(np.mean(d[moving] < FROZEN_BELOW)) if n else 0.0
    ratio = float(d.sum() / s.sum()) if s.sum() > 0 else 1.0
    return {"mouth_motion_ratio": ratio, "mouth_frozen_frac": frozen,
            "moving_transitions": n}
