"""The combined shape-and-appearance model, ``b = [Ws bs; ba] ≈ Q c`` (eq. 1 of the paper).

``Ws = r I`` with ``r² = Σλa / Σλs`` (Cootes), which puts a unit of shape parameter on the
same footing as a unit of (normalised) texture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsynth.model.pca import PCA, fit_pca

__all__ = ["CombinedModel", "fit_combined_model"]


@dataclass(frozen=True)
class CombinedModel:
    """Attributes: ``pca`` over ``[r bs, ba]``; ``r``; ``n_shape`` (length of ``bs``)."""

    pca: PCA
    r: float
    n_shape: int

    @property
    def n_params(self) -> int:
        return self.pca.n_components

    def from_separate(self, bs: np.ndarray, ba: np.ndarray) -> np.ndarray:
        """``c`` (..., n_params) from ``bs`` (..., ns) and ``ba`` (..., na)."""
        b = np.concatenate([self.r * np.asarray(bs, np.float64), np.asarray(ba, np.float64)],
                           -1)
        return self.pca.project(b)

    def to_separate(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(bs, ba)`` from ``c`` (eq. 1: ``bs = Ws⁻¹ Qs c``, ``ba = Qa c``)."""
        b = self.pca.reconstruct(np.asarray(c, np.float64))
        return b[..., : self.n_shape] / self.r, b[..., self.n_shape:]


def fit_combined_model(bs: np.ndarray, ba: np.ndarray, shape_variances: np.ndarray,
                       app_variances: np.ndarray, variance: float = 0.98,
                       n_components: int | None = None) -> CombinedModel:
    """Build the combined model from training scores ``bs`` (n, ns), ``ba`` (n, na)."""
    r = float(np.sqrt(np.sum(app_variances) / np.sum(shape_variances)))
    b = np.concatenate([r * bs, ba], 1)
    return CombinedModel(fit_pca(b, variance, n_components), r, bs.shape[1])
