#!/usr/bin/env python3
"""Update the synthesis codebook from sessions recorded on the capture box.

A *session folder* holds, per recorded sentence ``NAME``:

* ``NAME.txt`` (its words) or ``NAME.align`` (GRID word timings);
* the picture: the parameter stream the box tracked live, ``[record] params =
  ".../NAME.params.npz"`` (files ``NAME.params.STAMP.npz``, joined), or else one video,
  ``[record] frames = ".../NAME.mp4"`` (``NAME.STAMP.mp4``: the UTC start time counts as
  ``NAME`` here), which is tracked;
* the sound: ``NAME.wav`` (or ``.flac``), else the video's own audio track. The capture
  service records no audio: record the sentence's audio so that it starts with the
  recording, or bring videos with sound; ``tools/box/enrol.py`` records takes of picture
  and sound in sync (its session folder suits this tool too).

Steps: (0) the session laid out as links, ``WORK/corpus/speech`` (sound and words) and
``WORK/corpus/video`` (videos to track); (1) ``vsynth align WORK/corpus/speech -o
WORK/align`` (forced alignment to phones); (2) tracks: each live parameter stream
converted to a track file, the videos by ``vsynth track`` into ``WORK/tracks``; (3)
``vsynth codebook add CODEBOOK --tracks WORK/tracks --alignments WORK/align -m MODEL
[-o OUT]``.

Example::

    tools/box/update_codebook.py /var/lib/vsynth/sessions -m /var/lib/vsynth/model.npz \\
        --codebook /var/lib/vsynth/codebook.npz
"""

from __future__ import annotations

import argparse
import logging
import os
import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))   # run from a checkout
from vsynth.corpus.layout import VIDEO_SUFFIXES  # noqa: E402

__all__ = ["gather", "stream_to_track", "main"]

log = logging.getLogger("vsynth.box.codebook")

AUDIO_SUFFIXES = (".wav", ".flac")
#: ``NAME[.params][.STAMP[-N]].SUFFIX``: a file as the box's recorders name it.
_RECORDED = re.compile(r"^(?P<name>.+?)(?P<params>\.params)?(?:\.\d{8}T\d{6}Z(?:-\d+)?)?"
                       r"(?P<suffix>\.[^.]+)$")


def gather(sessions: Path, corpus: Path) -> dict[str, Path]:
    """Lay a session folder out as two corpora of links: ``corpus/speech/NAME.*`` (the
    sentence's audio, ``NAME.wav`` / ``.flac`` if there is one, else its video) with
    ``NAME.txt`` / ``.align``, to align; and ``corpus/video/NAME.*``, to track, for the
    sentences without a live parameter stream. Returns, by name, the base of each live
    stream (for :func:`firmware_host.recording.load_stream`).

    A sentence without words, or with neither a stream nor exactly one video file to
    track, or nothing to hear, is left out with a warning.
    """
    found: dict[str, dict] = {}
    for f in sorted(sessions.iterdir()):
        m = _RECORDED.match(f.name)
        if not m or not f.is_file():
            continue
        got = found.setdefault(m["name"], {"video": [], "audio": None, "words": [],
                                           "stream": None})
        suffix = m["suffix"].lower()
        if m["params"]:
            if suffix == ".npz":
                got["stream"] = sessions / f"{m['name']}.params.npz"
        elif suffix in VIDEO_SUFFIXES:
            got["video"].append(f)
        elif suffix in AUDIO_SUFFIXES and f.name == m["name"] + suffix:
            got["audio"] = f
        elif suffix in (".txt", ".align") and f.name == m["name"] + suffix:
            got["words"].append(f)
    speech, video = corpus / "speech", corpus / "video"
    for d in (speech, video):
        d.mkdir(parents=True, exist_ok=True)
    streams = {}
    for name, got in found.items():
        one_video = got["video"][0] if len(got["video"]) == 1 else None
        hear = got["audio"] or one_video
        why = ("no NAME.txt or NAME.align" if not got["words"] else
               "nothing to hear: no NAME.wav and not one video" if hear is None else
               f"{len(got['video'])} video files and no live stream"
               if got["stream"] is None and one_video is None else "")
        if why:
            if got["video"] or got["stream"] or got["audio"]:
                log.warning("%s: left out (%s)", name, why)
            continue
        for src in (hear, *got["words"]):
            _link(src, speech / f"{name}{src.suffix}")
        if got["stream"] is not None:
            streams[name] = got["stream"]
        else:
            _link(one_video, video / f"{name}{one_video.suffix}")
    return streams


def _link(src: Path, dst: Path) -> None:
    if dst.is_symlink() or dst.exists():
        dst.unlink()
    os.symlink(src.resolve(), dst)


def stream_to_track(stream_path: Path, model, out: Path) -> int:
    """Convert a box parameter recording to a ``vsynth.track`` file; returns its frames.

    Frames the tracker lost (``converged`` false) stay flagged so ``codebook add``
    interpolates short losses and skips sentences with too many.
    """
    from firmware_host.recording import load_stream
    from vsynth.fit import Track, save_track

    header, a = load_stream(stream_path)
    if header.get("model_id") != model.model_id:
        raise ValueError(f"{stream_path}: recorded with model {header.get('model_id')}, "
                         f"not {model.model_id}")
    params = a["params"].astype(np.float32)
    conv = a["converged"].astype(bool)
    lms = np.stack([model.landmarks(p) for p in params]).astype(np.float32)
    res = a["residual"] if "residual" in a else np.where(conv, 0.0, 1.0)
    save_track(out, Track(params, lms, res, conv, float(header.get("fps", 25.0)),
                          model.model_id, str(stream_path), "box-live",
                          {"from": "vsynth-capture recording"}))
    return len(params)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sessions", help="session folder (NAME.mp4 + NAME.txt|.align)")
    p.add_argument("-m", "--model", required=True, help="the face model the box uses")
    p.add_argument("--codebook", required=True, help="codebook to extend")
    p.add_argument("-o", "--out", help="codebook to write (default: in place)")
    p.add_argument("--work", help="folder for alignments and tracks (default SESSIONS/work)")
    p.add_argument("-j", "--jobs", type=int, default=1)
    a = p.parse_args(argv)
    from vsynth.cli import main as vsynth_main
    from vsynth.logs import setup_logging

    setup_logging("info")

    def vsynth(argv):  # -v: the vsynth commands keep this tool's INFO level
        return vsynth_main(["-v", *argv])

    from vsynth.model import load_model

    sessions = Path(a.sessions)
    work = Path(a.work) if a.work else sessions / "work"
    corpus, align, tracks = work / "corpus", work / "align", work / "tracks"
    tracks.mkdir(parents=True, exist_ok=True)
    streams = gather(sessions, corpus)
    if vsynth(["align", str(corpus / "speech"), "-o", str(align), "-j", str(a.jobs)]):
        log.warning("some sessions could not be aligned (see above); continuing with "
                    "the others")
    model = load_model(a.model)
    for name, base in streams.items():
        n = stream_to_track(base, model, tracks / f"{name}.npz")
        log.info("%s: %d live-tracked frames", name, n)
    videos = [v for v in sorted((corpus / "video").iterdir())
              if not (tracks / f"{v.stem}.npz").exists()]
    if videos and vsynth(["track", *map(str, videos), "-m", a.model, "-o", str(tracks),
                          "-j", str(a.jobs)]):
        log.warning("some videos lost frames or failed to track (see above)")
    args = ["codebook", "add", a.codebook, "--tracks", str(tracks), "--alignments",
            str(align), "-m", a.model]
    if a.out:
        args += ["-o", a.out]
    return vsynth(args)


if __name__ == "__main__":
    raise SystemExit(main())
