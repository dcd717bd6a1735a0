"""Similarity transforms and generalised Procrustes alignment of ``(n, 2)`` shapes.

A similarity is stored as its 4 parameters ``(a, b, tx, ty)``: a point ``p`` maps to
``[[a, -b], [b, a]] @ p + (tx, ty)``, i.e. scale ``hypot(a, b)``, rotation ``atan2(b, a)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fit_similarity", "apply_similarity", "similarity_matrix", "invert_similarity",
           "compose_similarity", "generalised_procrustes", "IDENTITY"]

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def similarity_matrix(q: np.ndarray) -> np.ndarray:
    """The 2x3 affine matrix of similarity parameters ``q`` (4,)."""
    a, b, tx, ty = q
    return np.array([[a, -b, tx], [b, a, ty]])


def apply_similarity(q: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map ``points`` (..., n, 2) by the similarity ``q`` (4,)."""
    a, b, tx, ty = q
    x, y = points[..., 0], points[..., 1]
    return np.stack([a * x - b * y + tx, b * x + a * y + ty], axis=-1)


def invert_similarity(q: np.ndarray) -> np.ndarray:
    """Parameters (4,) of the inverse of ``q``."""
    a, b, tx, ty = q
    d = a * a + b * b
    ia, ib = a / d, -b / d
    return np.array([ia, ib, -(ia * tx - ib * ty), -(ib * tx + ia * ty)])


def compose_similarity(q2: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Parameters of ``q2 ∘ q1`` (apply ``q1`` first)."""
    a1, b1, x1, y1 = q1
    a2, b2, x2, y2 = q2
    return np.array([a2 * a1 - b2 * b1, a2 * b1 + b2 * a1,
                     a2 * x1 - b2 * y1 + x2, b2 * x1 + a2 * y1 + y2])


def fit_similarity(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares similarity taking ``src`` (n, 2) onto ``dst`` (n, 2).

    Returns
    -------
    q : ndarray, shape (4,)
        ``(a, b, tx, ty)`` minimising ``||apply_similarity(q, src) - dst||``.
    """
    ms, md = src.mean(0), dst.mean(0)
    s, d = src - ms, dst - md
    den = (s * s).sum()
    a = (s * d).sum() / den
    b = (s[:, 0] * d[:, 1] - s[:, 1] * d[:, 0]).sum() / den
    t = md - np.array([a * ms[0] - b * ms[1], b * ms[0] + a * ms[1]])
    return np.array([a, b, t[0], t[1]])


def generalised_procrustes(shapes: np.ndarray, max_iter: int = 100,
                           tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Generalised Procrustes alignment.

    Parameters
    ----------
    shapes : ndarray, shape (n_shapes, n_points, 2)

    Returns
    -------
    aligned : ndarray, shape (n_shapes, n_points, 2)
        Each shape similarity-aligned to the mean.
    mean : ndarray, shape (n_points, 2)
        Centred at the origin, with unit RMS distance of its points from the origin (so the
        alignment is independent of the input's overall position, rotation and scale, up to
        the rotation of the first shape, which fixes the frame).
    """
    shapes = np.asarray(shapes, dtype=np.float64)
    centred = shapes - shapes.mean(1, keepdims=True)
    mean = _normalise(centred[0])
    aligned = centred
    for _ in range(max_iter):
        aligned = np.stack([apply_similarity(fit_similarity(s, mean), s) for s in centred])
        new = aligned.mean(0)
        # Re-anchor the frame to the first estimate so the mean does not drift or shrink.
        new = _normalise(apply_similarity(fit_similarity(new, mean), new))
        done = np.abs(new - mean).max() < tol
        mean = new
        if done:
            break
    aligned = np.stack([apply_similarity(fit_similarity(s, mean), s) for s in centred])
    return aligned, mean


def _normalise(shape: np.ndarray) -> np.ndarray:
    c = shape - shape.mean(0)
    return c / np.sqrt((c * c).sum(1).mean())
