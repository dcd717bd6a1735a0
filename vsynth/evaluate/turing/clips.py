"""Where a study's clips come from: rendered MP4 pairs on disk, or the synthesiser."""

from __future__ import annotations

import logging
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from vsynth.codebook import MODES, load_codebook
from vsynth.corpus import list_clips
from vsynth.errors import VsynthError
from vsynth.evaluate.protocol import load_sentences
from vsynth.fit import DEFAULT_ALGORITHM, FaceDetector, Track, Tracker, make_fitter, save_track
from vsynth.geometry import IBUG68
from vsynth.model import load_model
from vsynth.paths import default_codebook_path, default_model_path
from vsynth.render import Renderer
from vsynth.speech.batch import Clip, align_clip
from vsynth.synth import LEARNED_MODES, Synthesiser, SynthesisOptions
from vsynth.video import read_frames, video_info

from .study import MODE_RE, SentenceClips

__all__ = ["DEFAULT_MASK_FRACTION", "clips_from_folder", "folder_fps", "make_clips"]

log = logging.getLogger(__name__)

DEFAULT_MASK_FRACTION = 0.5


def clips_from_folder(folder: str | os.PathLike, modes: Sequence[str] | None = None,
                      mask_above: float | None = None,
                      mask_fraction: float = DEFAULT_MASK_FRACTION,
                      sentences: int | None = None) -> list[SentenceClips]:
    """Read ``DIR/<sentence>/real.mp4`` and ``DIR/<sentence>/<mode>.mp4`` into clips.

    Parameters
    ----------
    folder : path-like
        One sub-folder per sentence (sorted by name).
    modes : sequence of str, optional
        Modes to use; by default the ``*.mp4`` names (other than ``real``) of the first
        sentence. Every sentence must have every mode.
    mask_above : float, optional
        Eye line in pixels (rows above it are masked); overrides ``mask_fraction``.
    mask_fraction : float
        Eye line as a fraction of the frame height, used when ``mask_above`` is not given.
    sentences : int, optional
        Use only the first this many sentences.

    Returns
    -------
    list of SentenceClips
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise VsynthError(f"{folder}: no such folder of clips")
    if mask_above is None and not 0.0 <= mask_fraction <= 1.0:
        raise VsynthError(f"mask fraction {mask_fraction} is not within [0, 1]")
    dirs = sorted(d for d in folder.iterdir() if d.is_dir() and not d.name.startswith("."))
    if not dirs:
        raise VsynthError(f"{folder}: no sentence folders (expected "
                          "DIR/<sentence>/real.mp4 and DIR/<sentence>/<mode>.mp4)")
    if modes is None:
        modes = sorted(p.stem for p in dirs[0].glob("*.mp4") if p.stem != "real")
    modes = list(modes)
    if not modes:
        raise VsynthError(f"{dirs[0]}: no synthetic clips (<mode>.mp4 beside real.mp4)")
    for m in modes:
        if not MODE_RE.fullmatch(m):
            raise VsynthError(f"mode name {m!r}: use lower-case letters, digits, - or _")
    if sentences is not None:
        if sentences < 1:
            raise VsynthError(f"--sentences {sentences}: need at least one")
        if sentences > len(dirs):
            raise VsynthError(f"{folder}: only {len(dirs)} sentence folders, "
                              f"{sentences} asked for")
        dirs = dirs[:sentences]
    missing = [str(d / f"{n}.mp4") for d in dirs for n in ["real", *modes]
               if not (d / f"{n}.mp4").is_file()]
    if missing:
        raise VsynthError(f"{folder}: {len(missing)} clips missing: "
                          + ", ".join(missing[:5]) + (" ..." if len(missing) > 5 else ""))
    out = []
    for d in dirs:
        real = read_frames(d / "real.mp4")
        eye = mask_above if mask_above is not None else mask_fraction * real.shape[1]
        out.append(SentenceClips(sentence=d.name, real=real,
                                 synthetic={m: read_frames(d / f"{m}.mp4") for m in modes},
                                 eye_y=float(eye)))
    return out


def folder_fps(folder: str | os.PathLike) -> float:
    """Frame rate of the first sentence's ``real.mp4`` in a clip folder (25 if unknown)."""
    dirs = sorted(d for d in Path(folder).iterdir() if d.is_dir() and not d.name.startswith("."))
    for d in dirs:
        if (d / "real.mp4").is_file():
            return float(video_info(d / "real.mp4")["fps"] or 25.0)
    return 25.0


def make_clips(corpus: str | os.PathLike, k: int, modes: Sequence[str] | None, seed: int,
               model_path: str | os.PathLike | None = None,
               codebook_path: str | os.PathLike | None = None,
               work: str | os.PathLike | None = None) -> list[SentenceClips]:
    """Render the real and synthetic clips of ``k`` sentences of a recorded corpus.

    Sentences are drawn (seeded) from the corpus's clips that the codebook does *not*
    hold, the held-out case: each is tracked with the model and force-aligned to its
    transcript (cached in ``work``, a temporary folder by default; a clip the tracker
    loses is skipped with a warning), and synthesised on its own phone timings in every
    mode of ``modes`` (default: the codebook's chosen default mode, see
    :meth:`~vsynth.synth.Synthesiser.default_mode`, and the paper's three). When fewer than
    ``k`` such clips are usable, codebook sentences are used instead, each synthesised
    leave-one-out (its own units excluded); the learned mode, trained on every codebook
    sentence, cannot leave one out: asked for, it is refused; in the default modes, it is
    left out with a warning. The "real" clip is the sentence's track rendered through the
    model: model-encoded video, as the paper plays it. Both are drawn at the background
    frame's head pose and lighting, so head motion (which the synthesiser does not model)
    cannot give the real clip away, and the eye line is taken from the rendered eye
    landmarks.

    Raises
    ------
    VsynthError
        If the corpus has fewer than ``k`` usable clips, or the learned mode is asked for
        with codebook sentences.
    """
    model = load_model(model_path or default_model_path())
    cb = load_codebook(codebook_path or default_codebook_path(), model.model_id)
    clips = list_clips(corpus)
    if not clips:
        raise VsynthError(f"{corpus}: no clips (expected video/NAME.mpg)")
    in_cb = {n: i for i, n in enumerate(cb.names)}
    new = [c for c in clips if c.name not in in_cb]
    syn = Synthesiser(model, cb)
    explicit = modes is not None
    if modes is None:
        modes = list(dict.fromkeys([syn.default_mode(), *MODES]))
    rng = np.random.default_rng(seed)
    sentences = []  # (name, real params, phones, excluded codebook sentences)
    with tempfile.TemporaryDirectory(prefix="vsynth-turing-") as tmp:
        for i in rng.permutation(len(new)) if len(new) >= k else []:
            try:
                params, phones = _track_and_align(model, new[i], work or tmp)
            except VsynthError as e:
                log.warning("%s: skipped (%s)", new[i].name, e)
                continue
            sentences.append((new[i].name, params, phones, frozenset()))
            if len(sentences) == k:
                break
    if len(sentences) < k:
        held = sorted(in_cb[c.name] for c in clips if c.name in in_cb)
        if k > len(held):
            raise VsynthError(f"{corpus}: {len(sentences)} usable clips the codebook lacks and "
                              f"{len(held)} it holds: too few for {k}")
        learned = [m for m in modes if m in LEARNED_MODES
                   or (m == "auto" and syn.default_mode() in LEARNED_MODES)]
        if learned and explicit:
            raise VsynthError(f"{corpus}: too few clips the codebook lacks, and the learned "
                              "mode was trained on the others; give recordings the codebook "
                              "does not hold, or unit-selection modes only")
        if learned:
            log.warning("too few clips the codebook lacks: codebook sentences, left out one at "
                        "a time, and without the learned mode (trained on them)")
            modes = [m for m in modes if m not in learned]
        sentences = [(cb.names[s], cb.params[cb.offsets[s]:cb.offsets[s + 1]],
                      cb.sentence_phones(s), frozenset({s}))
                     for s in sorted(rng.choice(held, k, replace=False).tolist())]
    rest = cb.background_params if cb.background_params is not None else model.mean_params()
    return [_render(syn, sentence, modes, rest) for sentence in sentences]


def _render(syn: Synthesiser, sentence: tuple, modes: Sequence[str], rest: np.ndarray
            ) -> SentenceClips:
    """One sentence's (name, real params, phones, excluded codebook sentences) real and
    synthetic clips at the background frame's pose ``rest``."""
    name, params, phones, exclude = sentence
    model = syn.model
    render = Renderer(model, background=syn.codebook.background)
    real = np.array(params, np.float32)
    real[:, :6] = rest[:6]
    synth = {m: syn.trajectory(phones, SynthesisOptions(mode=m), rest,
                               exclude=exclude)[:len(real)]
             for m in modes}
    tracks = [real, *synth.values()]
    if model.shape.n_points == 68:
        eyes = IBUG68["eyes"]
        eye_y = max(float(model.landmarks(p)[eyes, 1].max()) for t in tracks for p in t)
    else:
        eye_y = DEFAULT_MASK_FRACTION * render.size[0]
    return SentenceClips(sentence=name, real=np.stack(list(render.frames(real))),
                         synthetic={m: np.stack(list(render.frames(t)))
                                    for m, t in synth.items()},
                         eye_y=(eye_y + 2.0) * render.scale)


def _track_and_align(model, clip, work) -> tuple:
    """Track a clip with ``model`` and force-align it (both cached in ``work``): its
    parameters (n_frames, n_params), lost frames interpolated, and its phones."""
    folder = Path(work)
    (folder / "tracks").mkdir(parents=True, exist_ok=True)
    (folder / "align").mkdir(parents=True, exist_ok=True)
    tpath = folder / "tracks" / f"{clip.name}.npz"
    if not tpath.is_file():
        frames = read_frames(clip.video)
        tracker = Tracker(make_fitter(model, DEFAULT_ALGORITHM), FaceDetector())
        save_track(tpath, Track.from_steps(tracker.track(frames), 25.0, model.model_id,
                                           str(clip.video), tracker.fitter.name))
    if not (folder / "align" / f"{clip.name}.TextGrid").is_file():
        r = align_clip(Clip(clip.name, clip.video, clip.align), folder / "align")
        if r.error:
            raise VsynthError(f"{clip.video}: cannot align: {r.error}")
    got = load_sentences(folder / "tracks", folder / "align", [clip.name], model.model_id)
    if not got:
        raise VsynthError(f"{clip.video}: the tracker lost too many frames to use it")
    return got[0].params, got[0].phones
