#!/usr/bin/env python3
"""Enrol a new wearer in one sitting: prompted sentences recorded with sound and picture in
sync, then the wearer's own speaker for ``vsynth say`` and the receiver.

1. *record*: each prompt (the shipped list, ``vsynth/data/prompts.txt``, in order; or
   ``--prompts FILE``) is shown and recorded for ``--seconds`` from the camera and its
   microphone (``--mic``: ``alsa://hw:CARD``, ``file://PATH``, ``mock://...``) into
   ``OUT/session/NAME.mp4`` (picture and sound), ``NAME.wav``, ``NAME.txt`` and
   ``NAME.take.json`` (frames, drops, the measured start offset of sound and picture).
   Enter keeps a take, ``r`` records it again, ``q`` stops; ``--auto`` keeps every take.
2. *speaker*: the takes are forced-aligned, tracked with the wearer's face model
   (``-m``, from ``tools/box/calibrate_on_box.py``), made into a codebook (or added to
   ``--add-to CODEBOOK``) with the learned and audio-driven models, and installed in
   ``--install`` (default ``OUT/speaker``): ``vsynth say -m OUT/speaker "..."``; point the
   receiver's ``[model] path`` at ``OUT/speaker/model.npz``.

Run it again to resume: recorded takes are kept, and only what is missing is aligned,
tracked, built and installed. Stop ``vsynth-capture`` first (it owns the camera).
Examples::

    tools/box/enrol.py --camera "v4l2:///dev/vsynth-camera" --mic "alsa://hw:1" \\
        -m /var/lib/vsynth/cal/model.npz -o /var/lib/vsynth/enrol
    tools/box/enrol.py --corpus ../shared/data/grid_s1 --count 5 --auto \\
        -o work/enrol \\
        --camera "mock://?clips=$PWD/../shared/data/grid_s1&first={index}&n=1&session={take}" \\
        --mic "mock://?clips=$PWD/../shared/data/grid_s1&first={index}&n=1&session={take}"

With ``--corpus DIR`` the prompts are the sentences of a GRID-layout corpus, named as its
clips, in the order the mock camera and microphone play them (``{index}``).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))   # run from a checkout

from firmware_host.audio import MicrophoneError  # noqa: E402
from firmware_host.camera import CameraError, CameraMissing  # noqa: E402
from firmware_host.enrol.session import line_keys, run_session, terminal_keys  # noqa: E402
from vsynth.corpus import list_clips  # noqa: E402
from vsynth.errors import VsynthError  # noqa: E402
from vsynth.logs import setup_logging  # noqa: E402
from vsynth.paths import default_model_path, model_path  # noqa: E402
from vsynth.pipelines.enrol import EnrolOptions, process_session  # noqa: E402
from vsynth.speech import read_align  # noqa: E402
from vsynth.speech.batch import grid_transcript  # noqa: E402
from vsynth.speech.prompts import load_prompts  # noqa: E402

__all__ = ["corpus_prompts", "main"]

log = logging.getLogger("vsynth.box.enrol")

#: Exit status when the session was stopped (``q``) before every prompt was recorded.
STOPPED = 3


def corpus_prompts(corpus: str | Path) -> list[tuple[str, str]]:
    """``(clip name, words)`` of every clip of a GRID-layout corpus, by name: the words of
    its ``.align`` file, else the ones its GRID name spells."""
    out = []
    for c in list_clips(corpus):
        if c.align is not None:
            words = [s.label for s in read_align(c.align) if s.label not in ("sil", "sp")]
        else:
            words = grid_transcript(c.name)
        out.append((c.name, " ".join(words)))
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--camera", help="camera URL (may hold {index} and {take})")
    p.add_argument("--mic", help="microphone URL: alsa://hw:CARD, file://PATH, mock://...")
    p.add_argument("-m", "--model",
                   help="the wearer's face model, or a speaker folder (default: the bundled "
                        "speaker's, a GRID speaker: for trying enrolment on the mock only)")
    p.add_argument("-o", "--out", required=True, type=Path, help="enrolment folder")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--prompts", type=Path, help="prompt list (NAME<TAB>words lines)")
    src.add_argument("--corpus", type=Path, help="prompts: a GRID-layout corpus's sentences")
    p.add_argument("--count", type=int, default=100,
                   help="sentences to enrol (the first of the list; see docs/enrol.md)")
    p.add_argument("--seconds", type=float, default=3.5, help="seconds a take")
    p.add_argument("--auto", action="store_true", help="keep every take without asking")
    p.add_argument("--limit", type=int, help="record at most this many takes in this run")
    p.add_argument("--record-only", action="store_true")
    p.add_argument("--process-only", action="store_true")
    p.add_argument("--install", type=Path, help="speaker folder (default OUT/speaker)")
    p.add_argument("--add-to", type=Path, help="add the takes to this codebook")
    p.add_argument("-j", "--jobs", type=int, default=2)
    p.add_argument("--grid", choices=("quick", "full"), default="quick",
                   help="learned-model settings searched on validation takes")
    p.add_argument("--no-audio-models", action="store_true",
                   help="no audio-driven models (faster)")
    return p


def main(argv=None) -> int:
    a = _parser().parse_args(argv)
    setup_logging("info")
    if a.count < 1 or a.seconds <= 0 or a.jobs < 1:
        log.error("--count, --seconds and --jobs must be positive")
        return 2
    try:
        a.model = str(model_path(a.model))
    except (VsynthError, OSError) as e:
        log.error("%s", e)
        return 2
    if not Path(a.model).is_file():
        log.error("%s: no such face model (make one with tools/box/calibrate_on_box.py)",
                  a.model)
        return 2
    if a.model == str(default_model_path()):
        log.warning("enrolling with the bundled speaker's face model (a GRID speaker's); "
                    "a wearer needs their own (tools/box/calibrate_on_box.py)")
    try:
        prompts = (corpus_prompts(a.corpus) if a.corpus else load_prompts(a.prompts))
    except (VsynthError, OSError) as e:
        log.error("%s", e)
        return 2
    prompts = prompts[:a.count]
    session = a.out / "session"
    if not a.process_only:
        if not (a.camera and a.mic):
            log.error("recording needs --camera and --mic (or --process-only)")
            return 2
        keys = None if a.auto else terminal_keys() if sys.stdin.isatty() \
            else line_keys(sys.stdin)
        try:
            res = run_session(prompts, a.camera, a.mic, session, a.seconds, keys,
                              limit=a.limit)
        except (CameraMissing, MicrophoneError, CameraError, ValueError) as e:
            log.error("%s", e)
            return 66 if isinstance(e, (CameraMissing, MicrophoneError)) else 2
        log.info("session: %d takes recorded, %d found from before, %d retakes",
                 len(res.recorded), len(res.resumed), res.retakes)
        done = len(res.recorded) + len(res.resumed)
        if res.stopped or done < len(prompts):
            log.info("%d of %d prompts recorded; run again to go on", done, len(prompts))
            return STOPPED
    if a.record_only:
        return 0
    names = [n for n, _ in prompts]
    options = EnrolOptions(jobs=a.jobs, grid=a.grid, audio_models=not a.no_audio_models)
    try:
        out = process_session(session, a.model, a.out / "work", a.install or a.out / "speaker",
                              options, names, a.add_to)
    except (VsynthError, OSError) as e:
        log.error("%s", e)
        return 1
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
