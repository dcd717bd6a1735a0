"""From selected units to a frame-rate trajectory: time warp, blend, concatenate, smooth."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.interpolate import make_smoothing_spline

from vsynth.codebook import Codebook, frame_times
from vsynth.synth.select import Selection

__all__ = ["concatenate_units", "smooth", "n_frames_for"]


def n_frames_for(phones: Sequence[tuple[str, float, float]], fps: float) -> int:
    """Frames needed to cover the phones (at least 2)."""
    return max(2, int(np.ceil(phones[-1][2] * fps - 1e-6)))


def concatenate_units(cb: Codebook, mode: str, phones: Sequence[tuple[str, float, float]],
                      selections: Sequence[Selection], fps: float) -> np.ndarray:
    """Blend each phone's units over its frames and lay the phones end to end.

    Each target frame time ``t`` in phone ``[T0, T1)`` maps linearly into each selected
    unit ``[a, b]`` (``a + (t - T0) / (T1 - T0) · (b - a)``), i.e. the unit is time-warped
    to the target duration; the units' Hermite trajectories are read there and blended
    with the selection's weights.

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
            acc = acc + w * cb.trajectory(mode, cb.unit_sentence[unit])(a + u * (b - a))
        if out is None:
            out = np.zeros((n, acc.shape[1]))
        out[f] = acc
    if out is None:
        raise ValueError("no target phone spans a frame")
    # Frames past the last phone (rounding) repeat the last synthesised frame.
    last = np.nonzero(t < phones[-1][2])[0][-1]
    out[last + 1:] = out[last]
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
