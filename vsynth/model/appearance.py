"""The shape-free appearance model: ``a ≈ ā + Pa ba`` over the reference frame's RGB pixels.

Each training texture is photometrically normalised before the PCA: ``g = α gₙ + β`` with
``β`` its mean and ``α`` its standard deviation over the mask. ``(α, β)`` travel with the
other parameters (the "photometric pose"), so lighting changes do not spend appearance
components, and rendering restores the measured brightness and contrast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsynth.geometry import ReferenceFrame
from vsynth.model.pca import PCA, fit_pca

__all__ = ["AppearanceModel", "fit_appearance_model", "normalise_texture"]


def normalise_texture(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split textures (..., n_features) into normalised textures and ``(α, β)`` (..., 2)."""
    g = np.asarray(g, np.float64)
    beta = g.mean(-1, keepdims=True)
    alpha = g.std(-1, keepdims=True)
    alpha = np.where(alpha < 1e-6, 1.0, alpha)
    return (g - beta) / alpha, np.concatenate([alpha, beta], -1)


@dataclass(frozen=True)
class AppearanceModel:
    """PCA of normalised shape-free textures.

    Attributes
    ----------
    frame : ReferenceFrame
        Where textures live: ``frame.n_pixels`` pixels, ``channels`` each.
    pca : PCA
        Over flattened normalised textures (n_pixels * channels features).
    channels : int
    """

    frame: ReferenceFrame
    pca: PCA
    channels: int = 3

    @property
    def n_params(self) -> int:
        return self.pca.n_components

    def texture(self, ba: np.ndarray, photometric: np.ndarray) -> np.ndarray:
        """Pixel values (n_pixels, channels), float32, from ``ba`` (k,) and ``(α, β)`` (2,)."""
        g = self.pca.reconstruct(np.asarray(ba, self.pca.mean.dtype))
        return (photometric[0] * g + photometric[1]).astype(np.float32).reshape(
            -1, self.channels)

    def project(self, texture: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(ba, photometric)`` of a sampled texture (n_pixels, channels)."""
        gn, photo = normalise_texture(texture.reshape(-1))
        return self.pca.project(gn.astype(self.pca.mean.dtype)), photo


def fit_appearance_model(frame: ReferenceFrame, textures: np.ndarray, variance: float = 0.98,
                         n_components: int | None = None) -> AppearanceModel:
    """Build the appearance model from textures (n_samples, n_pixels, channels)."""
    textures = np.asarray(textures)
    gn, _ = normalise_texture(textures.reshape(len(textures), -1))
    pca = fit_pca(gn, variance, n_components, dtype=np.float32)
    return AppearanceModel(frame, pca, textures.shape[2])
