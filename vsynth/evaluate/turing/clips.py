"""Where a study's clips come from: rendered MP4 pairs on disk, or (later) the synthesiser."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from vsynth.errors import VsynthError
from vsynth.video import read_frames, video_info

from .study import MODE_RE, SentenceClips

__all__ = ["DEFAULT_MASK_FRACTION", "clips_from_folder", "folder_fps", "make_clips"]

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


def make_clips(corpus: str | os.PathLike, k: int, modes: Sequence[str], seed: int,
               model_path: str | os.PathLike | None = None,
               codebook_path: str | os.PathLike | None = None) -> list[SentenceClips]:
    """Render the real and synthetic clips of ``k`` held-out sentences of a corpus.

    Sentences are drawn (seeded) from the corpus clips that the codebook holds. The "real"
    clip is the sentence's track (the tracker's output, as stored in the codebook)
    rendered through the model: model-encoded video, as the paper plays it. Each synthetic
    clip is the same sentence synthesised, on its own phone timings, from the codebook
    with that sentence's units excluded (leave-one-out), once per driving mode. Both are
    drawn at the background frame's head pose and lighting, so head motion (which the
    synthesiser does not model) cannot give the real clip away, and the eye line is taken
    from the rendered eye landmarks.

    Raises
    ------
    VsynthError
        If none of the corpus's clips is in the codebook, or ``k`` is larger than the
        number that are.
    """
    import numpy as np

    from vsynth.codebook import load_codebook
    from vsynth.corpus import list_clips
    from vsynth.geometry import IBUG68
    from vsynth.model import load_model
    from vsynth.render import Renderer
    from vsynth.speaker import default_codebook_path, default_model_path
    from vsynth.synth import Synthesiser, SynthesisOptions

    model = load_model(model_path or default_model_path())
    cb = load_codebook(codebook_path or default_codebook_path(), model.model_id)
    names = {c.name for c in list_clips(corpus)}
    held = sorted(i for i, n in enumerate(cb.names) if n in names)
    if not held:
        raise VsynthError(f"{corpus}: none of its clips is in the codebook; track and align "
                          "them and add them (vsynth codebook add), or use --from-clips")
    if k > len(held):
        raise VsynthError(f"{corpus}: only {len(held)} of its clips are in the codebook, "
                          f"{k} asked for")
    chosen = sorted(np.random.default_rng(seed).choice(held, k, replace=False).tolist())
    syn = Synthesiser(model, cb)
    rest = cb.background_params if cb.background_params is not None else model.mean_params()
    render = Renderer(model, background=cb.background)
    eyes = IBUG68["eyes"] if model.shape.n_points == 68 else None
    out = []
    for s in chosen:
        real = np.array(cb.params[cb.offsets[s]:cb.offsets[s + 1]], np.float32)
        real[:, :6] = rest[:6]
        synth = {m: syn.trajectory(cb.sentence_phones(s), SynthesisOptions(mode=m), rest,
                                   exclude={s})[:len(real)] for m in modes}
        tracks = [real, *synth.values()]
        if eyes is not None:
            eye_y = max(float(model.landmarks(p)[eyes, 1].max()) for t in tracks for p in t)
        else:
            eye_y = DEFAULT_MASK_FRACTION * render.size[0]
        out.append(SentenceClips(
            sentence=cb.names[s], real=np.stack(list(render.frames(real))),
            synthetic={m: np.stack(list(render.frames(t))) for m, t in synth.items()},
            eye_y=(eye_y + 2.0) * render.scale))
    return out
