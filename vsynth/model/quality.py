"""How well a model reconstructs faces with known landmarks (PSNR, shape-free and in-image)."""

from __future__ import annotations

import cv2
import numpy as np

from vsynth.model.appearance import normalise_texture
from vsynth.model.face import FaceModel

__all__ = ["psnr", "texture_psnr", "image_psnr"]


def psnr(a: np.ndarray, b: np.ndarray, peak: float = 255.0) -> float:
    """Peak signal-to-noise ratio in dB between two arrays of the same shape."""
    mse = float(np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(peak * peak / mse)


def texture_psnr(model: FaceModel, images, shapes, n_components: int | None = None
                 ) -> np.ndarray:
    """Shape-free PSNR (dB) per image of the texture reconstructed from its projection.

    Parameters
    ----------
    images : sequence of (H, W, 3) uint8
    shapes : ndarray, shape (n, n_points, 2)
        Landmarks of each image.
    n_components : int, optional
        Appearance components used (default all; 0 gives the mean texture alone).

    Returns
    -------
    psnr : ndarray, shape (n,)
    """
    pca = model.appearance.pca
    k = pca.n_components if n_components is None else n_components
    out = []
    for im, s in zip(images, shapes, strict=True):
        tex = model.frame.sample(im, s).reshape(-1)
        gn, (alpha, beta) = normalise_texture(tex)
        b = pca.project(gn.astype(pca.mean.dtype))[:k]
        out.append(psnr(np.clip(alpha * pca.reconstruct(b) + beta, 0, 255), tex))
    return np.array(out)


def image_psnr(model: FaceModel, images, shapes) -> np.ndarray:
    """PSNR (dB) inside the face outline of each image re-rendered from its projection.

    The face is projected with :meth:`FaceModel.project` (shape and appearance fitted to
    the known landmarks) and drawn back into the image; the comparison covers the convex
    hull of the landmarks.
    """
    out = []
    for im, s in zip(images, shapes, strict=True):
        rendered = model.render(model.project(im, s), out=im.copy())
        hull = np.zeros(im.shape[:2], np.uint8)
        cv2.fillConvexPoly(hull, cv2.convexHull(np.round(s).astype(np.int32)), 1)
        m = hull.astype(bool)
        out.append(psnr(rendered[m], im[m]))
    return np.array(out)
