#!/usr/bin/env python3
"""Update the synthesis codebook from sessions recorded on the capture box.

A *session folder* holds, per recorded sentence ``NAME``:

* ``NAME.mp4`` (or ``.mpg``) -- the raw frames the box recorded (``[record] frames``),
  with the sentence's audio, and ``NAME.txt`` (its words) or ``NAME.align`` (GRID word
  timings) -- the corpus layout ``vsynth align`` reads;
* optionally ``NAME.params.npz`` -- the parameter stream the box tracked live
  (``[record] params``); when present it is used as the track, else the video is tracked.

Steps: (1) ``vsynth align SESSIONS -o WORK/align`` (forced alignment to phones);
(2) tracks: each ``NAME.params.npz`` converted to a track file, the rest by
``vsynth track SESSIONS -m MODEL -o WORK/tracks``; (3) ``vsynth codebook add CODEBOOK
--tracks WORK/tracks --alignments WORK/align -m MODEL [-o OUT]``.

Example::

    tools/box/update_codebook.py /var/lib/vsynth/sessions -m /var/lib/vsynth/model.npz \\
        --codebook /var/lib/vsynth/codebook.npz
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

__all__ = ["stream_to_track", "main"]

log = logging.getLogger("vsynth.box.codebook")


def stream_to_track(stream_path: Path, model, out: Path) -> int:
    """Convert a box parameter recording to a ``vsynth.track`` file; returns its frames.

    Frames the tracker lost (``converged`` false) stay flagged so ``codebook add``
    interpolates short losses and skips sentences with too many.
    """
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from firmware_host.record import load_stream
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
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from vsynth.cli import main as vsynth_main
    from vsynth.logs import setup_logging

    setup_logging("info")

    def vsynth(argv):  # -v: the vsynth commands keep this tool's INFO level
        return vsynth_main(["-v", *argv])

    from vsynth.model import load_model

    sessions = Path(a.sessions)
    work = Path(a.work) if a.work else sessions / "work"
    align, tracks = work / "align", work / "tracks"
    tracks.mkdir(parents=True, exist_ok=True)
    if vsynth(["align", str(sessions), "-o", str(align), "-j", str(a.jobs)]):
        log.warning("some sessions could not be aligned (see above); continuing with "
                    "the others")
    model = load_model(a.model)
    live = sorted(sessions.glob("*.params.npz"))
    for s in live:
        name = s.name[: -len(".params.npz")]
        n = stream_to_track(s, model, tracks / f"{name}.npz")
        log.info("%s: %d live-tracked frames", name, n)
    videos = [v for v in sorted(sessions.iterdir())
              if v.suffix.lower() in (".mp4", ".mpg", ".avi", ".mkv")
              and not (tracks / f"{v.stem}.npz").exists()]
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
