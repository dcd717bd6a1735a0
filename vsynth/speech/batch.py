"""Aligning a whole corpus (GRID layout) in parallel, and scoring word boundaries.

A corpus folder holds ``video/NAME.mpg`` (or ``audio/NAME.wav``) and, optionally,
``align/NAME.align``; the transcript comes from the ``.align`` words, else from the GRID
file name (``bbaf2n`` -> "bin blue at f two now"), else from ``NAME.txt`` beside the media.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from concurrent.futures import as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vsynth.errors import SpeechError, VsynthError
from vsynth.parallel import process_pool
from vsynth.progress import progress
from vsynth.speech.align import SAMPLE_RATE, Aligner, Alignment
from vsynth.speech.alignfiles import read_align, write_textgrid
from vsynth.speech.audio import load_audio
from vsynth.speech.segments import Segment

__all__ = [
    "Clip",
    "ClipResult",
    "find_clips",
    "grid_transcript",
    "align_clip",
    "align_corpus",
    "word_boundary_errors",
    "boundary_summary",
]

_GRID = [
    {"b": "bin", "l": "lay", "p": "place", "s": "set"},
    {"b": "blue", "g": "green", "r": "red", "w": "white"},
    {"a": "at", "b": "by", "i": "in", "w": "with"},
    None,
    {**{str(i): w for i, w in enumerate("zero one two three four five six seven eight nine"
                                        .split())}, "z": "zero"},
    {"a": "again", "n": "now", "p": "please", "s": "soon"},
]
_MEDIA = (".mpg", ".mp4", ".avi", ".mov", ".wav", ".flac", ".mp3", ".ogg")


def grid_transcript(name: str) -> list[str]:
    """The sentence a GRID file name spells: ``"bbaf2n"`` -> ``bin blue at f two now``.

    The digit ``z`` is zero; a prefix ending in ``_`` (``id2_vcd_swwp2s``) is ignored.

    Raises
    ------
    SpeechError
        If the name is not a GRID sentence code.
    """
    name = name.rsplit("_", 1)[-1]
    if len(name) != 6:
        raise SpeechError(f"{name!r} is not a GRID sentence code (six characters)")
    out = []
    for ch, table in zip(name.lower(), _GRID, strict=True):
        if table is None:
            if not ch.isalpha() or ch == "w":
                raise SpeechError(f"{name!r}: {ch!r} is not a GRID letter")
            out.append(ch)
        elif ch in table:
            out.append(table[ch])
        else:
            raise SpeechError(f"{name!r} is not a GRID sentence code ({ch!r})")
    return out


@dataclass(frozen=True)
class Clip:
    """One clip of a corpus: media file, reference ``.align`` (optional), name."""

    name: str
    media: Path
    align: Path | None = None


@dataclass
class ClipResult:
    """Outcome of aligning one clip; ``error`` is set (and the rest empty) on failure."""

    name: str
    words: list[Segment] = field(default_factory=list)
    phones: list[Segment] = field(default_factory=list)
    reference: list[Segment] = field(default_factory=list)
    seconds: float = 0.0
    error: str | None = None


def find_clips(corpus_dir: str | os.PathLike) -> list[Clip]:
    """List the clips of a corpus folder (GRID layout or media files side by side)."""
    root = Path(corpus_dir)
    if not root.is_dir():
        raise SpeechError(f"{root}: not a folder")
    media_dirs = [d for d in (root / "video", root / "audio") if d.is_dir()] or [root]
    align_dir = root / "align"
    clips: dict[str, Clip] = {}
    for d in media_dirs:
        for p in sorted(d.iterdir()):
            if p.suffix.lower() in _MEDIA and p.stem not in clips:
                code = p.stem.rsplit("_", 1)[-1]
                cands = [align_dir / f"{p.stem}.align", p.with_suffix(".align"),
                         align_dir / f"{code}.align", p.parent / f"{code}.align"]
                a = next((c for c in cands if c.is_file()), None)
                clips[p.stem] = Clip(p.stem, p, a)
    return sorted(clips.values(), key=lambda c: c.name)


def _transcript(clip: Clip) -> tuple[list[str], list[Segment]]:
    if clip.align is not None:
        ref = read_align(clip.align)
        return [s.label for s in ref if s.label not in ("sil", "sp")], ref
    txt = clip.media.with_suffix(".txt")
    if txt.is_file():
        return txt.read_text().split(), []
    return grid_transcript(clip.name), []


_WORKER: Aligner | None = None


def align_clip(clip: Clip, out_dir: str | os.PathLike | None = None,
               constrain: bool = False, aligner: Aligner | None = None) -> ClipResult:
    """Align one clip; failures are returned in :attr:`ClipResult.error`, never raised.

    Parameters
    ----------
    clip : Clip
    out_dir : path-like, optional
        Write ``NAME.TextGrid`` (tiers ``words``, ``phones``) there.
    constrain : bool
        Align each word inside its ``.align`` span (see :class:`Aligner`).
    aligner : Aligner, optional
        By default one per process.
    """
    global _WORKER
    t0 = time.perf_counter()
    try:
        if aligner is None:
            if _WORKER is None:
                _WORKER = Aligner()
            aligner = _WORKER
        words, ref = _transcript(clip)
        audio = load_audio(clip.media, SAMPLE_RATE)
        bounds = None
        if constrain:
            if not ref:
                raise SpeechError(f"{clip.name}: no .align file to constrain the words")
            bounds = [(s.start, s.end) for s in ref if s.label not in ("sil", "sp")]
        al: Alignment = aligner.align(audio, SAMPLE_RATE, words, bounds)
        if out_dir is not None:
            write_textgrid(Path(out_dir) / f"{clip.name}.TextGrid", al.words, al.phones)
        return ClipResult(clip.name, al.words, al.phones, ref, time.perf_counter() - t0)
    except VsynthError as e:
        return ClipResult(clip.name, seconds=time.perf_counter() - t0, error=str(e))
    except Exception as e:  # one bad clip must not stop the others
        return ClipResult(clip.name, seconds=time.perf_counter() - t0,
                          error=f"{type(e).__name__}: {e}")


def align_corpus(clips: Sequence[Clip], out_dir: str | os.PathLike | None = None,
                 jobs: int | None = None, constrain: bool = False,
                 show_progress: bool | None = None) -> list[ClipResult]:
    """Align many clips in parallel (one process per core), with a progress bar.

    Returns
    -------
    list of ClipResult
        In the order of ``clips``; failed clips carry their error.
    """
    jobs = jobs or os.cpu_count() or 1
    results: dict[str, ClipResult] = {}
    bar = progress(total=len(clips), desc="align", unit="clip",
                   disable=None if show_progress is None else not show_progress)
    if jobs == 1:
        for c in clips:
            results[c.name] = align_clip(c, out_dir, constrain)
            bar.update(1)
    else:
        with process_pool(jobs) as ex:
            futs = {ex.submit(align_clip, c, out_dir, constrain): c for c in clips}
            for f in as_completed(futs):
                c = futs[f]
                try:
                    results[c.name] = f.result()
                except Exception as e:  # a crashed worker
                    results[c.name] = ClipResult(c.name, error=f"{type(e).__name__}: {e}")
                bar.update(1)
    bar.close()
    return [results[c.name] for c in clips]


def word_boundary_errors(reference: Sequence[Segment], hypothesis: Sequence[Segment]
                         ) -> np.ndarray:
    """Absolute differences (s) of every word start and end, reference vs hypothesis.

    Silences and pauses are skipped; the words must agree in order.

    Returns
    -------
    ndarray, shape (2 * n_words,)
    """
    ref = [s for s in reference if s.label not in ("sil", "sp", "")]
    hyp = [s for s in hypothesis if s.label not in ("sil", "sp", "")]
    if len(ref) != len(hyp):
        raise SpeechError(f"{len(ref)} reference words but {len(hyp)} aligned words")
    err = []
    for r, h in zip(ref, hyp, strict=True):
        err += [abs(r.start - h.start), abs(r.end - h.end)]
    return np.asarray(err, dtype=np.float64)


def boundary_summary(results: Sequence[ClipResult]) -> dict:
    """Median / 90th percentile absolute word-boundary error (ms), share within 50 ms."""
    errs = [word_boundary_errors(r.reference, r.words) for r in results
            if r.error is None and r.reference]
    e = np.concatenate(errs) * 1000 if errs else np.zeros(0)
    ok = [r for r in results if r.error is None]
    return {
        "clips": len(ok),
        "failed": len(results) - len(ok),
        "boundaries": int(e.size),
        "median_word_boundary_err_ms": round(float(np.median(e)), 2) if e.size else None,
        "p90_word_boundary_err_ms": round(float(np.percentile(e, 90)), 2) if e.size else None,
        "within_50ms": round(float(np.mean(e <= 50.0)), 4) if e.size else None,
        "seconds_per_clip": round(float(np.mean([r.seconds for r in results])), 3)
        if results else None,
    }
