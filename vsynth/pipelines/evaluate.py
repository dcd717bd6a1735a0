"""``vsynth evaluate``: objective evaluation of synthesis on folders of tracks and phones."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

from vsynth.errors import UsageError, VsynthError
from vsynth.evaluate.learn import DEFAULT_GRID, QUICK_GRID
from vsynth.evaluate.learn_audio import AUDIO_GRID, QUICK_AUDIO_GRID
from vsynth.evaluate.protocol import Sweep, load_sentences, with_acoustics
from vsynth.evaluate.report import write_json
from vsynth.evaluate.run import ReportOptions, evaluate_corpus, leave_one_out
from vsynth.model import load_model

__all__ = ["Sentences", "Sweep", "evaluate_folders"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Sentences:
    """Where the training and test sentences are (tracks ``NAME.npz`` with phones
    ``NAME.TextGrid``).

    Attributes
    ----------
    tracks, alignments : path
        The training sentences.
    test_tracks : path, optional
        Held-out sentences (never in the codebook).
    test_alignments : path, optional
        Their phones (default ``alignments``).
    holdout_every : int
        Without ``test_tracks``: hold out every this many-th training sentence instead.
    """

    tracks: str | os.PathLike
    alignments: str | os.PathLike
    test_tracks: str | os.PathLike | None = None
    test_alignments: str | os.PathLike | None = None
    holdout_every: int = 0


def evaluate_folders(model_path, data: Sentences, out, sweep: Sweep = Sweep(),
                     grid: str = "full", pixel_every: int = 10, loo: int = 0,
                     video: str | None = None, audio: bool = True) -> dict | None:
    """Evaluate synthesis against held-out sentences (:func:`vsynth.evaluate.run.evaluate_corpus`)
    and/or leave-one-out on ``loo`` training sentences (``out/loo.json``).

    ``grid`` is ``"full"`` or ``"quick"`` (the learned settings searched on validation);
    ``video`` names the test sentence of the side-by-side video. Returns the held-out
    evaluation's summary line (None without test sentences). With ``audio`` the
    audio-driven models are chosen and measured too, when every sentence's video can be
    heard (else a warning says why they are left out).
    """
    if not (data.test_tracks or data.holdout_every or loo):
        raise UsageError("give --test-tracks, --holdout-every K or --loo N")
    if data.holdout_every == 1:
        raise UsageError("--holdout-every 1 would hold out every sentence; use K >= 2")
    model = load_model(model_path)
    train = load_sentences(data.tracks, data.alignments, model_id=model.model_id)
    test = None
    if data.test_tracks:
        test = load_sentences(data.test_tracks, data.test_alignments or data.alignments,
                              model_id=model.model_id)
    elif data.holdout_every:
        test = train[::data.holdout_every]
        train = [s for i, s in enumerate(train) if i % data.holdout_every]
    line = None
    if test:
        audio_grids = None
        if audio:
            try:
                train, test = with_acoustics(train), with_acoustics(test)
                audio_grids = QUICK_AUDIO_GRID if grid == "quick" else AUDIO_GRID
            except VsynthError as e:
                log.warning("no audio-driven models: %s", e)
        line = evaluate_corpus(model, train, test, out, sweep,
                               QUICK_GRID if grid == "quick" else DEFAULT_GRID, pixel_every,
                               ReportOptions(video=video), audio_grids)
    if loo:
        step = max(1, len(train) // loo)
        names = [s.name for s in train[::step][:loo]]
        res = leave_one_out(model, train, names, sweep.settings())
        write_json(f"{out}/loo.json", res)
        log.info("leave-one-out results in %s/loo.json", out)
    return line
