"""Codebooks from files: ``vsynth codebook build|add|learn|info|similarity``.

:func:`build_file` pairs track files with TextGrid alignments by name
(:func:`load_sentences`) and builds a codebook (:func:`vsynth.codebook.build_codebook`);
:func:`add_file` extends one; :func:`learn_file` trains the learned synthesis model on a
codebook's sentences, every setting chosen on validation sentences split from them
(:func:`vsynth.evaluate.learn.learn`), and stores it in the codebook.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from vsynth.codebook import Codebook, add_sentences, build_codebook, load_codebook
from vsynth.errors import VsynthError
from vsynth.evaluate.learn import (
    CRITERION,
    DEFAULT_GRID,
    QUICK_GRID,
    UNIT_PARTS,
    Part,
    blend_part,
    combine,
    finished,
    learned_final,
    learned_post,
    search_part,
    sweep_part,
    units_part,
    with_info,
)
from vsynth.evaluate.learn_audio import AUDIO_GRID, QUICK_AUDIO_GRID
from vsynth.evaluate.protocol import EvalSentence, with_acoustics
from vsynth.fit import load_track
from vsynth.model import load_model
from vsynth.npzfile import atomic_path, load_npz, save_npz
from vsynth.paths import default_codebook_path
from vsynth.speech import phones_from_textgrid
from vsynth.speech.acoustic import recording_acoustics
from vsynth.synth.learned import LearnedModel
from vsynth.video import iter_frames

__all__ = ["load_sentences", "build_file", "add_file", "learn_file", "MIN_LEARN_SENTENCES",
           "learn_grids", "search_names", "tail_names", "learned_models", "searched_by",
           "part_model", "hears",
           "save_part", "load_part",
           "acoustics_file", "learn_part_file", "assemble_file",
           "codebook_info", "similarity_matrix", "plot_similarity"]

log = logging.getLogger(__name__)

#: Fewest codebook sentences :func:`learn_file` trains on (some are held out to validate).
MIN_LEARN_SENTENCES = 10


def _interpolate_lost(params: np.ndarray, lost: np.ndarray) -> np.ndarray:
    """``params`` (n_frames, n_params) with the ``lost`` (n_frames,) bool frames
    interpolated linearly from the others."""
    if not lost.any():
        return params
    good = np.flatnonzero(~lost)
    out = params.copy()
    for k in range(params.shape[1]):
        out[lost, k] = np.interp(np.flatnonzero(lost), good, params[good, k])
    return out


def load_sentences(tracks: str | os.PathLike, alignments: str | os.PathLike, model_id: str,
                   max_lost: float):
    """Pair track files with TextGrids by name.

    Sentences with more than ``max_lost`` of their frames lost are skipped (and so are
    tracks without an alignment); shorter losses are interpolated.

    Returns
    -------
    sentences : list of (name, params (n_frames, n_params), phones)
    fps : float
    sources : list of str
        The video each track was made from.
    skipped : dict of str to str
        Name -> why it was left out.
    """
    files = sorted(Path(tracks).glob("*.npz"))
    if not files:
        raise VsynthError(f"{tracks}: no track files")
    sentences, sources, skipped, fps = [], [], {}, None
    for f in files:
        tg = Path(alignments) / f"{f.stem}.TextGrid"
        if not tg.is_file():
            skipped[f.stem] = "no alignment"
            continue
        t = load_track(f, model_id)
        lost = ~t.converged
        if lost.mean() > max_lost:
            skipped[f.stem] = f"{lost.sum()} of {t.n_frames} frames lost"
            continue
        params = _interpolate_lost(t.params, lost)
        phones = [tuple(p) for p in phones_from_textgrid(tg)]
        if fps is not None and abs(t.fps - fps) > 1e-6:
            raise VsynthError(f"{f}: {t.fps} fps, the other tracks are {fps}")
        fps = t.fps
        sentences.append((f.stem, params, phones))
        sources.append(t.source)
    for name, why in skipped.items():
        log.warning("skipped %s: %s", name, why)
    if not sentences:
        raise VsynthError("no usable sentences")
    return sentences, fps, sources, skipped


def _background(sentences, sources) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The first frame of the first sentence (GRID opens in silence, mouth at rest), and
    its parameters."""
    for (name, params, _), src in zip(sentences, sources, strict=True):
        if src and Path(src).is_file():
            return next(iter(iter_frames(src))), params[0]
        log.warning("no source video for %s; trying the next sentence", name)
    log.warning("no background frame found: faces will be drawn on black")
    return None, None


def _provenance(sources, skipped) -> dict:
    """Portable provenance for the codebook's settings: the corpora the tracked videos
    came from (folder names: .../grid_s1/video/x.mpg -> grid_s1) and the counts."""
    corpora = set()
    for src in sources:
        if src:
            folder = Path(src).parent
            corpora.add((folder.parent if folder.name == "video" else folder).name)
    return {"corpora": sorted(corpora), "n_tracks": len(sources), "n_skipped": len(skipped)}


def build_file(tracks, alignments, model, out, max_lost: float = 0.2,
               nu: float | None = None, float16: bool = False) -> tuple[Codebook, dict]:
    """Build and save a codebook from track and TextGrid folders.

    Returns
    -------
    codebook : Codebook
    skipped : dict of str to str
        The sentences left out, and why.
    """
    model = load_model(model)
    sentences, fps, sources, skipped = load_sentences(tracks, alignments, model.model_id,
                                                      max_lost)
    bg, bgp = _background(sentences, sources)
    cb = build_codebook(model, sentences, fps, nu, bg, bgp)
    cb.settings.update(_provenance(sources, skipped))
    cb.save(out, float16=float16)
    log.info("wrote %s: %d sentences, %d units", out, cb.n_sentences, cb.n_units)
    return cb, skipped


def add_file(codebook, tracks, alignments, model, out=None, max_lost: float = 0.2,
             float16: bool = False) -> dict:
    """Add the tracked and aligned sentences of two folders to a codebook file and save
    it to ``out`` (default: in place); returns the sentences skipped, and why.

    A learned synthesis model in the codebook was trained without the new sentences: it
    is dropped (train it again with :func:`learn_file`)."""
    model = load_model(model)
    cb = load_codebook(codebook, model.model_id)
    sentences, fps, sources, skipped = load_sentences(tracks, alignments, model.model_id,
                                                      max_lost)
    if abs(fps - cb.fps) > 1e-6:
        raise VsynthError(f"tracks are {fps} fps, the codebook {cb.fps}")
    new = add_sentences(cb, model, sentences)
    old = new.settings.get("corpora", [])
    new.settings.update(_provenance(sources, skipped))
    new.settings["corpora"] = sorted(set(old) | set(new.settings["corpora"]))
    if cb.learned is not None:
        log.warning("the codebook's learned model was trained without the new sentences and "
                    "is dropped: run 'vsynth codebook learn' on the result")
    new.save(out or codebook, float16=float16)
    log.info("codebook now %d sentences (%+d)", new.n_sentences,
             new.n_sentences - cb.n_sentences)
    return skipped


LEARN_PART_KIND = "vsynth.learn_part"
#: The phone-driven model's name among the learned models' grids (:func:`learn_grids`).
PHONES = "phones"


def learn_grids(grid: str = "full", audio: bool = True) -> dict[str, tuple]:
    """The grids searched on validation, by model: the phone-driven model's
    (:data:`PHONES`) and, with ``audio``, each audio model's; ``grid`` is ``"full"`` or
    ``"quick"``."""
    quick = grid == "quick"
    out = {PHONES: QUICK_GRID if quick else DEFAULT_GRID}
    if audio:
        out.update(QUICK_AUDIO_GRID if quick else AUDIO_GRID)
    return out


def search_names(grid: str = "full", audio: bool = True, phones: bool = True) -> list[str]:
    """The independent parts of the validation search, in the order the whole search runs
    them: ``units.I``, part I of the unit-selection sweep (with ``phones``), then
    ``MODEL.I``, configuration I of a model's grid. Each is a task of the speaker build
    (:func:`learn_part_file`)."""
    names = [f"units.{i}" for i in range(UNIT_PARTS)] if phones else []
    for model, g in learn_grids(grid, audio).items():
        if model != PHONES or phones:
            names += [f"{model}.{i}" for i in range(len(g))]
    return names


def tail_names(audio: bool = True, phones: bool = True) -> list[str]:
    """The parts that follow the search: ``units`` (the sweep's best and its smoothing),
    and for each learned model ``post.MODEL`` (its best configuration's closure, take
    mean and gain on validation) and ``final.MODEL`` (that configuration trained on every
    sentence). The tails of ``MODEL`` read its search parts ``MODEL.I``
    (:func:`searched_by`)."""
    models = learned_models(audio, phones)
    return (["units"] if phones else []) + [f"{k}.{m}" for m in models
                                            for k in ("post", "final")]


def learned_models(audio: bool = True, phones: bool = True) -> list[str]:
    """The learned models a search trains: the phone-driven one and the audio ones."""
    return ([PHONES] if phones else []) + (list(AUDIO_GRID) if audio else [])


def part_model(name: str) -> str:
    """The model a part belongs to: ``units``, or a learned model's name."""
    head, _, tail = name.partition(".")
    return tail if head in ("post", "final") else head


def hears(name: str) -> bool:
    """Whether a part trains or scores an audio model (it needs the acoustic frames)."""
    return part_model(name) not in ("units", PHONES)


def searched_by(tail: str, names) -> list[str]:
    """The search parts of ``names`` (in order) that the tail ``tail`` reads."""
    model = part_model(tail)
    return [n for n in names if n.partition(".")[0] == model and n != tail]


def _plain(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"{type(x).__name__} is not JSON-able")


def save_part(path: str | os.PathLike, part: Part) -> None:
    """Write a validation-search part (``vsynth.learn_part``, atomically)."""
    header = {"kind": LEARN_PART_KIND, "format_version": 1,
              "rows": part.rows, "result": part.result, "model": None}
    arrays = {}
    if part.model is not None:
        header["model"], arrays = part.model.to_record()
    header = json.loads(json.dumps(header, default=_plain))
    save_npz(path, header, arrays)


def load_part(path: str | os.PathLike) -> Part:
    """Read :func:`save_part`'s file."""
    header, arrays = load_npz(path, LEARN_PART_KIND, (1,))
    model = (None if header["model"] is None
             else LearnedModel.from_record(header["model"], arrays, str(path)))
    return Part(header["rows"], header["result"], model)


def _load_for_learning(codebook, model_path):
    model = load_model(model_path)
    cb = load_codebook(codebook, model.model_id).bind(model)
    sentences = [EvalSentence(cb.names[s], cb.params[cb.offsets[s]:cb.offsets[s + 1]],
                              cb.sentence_phones(s)) for s in range(cb.n_sentences)]
    if len(sentences) < MIN_LEARN_SENTENCES:
        raise VsynthError(f"{codebook}: {len(sentences)} sentences are too few to train on "
                          f"and validate (need at least {MIN_LEARN_SENTENCES})")
    return model, cb, sentences


def _heard(sentences, acoustics: dict) -> list[EvalSentence]:
    """The sentences with their acoustic frames, from :func:`acoustics_file` outputs
    (name -> path)."""
    out = []
    for s in sentences:
        if s.name not in acoustics:
            raise VsynthError(f"{s.name}: no acoustic frames (its recording was not heard)")
        _, a = load_npz(acoustics[s.name], ACOUSTICS_KIND, (1,))
        out.append(replace(s, acoustic=a["acoustic"]))
    return out


ACOUSTICS_KIND = "vsynth.acoustics"


def acoustics_file(recording: str | os.PathLike, out: str | os.PathLike) -> dict:
    """The acoustic frames of one recording (what the audio models hear,
    :func:`vsynth.evaluate.protocol.with_acoustics`), saved to ``out``."""
    a = recording_acoustics(Path(recording))
    save_npz(out, {"kind": ACOUSTICS_KIND, "format_version": 1,
                   "recording": Path(recording).name}, {"acoustic": a})
    return {"frames": len(a)}


def _run_part(model, cb, sentences, heard, name: str, grid: str, searched=()) -> Part:
    grids = learn_grids(grid)
    head, _, tail = name.partition(".")
    kind, base = (head, tail) if head in ("post", "final") else ("search", head)
    if base != "units" and base not in grids:
        raise VsynthError(f"{name!r}: not a part of the validation search")
    said = heard if hears(name) else sentences
    if said is None:
        raise VsynthError(f"{name}: the audio models need the recordings")
    before = [load_part(p) for p in searched]
    if base == "units":
        return (sweep_part(model, said, int(tail), fps=cb.fps) if tail
                else units_part(model, said, before, fps=cb.fps))
    if kind == "post":
        return learned_post(model, said, before, cb.fps)
    if kind == "final":
        return learned_final(model, said, before, cb.phone_map, cb.fps)
    return search_part(model, said, grids[base][int(tail)], cb.fps)


def learn_part_file(codebook, model_path, name: str, out, grid: str = "full",
                    acoustics: dict | None = None, searched=()) -> dict:
    """One part of :func:`learn_file`'s validation search (a task of the speaker build),
    saved to ``out`` (:func:`save_part`).

    ``name`` is one of :func:`search_names` or :func:`tail_names`; a tail reads its
    model's ``searched`` part files (in grid order). ``acoustics`` maps each sentence to
    its :func:`acoustics_file` (the audio models' parts). Returns ``{"score": ...}``."""
    model, cb, sentences = _load_for_learning(codebook, model_path)
    heard = _heard(sentences, acoustics) if acoustics is not None else None
    part = _run_part(model, cb, sentences, heard, name, grid, searched)
    save_part(out, part)
    return {"score": part.result.get("score")}


def assemble_file(codebook, model_path, out, parts: dict, float16: bool = False) -> dict:
    """The codebook with the learned models of a finished validation search: ``parts``
    maps each part's name (:func:`search_names`, :func:`tail_names`) to its file. Without
    the phone-driven parts the codebook's own learned model is kept. The blend of unit
    selection and the learned model is scored here, on validation, once both tails are
    known (:func:`~vsynth.evaluate.learn.blend_part`). Returns the codebook's ``learned``
    summary (with ``audio_models``)."""
    model, cb, sentences = _load_for_learning(codebook, model_path)
    default_mode = None
    if f"post.{PHONES}" in parts:
        post, units = load_part(parts[f"post.{PHONES}"]), load_part(parts["units"])
        searched = [load_part(parts[n]) for n in searched_by(PHONES, parts)]
        blend = blend_part(model, sentences, units, searched, post, cb.fps)
        choice = combine(sentences, units, searched, post, blend)
        lm = finished(load_part(parts[f"final.{PHONES}"]), post, sentences, cb.fps)
        header, arrays = with_info(lm, sentences, choice).to_record()
        cb.learned = {"header": header, "arrays": arrays}
        default_mode = choice.default_mode
    cb.audio = {}
    for name in AUDIO_GRID:
        if f"post.{name}" in parts:
            post = load_part(parts[f"post.{name}"])
            lm = finished(load_part(parts[f"final.{name}"]), post, sentences, cb.fps)
            lm.info = {"trained_on": [s.name for s in sentences], "name": name,
                       "choice": {"criterion": CRITERION, "learned": post.result}}
            h, a = lm.to_record()
            cb.audio[name] = {"header": h, "arrays": a}
    cb.save(out, float16=float16)
    log.info("wrote %s: learned model on %d sentences; default mode %s; audio models %s", out,
             len(sentences), default_mode, sorted(cb.audio) or "none")
    info = cb.info()
    return dict(info["learned"], audio_models=info["audio_models"])


def learn_file(codebook, model_path, out, grid: str = "full", float16: bool = False,
               audio_dir: str | os.PathLike | dict | None = None,
               keep_learned: bool = False) -> dict:
    """Train the learned model on a codebook file's sentences and write the codebook with
    it (``vsynth codebook learn``).

    ``grid`` is ``"full"`` or ``"quick"`` (:data:`vsynth.evaluate.learn.QUICK_GRID`). With
    ``audio_dir``, the folder of the sentences' recordings (``NAME.wav`` or the corpus's
    ``NAME.mpg``), the audio-driven models are trained and stored too
    (:mod:`vsynth.evaluate.learn_audio`); ``audio_dir`` may also map each sentence name to
    its file. ``keep_learned`` keeps the codebook's phone-driven model as it is and trains
    only the audio models. Returns the codebook's ``learned`` summary (with
    ``audio_models``).

    The search runs part by part (:func:`search_names`, :func:`tail_names`), each part
    saved and read back as the speaker build's tasks save and read theirs, so the two
    make the same codebook."""
    model, cb, sentences = _load_for_learning(codebook, model_path)
    if keep_learned and (cb.learned is None or audio_dir is None):
        raise VsynthError(f"{codebook}: keeping the learned model needs one, and the "
                          "recordings to train the audio models from")
    audio, phones = audio_dir is not None, not keep_learned
    heard = with_acoustics(sentences, audio_dir=audio_dir) if audio else None
    with tempfile.TemporaryDirectory(prefix="vsynth-learn-") as tmp:
        parts = {}
        for name in search_names(grid, audio, phones):
            parts[name] = Path(tmp) / f"{name}.npz"
            save_part(parts[name], _run_part(model, cb, sentences, heard, name, grid))
        for name in tail_names(audio, phones):
            searched = [parts[n] for n in searched_by(name, search_names(grid, audio, phones))]
            parts[name] = Path(tmp) / f"{name}.npz"
            save_part(parts[name], _run_part(model, cb, sentences, heard, name, grid,
                                             searched))
        return assemble_file(codebook, model_path, out, parts, float16)


def codebook_info(path: str | os.PathLike | None) -> dict:
    """A codebook's summary (default: the bundled speaker's)."""
    return load_codebook(path or default_codebook_path()).info()


def similarity_matrix(path: str | os.PathLike | None, mode: str
                      ) -> tuple[list[str], np.ndarray, float]:
    """The phoneme similarity matrix of a driving mode over the phones the codebook has
    (default: the bundled speaker's).

    Returns
    -------
    labels : list of str
    S : ndarray, shape (n_phones, n_phones)
    nu : float
        The spread it was made with.
    """
    cb = load_codebook(path or default_codebook_path())
    present = sorted({int(p) for p in cb.unit_phone})
    return ([cb.phone_set[i] for i in present], cb.similarity[mode][np.ix_(present, present)],
            float(cb.sim_info[mode]["nu"]))


def plot_similarity(path: str | os.PathLike | None, mode: str, png: str | os.PathLike
                    ) -> Path:
    """Draw :func:`similarity_matrix` as a heat map with phone labels into ``png``
    (atomically); returns the file written."""
    import matplotlib  # here: only this drawing needs it (seconds of import)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels, S, nu = similarity_matrix(path, mode)
    fig, ax = plt.subplots(figsize=(9, 8))
    im = ax.imshow(S, cmap="viridis", vmin=0, vmax=1)
    ax.set_xticks(range(len(labels)), labels, rotation=90, fontsize=8)
    ax.set_yticks(range(len(labels)), labels, fontsize=8)
    ax.set_title(f"phoneme similarity S (mode {mode}, ν = {nu:.3g})")
    fig.colorbar(im, ax=ax, shrink=0.8)
    fig.tight_layout()
    tmp, final = atomic_path(png, ".png")
    fig.savefig(tmp, dpi=100)
    tmp.replace(final)
    log.info("wrote %s", final)
    return final
