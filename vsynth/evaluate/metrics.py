"""Objective measures between a real and a synthetic track (the paper's Figs. 3 and 4).

Plain arrays in, numbers out:

- :func:`correlation`: Pearson's r of each parameter over the frames of one sentence;
- :func:`rms_points`: RMS Euclidean distance (pixels) between corresponding landmarks;
- :func:`rms_pixels`: RMS difference (0-255 grey levels, over channels) inside a mask;
- :func:`mean_ci`: the mean over sentences and its 95 % t interval;
- :class:`MouthBasis`: the "mouth parameters", a PCA of the Procrustes-aligned mouth points
  (iBUG 48-67) of the training tracks, free of head pose and jaw-outline offsets;
- from the inner-lip opening of each frame (:func:`~vsynth.synth.lips.lip_gap`):
  :func:`amplitude_ratio` (articulation amplitude), :func:`bilabial_gap_ratio` (do the lips
  close at /p b m/?) and :func:`av_lag` (is the synthetic mouth early or late?).
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from vsynth.geometry import IBUG68, apply_similarity, fit_similarity, generalised_procrustes
from vsynth.synth.lips import BILABIALS, INNER_LIPS, bilabial_spans, lip_gap

__all__ = ["correlation", "rms_points", "rms_pixels", "mean_ci", "MouthBasis", "MOUTH",
           "INNER_LIPS", "BILABIALS", "lip_gap", "amplitude_ratio", "bilabial_gap_ratio",
           "av_lag"]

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


def amplitude_ratio(real_gap: np.ndarray, synth_gap: np.ndarray) -> float:
    """Standard deviation of the synthetic mouth opening over that of the real one.

    Below 1 the synthetic mouth moves less than the real one (over-smoothed articulation).
    NaN for a real track whose mouth does not move.
    """
    sr = float(np.std(real_gap))
    return float(np.std(synth_gap) / sr) if sr > 1e-9 else float("nan")


def bilabial_gap_ratio(real_gap: np.ndarray, synth_gap: np.ndarray,
                       phones, fps: float, floor: float = 0.5) -> float:
    """Do the synthetic lips close where the real ones do?

    At every /p b m/ the smallest inner-lip gap over the phone's frames (the frames either
    side included: a closure can fall between samples) is taken in both tracks; the ratio is
    the mean synthetic smallest gap over the mean real one, the latter at least ``floor``
    pixels (a tracker can read closed lips as a gap near zero or below). 1: the synthetic
    lips close as far as the real ones; above 1 they stay open. NaN for a sentence without
    /p b m/.

    Parameters
    ----------
    real_gap, synth_gap : ndarray, shape (n_frames,)
        :func:`lip_gap` of the two tracks.
    phones : sequence of (label, start_s, end_s)
    fps : float
    floor : float
    """
    spans = bilabial_spans(phones, len(real_gap), fps)
    if not spans:
        return float("nan")
    r = np.mean([np.min(real_gap[f]) for f in spans])
    s = np.mean([np.min(synth_gap[f]) for f in spans])
    return float(s) / max(float(r), floor)


def av_lag(real: np.ndarray, synth: np.ndarray, fps: float, max_lag_s: float = 0.2
           ) -> float:
    """The lag (s) that maximises the correlation of a synthetic and a real signal.

    Positive: the synthetic signal comes *later* than the real one. Lags of whole frames
    within ``± max_lag_s`` are tried over the frames both signals cover, and the peak is
    refined by a parabola through it and its neighbours (sub-frame precision).

    Parameters
    ----------
    real, synth : ndarray, shape (n_frames,)
        E.g. the mouth openings (:func:`lip_gap`) of the two tracks.
    """
    a = np.asarray(real, np.float64)
    b = np.asarray(synth, np.float64)
    n = len(a)
    K = max(1, min(int(round(max_lag_s * fps)), n // 3))
    lags = np.arange(-K, K + 1)
    r = np.full(len(lags), np.nan)
    for i, k in enumerate(lags):  # synth[f + k] against real[f]
        x, y = (a[:n - k], b[k:]) if k >= 0 else (a[-k:], b[:n + k])
        if np.std(x) > 1e-9 and np.std(y) > 1e-9:
            r[i] = np.corrcoef(x, y)[0, 1]
    if not np.isfinite(r).any():
        return float("nan")
    i = int(np.nanargmax(r))
    lag = float(lags[i])
    if 0 < i < len(lags) - 1 and np.isfinite(r[i - 1]) and np.isfinite(r[i + 1]):
        den = r[i - 1] - 2 * r[i] + r[i + 1]
        if den < 0:
            lag += 0.5 * (r[i - 1] - r[i + 1]) / den
    return lag / fps
