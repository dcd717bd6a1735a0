"""Choosing calibration frames that differ from each other."""

from __future__ import annotations

import cv2
import numpy as np

from vsynth.geometry import IBUG68, apply_similarity, fit_similarity

__all__ = ["select_frames"]


def select_frames(shapes: np.ndarray, n: int, seed: int = 0,
                  mouth_weight: float = 2.0) -> np.ndarray:
    """Pick ``n`` candidates that cover the variety of faces (open and closed mouths).

    Each candidate's landmarks are similarity-aligned to the first one; k-means with ``n``
    clusters runs on the aligned points (mouth points weighted by ``mouth_weight``, since
    speech lives there), and the candidate nearest each centre is chosen.

    Parameters
    ----------
    shapes : ndarray, shape (n_candidates, n_points, 2)

    Returns
    -------
    index : ndarray, shape (n,), int
        Sorted indices into ``shapes``.
    """
    shapes = np.asarray(shapes, np.float64)
    if n >= len(shapes):
        return np.arange(len(shapes))
    ref = shapes[0]
    aligned = np.stack([apply_similarity(fit_similarity(s, ref), s) for s in shapes])
    w = np.ones(shapes.shape[1])
    if shapes.shape[1] == 68:
        w[IBUG68["mouth"]] = mouth_weight
    X = (aligned * w[None, :, None]).reshape(len(shapes), -1).astype(np.float32)
    cv2.setRNGSeed(seed)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-3)
    _, labels, centres = cv2.kmeans(X, n, None, crit, 3, cv2.KMEANS_PP_CENTERS)
    chosen = set()
    for k in range(n):
        d = ((X - centres[k]) ** 2).sum(1)
        d[labels.ravel() != k] = np.inf
        for i in np.argsort(d):
            if np.isfinite(d[i]) and i not in chosen:
                chosen.add(int(i))
                break
    return np.array(sorted(chosen))
