"""Building (and extending) a codebook from tracked, phone-aligned sentences."""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from vsynth.codebook.similarity import phone_matrices, similarity_matrix, stand_ins
from vsynth.codebook.store import MODES, SILENCE, Codebook
from vsynth.errors import CodebookError
from vsynth.model import FaceModel
from vsynth.speech import PHONES, VISEMES

__all__ = ["build_codebook", "add_sentences", "Sentence"]

log = logging.getLogger(__name__)

#: One training sentence: its name, per-frame parameters (n_frames, n_params) in the model's
#: separate layout, and its phones ``[(label, start_s, end_s), ...]``.
Sentence = tuple[str, np.ndarray, Sequence[tuple[str, float, float]]]


def build_codebook(model: FaceModel, sentences: Sequence[Sentence], fps: float = 25.0,
                   nu: float | None = None, background: np.ndarray | None = None,
                   background_params: np.ndarray | None = None) -> Codebook:
    """Build a codebook: trajectories, units, eq. 4's map and the three similarity matrices.

    Phones are mapped to the ARPAbet set of :mod:`vsynth.speech`; a sentence whose phones
    run past its frames, or which has fewer than 2 frames, is refused with a CodebookError.
    ``background`` (H, W, 3) uint8 and its parameters (n_params,) are stored for rendering.
    """
    cb = Codebook(model_id=model.model_id, fps=float(fps), phone_set=list(PHONES), names=[],
                  offsets=np.zeros(1, np.int64), params=np.zeros((0, model.n_params), np.float32),
                  combined=np.zeros((0, model.n_combined), np.float32), n_shape=model.n_shape,
                  n_appearance=model.n_appearance, unit_sentence=np.zeros(0, np.int64),
                  unit_phone=np.zeros(0, np.int64), unit_start=np.zeros(0),
                  unit_end=np.zeros(0), settings={"nu": nu}, background=background,
                  background_params=None if background_params is None
                  else np.asarray(background_params, np.float32))
    return add_sentences(cb, model, sentences)


def add_sentences(cb: Codebook, model: FaceModel, sentences: Sequence[Sentence]) -> Codebook:
    """A new codebook with ``sentences`` appended (a sentence of the same name is replaced),
    then the similarity matrices and eq. 4's map recomputed: no rebuilding from tracks."""
    if model.model_id != cb.model_id:
        raise CodebookError(f"codebook is for model {cb.model_id}, tracks are for "
                            f"{model.model_id}")
    new = {name for name, _, _ in sentences}
    keep = [i for i, n in enumerate(cb.names) if n not in new]
    names = [cb.names[i] for i in keep]
    params = [cb.params[cb.offsets[i]:cb.offsets[i + 1]] for i in keep]
    units = [(list(np.nonzero(cb.unit_sentence == i)[0]), i) for i in keep]
    u_s, u_p, u_a, u_b = [], [], [], []
    for k, (sel, _) in enumerate(units):
        u_s += [k] * len(sel)
        u_p += list(cb.unit_phone[sel])
        u_a += list(cb.unit_start[sel])
        u_b += list(cb.unit_end[sel])
    for name, frames, phones in sentences:
        frames = np.asarray(frames, np.float32)
        if frames.ndim != 2 or frames.shape[1] != model.n_params or len(frames) < 2:
            raise CodebookError(f"sentence {name}: parameters must be (n_frames >= 2, "
                                f"{model.n_params}), got {frames.shape}")
        if not np.all(np.isfinite(frames)):
            raise CodebookError(f"sentence {name}: non-finite parameters")
        dur = len(frames) / cb.fps
        k = len(names)
        for label, start, end in phones:
            if label not in PHONES:
                raise CodebookError(f"sentence {name}: unknown phone {label!r}")
            if not (0 <= start <= end <= dur + 0.5 / cb.fps):
                raise CodebookError(f"sentence {name}: phone {label} [{start}, {end}] s lies "
                                    f"outside its {dur:.2f} s of frames")
            u_s.append(k)
            u_p.append(PHONES.index(label))
            u_a.append(start)
            u_b.append(min(end, dur))
        names.append(name)
        params.append(frames)
    allp = np.concatenate(params).astype(np.float32)
    out = Codebook(
        model_id=cb.model_id, fps=cb.fps, phone_set=cb.phone_set, names=names,
        offsets=np.concatenate([[0], np.cumsum([len(p) for p in params])]).astype(np.int64),
        params=allp, combined=model.to_combined(allp)[:, 6:].astype(np.float32),
        n_shape=cb.n_shape, n_appearance=cb.n_appearance,
        unit_sentence=np.array(u_s, np.int64), unit_phone=np.array(u_p, np.int64),
        unit_start=np.array(u_a, np.float64), unit_end=np.array(u_b, np.float64),
        settings=dict(cb.settings), background=cb.background,
        background_params=cb.background_params)
    _derive(out, model)
    log.info("codebook: %d sentences, %d frames, %d units", out.n_sentences,
             int(out.offsets[-1]), out.n_units)
    return out


def _mode_scales(model: FaceModel, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Standard deviation and significance weight of each parameter of a mode."""
    lam_s = np.asarray(model.shape.pca.variances, np.float64)
    lam_a = np.asarray(model.appearance.pca.variances, np.float64)
    lam_c = np.asarray(model.combined.pca.variances, np.float64)
    if mode == "shape":
        lam, w = lam_s, lam_s / lam_s.sum()
    elif mode == "separate":
        lam = np.concatenate([lam_s, lam_a])
        w = np.concatenate([lam_s / lam_s.sum(), lam_a / lam_a.sum()]) / 2
    else:
        lam, w = lam_c, lam_c / lam_c.sum()
    return np.sqrt(lam), w


def _derive(cb: Codebook, model: FaceModel) -> None:
    """Eq. 4's map, the similarity matrix of each mode, and stand-ins for absent phones."""
    L = model.layout
    bs, ba = cb.params[:, L["shape"]], cb.params[:, L["appearance"]]
    X = np.concatenate([bs, np.ones((len(bs), 1), np.float32)], 1).astype(np.float64)
    cb.shape_to_appearance = np.linalg.lstsq(X, ba.astype(np.float64), rcond=None)[0].T
    n_ph = len(cb.phone_set)
    present = np.bincount(cb.unit_phone, minlength=n_ph) > 0
    cb.similarity, cb.sim_info = {}, {}
    for mode in MODES:
        scale, w = _mode_scales(model, mode)
        occ = phone_matrices(lambda s, m=mode: cb.trajectory(m, s), cb.unit_sentence,
                             cb.unit_phone, cb.unit_start, cb.unit_end, n_ph, scale)
        S, info = similarity_matrix(occ, w, cb.settings.get("nu"))
        if mode == "separate":  # the stand-ins are chosen once, in the richest mode
            means = np.stack([o.mean(0).ravel() if len(o) else np.zeros(o.shape[1] * 5)
                              for o in occ])
            cb.phone_map = stand_ins(cb.phone_set, present, VISEMES, means, SILENCE)
        cb.similarity[mode] = S
        cb.sim_info[mode] = info
    for mode in MODES:  # absent phones borrow their stand-in's row and column
        S = cb.similarity[mode]
        S[:] = S[np.ix_(cb.phone_map, cb.phone_map)]
        np.fill_diagonal(S, 1.0)
