"""Principal component analysis with a variance-retained or component-count choice."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["PCA", "fit_pca", "fit_pca_rows"]


@dataclass(frozen=True)
class PCA:
    """A linear subspace ``x ≈ mean + components.T @ b``.

    Attributes
    ----------
    mean : ndarray, shape (n_features,)
    components : ndarray, shape (n_components, n_features)
        Orthonormal rows, in decreasing order of variance.
    variances : ndarray, shape (n_components,)
        The eigenvalues (variance of each score over the training set).
    total_variance : float
        Sum of all eigenvalues of the training data, kept or not.
    """

    mean: np.ndarray
    components: np.ndarray
    variances: np.ndarray
    total_variance: float

    @property
    def n_components(self) -> int:
        return len(self.variances)

    @property
    def variance_retained(self) -> float:
        return float(self.variances.sum() / self.total_variance) if self.total_variance else 1.0

    def project(self, x: np.ndarray) -> np.ndarray:
        """Scores (..., n_components) of samples ``x`` (..., n_features)."""
        return (x - self.mean) @ self.components.T

    def reconstruct(self, b: np.ndarray) -> np.ndarray:
        """Samples (..., n_features) from scores ``b`` (..., k), k <= n_components."""
        k = b.shape[-1]
        return self.mean + b @ self.components[:k]

    def truncated(self, k: int) -> PCA:
        """The same subspace keeping only the first ``k`` components."""
        return PCA(self.mean, self.components[:k], self.variances[:k], self.total_variance)


def fit_pca(X: np.ndarray, variance: float | None = 0.98, n_components: int | None = None,
            dtype=np.float64) -> PCA:
    """Fit a PCA to samples ``X`` (n_samples, n_features).

    Parameters
    ----------
    variance : float, optional
        Keep the fewest components whose variance sum reaches this share of the total.
    n_components : int, optional
        Keep exactly this many (capped at the rank); overrides ``variance``.

    Returns
    -------
    PCA
    """
    X = np.asarray(X, np.float64)
    n = len(X)
    if n < 2:
        raise ValueError(f"PCA needs at least 2 samples, got {n}")
    mean = X.mean(0)
    Xc = X - mean
    # Economy SVD of the thinner side: with n << d this is the Gram-matrix trick.
    if n < X.shape[1]:
        G = Xc @ Xc.T
        w, V = np.linalg.eigh(G)
        order = np.argsort(w)[::-1]
        w, V = np.clip(w[order], 0, None), V[:, order]
        keep = w > w[0] * 1e-12
        w, V = w[keep], V[:, keep]
        comps = (V.T @ Xc) / np.sqrt(w)[:, None]
        var = w / (n - 1)
    else:
        _, s, Vt = np.linalg.svd(Xc, full_matrices=False)
        var = s**2 / (n - 1)
        keep = var > (var[0] if len(var) else 0) * 1e-12
        comps, var = Vt[keep], var[keep]
    total = float(Xc.var(0, ddof=1).sum())
    if n_components is not None:
        k = min(int(n_components), len(var))
    elif variance is not None:
        k = int(np.searchsorted(np.cumsum(var) / total, variance - 1e-12) + 1)
        k = min(k, len(var))
    else:
        k = len(var)
    return PCA(mean.astype(dtype), comps[:k].astype(dtype), var[:k].astype(dtype), total)


def fit_pca_rows(X: np.ndarray, rows: np.ndarray | None = None, variance: float | None = 0.98,
                 n_components: int | None = None, dtype=np.float64, block: int = 256) -> PCA:
    """:func:`fit_pca` of ``X[rows]`` in bounded memory, for many wide samples.

    ``X`` (n, n_features) is read in float64 blocks of ``block`` rows and never copied
    whole: beside it the fit holds the (n, n) Gram matrix and a few blocks, where
    :func:`fit_pca` holds two float64 copies of the samples. The numbers agree with
    :func:`fit_pca`'s to float rounding (the products are summed in another order).

    Parameters
    ----------
    X : ndarray, shape (n_samples, n_features)
        Any float dtype (float32 textures stay float32).
    rows : ndarray of int, optional
        The samples to fit (default all).
    variance, n_components, dtype
        As :func:`fit_pca`.
    block : int
        Rows a block.

    Returns
    -------
    PCA
    """
    rows = np.arange(len(X)) if rows is None else np.asarray(rows, np.int64)
    n = len(rows)
    if n < 2:
        raise ValueError(f"PCA needs at least 2 samples, got {n}")
    if n >= X.shape[1]:
        return fit_pca(X[rows], variance, n_components, dtype)
    chunks = [rows[i:i + block] for i in range(0, n, block)]
    mean = np.zeros(X.shape[1])
    for c in chunks:
        mean += X[c].astype(np.float64).sum(0)
    mean /= n
    G = _gram(X, chunks, mean, block)
    w, V = np.linalg.eigh(G)
    del G
    order = np.argsort(w)[::-1]
    w, V = np.clip(w[order], 0, None), V[:, order]
    total = float(w.sum() / (n - 1))
    keep = w > w[0] * 1e-12
    w, V = w[keep], V[:, keep]
    var = w / (n - 1)
    if n_components is not None:
        k = min(int(n_components), len(var))
    elif variance is not None:
        k = min(int(np.searchsorted(np.cumsum(var) / total, variance - 1e-12) + 1), len(var))
    else:
        k = len(var)
    comps = np.zeros((k, X.shape[1]))
    for i, c in enumerate(chunks):
        comps += V[i * block:i * block + len(c), :k].T @ (X[c].astype(np.float64) - mean)
    comps /= np.sqrt(w[:k])[:, None]
    return PCA(mean.astype(dtype), comps.astype(dtype), var[:k].astype(dtype), total)


def _gram(X: np.ndarray, chunks: list[np.ndarray], mean: np.ndarray, block: int
          ) -> np.ndarray:
    """The (n, n) Gram matrix of the centred rows ``X[concatenated chunks]``, by blocks."""
    n = sum(len(c) for c in chunks)
    G = np.empty((n, n))
    for i, ci in enumerate(chunks):
        a = X[ci].astype(np.float64) - mean
        si = slice(i * block, i * block + len(ci))
        for j, cj in enumerate(chunks[:i + 1]):
            b = a if j == i else X[cj].astype(np.float64) - mean
            sj = slice(j * block, j * block + len(cj))
            G[si, sj] = a @ b.T
            G[sj, si] = G[si, sj].T
    return G
