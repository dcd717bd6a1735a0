"""Objective measures between a real and a synthetic track (the paper's Figs. 3 and 4).

Plain arrays in, numbers out:

- :func:`correlation`: Pearson's r of each parameter over the frames of one sentence;
- :func:`rms_points`: RMS Euclidean distance (pixels) between corresponding landmarks;
- :func:`rms_pixels`: RMS difference (0-255 grey levels, over channels) inside a mask;
- :func:`mean_ci`: the mean over sentences and its 95 % t interval;
- :class:`MouthBasis`: the "mouth parameters", a PCA of the Procrustes-aligned mouth points
  (iBUG 48-67) of the training tracks, free of head pose and jaw-outline offsets.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from vsynth.geometry import IBUG68, apply_similarity, fit_similarity, generalised_procrustes

__all__ = ["correlation", "rms_points", "rms_pixels", "mean_ci", "MouthBasis", "MOUTH"]

#: iBUG indices of the mouth (outer and inner lips, 48-67).
MOUTH = IBUG68["mouth"]


def correlation(real: np.ndarray, synth: np.ndarray) -> np.ndarray:
    """Pearson correlation of each column of two frame-aligned tracks.

    Parameters
    ----------
    real, synth : ndarray, shape (n_frames, k)

    Returns
    -------
    r : ndarray, shape (k,)
        NaN where either column is constant (correlation undefined).
    """
    a = np.asarray(real, np.float64)
    b = np.asarray(synth, np.float64)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"tracks must be (n_frames, k) of equal shape, got {a.shape}, {b.shape}")
    a = a - a.mean(0)
    b = b - b.mean(0)
    den = np.sqrt((a * a).sum(0) * (b * b).sum(0))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (a * b).sum(0) / den
    r[~(den > 1e-12 * max(1.0, float(np.abs(den).max(initial=0))))] = np.nan
    return np.clip(r, -1.0, 1.0)


def rms_points(real: np.ndarray, synth: np.ndarray, index=None) -> float:
    """RMS distance (pixels) between corresponding points, over frames and points.

    Parameters
    ----------
    real, synth : ndarray, shape (n_frames, n_points, 2)
    index : array of int, optional
        Points to use (e.g. :data:`MOUTH`); default all.
    """
    a = np.asarray(real, np.float64)
    b = np.asarray(synth, np.float64)
    if a.shape != b.shape:
        raise ValueError(f"landmark tracks differ in shape: {a.shape}, {b.shape}")
    if index is not None:
        a, b = a[:, index], b[:, index]
    return float(np.sqrt(((a - b) ** 2).sum(-1).mean()))


def rms_pixels(real: np.ndarray, synth: np.ndarray, mask: np.ndarray) -> tuple[float, int]:
    """Sum of squared grey-level differences inside ``mask`` and the count, for pooling.

    Parameters
    ----------
    real, synth : ndarray, shape (H, W, C) uint8
    mask : ndarray, shape (H, W) bool

    Returns
    -------
    sse, count : float, int
        ``sqrt(sse / count)`` is the RMS error; summing over frames first gives a
        sentence's RMS over all its masked pixels.
    """
    m = np.asarray(mask, bool)
    d = real[m].astype(np.float64) - synth[m].astype(np.float64)
    return float((d * d).sum()), int(d.size)


def mean_ci(values, level: float = 0.95) -> dict:
    """Mean over sentences and its two-sided ``level`` t interval (NaNs ignored)."""
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return {"mean": float("nan"), "lo": float("nan"), "hi": float("nan"), "n": 0}
    m = float(v.mean())
    if len(v) < 2:
        return {"mean": m, "lo": m, "hi": m, "n": 1}
    h = float(stats.t.ppf(0.5 + level / 2, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v)))
    return {"mean": m, "lo": m - h, "hi": m + h, "n": int(len(v))}


class MouthBasis:
    """Mouth parameters: the first ``k`` components of a PCA of aligned mouth points.

    Each frame's mouth points are similarity-aligned (Procrustes) to the mean mouth, so head
    position, in-plane rotation and scale do not count; the PCA of the aligned points over
    the training frames gives the directions the lips move in (opening, spreading, ...).

    Parameters
    ----------
    landmarks : ndarray, shape (n_frames, n_points, 2)
        Training frames (all sentences stacked).
    k : int
    index : array of int
        Mouth point indices (default iBUG 48-67).
    groups : array of int, shape (n_frames,), optional
        Sentence of each frame: the PCA is then of the aligned points minus their sentence
        mean (within-take motion only, so per-take offsets of head pose and tracker bias
        do not claim components). Default: the pooled PCA.
    """

    def __init__(self, landmarks: np.ndarray, k: int = 3, index=MOUTH, groups=None):
        self.index = np.asarray(index)
        pts = np.asarray(landmarks, np.float64)[:, self.index]
        aligned, self.reference = generalised_procrustes(pts)
        X = aligned.reshape(len(aligned), -1)
        self.mean = X.mean(0)
        D = X - self.mean
        if groups is not None:
            g = np.asarray(groups)
            for v in np.unique(g):
                D[g == v] -= D[g == v].mean(0)
        _, s, vt = np.linalg.svd(D, full_matrices=False)
        var = s ** 2 / max(len(X) - 1, 1)
        self.components = vt[:k]
        self.variances = var[:k]
        self.variance_share = var[:k] / var.sum()
        self.k = k

    def align(self, landmarks: np.ndarray) -> np.ndarray:
        """Mouth points (n_frames, n_mouth, 2) similarity-aligned to the reference mouth."""
        pts = np.asarray(landmarks, np.float64)[:, self.index]
        return np.stack([apply_similarity(fit_similarity(p, self.reference), p) for p in pts])

    def params(self, landmarks: np.ndarray) -> np.ndarray:
        """Mouth parameters (n_frames, k) of full landmark frames (n_frames, n_points, 2)."""
        X = self.align(landmarks).reshape(len(landmarks), -1)
        return (X - self.mean) @ self.components.T
