"""Dead-zone scalar quantisation and the rate model of a quantised Gaussian residual.

The quantiser maps a residual ``r`` to ``q = sign(r) * floor(|r| / step + offset)`` and back
to ``q * step``.  ``offset = 0.5`` is plain rounding; a smaller offset widens the zero bin
(the dead zone is ``|r| < (1 - offset) * step``), which removes tracking jitter and makes
zeros, the cheapest symbol, more frequent.  The error stays below ``(1 - offset) * step``.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

__all__ = ["quantise", "dequantise", "quantised_gaussian_pmf", "entropy_bits",
           "gaussian_rate"]


def quantise(residual: np.ndarray, steps: np.ndarray, offset: float) -> np.ndarray:
    """Quantise ``residual`` with per-parameter ``steps``.

    Parameters
    ----------
    residual : ndarray, shape (..., n_params)
    steps : ndarray, shape (n_params,)
        Positive step sizes.
    offset : float or ndarray broadcasting against ``residual``
        Rounding offset in ``(0, 0.5]``.

    Returns
    -------
    q : ndarray of int64, shape (..., n_params)
    """
    r = np.asarray(residual, dtype=np.float64)
    a = np.floor(np.abs(r) / steps + offset)
    return (np.sign(r) * a).astype(np.int64)


def dequantise(q: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Reconstruct residuals ``q * steps`` (float64, same shape as ``q``)."""
    return np.asarray(q, dtype=np.float64) * np.asarray(steps, dtype=np.float64)


def quantised_gaussian_pmf(std: np.ndarray, steps: np.ndarray, offset: float,
                           max_index: int = 64) -> np.ndarray:
    """Probabilities of ``|q| = 0, 1, ..., max_index`` for ``r ~ N(0, std**2)``.

    Parameters
    ----------
    std, steps : ndarray, shape (n_params,)
    offset : float
    max_index : int
        The last column holds the whole tail ``|q| >= max_index``.

    Returns
    -------
    pmf : ndarray, shape (n_params, max_index + 1)
        Rows sum to one; ``pmf[:, m]`` for ``m >= 1`` counts both signs.
    """
    std = np.maximum(np.asarray(std, dtype=np.float64), 1e-30)[:, None]
    steps = np.asarray(steps, dtype=np.float64)[:, None]
    m = np.arange(max_index + 1, dtype=np.float64)[None, :]
    lo = np.where(m == 0, 0.0, (m - offset) * steps)          # |r| >= lo
    # P(|r| >= t) = 2 * (1 - Phi(t / std))
    tail_lo = np.where(m == 0, 1.0, 2.0 * ndtr(-lo / std))
    hi = (m + 1 - offset) * steps
    tail_hi = 2.0 * ndtr(-hi / std)
    tail_hi[:, -1] = 0.0
    pmf = np.clip(tail_lo - tail_hi, 0.0, 1.0)
    return pmf / pmf.sum(axis=1, keepdims=True)


def entropy_bits(pmf: np.ndarray) -> np.ndarray:
    """Bits per symbol of ``q`` (magnitude pmf, plus one sign bit when nonzero).

    Parameters
    ----------
    pmf : ndarray, shape (n_params, n_bins)

    Returns
    -------
    bits : ndarray, shape (n_params,)
    """
    p = np.clip(pmf, 1e-300, 1.0)
    h = -(pmf * np.log2(p)).sum(axis=1)
    return h + (1.0 - pmf[:, 0])


def gaussian_rate(std: np.ndarray, steps: np.ndarray, offset: float) -> np.ndarray:
    """Entropy in bits of ``q`` for ``r ~ N(0, std**2)``, per parameter.

    Exact (a pmf wide enough for ``10 std``) up to ``std / step = 100``; beyond that the
    high-rate approximation ``log2(sqrt(2 pi e) std / step)``.

    Parameters
    ----------
    std, steps : ndarray, shape (n_params,)
    offset : float

    Returns
    -------
    bits : ndarray, shape (n_params,)
    """
    std = np.asarray(std, dtype=np.float64)
    steps = np.asarray(steps, dtype=np.float64)
    ratio = std / steps
    out = np.log2(np.sqrt(2 * np.pi * np.e) * np.maximum(ratio, 1e-300))
    small = ratio <= 100
    if np.any(small):
        mi = int(np.ceil(10 * ratio[small].max())) + 4
        out[small] = entropy_bits(quantised_gaussian_pmf(std[small], steps[small], offset, mi))
    return out
