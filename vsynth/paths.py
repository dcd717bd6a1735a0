"""Where a speaker's files are: the bundled default speaker, and speaker folders made by
``vsynth speaker build``.

A speaker folder holds ``speaker.json`` (the manifest), ``model.npz`` and ``codebook.npz``
beside the material they were built from; :func:`speaker_files` finds the two files, and
:func:`model_path` / :func:`codebook_path` accept a model file, a speaker folder or nothing
(the bundled speaker), so every command and daemon that takes a model takes a folder too.

This module only locates files (any layer may import it); the build is
:mod:`vsynth.speaker`.
"""

from __future__ import annotations

import json
import os
from importlib import resources
from pathlib import Path

from vsynth.errors import ModelError

__all__ = ["default_model_path", "default_codebook_path", "speaker_files", "model_path",
           "codebook_path", "MANIFEST"]

MANIFEST = "speaker.json"


def _data(name: str) -> Path:
    p = Path(str(resources.files("vsynth") / "data" / name))
    if not p.is_file():
        raise ModelError(f"the bundled default speaker is missing ({p}); reinstall vsynth or "
                         "give a model with -m")
    return p


def default_model_path() -> Path:
    """Path of the bundled face model."""
    return _data("default_model.npz")


def default_codebook_path() -> Path:
    """Path of the bundled synthesis codebook."""
    return _data("default_codebook.npz")


def speaker_files(folder: str | os.PathLike) -> tuple[Path, Path]:
    """The ``(model, codebook)`` files of a speaker folder, as its manifest names them.

    Raises
    ------
    ModelError
        If the folder has no readable manifest or the build did not get that far.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such speaker folder")
    man = folder / MANIFEST
    try:
        m = json.loads(man.read_text())
        files = m["files"]
    except FileNotFoundError:
        raise ModelError(f"{folder}: not a speaker folder (no {MANIFEST}; make one with "
                         "'vsynth speaker build')") from None
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ModelError(f"{man}: unreadable speaker manifest ({e})") from None
    out = []
    for what in ("model", "codebook"):
        name = files.get(what) if isinstance(files, dict) else None
        p = folder / name if name else None
        if p is None or not p.is_file():
            raise ModelError(f"{folder}: the speaker has no {what} yet (the build stopped "
                             f"before it; see {man})")
        out.append(p)
    return out[0], out[1]


def model_path(path: str | os.PathLike | None) -> Path:
    """A model file given as itself, as a speaker folder, or as nothing (the bundled one)."""
    if not path:
        return default_model_path()
    return speaker_files(path)[0] if Path(path).is_dir() else Path(path)


def codebook_path(path: str | os.PathLike | None) -> Path:
    """A codebook file given as itself, as a speaker folder, or as nothing (the bundled one)."""
    if not path:
        return default_codebook_path()
    return speaker_files(path)[1] if Path(path).is_dir() else Path(path)
