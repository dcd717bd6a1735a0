"""The shape-free appearance model: ``a ≈ ā + Pa ba`` over the reference frame's RGB pixels.

Each training texture is photometrically normalised before the PCA: ``g = α gₙ + β`` with
``β`` its mean and ``α`` its standard deviation over the mask. ``(α, β)`` travel with the
other parameters (the "photometric pose"), so lighting changes do not spend appearance
components, and rendering restores the measured brightness and contrast.

A PCA of a few dozen components keeps what faces share and drops what makes one frame
look like video: the sheen of the lips, the edges of the teeth, the camera's grain. A
:class:`DetailBank` puts that back when a face is drawn, at no cost on the wire: it holds,
for real training frames, what the PCA missed around the mouth (their luma residuals), and
a texture with appearance ``ba`` gets the mean residual of the ``k`` frames whose
appearance is nearest (as sample-based talking heads such as Video Rewrite stay sharp).
Fitting and projection never see it: it is part of drawing, not of the model's subspace.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsynth.geometry import ReferenceFrame
from vsynth.model.pca import PCA, fit_pca

__all__ = ["AppearanceModel", "DetailBank", "fit_appearance_model", "normalise_texture"]


def normalise_texture(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split textures (..., n_features) into normalised textures and ``(α, β)`` (..., 2)."""
    g = np.asarray(g, np.float64)
    beta = g.mean(-1, keepdims=True)
    alpha = g.std(-1, keepdims=True)
    alpha = np.where(alpha < 1e-6, 1.0, alpha)
    return (g - beta) / alpha, np.concatenate([alpha, beta], -1)


@dataclass(frozen=True)
class DetailBank:
    """Texture detail of real frames, chosen by appearance (see the module docstring).

    Attributes
    ----------
    keys : ndarray, shape (n_exemplars, n_key), float32
        The first ``n_key`` appearance parameters of each exemplar frame.
    residuals : ndarray, shape (n_exemplars, n_region), int8
        Each exemplar's luma residual (normalised texture minus its PCA reconstruction) at
        the region's pixels, in units of ``scale``.
    scale : float
    region : ndarray, shape (n_region,), int
        Indices of the reference-frame pixels that get detail.
    weights : ndarray, shape (n_region,), float32
        Opacity of the detail per region pixel (feathered to 0 at the region's edge).
    k : int
        Exemplars averaged per texture.
    """

    keys: np.ndarray
    residuals: np.ndarray
    scale: float
    region: np.ndarray
    weights: np.ndarray
    k: int

    def detail(self, ba: np.ndarray) -> np.ndarray:
        """Luma detail (n_region,) float32, in normalised texture units, for ``ba`` (>= n_key,)."""
        q = np.asarray(ba, np.float32)[: self.keys.shape[1]]
        d2 = ((self.keys - q) ** 2).sum(1)
        k = min(self.k, len(d2))
        near = np.argpartition(d2, k - 1)[:k] if k < len(d2) else np.arange(len(d2))
        r = self.residuals[near].astype(np.float32).mean(0)
        return r * (self.scale * self.weights)

    def details(self, ba: np.ndarray) -> np.ndarray:
        """:meth:`detail` of each row of ``ba`` (n, >= n_key): (n, n_region) float32, the
        same numbers."""
        q = np.asarray(ba, np.float32)[:, : self.keys.shape[1]]
        d2 = ((self.keys[None] - q[:, None]) ** 2).sum(2)
        n = d2.shape[1]
        k = min(self.k, n)
        near = (np.argpartition(d2, k - 1, axis=1)[:, :k] if k < n
                else np.broadcast_to(np.arange(n), d2.shape))
        r = self.residuals[near].astype(np.float32).mean(1)
        return r * (self.scale * self.weights)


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
    detail : DetailBank, optional
        Exemplar detail added when textures are drawn.
    """

    frame: ReferenceFrame
    pca: PCA
    channels: int = 3
    detail: DetailBank | None = None

    @property
    def n_params(self) -> int:
        return self.pca.n_components

    def texture(self, ba: np.ndarray, photometric: np.ndarray, detail: bool = True
                ) -> np.ndarray:
        """Pixel values (n_pixels, channels), float32, from ``ba`` (k,) and ``(α, β)`` (2,).

        ``detail=False`` leaves out the :class:`DetailBank`'s exemplar detail.
        """
        g = self.pca.reconstruct(np.asarray(ba, self.pca.mean.dtype)).astype(np.float32)
        g = g.reshape(-1, self.channels)
        if detail and self.detail is not None:
            g[self.detail.region] += self.detail.detail(ba)[:, None]
        return (photometric[0] * g + photometric[1]).astype(np.float32, copy=False)

    def textures(self, ba: np.ndarray, photometric: np.ndarray, detail: bool = True
                 ) -> np.ndarray:
        """:meth:`texture` of ``n`` frames at once: (n, n_pixels, channels) float32 from
        ``ba`` (n, k) and ``photometric`` (n, 2).

        The reconstruction is one matrix product for all frames rather than one a frame
        (a fraction of the CPU, and far less again where idle BLAS threads spin between
        small products), so a texture may differ from :meth:`texture`'s by float rounding
        (1e-6 of a normalised grey level); everything else is the same arithmetic.
        """
        ba = np.asarray(ba)
        g = self.pca.reconstruct(np.asarray(ba, self.pca.mean.dtype)).astype(np.float32)
        g = g.reshape(len(ba), -1, self.channels)
        if detail and self.detail is not None:
            g[:, self.detail.region] += self.detail.details(ba)[:, :, None]
        photometric = np.asarray(photometric)
        return (photometric[:, 0, None, None] * g + photometric[:, 1, None, None]).astype(
            np.float32, copy=False)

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
