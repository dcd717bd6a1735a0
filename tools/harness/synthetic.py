"""Synthetic parameter trajectories for tests and rate measurements (no model needed)."""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

__all__ = ["smooth_trajectory"]


def smooth_trajectory(param_std: np.ndarray, n_frames: int, rho: float = 0.95,
                      order: int = 1, seed: int = 0) -> np.ndarray:
    """A stationary Gaussian trajectory scaled by ``param_std``.

    ``order = 1``: AR(1), ``x_t = rho x_{t-1} + sqrt(1 - rho^2) sigma e_t`` (lag-1
    correlation ``rho``).  ``order = 2``: the AR(1) filter applied twice (smoother, like
    real face tracks at 25 fps, lag-1 correlation about ``1 - (1 - rho)^2 / (1 + rho^2)``),
    renormalised to unit variance before scaling.

    Parameters
    ----------
    param_std : ndarray, shape (n_params,)
    n_frames : int
    rho : float
        Pole of the AR(1) filter, in [0, 1).
    order : {1, 2}
    seed : int

    Returns
    -------
    x : ndarray of float32, shape (n_frames, n_params)
    """
    std = np.asarray(param_std, dtype=np.float64)
    rng = np.random.default_rng(seed)
    warm = int(10 / max(1e-3, 1 - rho))
    y = rng.standard_normal((n_frames + warm, std.size))
    for _ in range(order):
        y = lfilter([1.0], [1.0, -rho], y, axis=0)
    y = y[warm:]
    # Normalise by the theoretical std (not the sample's) so runs are comparable.
    if order == 1:
        y = y * np.sqrt(1 - rho ** 2)
    else:
        y = y * np.sqrt((1 - rho ** 2) ** 3 / (1 + rho ** 2))
    return (y * std).astype(np.float32)
