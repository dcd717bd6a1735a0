"""Baselines run beside the synthesiser: per-phone mean, nearest unit, dominance functions.

Each baseline maps timed phones to a separate-layout trajectory of the speech parameters
(``bs`` and ``ba``: columns 6: of the model layout), learned from a codebook's sentences
minus an excluded set (leave-one-out), so it competes on equal terms.

- :class:`PhoneMeanBaseline`: every phone's mean time-normalised trajectory (its units
  sampled at ``n_samples`` evenly spaced points), time-warped to the target duration
  (linear interpolation between the samples), concatenated and smoothed with the same
  smoothing spline as the synthesiser.
- n = 1 nearest unit is the synthesiser itself with ``n_best=1`` (no baseline class).
- :class:`DominanceBaseline`: Cohen & Massaro's coarticulation model. Each phone segment
  ``s`` (centre ``c_s``) exerts dominance ``D_s(t) = exp(-θ |t - c_s|)`` over time and the
  trajectory is the dominance-weighted mean of the phones' targets,
  ``F(t) = Σ_s D_s(t) T_{p(s)} / Σ_s D_s(t)``. For a fixed rate ``θ`` the targets are linear
  least squares (ridge ``1e-3``) over every training frame; ``θ`` is chosen from
  ``THETAS`` by the training fit. One rate for all phones (the per-phone magnitudes and
  rates of the full model are not fitted).

And one diagnostic that is *not* a method: :func:`oracle_selections` picks each phone's
units by looking at the answer, the ceiling of n-best unit selection with this codebook.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vsynth.codebook import Codebook, frame_times
from vsynth.synth import smooth
from vsynth.synth.concatenate import n_frames_for, sentence_means
from vsynth.synth.select import Selection, select_units

__all__ = ["PhoneMeanBaseline", "DominanceBaseline", "oracle_selections", "THETAS"]

#: Candidate dominance rates (1/s) for :class:`DominanceBaseline`.
THETAS = (5.0, 10.0, 20.0, 40.0, 80.0)


def _speech(cb: Codebook) -> slice:
    return cb.columns("separate")


class PhoneMeanBaseline:
    """Per-phone mean trajectories (see the module docstring)."""

    def __init__(self, cb: Codebook, n_samples: int = 10, smoothing: float = 2.0):
        self.cb, self.smoothing = cb, smoothing
        u = np.linspace(0.0, 1.0, n_samples)
        self.curves = np.stack([
            cb.trajectory("separate", cb.unit_sentence[j])(
                cb.unit_start[j] + u * (cb.unit_end[j] - cb.unit_start[j]))
            for j in range(cb.n_units)])
        n_ph = len(cb.phone_set)
        self.sums = np.zeros((n_ph,) + self.curves.shape[1:])
        np.add.at(self.sums, cb.unit_phone, self.curves)
        self.counts = np.bincount(cb.unit_phone, minlength=n_ph).astype(np.float64)
        self.u = u

    def _means(self, exclude) -> tuple[np.ndarray, np.ndarray]:
        sums, counts = self.sums.copy(), self.counts.copy()
        for s in exclude:
            sel = np.nonzero(self.cb.unit_sentence == s)[0]
            np.subtract.at(sums, self.cb.unit_phone[sel], self.curves[sel])
            np.subtract.at(counts, self.cb.unit_phone[sel], 1)
        return sums, counts

    def trajectory(self, phones: Sequence[tuple[str, float, float]], exclude=frozenset()
                   ) -> np.ndarray:
        """Speech parameters (n_frames, n_shape + n_appearance)."""
        cb = self.cb
        sums, counts = self._means(exclude)
        sil = cb.phone_id("sil")
        n = n_frames_for(phones, cb.fps)
        t = frame_times(n, cb.fps)
        out = np.zeros((n, sums.shape[2]))
        for label, T0, T1 in phones:
            p = cb.phone_map[cb.phone_id(label)]
            if counts[p] < 1:
                p = sil
            mean = sums[p] / max(counts[p], 1)
            f = np.nonzero((t >= T0) & (t < T1))[0]
            if len(f):
                u = (t[f] - T0) / max(T1 - T0, 1e-9)
                out[f] = np.stack([np.interp(u, self.u, mean[:, k])
                                   for k in range(mean.shape[1])], 1)
        last = np.nonzero(t < phones[-1][2])[0][-1]
        out[last + 1:] = out[last]
        return smooth(out, self.smoothing)


def _dominance(phones, t, theta) -> np.ndarray:
    """Normalised dominance weights (len(t), n_segments)."""
    c = np.array([(a + b) / 2 for _, a, b in phones])
    D = np.exp(-theta * np.abs(t[:, None] - c[None, :]))
    return D / np.maximum(D.sum(1, keepdims=True), 1e-300)


class DominanceBaseline:
    """Cohen-Massaro dominance-function coarticulation (see the module docstring)."""

    def __init__(self, cb: Codebook, thetas: Sequence[float] = THETAS, ridge: float = 1e-3):
        self.cb, self.ridge = cb, ridge
        n_ph = len(cb.phone_set)
        self.thetas = list(thetas)
        self.gram, self.rhs, self.yy = [], [], []
        for theta in self.thetas:
            G, R, Y = [], [], []
            for s in range(cb.n_sentences):
                A = self._design(cb.sentence_phones(s), theta, len(cb.frames("separate", s)),
                                 n_ph)
                y = cb.frames("separate", s).astype(np.float64)
                G.append(A.T @ A)
                R.append(A.T @ y)
                Y.append((y * y).sum())
            self.gram.append(np.stack(G))
            self.rhs.append(np.stack(R))
            self.yy.append(np.array(Y))
        self._fits = {}

    def _design(self, phones, theta, n_frames, n_ph) -> np.ndarray:
        t = frame_times(n_frames, self.cb.fps)
        W = _dominance(phones, t, theta)
        ids = np.array([self.cb.phone_map[self.cb.phone_id(p)] for p, _, _ in phones])
        A = np.zeros((n_frames, n_ph))
        np.add.at(A.T, ids, W.T)
        return A

    def fit(self, exclude=frozenset()) -> tuple[float, np.ndarray]:
        """The rate θ and targets (n_phones, D) fitted without the ``exclude`` sentences."""
        key = frozenset(exclude)
        if key in self._fits:
            return self._fits[key]
        keep = np.array([s not in key for s in range(self.cb.n_sentences)])
        best = None
        for k, theta in enumerate(self.thetas):
            G = self.gram[k][keep].sum(0)
            R = self.rhs[k][keep].sum(0)
            # Ridge towards the pooled mean keeps absent phones at the mean.
            mean = R.sum(0) / max(np.trace(G), 1e-9)
            lam = self.ridge * np.trace(G) / len(G)
            T = np.linalg.solve(G + lam * np.eye(len(G)), R + lam * mean[None, :])
            sse = self.yy[k][keep].sum() - 2 * (T * R).sum() + np.einsum("ij,ik,kj->", T, G, T)
            if best is None or sse < best[0]:
                best = (sse, theta, T)
        self._fits = {key: best[1:]}  # one exclusion set at a time is all a run needs
        return best[1:]

    def trajectory(self, phones, exclude=frozenset()) -> np.ndarray:
        """Speech parameters (n_frames, n_shape + n_appearance)."""
        theta, T = self.fit(exclude)
        n = n_frames_for(phones, self.cb.fps)
        return self._design(phones, theta, n, len(self.cb.phone_set)) @ T


def oracle_selections(cb: Codebook, phones: Sequence[tuple[str, float, float]],
                      real: np.ndarray, n_best: int, exclude=frozenset()) -> list[Selection]:
    """Each phone's ``n_best`` units nearest the real track: the ceiling of unit selection.

    Every instance of the target phone (minus ``exclude``) is read over the phone's frames
    as :func:`~vsynth.synth.concatenate.concatenate_units` reads it (time-warped, centred on
    its sentence's mean) and ranked by its squared distance to the real, sentence-centred
    shape parameters there (landmark error in the model frame). It uses the answer, so it
    is a diagnostic, never a result; weights are equal.

    Parameters
    ----------
    real : ndarray, shape (n_frames, n_shape + n_appearance)
        The real track's speech parameters (separate layout, columns 6: of the model).
    """
    cols = cb.columns("separate")
    n_shape = cb.columns("shape").stop - cols.start
    every = select_units(cb, "separate", phones, cb.n_units, 0, 1.0, exclude)
    t = frame_times(len(real), cb.fps)
    target = real[:, :n_shape] - real[:, :n_shape].mean(0)
    means = sentence_means(cb, "separate")[:, :n_shape]
    out = []
    for (_, T0, T1), sel in zip(phones, every, strict=True):
        f = np.nonzero((t >= T0) & (t < T1))[0]
        if len(f) == 0:
            out.append(Selection(sel.units[:n_best], np.ones(min(n_best, len(sel.units)))))
            continue
        u = (t[f] - T0) / max(T1 - T0, 1e-9)
        err = np.array([
            ((cb.trajectory("separate", s)(a + u * (b - a))[:, :n_shape] - means[s]
              - target[f]) ** 2).sum()
            for s, a, b in zip(cb.unit_sentence[sel.units], cb.unit_start[sel.units],
                               cb.unit_end[sel.units], strict=True)])
        best = np.argsort(err, kind="stable")[:n_best]
        out.append(Selection(sel.units[best], np.ones(len(best))))
    return out
