"""The point distribution model: ``x ≈ x̄ + Ps bs``, with pose held apart from ``bs``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsynth.geometry import (
    apply_similarity,
    fit_similarity,
    generalised_procrustes,
    invert_similarity,
)
from vsynth.model.pca import PCA, fit_pca

__all__ = ["ShapeModel", "fit_shape_model"]


@dataclass(frozen=True)
class ShapeModel:
    """A PDM in a model frame (sized like the training faces, or as the model chose).

    Image landmarks are ``apply_similarity(pose, instance(bs))`` with ``pose = (a, b, tx, ty)``.

    Attributes
    ----------
    pca : PCA
        Over flattened model-frame shapes ``[x0, y0, x1, y1, ...]`` (2 n_points features).
    """

    pca: PCA

    @property
    def n_points(self) -> int:
        return len(self.pca.mean) // 2

    @property
    def n_params(self) -> int:
        return self.pca.n_components

    @property
    def mean(self) -> np.ndarray:
        """Mean shape (n_points, 2) in the model frame."""
        return self.pca.mean.reshape(-1, 2)

    def translated(self, offset: np.ndarray) -> ShapeModel:
        """The same model with its mean shape moved by ``offset`` (2,)."""
        p = self.pca
        mean = p.mean + np.tile(np.asarray(offset, np.float64), self.n_points)
        return ShapeModel(PCA(mean, p.components, p.variances, p.total_variance))

    def scaled(self, factor: float) -> ShapeModel:
        """The same model drawn ``factor`` times larger (parameters scale with it)."""
        p = self.pca
        return ShapeModel(PCA(p.mean * factor, p.components, p.variances * factor ** 2,
                              p.total_variance * factor ** 2))

    def instance(self, bs: np.ndarray) -> np.ndarray:
        """Model-frame shape(s) (..., n_points, 2) from parameters ``bs`` (..., k)."""
        bs = np.asarray(bs, np.float64)
        return self.pca.reconstruct(bs).reshape(*bs.shape[:-1], -1, 2)

    def to_image(self, bs: np.ndarray, pose: np.ndarray) -> np.ndarray:
        """Image landmarks (n_points, 2) from shape parameters (k,) and pose (4,)."""
        return apply_similarity(pose, self.instance(bs))

    def project(self, points: np.ndarray, n_iter: int = 3) -> tuple[np.ndarray, np.ndarray]:
        """Pose and parameters of image landmarks.

        Parameters
        ----------
        points : ndarray, shape (n_points, 2)

        Returns
        -------
        bs : ndarray, shape (n_params,)
        pose : ndarray, shape (4,)
            Similarity from the model frame to the image.
        """
        points = np.asarray(points, np.float64)
        bs = np.zeros(self.n_params)
        for _ in range(n_iter):
            pose = fit_similarity(self.instance(bs), points)
            local = apply_similarity(invert_similarity(pose), points)
            bs = self.pca.project(local.ravel())
        return bs, fit_similarity(self.instance(bs), points)


def fit_shape_model(shapes: np.ndarray, variance: float = 0.98,
                    n_components: int | None = None) -> ShapeModel:
    """Build a PDM from training landmarks.

    Parameters
    ----------
    shapes : ndarray, shape (n_shapes, n_points, 2)
        Image landmarks.
    variance, n_components
        See :func:`vsynth.model.pca.fit_pca`.
    """
    shapes = np.asarray(shapes, np.float64)
    aligned, mean = generalised_procrustes(shapes)
    c = shapes - shapes.mean(1, keepdims=True)
    size = float(np.sqrt((c * c).sum(2).mean()))  # mean RMS radius of the training faces
    aligned = aligned * size
    # Tangent-space-free PCA on the aligned shapes, re-aligned to the sized mean.
    mean = mean * size
    aligned = np.stack([apply_similarity(fit_similarity(s, mean), s) for s in aligned])
    return ShapeModel(fit_pca(aligned.reshape(len(shapes), -1), variance, n_components))
