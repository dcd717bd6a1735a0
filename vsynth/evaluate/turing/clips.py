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


def make_clips(corpus: str | os.PathLike, k: int, modes: Sequence[str],
               seed: int) -> list[SentenceClips]:
    """Render the real and synthetic clips of ``k`` held-out sentences of a corpus.

    INTEGRATION POINT for the synthesis layer. The intended flow per held-out sentence
    (chosen from the corpus with ``seed``): track the recording and render the track with
    the face model (the "real", model-encoded clip); synthesise the sentence from a
    codebook built without it, once per driving mode, and render each; take the eye line
    from the rendered shapes' eye landmarks.

    Raises
    ------
    VsynthError
        If :mod:`vsynth.synth` cannot be imported (synthesis is not built yet).
    NotImplementedError
        If it can be imported but this function has not been wired to it yet.
    """
    try:
        import vsynth.synth  # noqa: F401
    except ImportError as e:
        raise VsynthError(
            "synthesis is not available yet (vsynth.synth cannot be imported: "
            f"{e}); build a study from rendered clips instead with "
            "'vsynth turing prepare --from-clips DIR' "
            "(DIR/<sentence>/real.mp4 and DIR/<sentence>/<mode>.mp4)") from e
    raise NotImplementedError(
        "vsynth.evaluate.turing.clips.make_clips: wire the synthesiser in here "
        f"(corpus={corpus}, k={k}, modes={list(modes)}, seed={seed})")
