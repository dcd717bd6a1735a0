"""From selected units to a frame-rate trajectory: time warp, blend, concatenate, smooth."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vsynth.codebook import Codebook, frame_times
from vsynth.synth.options import SynthesisOptions
from vsynth.synth.select import Selection

__all__ = ["concatenate_units", "smooth", "n_frames_for", "sentence_means", "pooled_mean",
           "pose_features", "pose_mean"]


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


def pose_features(pose: np.ndarray) -> np.ndarray:
    """Head-pose features ``(log scale, rotation, tx / scale, ty / scale)`` of poses (..., 4)."""
    pose = np.asarray(pose, np.float64)
    a, b, tx, ty = (pose[..., i] for i in range(4))
    s = np.maximum(np.hypot(a, b), 1e-9)
    return np.stack([np.log(s), np.arctan2(b, a), tx / s, ty / s], -1)


def pose_mean(cb: Codebook, mode: str, pose: np.ndarray, exclude=frozenset(),
              ridge: float = 1e-3) -> np.ndarray:
    """The sentence mean a head at ``pose`` (4,) is expected to have (D,).

    A take's head position and size in the image go with offsets of the non-speech
    components (head turn and tilt leak into the shape parameters): a linear least-squares
    map (ridge ``ridge`` relative to the features' variance) from each codebook sentence's
    mean pose features to its mean parameters, over the sentences not in ``exclude``.
    """
    key = ("_posefeat",)
    if key not in cb._traj:
        cb._traj[key] = np.stack([pose_features(cb.params[cb.offsets[i]:cb.offsets[i + 1], :4]
                                                ).mean(0) for i in range(cb.n_sentences)])
    F = cb._traj[key]
    keep = np.array([s not in exclude for s in range(cb.n_sentences)])
    if keep.sum() < 6:  # too few takes for a map
        return pooled_mean(cb, mode, exclude)
    Y = sentence_means(cb, mode)[keep]
    mu, sd = F[keep].mean(0), F[keep].std(0) + 1e-12
    X = (F[keep] - mu) / sd
    ym = Y.mean(0)
    coef = np.linalg.solve(X.T @ X + ridge * len(X) * np.eye(X.shape[1]), X.T @ (Y - ym))
    return ym + ((pose_features(pose) - mu) / sd) @ coef


def concatenate_units(cb: Codebook, phones: Sequence[tuple[str, float, float]],
                      selections: Sequence[Selection], fps: float, options: SynthesisOptions,
                      exclude=frozenset(), offset: np.ndarray | None = None) -> np.ndarray:
    """Blend each phone's units over its frames and lay the phones end to end, at ``fps``
    frames a second, in the driving mode, centring and cross-fade of ``options`` (its
    ``mode`` a codebook mode, see :data:`vsynth.codebook.MODES`).

    Each target frame time ``t`` in phone ``[T0, T1)`` maps linearly into each selected
    unit ``[a, b]`` (``a + (t - T0) / (T1 - T0) · (b - a)``), i.e. the unit is time-warped
    to the target duration; the units' Hermite trajectories are read there and blended
    with the selection's weights.

    With ``options.centre``, each unit is read relative to its source sentence's mean and the
    result is offset by ``offset`` (default: the pooled mean of the sentences not
    excluded; see :func:`pose_mean` for one that follows the head pose): the per-take
    offsets of head pose and jaw outline that no phone predicts then do not jump at the
    joins between units from different sentences.

    With ``options.overlap`` > 0, units cross-fade instead of meeting at a hard join: each unit is
    read (through the same linear time warp, extended into its own source context) beyond
    its phone's ends, and at each boundary the two phones' blends are mixed with linear
    weights over ``± overlap · min(d_left, d_right)`` (the two weights sum to one).

    Returns
    -------
    trajectory : ndarray, shape (n_frames, D)
    """
    mode, centre, overlap = options.mode, options.centre, options.overlap
    n = n_frames_for(phones, fps)
    t = frame_times(n, fps)
    dur = np.array([max(T1 - T0, 0.0) for _, T0, T1 in phones])
    # Half-width of the cross-fade at each boundary between phones k-1 and k.
    half = np.zeros(len(phones) + 1)
    if overlap > 0 and len(phones) > 1:
        half[1:-1] = overlap * np.minimum(dur[:-1], dur[1:])
    out, wsum = None, np.zeros(n)
    for k, ((_, T0, T1), sel) in enumerate(zip(phones, selections, strict=True)):
        hl, hr = half[k], half[k + 1]
        f = np.nonzero((t >= T0 - hl) & (t < T1 + hr))[0]
        if len(f) == 0:
            continue
        wl = np.clip(0.5 + (t[f] - T0) / (2 * hl), 0, 1) if hl > 0 else (t[f] >= T0) * 1.0
        wr = np.clip(0.5 + (T1 - t[f]) / (2 * hr), 0, 1) if hr > 0 else (t[f] < T1) * 1.0
        wt = np.minimum(wl, wr)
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
        out[f] += wt[:, None] * acc
        wsum[f] += wt
    if out is None:
        raise ValueError("no target phone spans a frame")
    # Frames past the last phone (rounding) repeat the last synthesised frame.
    last = np.nonzero(t < phones[-1][2])[0][-1]
    ok = wsum > 0
    out[ok] /= wsum[ok, None]
    out[last + 1:] = out[last]
    if centre:
        out += pooled_mean(cb, mode, exclude) if offset is None else offset
    return out


def smooth(trajectory: np.ndarray, lam: float) -> np.ndarray:
    """Fit a cubic smoothing spline through each parameter and sample it at the frames.

    ``lam`` is the roughness penalty with time in frames (0: no smoothing); it removes
    the steps where units from different sentences meet.
    """
    if lam <= 0 or len(trajectory) < 5:
        return trajectory
    # here: scipy.interpolate costs ~0.8 s to import; `vsynth say` (the learned model) only
    # smooths on the concatenative path
    from scipy.interpolate import make_smoothing_spline

    x = np.arange(len(trajectory), dtype=np.float64)
    return make_smoothing_spline(x, trajectory, lam=lam)(x)
