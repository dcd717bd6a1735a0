"""A Turing-test study folder: masked clips under opaque ids, a manifest, and a key.

Layout of a study folder::

    manifest.json      what a viewer may know: study id, seed, clip ids in the seeded order
    key.json           the answers (which clip is real, its sentence and mode); never served
    clips/<id>.mp4     H.264 yuv420p MP4s, no audio, named by a random 32-hex-digit id
    answers.sqlite     created by the server (see :mod:`.store`)

Every clip is masked the same way (rows above the eye line set to flat grey), encoded with
the same settings, written in the shuffled order and given the same modification time, so
nothing but the picture content tells a real clip from a synthetic one.
"""

from __future__ import annotations

import json
import os
import random
import re
import secrets
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vsynth.errors import FormatError, VsynthError
from vsynth.npzfile import atomic_write_bytes
from vsynth.video import write_video

__all__ = [
    "SentenceClips",
    "Study",
    "MASK_GREY",
    "CLIP_ID_RE",
    "mask_above",
    "write_study",
    "load_study",
]

MASK_GREY = 128
CLIP_ID_RE = re.compile(r"[0-9a-f]{32}")
MODE_RE = re.compile(r"[a-z][a-z0-9_-]{0,31}")
MANIFEST_KIND, KEY_KIND, FORMAT_VERSION = "vsynth-turing-study", "vsynth-turing-key", 1
_CLIP_MTIME = 946684800  # 2000-01-01: every clip gets the same time stamp


@dataclass
class SentenceClips:
    """The clips of one held-out sentence.

    Parameters
    ----------
    sentence : str
        Sentence id (kept in the key only).
    real : ndarray, shape (n_frames, H, W, 3), uint8, BGR
        The real clip (model-encoded tracker output).
    synthetic : dict of str to ndarray, each (n_frames_m, H, W, 3) uint8 BGR
        One synthetic clip per driving mode.
    eye_y : float or ndarray (n_frames,) or dict, optional
        Eye line: rows above it (``y < eye_y``) are masked to flat grey. One value for
        every clip of the sentence, one per frame, or a dict keyed by ``"real"`` and the
        mode names (each a value or a per-frame array). ``None`` masks nothing.
    """

    sentence: str
    real: np.ndarray
    synthetic: dict[str, np.ndarray]
    eye_y: float | np.ndarray | Mapping[str, float | np.ndarray] | None = None


@dataclass
class Study:
    """A loaded, checked study folder.

    Attributes
    ----------
    path : Path
    study_id : str
    seed : int
    order : list of str
        Clip ids in the seeded base order.
    key : dict of str to dict
        Per clip id: ``{"real": bool, "sentence": str, "mode": str or None}``.
    modes : list of str
    sentences : list of str
    per_viewer_shuffle : bool
    """

    path: Path
    study_id: str
    seed: int
    order: list[str]
    key: dict[str, dict]
    modes: list[str]
    sentences: list[str]
    per_viewer_shuffle: bool = True
    fps: float = 25.0
    _clip_set: frozenset = field(default=frozenset(), repr=False)

    def clip_path(self, clip_id: str) -> Path:
        """Path of a clip, or ``KeyError`` for an id that is not in the study."""
        if clip_id not in self._clip_set:
            raise KeyError(clip_id)
        return self.path / "clips" / f"{clip_id}.mp4"

    def viewer_order(self, viewer: str) -> list[str]:
        """The order in which ``viewer`` sees the clips (seeded by study seed and viewer)."""
        order = list(self.order)
        if self.per_viewer_shuffle:
            random.Random(f"{self.seed}:{viewer}").shuffle(order)
        return order


def mask_above(frames: np.ndarray, eye_y, grey: int = MASK_GREY) -> np.ndarray:
    """Set every pixel above the eye line to flat grey.

    Parameters
    ----------
    frames : ndarray, shape (n_frames, H, W, 3), uint8
    eye_y : float or array_like, shape (n_frames,), or None
        Row of the eye line per clip or per frame; rows ``y < ceil(eye_y)`` are masked.
        Values are clipped to ``[0, H]``. ``None`` returns a copy unchanged.
    grey : int

    Returns
    -------
    masked : ndarray, same shape, uint8
    """
    frames = _check_frames(frames, "frames")
    out = frames.copy()
    if eye_y is None:
        return out
    n, h = frames.shape[:2]
    y = np.asarray(eye_y, dtype=np.float64)
    if y.ndim == 0:
        y = np.full(n, float(y))
    if y.shape != (n,):
        raise VsynthError(f"eye line: expected one value or {n} values (one per frame), "
                          f"got shape {y.shape}")
    if not np.all(np.isfinite(y)):
        raise VsynthError("eye line: values must be finite")
    rows = np.clip(np.ceil(y), 0, h).astype(np.intp)
    above = np.arange(h)[None, :] < rows[:, None]  # (n, H)
    out[above] = grey
    return out


def _check_frames(frames, what: str) -> np.ndarray:
    a = np.asarray(frames)
    if a.dtype != np.uint8 or a.ndim != 4 or a.shape[-1] != 3 or a.shape[0] < 1:
        raise VsynthError(f"{what}: expected uint8 frames of shape (n_frames, H, W, 3), "
                          f"got {a.dtype} {a.shape}")
    return a


def _eye_for(eye_y, name: str):
    if isinstance(eye_y, Mapping):
        if name not in eye_y:
            raise VsynthError(f"eye line: no entry for clip {name!r}")
        return eye_y[name]
    return eye_y


def write_study(out_dir: str | os.PathLike, sentences: Sequence[SentenceClips], seed: int,
                fps: float = 25.0, crf: int = 20, per_viewer_shuffle: bool = True) -> Study:
    """Mask, encode and write a study folder.

    Parameters
    ----------
    out_dir : path-like
        Must not exist or be empty; the folder appears complete or not at all.
    sentences : sequence of SentenceClips
        Every sentence must have a synthetic clip for the same modes, and every clip the
        same frame size (so the size of the picture reveals nothing).
    seed : int
        Seeds the clip order (clip ids themselves come from :mod:`secrets`).
    fps, crf : float, int
        Encoding settings, the same for every clip.
    per_viewer_shuffle : bool
        Each viewer sees the clips in an order seeded by the study seed and the viewer id;
        otherwise every viewer sees the manifest order.

    Returns
    -------
    Study
    """
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise VsynthError(f"{out}: already exists and is not an empty folder")
    if not sentences:
        raise VsynthError("a study needs at least one sentence")
    modes = list(sentences[0].synthetic)
    if not modes:
        raise VsynthError(f"sentence {sentences[0].sentence!r}: no synthetic clips")
    seen, shape = set(), None
    jobs = []  # (clip_id, frames, eye, key entry)
    for s in sentences:
        if s.sentence in seen:
            raise VsynthError(f"sentence {s.sentence!r} appears twice")
        seen.add(s.sentence)
        if set(s.synthetic) != set(modes):
            raise VsynthError(f"sentence {s.sentence!r}: modes {sorted(s.synthetic)} differ "
                              f"from {modes}")
        for name, frames, mode in [("real", s.real, None)] + [
                (m, s.synthetic[m], m) for m in modes]:
            if mode is not None and not MODE_RE.fullmatch(mode):
                raise VsynthError(f"mode name {mode!r}: use lower-case letters, digits, - or _")
            frames = _check_frames(frames, f"sentence {s.sentence!r}, clip {name!r}")
            if shape is None:
                shape = frames.shape[1:3]
            elif frames.shape[1:3] != shape:
                raise VsynthError(f"sentence {s.sentence!r}, clip {name!r}: frame size "
                                  f"{frames.shape[1:3]} differs from {shape}; every clip of "
                                  "a study must have the same size")
            jobs.append((secrets.token_hex(16), frames, _eye_for(s.eye_y, name),
                         {"real": mode is None, "sentence": s.sentence, "mode": mode}))
    if shape[0] % 2 or shape[1] % 2:
        raise VsynthError(f"frame size {shape}: H.264 needs an even width and height")
    rng = random.Random(seed)
    rng.shuffle(jobs)
    study_id = secrets.token_hex(8)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        (tmp / "clips").mkdir()
        for clip_id, frames, eye, _ in jobs:  # written in shuffled order
            path = tmp / "clips" / f"{clip_id}.mp4"
            write_video(path, mask_above(frames, eye), fps=fps, crf=crf)
        for clip_id, *_ in jobs:
            os.utime(tmp / "clips" / f"{clip_id}.mp4", (_CLIP_MTIME, _CLIP_MTIME))
        manifest = {"kind": MANIFEST_KIND, "format_version": FORMAT_VERSION,
                    "study": study_id, "seed": int(seed), "fps": float(fps),
                    "per_viewer_shuffle": bool(per_viewer_shuffle),
                    "clips": [j[0] for j in jobs]}
        key = {"kind": KEY_KIND, "format_version": FORMAT_VERSION, "study": study_id,
               "modes": modes, "sentences": [s.sentence for s in sentences],
               "clips": {j[0]: j[3] for j in sorted(jobs, key=lambda j: j[0])}}
        atomic_write_bytes(tmp / "manifest.json", json.dumps(manifest, indent=1).encode())
        atomic_write_bytes(tmp / "key.json", json.dumps(key, indent=1).encode())
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return load_study(out)


def _read_json(path: Path, kind: str) -> dict:
    if not path.is_file():
        raise FormatError(f"{path}: missing (is this a study folder made by "
                          "'vsynth turing prepare'?)")
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise FormatError(f"{path}: not valid JSON ({e})") from e
    if not isinstance(d, dict) or d.get("kind") != kind:
        raise FormatError(f"{path}: not a {kind} file")
    if d.get("format_version") != FORMAT_VERSION:
        raise FormatError(f"{path}: format version {d.get('format_version')!r} is not "
                          f"{FORMAT_VERSION}")
    return d


def load_study(path: str | os.PathLike) -> Study:
    """Load and check a study folder.

    Raises
    ------
    FormatError
        If the manifest or key is missing or malformed, they disagree, or any clip file is
        missing or empty (all missing clips are named).
    """
    path = Path(path)
    if not path.is_dir():
        raise FormatError(f"{path}: no such study folder")
    m = _read_json(path / "manifest.json", MANIFEST_KIND)
    k = _read_json(path / "key.json", KEY_KIND)
    where = f"{path / 'manifest.json'}"
    try:
        study_id, seed, clips = str(m["study"]), int(m["seed"]), list(m["clips"])
        entries, modes = dict(k["clips"]), list(k["modes"])
        sentences = list(k["sentences"])
        shuffle, fps = bool(m.get("per_viewer_shuffle", True)), float(m.get("fps", 25.0))
    except (KeyError, TypeError, ValueError) as e:
        raise FormatError(f"{where}: missing or malformed entry ({e})") from e
    if k.get("study") != study_id:
        raise FormatError(f"{path / 'key.json'}: belongs to study {k.get('study')!r}, "
                          f"not {study_id!r}")
    bad = [c for c in clips if not isinstance(c, str) or not CLIP_ID_RE.fullmatch(c)]
    if bad:
        raise FormatError(f"{where}: malformed clip ids {bad[:3]}")
    if len(set(clips)) != len(clips) or not clips:
        raise FormatError(f"{where}: clip list is empty or has duplicates")
    if set(entries) != set(clips):
        raise FormatError(f"{path / 'key.json'}: clip ids do not match the manifest")
    for c, e in entries.items():
        if (not isinstance(e, dict) or not isinstance(e.get("real"), bool)
                or (e["real"] and e.get("mode") is not None)
                or (not e["real"] and e.get("mode") not in modes)):
            raise FormatError(f"{path / 'key.json'}: malformed entry for clip {c}")
    missing = [c for c in clips
               if not (path / "clips" / f"{c}.mp4").is_file()
               or (path / "clips" / f"{c}.mp4").stat().st_size == 0]
    if missing:
        raise FormatError(f"{path}: {len(missing)} of {len(clips)} clips are missing or "
                          f"empty: " + ", ".join(f"clips/{c}.mp4" for c in missing[:5])
                          + (" ..." if len(missing) > 5 else ""))
    return Study(path=path, study_id=study_id, seed=seed, order=clips, key=entries,
                 modes=modes, sentences=sentences, per_viewer_shuffle=shuffle, fps=fps,
                 _clip_set=frozenset(clips))
