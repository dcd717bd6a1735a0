"""Measured render sensitivity of each parameter, and the codec table built from it.

The codec (:mod:`vsynth.codec`) allocates quantiser steps ``step_k = D / w_k`` from
perceptual weights ``w_k`` but must not import the model, so the weights are measured
here: ``w_k`` is the RMS change of the rendered face (grey levels, BT.601 luma, over the
pixels the mean face covers) per unit change of parameter ``k``, by central finite
differences at the model's mean face.  The perturbed face is drawn over the mean face's
own rendering, so a moving outline changes pixels the way it does over a real
background frame of the speaker.

:mod:`vsynth.evaluate.stream.coding` fits the stream coding
(:mod:`vsynth.codec.transform`) from the metric.
"""

from __future__ import annotations

import numpy as np

from vsynth.codec.transform import PHOTO_STD, POSE_STD, model_spread
from vsynth.model import FaceModel

__all__ = ["render_sensitivity", "render_jacobian", "render_metric", "luma", "default_spread",
           "track_spread", "POSE_STD", "PHOTO_STD"]


_Y = np.array([0.114, 0.587, 0.299], np.float32)   # BT.601 luma weights of B, G, R


def luma(frames: np.ndarray) -> np.ndarray:
    """BT.601 luma (full range, float32) of BGR uint8 frames (..., H, W, 3)."""
    return np.asarray(frames, np.float32) @ _Y


def default_spread(model: FaceModel) -> np.ndarray:
    """Parameter spreads from the model alone: PCA standard deviations, fixed pose spreads.

    Returns
    -------
    std : ndarray of float64, shape (n_params,)
    """
    return model_spread(model)


def _default_steps(model: FaceModel) -> np.ndarray:
    """Finite-difference half-steps as fractions of the spreads (see render_jacobian)."""
    r = np.full(model.n_params, 0.5)
    L = model.layout
    r[L["pose"]] = 0.1
    r[L["shape"]] = 0.1
    return r


def render_jacobian(model: FaceModel, rel_step: float | np.ndarray | None = None,
                    spread: np.ndarray | None = None) -> np.ndarray:
    """Luma change of the rendered face per unit change of each parameter, per pixel.

    Parameters
    ----------
    model : FaceModel
    rel_step : float or ndarray, optional
        Finite-difference half-step as a fraction of each parameter's spread.  Default
        0.1 for pose and shape (about a pixel of motion: a step of several pixels
        smooths the image gradient and underestimates the effect of the sub-pixel
        errors quantisation makes, by up to 1.8x for translation) and 0.5 for the
        photometric and appearance parameters (the rendering is linear in them; a large
        step keeps the uint8 rounding of the rendering negligible).
    spread : ndarray, shape (n_params,), optional
        Parameter spreads (default :func:`default_spread`).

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
    std = default_spread(model) if spread is None else np.asarray(spread, np.float64)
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


def render_metric(model: FaceModel, jacobian: np.ndarray | None = None) -> np.ndarray:
    """The image metric ``G = J^T J / n_pixels`` (n_params, n_params), float64.

    A parameter error ``e`` changes the face by about ``e^T G e`` of mean squared luma;
    ``sqrt(diag(G))`` is :func:`render_sensitivity`.
    """
    J = render_jacobian(model) if jacobian is None else np.asarray(jacobian)
    J = J.astype(np.float64)
    return J.T @ J / len(J)


def render_sensitivity(model: FaceModel, rel_step: float | np.ndarray | None = None,
                       spread: np.ndarray | None = None) -> np.ndarray:
    """RMS luma change of the rendered face per unit change of each parameter.

    Returns
    -------
    w : ndarray of float64, shape (n_params,)
        Grey levels per unit of the parameter, over the pixels the mean face covers
        (the root mean square of :func:`render_jacobian`'s columns).
    """
    J = render_jacobian(model, rel_step, spread).astype(np.float64)
    return np.sqrt(np.mean(J ** 2, axis=0))


def track_spread(model: FaceModel, tracks: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Spreads measured on tracks: about the mean face, and of frame-to-frame differences.

    Parameters
    ----------
    model : FaceModel
    tracks : list of ndarray, each (n_frames, n_params)

    Returns
    -------
    param_std : ndarray, shape (n_params,)
        RMS deviation from ``model.mean_params()``; shape and appearance parameters keep
        at least their PCA standard deviation, pose and photometric at least the fixed
        spreads (so the clip range covers other sessions).
    delta_std : ndarray, shape (n_params,)
        RMS of frame-to-frame differences.
    """
    x = np.concatenate([np.asarray(t, np.float64) for t in tracks])
    d = np.concatenate([np.diff(np.asarray(t, np.float64), axis=0) for t in tracks])
    m = model.mean_params().astype(np.float64)
    rms = np.sqrt(np.mean((x - m) ** 2, axis=0))
    param_std = np.maximum(rms, default_spread(model))
    delta_std = np.maximum(np.sqrt(np.mean(d ** 2, axis=0)), 1e-6 * param_std)
    return param_std, delta_std
