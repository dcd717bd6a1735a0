"""The data-derived phoneme similarity matrix (eqs. 2-3 of the paper).

For each phone, every occurrence's trajectory segment is time-normalised and sampled at five
evenly spaced points (start to end), giving an ``N x 5`` matrix in the parameters of the
driving mode (``2N x 5`` for separate shape + appearance: both are in the columns). With
parameters in units of their model standard deviation:

- ``P^i``: the mean of phone i's occurrence matrices;
- dispersion ``d_i``: the mean over occurrences of ``Σ_k w_k ∫ |p_k(t) - P^i_k(t)| dt``, the
  weighted area between each normalised trajectory and the mean (trapezoid rule on [0, 1]);
- stability ``v_i = 1 / (1 + d_i / median(d))``: 1 for a phone that never varies, ½ for a
  typically variable one, towards 0 for one its context reshapes completely;
- significance ``w_k = λ_k / Σ λ`` over the mode's parameters (each model part's
  eigenvalue shares halved for separate shape + appearance);
- ``D_ij = Σ_k Σ_l ((v_i P^i_kl − v_j P^j_kl) w_k)²``, ``S_ij = exp(−ν D_ij)`` with ``ν``
  set so the median distance between distinct present phones maps to ``S = ½``
  (``ν = ln 2 / median D``), unless given.

Phones absent from the corpus take the row and column of a stand-in: the present phone of
the same viseme class whose mean is nearest the class's mean, else silence.
"""

from __future__ import annotations

import numpy as np

__all__ = ["phone_matrices", "similarity_matrix", "stand_ins", "N_SAMPLES"]

N_SAMPLES = 5


def phone_matrices(trajectories, unit_sentence, unit_phone, unit_start, unit_end, n_phones,
                   scale: np.ndarray) -> list[np.ndarray]:
    """Every occurrence's ``N x 5`` matrix, grouped by phone.

    Parameters
    ----------
    trajectories : callable ``(sentence) -> Trajectory``
    unit_sentence, unit_phone, unit_start, unit_end : ndarray, shape (n_units,)
    n_phones : int
    scale : ndarray, shape (N,)
        Divides each parameter (its standard deviation).

    Returns
    -------
    occurrences : list of ndarray, one (n_occ, N, 5) array per phone (n_occ may be 0)
    """
    u = np.linspace(0.0, 1.0, N_SAMPLES)
    groups = [[] for _ in range(n_phones)]
    for j in range(len(unit_phone)):
        t = unit_start[j] + u * (unit_end[j] - unit_start[j])
        groups[unit_phone[j]].append((trajectories(unit_sentence[j])(t) / scale).T)
    width = len(scale)
    return [np.stack(g) if g else np.zeros((0, width, N_SAMPLES)) for g in groups]


def similarity_matrix(occurrences: list[np.ndarray], weights: np.ndarray,
                      nu: float | None = None) -> tuple[np.ndarray, dict]:
    """``S`` (n_phones, n_phones) from the occurrence matrices of each phone.

    Returns
    -------
    S : ndarray, shape (n_phones, n_phones)
        Phones with no occurrence get NaN rows and columns (see :func:`stand_ins`).
    info : dict
        ``stability`` (n_phones,), ``dispersion`` (n_phones,), ``nu`` and ``weights``.
    """
    n = len(occurrences)
    width = len(weights)
    present = np.array([len(o) > 0 for o in occurrences])
    means = np.zeros((n, width, N_SAMPLES))
    disp = np.full(n, np.nan)
    for i, occ in enumerate(occurrences):
        if len(occ):
            means[i] = occ.mean(0)
            area = np.trapezoid(np.abs(occ - means[i]), dx=1 / (N_SAMPLES - 1), axis=2)
            disp[i] = float((area * weights).sum(1).mean())
    med = np.nanmedian(disp[present]) if present.any() else 1.0
    v = 1.0 / (1.0 + disp / (med if med > 0 else 1.0))
    vp = (v[:, None, None] * means) * weights[None, :, None]
    flat = vp.reshape(n, -1)
    sq = (flat ** 2).sum(1)
    D = np.maximum(sq[:, None] + sq[None, :] - 2 * flat @ flat.T, 0.0)
    if nu is None:
        off = D[np.ix_(present, present)][~np.eye(present.sum(), dtype=bool)]
        m = np.median(off) if off.size else 1.0
        nu = float(np.log(2) / m) if m > 0 else 1.0
    S = np.exp(-nu * D)
    S[~present] = np.nan
    S[:, ~present] = np.nan
    return S, {"stability": np.nan_to_num(v, nan=0.0).tolist(),
               "dispersion": np.nan_to_num(disp, nan=0.0).tolist(), "nu": nu,
               "weights": weights.tolist()}


def stand_ins(phone_set: list[str], present: np.ndarray, visemes: dict[str, str],
              means: np.ndarray, silence: str = "sil") -> np.ndarray:
    """For each phone, the id of the phone whose units and similarities it borrows.

    Parameters
    ----------
    present : ndarray, shape (n_phones,), bool
    visemes : dict
        Phone -> viseme class.
    means : ndarray, shape (n_phones, F)
        Each present phone's mean (flattened) matrix, to choose within a class.
    """
    ids = np.arange(len(phone_set))
    sil = phone_set.index(silence)
    for i, p in enumerate(phone_set):
        if present[i]:
            continue
        cls = visemes.get(p)
        mates = [j for j, q in enumerate(phone_set) if present[j] and visemes.get(q) == cls]
        if not mates:
            ids[i] = sil
            continue
        centre = means[mates].mean(0)
        ids[i] = mates[int(np.argmin([np.sum((means[j] - centre) ** 2) for j in mates]))]
    return ids
