"""The bundle's coding order and the predictors fitted for it on training tracks.

A bundle of ``M`` delta frames is coded out of order (B-frames inside the bundle, so no
latency beyond the bundle's own): its last frame, the *anchor*, first, predicted ``M``
frames ahead from the decoded history; then the others by recursive bisection
(:func:`bundle_order`), each predicted from the decoded frames around it.

Two predictors are fitted by least squares on training tracks (codec coordinates ``z``,
whitened: squared error is image MSE), both stored in the codec table:

``anchor``  per horizon ``h = 1..MAX_FIT_BUNDLE`` a matrix ``A_h`` (``2 n`` x ``n``):
            ``z_{t+h} ~ z_t + [d_t, d_{t-1}] @ A_h``, ``d`` the decoded frame differences
            (:func:`fit_anchor`)
``interp``  per ``(M, frame)`` weights over the positions decoded before that frame
            (the two frames before the bundle, ``-2`` and ``-1``, and the bundle's frames
            already coded), shared by all coordinates, relative to the left reference
            ``a``: ``z_f ~ z_a + sum_p w_p (z_p - z_a)`` (:func:`fit_interp`)

Without fitted weights the interpolator is the straight line between the two neighbours
(:func:`linear_interp`), which the same array form expresses.

This module depends on numpy only.
"""

from __future__ import annotations

from functools import cache

import numpy as np

__all__ = ["MAX_FIT_BUNDLE", "ANCHOR_LAGS", "N_LEVELS", "bundle_order", "linear_interp",
           "default_interp", "fit_anchor", "fit_interp", "anchor_design"]

#: Bundle lengths (delta frames) with fitted predictors; longer ones fall back to the
#: momentum extrapolation (anchor) and straight lines (interpolators).
MAX_FIT_BUNDLE = 6
#: Decoded frame differences the anchor predictor regresses on.
ANCHOR_LAGS = 2
#: Coding levels: 0 the anchor, 1 the first bisection, 2 the rest.
N_LEVELS = 3


@cache
def bundle_order(m: int) -> tuple[tuple[int, int, int | None, int], ...]:
    """The coding order of ``m`` delta frames.

    Parameters
    ----------
    m : int
        Delta frames in the bundle (``>= 1``), numbered ``0 .. m-1``; ``-1`` is the frame
        before them (the reference).

    Returns
    -------
    tuple of (frame, left, right, level)
        The anchor ``(m - 1, -1, None, 0)`` first, then each bisection midpoint with the
        decoded neighbours it lies between; levels above 2 are coded as level 2.
        For ``m = 6``: frames 5, 2, 0, 1, 3, 4.
    """
    out = [(m - 1, -1, None, 0)]

    def split(a: int, b: int, lev: int) -> None:
        if b - a <= 1:
            return
        mid = (a + b) // 2
        out.append((mid, a, b, min(lev, N_LEVELS - 1)))
        split(a, mid, lev + 1)
        split(mid, b, lev + 1)

    split(-1, m - 1, 1)
    return tuple(out)


def linear_interp(m: int, frame: int, left: int, right: int) -> np.ndarray:
    """Straight-line weights in the :func:`fit_interp` form.

    Returns
    -------
    w : ndarray of float64, shape (m + 2,)
        Weight of positions ``-2 .. m-1`` (index ``p + 2``) relative to ``left``.
    """
    w = np.zeros(m + 2)
    w[right + 2] = (frame - left) / (right - left)
    return w


def anchor_design(z: np.ndarray, h: int, recon: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Regressors and targets of the ``h``-ahead anchor predictor on one track.

    Parameters
    ----------
    z : ndarray, shape (n_frames, n)
        The track (codec coordinates).
    h : int
        Horizon in frames.
    recon : ndarray, shape (n_frames, n), optional
        What a decoder has instead of ``z`` (regressors and the base come from it).

    Returns
    -------
    X : ndarray, shape (n_rows, ANCHOR_LAGS * n)
        ``[d_t, d_{t-1}]``.
    Y : ndarray, shape (n_rows, n)
        ``z_{t+h} - r_t``.
    """
    r = z if recon is None else recon
    p = ANCHOR_LAGS
    d = np.diff(r, axis=0)                  # d[t - 1] = r_t - r_{t-1}
    ts = np.arange(p, len(z) - h)
    if ts.size == 0:
        return np.zeros((0, p * z.shape[1])), np.zeros((0, z.shape[1]))
    X = np.concatenate([d[ts - 1 - j] for j in range(p)], axis=1)
    return X, z[ts + h] - r[ts]


def fit_anchor(tracks: list[np.ndarray], horizons: int = MAX_FIT_BUNDLE,
               ridge: float = 1e-3) -> np.ndarray:
    """Least-squares anchor predictors ``A_h`` for ``h = 1 .. horizons``.

    Parameters
    ----------
    tracks : list of ndarray, each (n_frames, n)
        Training tracks in codec coordinates.
    horizons : int
    ridge : float
        Tikhonov term, relative to the mean diagonal of the normal matrix (a coordinate
        that never moves still gets a solvable system).

    Returns
    -------
    A : ndarray of float16, shape (horizons, ANCHOR_LAGS * n, n)
        float16 is enough: a relative error of 1e-3 in the prediction is far below a step.
    """
    n = tracks[0].shape[1]
    k = ANCHOR_LAGS * n
    out = np.zeros((horizons, k, n))
    for h in range(1, horizons + 1):
        g, rhs = np.zeros((k, k)), np.zeros((k, n))
        for z in tracks:
            X, Y = anchor_design(np.asarray(z, np.float64), h)
            g += X.T @ X
            rhs += X.T @ Y
        g += (ridge * np.trace(g) / k + 1e-12) * np.eye(k)
        out[h - 1] = np.linalg.solve(g, rhs)
    return out.astype(np.float16)


def _interp_normal(tracks, m: int, frame: int, left: int, refs: list[int]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Normal equations of one interpolator, accumulated track by track (the design
    matrix of every track at once would not fit in memory)."""
    g, rhs = np.zeros((len(refs), len(refs))), np.zeros(len(refs))
    for z in tracks:
        z = np.asarray(z, np.float64)
        t0 = np.arange(2, len(z) - m + 1)
        if t0.size == 0:
            continue
        za = z[t0 + left]
        X = np.stack([z[t0 + p] - za for p in refs], axis=-1)     # (S, n, R)
        Y = z[t0 + frame] - za
        Xs = X.reshape(-1, len(refs))
        g += Xs.T @ Xs
        rhs += Xs.T @ Y.reshape(-1)
    return g, rhs


def fit_interp(tracks: list[np.ndarray], ridge: float = 1e-6) -> np.ndarray:
    """Least-squares interpolators of every bundle length ``2 .. MAX_FIT_BUNDLE``.

    Parameters
    ----------
    tracks : list of ndarray, each (n_frames, n)
        Training tracks in codec coordinates.
    ridge : float
        Relative to the trace of the normal matrix.

    Returns
    -------
    w : ndarray of float32, shape (MAX_FIT_BUNDLE + 1, MAX_FIT_BUNDLE, MAX_FIT_BUNDLE + 2)
        ``w[m, f, p + 2]``: weight of position ``p`` for frame ``f`` of an ``m``-frame
        bundle (zero where unused; rows of ``m < 2`` and anchors stay linear/zero).
    """
    w = default_interp()
    for m in range(2, MAX_FIT_BUNDLE + 1):
        done: list[int] = []
        for f, a, b, _lev in bundle_order(m):
            if b is not None:
                refs = [p for p in [-2, -1] + done if p != a]
                g, rhs = _interp_normal(tracks, m, f, a, refs)
                if g.trace() > 0:
                    sol = np.linalg.solve(g + ridge * np.trace(g) * np.eye(len(refs)), rhs)
                    w[m, f, :] = 0.0
                    w[m, f, np.asarray(refs) + 2] = sol
            done.append(f)
    return w


def default_interp() -> np.ndarray:
    """Straight-line interpolators in :func:`fit_interp`'s array form (float32)."""
    w = np.zeros((MAX_FIT_BUNDLE + 1, MAX_FIT_BUNDLE, MAX_FIT_BUNDLE + 2), np.float32)
    for m in range(2, MAX_FIT_BUNDLE + 1):
        for f, a, b, _lev in bundle_order(m):
            if b is not None:
                w[m, f, :m + 2] = linear_interp(m, f, a, b)
    return w
