"""How the rendered face responds to each parameter: the render Jacobian and image metric.

``J`` holds the luma change of the rendered face (grey levels, BT.601, over the pixels
the mean face covers) per unit change of each parameter, by central finite differences at
the model's mean face; the perturbed face is drawn over the mean face's own rendering, so
a moving outline changes pixels the way it does over a real background frame of the
speaker. ``G = J^T J / n_pixels`` is the image metric: ``e^T G e`` is the mean squared
luma change of a parameter error ``e``. The stream coding of the link
(:mod:`vsynth.codec.transform`) whitens it, but the codec must not import the model, so
it is measured here and passed in (:mod:`vsynth.pipelines.coding`).
"""

from __future__ import annotations

import numpy as np

from vsynth.model import FaceModel

__all__ = ["render_jacobian", "render_metric", "luma"]


_Y = np.array([0.114, 0.587, 0.299], np.float32)   # BT.601 luma weights of B, G, R


def luma(frames: np.ndarray) -> np.ndarray:
    """BT.601 luma (full range, float32) of BGR uint8 frames (..., H, W, 3)."""
    return np.asarray(frames, np.float32) @ _Y


def _default_steps(model: FaceModel) -> np.ndarray:
    """Finite-difference half-steps as fractions of the spreads (see render_jacobian)."""
    r = np.full(model.n_params, 0.5)
    L = model.layout
    r[L["pose"]] = 0.1
    r[L["shape"]] = 0.1
    return r


def render_jacobian(model: FaceModel, spread: np.ndarray,
                    rel_step: float | np.ndarray | None = None) -> np.ndarray:
    """Luma change of the rendered face per unit change of each parameter, per pixel.

    Parameters
    ----------
    model : FaceModel
    spread : ndarray, shape (n_params,)
        Parameter spreads (e.g. :func:`vsynth.codec.transform.model_spread`): the
        finite-difference steps are fractions of them.
    rel_step : float or ndarray, optional
        Finite-difference half-step as a fraction of each parameter's spread.  Default
        0.1 for pose and shape (about a pixel of motion: a step of several pixels
        smooths the image gradient and underestimates the effect of the sub-pixel
        errors quantisation makes, by up to 1.8x for translation) and 0.5 for the
        photometric and appearance parameters (the rendering is linear in them; a large
        step keeps the uint8 rounding of the rendering negligible).

    Returns
    -------
    J : ndarray of float32, shape (n_pixels, n_params)
        Over the pixels the mean face covers (grey levels per unit).

    Notes
    -----
    Central differences ``(I(p + h e_k) - I(p - h e_k)) / 2h`` at ``p`` = the mean face,
    ``h = rel_step_k * spread_k``; each perturbed face is rendered over the mean face's
    rendering (so an outline shift is measured against a face-like background, not
    black).  Deterministic for a given model.
    """
    std = np.asarray(spread, np.float64)
    rel = _default_steps(model) if rel_step is None else np.broadcast_to(
        np.asarray(rel_step, np.float64), std.shape)
    p0 = model.mean_params()
    size = tuple(model.settings.get("image_size", (288, 360)))
    base = model.render(p0, size=size)
    mask = model.frame.coverage(model.landmarks(p0), size)
    J = np.zeros((int(mask.sum()), model.n_params), np.float32)
    for k in range(model.n_params):
        h = rel[k] * std[k]
        ys = []
        for s in (1.0, -1.0):
            p = p0.copy()
            p[k] += s * h
            ys.append(luma(model.render(p, out=base.copy()))[mask])
        J[:, k] = (ys[0] - ys[1]) / (2.0 * h)
    return J


def render_metric(jacobian: np.ndarray) -> np.ndarray:
    """The image metric ``G = J^T J / n_pixels`` (n_params, n_params), float64, of a
    :func:`render_jacobian` (n_pixels, n_params).

    A parameter error ``e`` changes the face by about ``e^T G e`` of mean squared luma;
    ``sqrt(diag(G))`` is each parameter's RMS luma change per unit.
    """
    J = np.asarray(jacobian, np.float64)
    return J.T @ J / len(J)

