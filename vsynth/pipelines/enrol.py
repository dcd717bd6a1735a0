"""A new wearer's speaker from enrolment takes: align, track, codebook, learned model,
installed for ``vsynth say`` and the receiver.

The takes are a session folder of ``NAME.mp4`` (picture and sound), ``NAME.wav`` (the
sound) and ``NAME.txt`` (the prompted words), as ``tools/box/enrol.py`` records them.
:func:`process_session` runs, in ``WORK``:

1. *align*: each take's sound forced-aligned to its words (``WORK/align/NAME.TextGrid``);
2. *track*: each take's picture tracked with the wearer's face model (``WORK/tracks``);
3. *codebook*: built from every aligned and tracked take, or added to an existing
   codebook (``base_codebook``);
4. *learn*: the learned synthesis model and, hearing the takes' sound, the audio-driven
   models, every setting chosen on validation takes (from ``MIN_LEARN_SENTENCES`` takes
   on; fewer give unit selection only);
5. *install*: the model and the codebook copied into ``INSTALL`` with a ``speaker.json``
   naming them, so ``vsynth say -m INSTALL`` and the receiver's ``[model] path =
   "INSTALL/model.npz"`` find them.

Every step resumes: takes aligned or tracked already are not redone, and the codebook,
the learning and the installation are redone only when their inputs changed (the
record in ``WORK/enrol.json``, written atomically after each step).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from vsynth.codebook import load_codebook
from vsynth.errors import VsynthError
from vsynth.model import load_model
from vsynth.npzfile import atomic_path, atomic_write_bytes
from vsynth.paths import MANIFEST
from vsynth.pipelines.codebook import MIN_LEARN_SENTENCES, add_file, build_file, learn_file
from vsynth.pipelines.track import TrackOptions, track_videos
from vsynth.progress import progress
from vsynth.speech.batch import align_corpus, find_clips

__all__ = ["EnrolOptions", "process_session", "session_takes", "STATE", "INSTALL_KIND"]

log = logging.getLogger(__name__)

STATE = "enrol.json"
INSTALL_KIND = "vsynth.enrolment"
STEPS = ("align", "track", "codebook", "learn", "install")


@dataclass
class EnrolOptions:
    """How the takes become a speaker.

    Attributes
    ----------
    jobs : int
        Worker processes for alignment and tracking.
    grid : str
        The learned settings searched on validation: ``quick`` (the box's) or ``full``.
    audio_models : bool
        Also train the audio-driven models on the takes' sound.
    max_lost : float
        A take whose track lost more of its frames is left out of the codebook.
    float16 : bool
        Store the codebook at half size.
    """

    jobs: int = 2
    grid: str = "quick"
    audio_models: bool = True
    max_lost: float = 0.2
    float16: bool = False


def session_takes(session: str | os.PathLike) -> list[str]:
    """The complete takes of a session folder (``NAME.mp4``, ``.wav`` and ``.txt``
    present), sorted by name."""
    d = Path(session)
    if not d.is_dir():
        raise FileNotFoundError(f"{d}: no such session folder")
    return sorted(p.stem for p in d.glob("*.txt")
                  if (d / f"{p.stem}.mp4").is_file() and (d / f"{p.stem}.wav").is_file())


def _stamp(paths) -> str:
    """A key of files' names, sizes and times (what a step's result depends on)."""
    h = hashlib.sha256()
    for p in sorted(Path(x) for x in paths):
        st = p.stat()
        h.update(f"{p.name}:{st.st_size}:{st.st_mtime_ns};".encode())
    return h.hexdigest()[:24]


class _State:
    """``WORK/enrol.json``: each step's key and summary."""

    def __init__(self, work: Path):
        self.path = work / STATE
        self.data = {"steps": {}}
        if self.path.is_file():
            try:
                self.data = json.loads(self.path.read_text())
                self.data.setdefault("steps", {})
            except (OSError, ValueError) as e:
                raise VsynthError(f"{self.path}: unreadable enrolment record ({e}); move "
                                  "it away to redo every step") from None

    def current(self, step: str, key: str, *outputs: Path) -> bool:
        rec = self.data["steps"].get(step, {})
        return rec.get("key") == key and all(p.is_file() for p in outputs)

    def record(self, step: str, key: str, summary: dict) -> None:
        self.data["steps"][step] = {"key": key, **summary}
        atomic_write_bytes(self.path, json.dumps(self.data, indent=1).encode())


def _link(src: Path, dst: Path) -> None:
    if dst.is_symlink() or dst.exists():
        if dst.is_symlink() and os.readlink(dst) == str(src.resolve()):
            return
        dst.unlink()
    os.symlink(src.resolve(), dst)


def _align(session: Path, names: list[str], work: Path, jobs: int) -> dict:
    """Align the takes not aligned yet; returns counts and failures."""
    speech, out = work / "speech", work / "align"
    speech.mkdir(parents=True, exist_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    for n in names:
        _link(session / f"{n}.wav", speech / f"{n}.wav")
        _link(session / f"{n}.txt", speech / f"{n}.txt")
    want = set(names)
    todo = [c for c in find_clips(speech) if c.name in want
            and not (out / f"{c.name}.TextGrid").is_file()]
    failed = {r.name: r.error for r in align_corpus(todo, out, jobs=jobs) if r.error}
    for name, why in failed.items():
        log.warning("%s: not aligned (%s); left out", name, why)
    return {"aligned": len(todo) - len(failed), "reused": len(names) - len(todo),
            "failed": failed}


def _track(session: Path, names: list[str], model: Path, work: Path, jobs: int) -> dict:
    r = track_videos([session / f"{n}.mp4" for n in names], model, work / "tracks",
                     options=TrackOptions(jobs=jobs))
    return {"tracked": len(r["results"]) - len(r["failed"]), "reused": r["skipped"],
            "failed": {x["name"]: x["error"] for x in r["failed"]},
            "lossy": len(r["lossy"])}


def _usable(work: Path, names: list[str]) -> list[Path]:
    """The track and alignment files of the takes that have both."""
    out = []
    for n in names:
        t, a = work / "tracks" / f"{n}.npz", work / "align" / f"{n}.TextGrid"
        if t.is_file() and a.is_file():
            out += [t, a]
    return out


def _codebook(work: Path, names: list[str], model: Path, base: Path | None,
              o: EnrolOptions) -> dict:
    """Build (or add to ``base``) the codebook of the takes into WORK/codebook.npz, from
    a folder of links to just these takes' tracks and alignments."""
    sel = work / "selected"
    for kind in ("tracks", "align"):
        d = sel / kind
        d.mkdir(parents=True, exist_ok=True)
        for f in d.iterdir():
            f.unlink()
    for f in _usable(work, names):
        _link(f, sel / ("tracks" if f.suffix == ".npz" else "align") / f.name)
    out = work / "codebook.npz"
    if base is not None:
        skipped = add_file(base, sel / "tracks", sel / "align", model, out, o.max_lost,
                           o.float16)
    else:
        _, skipped = build_file(sel / "tracks", sel / "align", model, out, o.max_lost,
                                None, o.float16)
    return {"skipped": skipped}


def _learn(work: Path, session: Path, model: Path, o: EnrolOptions) -> dict:
    """The learned (and audio-driven) models into WORK/learned.npz, or the codebook as it
    is when it holds too few takes."""
    src, out = work / "codebook.npz", work / "learned.npz"
    cb = load_codebook(src)
    n = cb.n_sentences
    if n < MIN_LEARN_SENTENCES:
        log.warning("%d takes are too few to train the learned synthesis model on (%d "
                    "needed): the speaker has unit selection only", n, MIN_LEARN_SENTENCES)
        tmp, final = atomic_path(out, ".npz")
        shutil.copyfile(src, tmp)
        os.replace(tmp, final)
        return {"sentences": n, "learned": None}
    names = list(cb.names)
    audio = {s: str(session / f"{s}.wav") for s in names
             if (session / f"{s}.wav").is_file()} if o.audio_models else None
    if audio is not None and len(audio) < len(names):
        audio = None  # sentences added from a codebook without their recordings here
    learned = learn_file(src, model, out, o.grid, o.float16, audio)
    return {"sentences": n, "learned": learned}


def _install(work: Path, model: Path, install: Path, summary: dict) -> dict:
    install.mkdir(parents=True, exist_ok=True)
    for src, name in ((model, "model.npz"), (work / "learned.npz", "codebook.npz")):
        tmp, final = atomic_path(install / name, ".npz")
        shutil.copyfile(src, tmp)
        os.replace(tmp, final)
    m = {"kind": INSTALL_KIND, "format_version": 1,
         "files": {"model": "model.npz", "codebook": "codebook.npz"},
         "model_id": load_model(install / "model.npz").model_id, **summary}
    atomic_write_bytes(install / MANIFEST, json.dumps(m, indent=1).encode())
    return {"installed": str(install)}


def process_session(session: str | os.PathLike, model: str | os.PathLike,
                    work: str | os.PathLike, install: str | os.PathLike,
                    options: EnrolOptions | None = None, names: list[str] | None = None,
                    base_codebook: str | os.PathLike | None = None) -> dict:
    """Make and install the speaker of a session's takes (see the module docstring).

    Parameters
    ----------
    session : path
        The takes' folder.
    model : path
        The wearer's face model (``tools/box/calibrate_on_box.py``).
    work, install : path
        Working folder; the installed speaker folder.
    options : EnrolOptions, optional
    names : list of str, optional
        The takes to use (default every complete take of the session).
    base_codebook : path, optional
        Add the takes to this codebook instead of building one of their own.

    Returns
    -------
    dict
        Each step's summary and its seconds, and ``reused`` (the steps not redone).

    Raises
    ------
    VsynthError
        When no take could be aligned and tracked.
    """
    session, model, work, install = map(Path, (session, model, work, install))
    complete = session_takes(session)
    if names is None:
        names = complete
    else:
        missing = [n for n in names if n not in set(complete)]
        if missing:
            log.warning("%d of the %d takes asked for are not recorded (e.g. %s): left out",
                        len(missing), len(names), missing[0])
        names = [n for n in names if n in set(complete)]
    if not names:
        raise VsynthError(f"{session}: no complete takes (NAME.mp4 + .wav + .txt)")
    work.mkdir(parents=True, exist_ok=True)
    state = _State(work)
    o = options or EnrolOptions()
    out = {"takes": len(names), "seconds": {}, "reused": [], "options": asdict(o)}
    bar = progress(total=len(STEPS), desc="enrol", unit="step")
    for step in STEPS:
        t0 = time.perf_counter()
        bar.set_postfix_str(step)
        if step == "align":
            summary = _align(session, names, work, o.jobs)
            key = ""
        elif step == "track":
            summary = _track(session, names, model, work, o.jobs)
            key = ""
        else:
            inputs = {"codebook": _usable(work, names) + [model] + (
                [Path(base_codebook)] if base_codebook else []),
                "learn": [work / "codebook.npz"] + [session / f"{n}.wav" for n in names],
                "install": [model, work / "learned.npz"]}[step]
            if step == "codebook" and not inputs[:-1]:
                raise VsynthError(f"{session}: no take was both aligned and tracked")
            key = _stamp(inputs) + json.dumps(asdict(o), sort_keys=True)
            output = {"codebook": work / "codebook.npz", "learn": work / "learned.npz",
                      "install": install / MANIFEST}[step]
            if state.current(step, key, output):
                out["reused"].append(step)
                out[step] = state.data["steps"][step]
                bar.update()
                continue
            summary = (_codebook(work, names, model, base_codebook, o) if step == "codebook"
                       else _learn(work, session, model, o) if step == "learn"
                       else _install(work, model, install, {"takes": len(names)}))
        out["seconds"][step] = round(time.perf_counter() - t0, 3)
        out[step] = summary
        state.record(step, key, summary)
        bar.update()
    bar.close()
    return out
