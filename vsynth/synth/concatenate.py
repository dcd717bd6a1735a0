"""From selected units to a frame-rate trajectory: time warp, blend, concatenate, smooth."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.interpolate import make_smoothing_spline

from vsynth.codebook import Codebook, frame_times
from vsynth.synth.select import Selection

__all__ = ["concatenate_units", "smooth", "n_frames_for", "sentence_means", "pooled_mean"]


def n_frames_for(phones: Sequence[tuple[str, float, float]], fps: float) -> int:
    """Frames needed to cover the phones (at least 2)."""
    return max(2, int(np.ceil(phones[-1][2] * fps - 1e-6)))


def sentence_means(cb: Codebook, mode: str) -> np.ndarray:
    """Each codebook sentence's mean parameters in a mode (n_sentences, D), cached."""
    key = ("_means", mode)
    if key not in cb._traj:
        cb._traj[key] = np.stack([cb.frames(mode, s).astype(np.float64).mean(0)
                                  for s in range(cb.n_sentences)])
    return cb._traj[key]


def pooled_mean(cb: Codebook, mode: str, exclude=frozenset()) -> np.ndarray:
    """The frame-weighted mean of the sentences not in ``exclude`` (D,)."""
    keep = np.array([s not in exclude for s in range(cb.n_sentences)])
    if not keep.any():
        keep[:] = True
    w = np.diff(cb.offsets).astype(np.float64) * keep
    return (sentence_means(cb, mode) * w[:, None]).sum(0) / w.sum()


def concatenate_units(cb: Codebook, mode: str, phones: Sequence[tuple[str, float, float]],
                      selections: Sequence[Selection], fps: float, centre: bool = False,
                      exclude=frozenset()) -> np.ndarray:
    """Blend each phone's units over its frames and lay the phones end to end.

    Each target frame time ``t`` in phone ``[T0, T1)`` maps linearly into each selected
    unit ``[a, b]`` (``a + (t - T0) / (T1 - T0) · (b - a)``), i.e. the unit is time-warped
    to the target duration; the units' Hermite trajectories are read there and blended
    with the selection's weights.

    With ``centre``, each unit is read relative to its source sentence's mean and the
    result is offset by the pooled mean of the sentences not excluded: the per-take
    offsets of head pose and jaw outline that no phone predicts then do not jump at the
    joins between units from different sentences.

    Returns
    -------
    trajectory : ndarray, shape (n_frames, D)
    """
    n = n_frames_for(phones, fps)
    t = frame_times(n, fps)
    out = None
    for (_, T0, T1), sel in zip(phones, selections, strict=True):
        f = np.nonzero((t >= T0) & (t < T1))[0]
        if len(f) == 0:
            continue
        u = (t[f] - T0) / max(T1 - T0, 1e-9)
        acc = 0.0
        for unit, w in zip(sel.units, sel.weights, strict=True):
            a, b = cb.unit_start[unit], cb.unit_end[unit]
            s = cb.unit_sentence[unit]
            seg = cb.trajectory(mode, s)(a + u * (b - a))
            if centre:
                seg = seg - sentence_means(cb, mode)[s]
            acc = acc + w * seg
        if out is None:
            out = np.zeros((n, acc.shape[1]))
        out[f] = acc
    if out is None:
        raise ValueError("no target phone spans a frame")
    # Frames past the last phone (rounding) repeat the last synthesised frame.
    last = np.nonzero(t < phones[-1][2])[0][-1]
    out[last + 1:] = out[last]
    if centre:
        out += pooled_mean(cb, mode, exclude)
    return out


def smooth(trajectory: np.ndarray, lam: float) -> np.ndarray:
    """Fit a cubic smoothing spline through each parameter and sample it at the frames.

    ``lam`` is the roughness penalty with time in frames (0: no smoothing); it removes
    the steps where units from different sentences meet.
    """
    if lam <= 0 or len(trajectory) < 5:
        return trajectory
    x = np.arange(len(trajectory), dtype=np.float64)
    return make_smoothing_spline(x, trajectory, lam=lam)(x)
