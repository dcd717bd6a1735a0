"""Finding the clips of a corpus folder."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from vsynth.errors import VsynthError

__all__ = ["Clip", "list_clips", "VIDEO_SUFFIXES"]

VIDEO_SUFFIXES = (".mpg", ".mp4", ".avi", ".mkv", ".mov")


@dataclass(frozen=True)
class Clip:
    """One recorded sentence: its name, video file and (optional) word alignment file."""

    name: str
    video: Path
    align: Path | None


def list_clips(root: str | os.PathLike) -> list[Clip]:
    """The clips of a corpus, sorted by name.

    ``root`` is either a folder with ``video/`` (and optionally ``align/``) subfolders, or a
    folder of video files (alignments, if any, beside them as ``NAME.align``).
    """
    root = Path(root)
    vdir = root / "video" if (root / "video").is_dir() else root
    adir = root / "align" if (root / "align").is_dir() else vdir
    if not vdir.is_dir():
        raise VsynthError(f"{root}: not a corpus folder (no video files)")
    clips = []
    for v in sorted(vdir.iterdir()):
        if v.suffix.lower() in VIDEO_SUFFIXES and v.is_file():
            a = adir / f"{v.stem}.align"
            clips.append(Clip(v.stem, v, a if a.is_file() else None))
    if not clips:
        raise VsynthError(f"{root}: no video files ({', '.join(VIDEO_SUFFIXES)})")
    return clips
