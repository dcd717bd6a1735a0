"""Choosing the audio-driven models on validation, then training them on every sentence.

Two models hear the recording (:class:`~vsynth.synth.audio_features.AudioSpec`):

- ``audio``: the acoustic window alone, so ``vsynth say --audio FILE`` needs no
  transcript;
- ``audio_phones``: the acoustic window and the phone features of the aligned transcript
  (``say --audio FILE --text ...``).

Each is chosen exactly as the phone-driven model (:mod:`vsynth.evaluate.learn`): on the
same validation sentences split from the training sentences, every configuration of its
grid trained on the fit sentences and scored by :data:`~vsynth.evaluate.learn.CRITERION`
(networks every few epochs); then the take-mean model (``audio_phones`` only: the
audio-only model has no phones to describe the take) and the output gain and lip closure
(closure ``audio_phones`` only: without phones nothing says where a /p b m/ is) and the
fast motion (:func:`~vsynth.evaluate.learn.choose_tail`). The
chosen settings are trained again on every training sentence. Test sentences never enter.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from vsynth.evaluate.learn import (
    CRITERION,
    GAINS,
    STRENGTHS,
    Choice,
    _choose_network,
    choose_tail,
    train_chosen,
    validation_split,
)
from vsynth.evaluate.protocol import EvalSentence, Evaluator
from vsynth.model import FaceModel
from vsynth.synth.audio_features import AudioSpec
from vsynth.synth.learned import LearnedConfig, LearnedModel

__all__ = ["AUDIO_GRID", "QUICK_AUDIO_GRID", "choose_audio", "learn_audio", "train_audio"]

log = logging.getLogger(__name__)

_A, _A300 = AudioSpec(), AudioSpec(window_ms=300)
#: The audio models' grids searched on validation, by model name (a look at validation
#: sentences of GRID s1 found dropout 0.4 and the 4-frame output window no better, and
#: the ±300 ms window a little better than ±200 ms for the networks).
AUDIO_GRID = {
    "audio": (
        LearnedConfig(kind="ridge", ridge=1e-2, phones=False, audio=_A),
        LearnedConfig(kind="mlp", epochs=50, phones=False, audio=_A300),
        LearnedConfig(kind="mlp", epochs=50, dropout=0.1, phones=False, audio=_A300),
        LearnedConfig(kind="mlp", epochs=50, hidden=(512, 512), dropout=0.3, phones=False,
                      audio=_A),
    ),
    "audio_phones": (
        LearnedConfig(kind="ridge", ridge=1e-2, audio=_A),
        LearnedConfig(kind="mlp", epochs=40, audio=_A300),
        LearnedConfig(kind="mlp", epochs=40, dropout=0.1, audio=_A300),
    ),
}
#: A small grid for tests and quick looks.
QUICK_AUDIO_GRID = {
    "audio": (LearnedConfig(kind="ridge", ridge=1e-2, phones=False, audio=_A),),
    "audio_phones": (LearnedConfig(kind="ridge", ridge=1e-2, audio=_A),),
}


def _need_acoustics(sentences: Sequence[EvalSentence]) -> None:
    missing = [s.name for s in sentences if s.acoustic is None]
    if missing:
        raise ValueError(f"audio models need the sentences' acoustic frames (missing for "
                         f"{missing[:3]}): see vsynth.evaluate.protocol.with_acoustics")


def choose_audio(face: FaceModel, sentences: Sequence[EvalSentence],
                 grids: dict = AUDIO_GRID, fps: float = 25.0,
                 gains: Sequence[float] = GAINS, strengths: Sequence[float] = STRENGTHS
                 ) -> tuple[dict, dict, list]:
    """Choose each audio model's settings on validation sentences split from ``sentences``.

    Returns
    -------
    chosen : dict
        Name -> ``{"label", "config", "gain", "closure_strength", "offset_ridge",
        "score"}`` (JSON-able).
    models : dict
        Name -> the chosen :class:`LearnedModel` as trained on the fit sentences (what the
        machine Turing test trains its discriminators on).
    rows : list of dict
        Every validation row scored (as :class:`~vsynth.evaluate.learn.Choice` rows).
    """
    _need_acoustics(sentences)
    fit_i, val_i = validation_split([s.name for s in sentences])
    fit = [sentences[i] for i in fit_i]
    val = [sentences[i] for i in val_i]
    if not fit or not val:
        raise ValueError("too few sentences to split off validation")
    ev = Evaluator(face, fit, val, pixel_every=0, fps=fps)
    table = Choice([s.name for s in fit], [s.name for s in val])
    chosen, models = {}, {}
    for name, grid in grids.items():
        _, label, lm = _choose_network(ev, fit, grid, fps, table)
        models[name], chosen[name] = choose_tail(ev, fit, lm, label, table, gains, strengths,
                                                 fps)
        log.info("validation: %s -> %s gain %.2f closure %.2f fast motion %s, %s %.3f", name,
                 label, chosen[name]["gain"], chosen[name]["closure_strength"],
                 chosen[name]["fast_motion"], CRITERION, chosen[name]["score"])
    for r in table.rows:
        r["kind"] = "audio_" + r["kind"]
    return chosen, models, table.rows


def train_audio(face: FaceModel, sentences: Sequence[EvalSentence], chosen: dict,
                phone_map: np.ndarray, fps: float = 25.0, fitted: dict | None = None
                ) -> dict[str, LearnedModel]:
    """Each chosen audio model trained on every sentence, its choice in ``info``;
    ``fitted`` (name -> :func:`choose_audio`'s model) gives the fast motions validation
    fitted."""
    _need_acoustics(sentences)
    out = {}
    for name, c in chosen.items():
        at_fit = (fitted or {}).get(name)
        lm = train_chosen(face, sentences, c, phone_map, fps,
                          None if at_fit is None else at_fit.fast_motion)
        lm.info = {"trained_on": [s.name for s in sentences], "name": name,
                   "choice": {"criterion": CRITERION, "learned": c}}
        out[name] = lm
    return out


def learn_audio(face: FaceModel, sentences: Sequence[EvalSentence], phone_map: np.ndarray,
                grids: dict = AUDIO_GRID, fps: float = 25.0) -> tuple[dict, dict]:
    """:func:`choose_audio` on validation, then :func:`train_audio` on every sentence:
    ``(models by name, chosen settings by name)``."""
    chosen, fitted, _ = choose_audio(face, sentences, grids, fps)
    return train_audio(face, sentences, chosen, phone_map, fps, fitted), chosen
