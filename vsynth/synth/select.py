"""Unit selection: context scores and the n best codebook instances of each target phone.

The context score of inventory instance j of phone p for the target context
``(l_1..l_C, p, r_1..r_C)`` is ``s_j = Σ_i c_i (S[l_i, l_ij] + S[r_i, r_ij]) / (2 Σ_i c_i)``
with ``c_i = 1`` (the paper) or ``c_i = decay**(i-1)`` to favour the nearest context;
sentence edges and pauses count as silence. ``C = 0`` scores every instance 1.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vsynth.codebook import SILENCE, Codebook

__all__ = ["target_contexts", "select_units", "Selection"]


class Selection:
    """The units chosen for one target phone and their blend weights (summing to one)."""

    def __init__(self, units: np.ndarray, scores: np.ndarray):
        self.units = units
        self.scores = scores
        total = scores.sum()
        self.weights = scores / total if total > 0 else np.full(len(scores), 1 / len(scores))


def target_contexts(cb: Codebook, labels: Sequence[str], width: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phone ids of a target sequence and their left / right contexts (n, width)."""
    sil = cb.phone_id(SILENCE)
    ids = np.array([cb.phone_id(p) for p in labels], np.int64)
    ctx = np.where(ids == cb.phone_id("sp"), sil, ids) if "sp" in cb.phone_set else ids
    n = len(ids)
    left = np.full((n, width), sil, np.int64)
    right = np.full((n, width), sil, np.int64)
    for i in range(1, width + 1):
        left[i:, i - 1] = ctx[:-i] if i < n else left[i:, i - 1]
        right[:-i, i - 1] = ctx[i:] if i < n else right[:-i, i - 1]
    return ids, left, right


def select_units(cb: Codebook, mode: str, phones: Sequence[tuple[str, float, float]],
                 n_best: int = 3, context: int = 1, decay: float = 1.0,
                 exclude: set[int] | frozenset = frozenset()) -> list[Selection]:
    """The ``n_best`` most similar-context instances of each target phone.

    Ties in the context score go to the instance whose duration is closest to the target's
    (less time warping), then to the earlier unit, so selection is deterministic.

    Parameters
    ----------
    phones : sequence of (label, start_s, end_s)
    exclude : set of int
        Sentence indices whose units may not be used (leave-one-out evaluation).
    """
    S = cb.similarity[mode]
    ids, left, right = target_contexts(cb, [p for p, _, _ in phones], context)
    u_left, u_right = cb.contexts(context) if context else (None, None)
    c = decay ** np.arange(context)
    allowed = ~np.isin(cb.unit_sentence, list(exclude)) if exclude else np.ones(cb.n_units, bool)
    dur_u = np.maximum(cb.unit_end - cb.unit_start, 1e-3)
    out = []
    for k, (_, start, end) in enumerate(phones):
        cand = np.nonzero((cb.unit_phone == cb.phone_map[ids[k]]) & allowed)[0]
        if len(cand) == 0:  # every instance excluded: fall back to silence
            cand = np.nonzero((cb.unit_phone == cb.phone_id(SILENCE)) & allowed)[0]
        if context:
            sl = S[left[k][None, :], u_left[cand]]
            sr = S[right[k][None, :], u_right[cand]]
            score = ((sl + sr) * c).sum(1) / (2 * c.sum())
        else:
            score = np.ones(len(cand))
        mismatch = np.abs(np.log(dur_u[cand] / max(end - start, 1e-3)))
        order = np.lexsort((cand, mismatch, -np.round(score, 9)))[:n_best]
        out.append(Selection(cand[order], score[order]))
    return out
