"""``vsynth say``: text (or a recording, or timed phones) -> a talking-face video."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from vsynth.errors import VsynthError

log = logging.getLogger(__name__)


def register(sub) -> None:
    from vsynth.synth import SynthesisOptions

    d = SynthesisOptions()
    p = sub.add_parser(
        "say", help="synthesise a talking face saying some text, as an MP4",
        description="Convert text to timed phones, select and blend codebook units in each "
                    "phone's context, smooth, and render the speaker's face into a background "
                    "frame. With --audio the recording is force-aligned to its transcript and "
                    "the face is lip-synced to it (the audio is muxed into the MP4).")
    p.add_argument("text", nargs="?", help="what to say (English; numbers and letters are "
                                          "spelled out)")
    p.add_argument("-o", "--out", help="output video (.mp4)")
    p.add_argument("--params", help="also (or only) write the trajectory to this .npz")
    p.add_argument("--audio", help="a recording to lip-sync to (needs the text, or --text)")
    p.add_argument("--text", dest="text_opt", help="transcript of --audio")
    p.add_argument("--phones", help="take timed phones from a TextGrid or HTK .lab file")
    p.add_argument("--mode", default=d.mode, choices=["shape", "separate", "combined"],
                   help=f"driving mode (default {d.mode})")
    p.add_argument("--n", type=int, default=d.n_best,
                   help=f"units blended per phone (default {d.n_best})")
    p.add_argument("--context", type=int, default=d.context,
                   help=f"context width C, 1 = triphones (default {d.context})")
    p.add_argument("--smoothing", type=float, default=d.smoothing,
                   help=f"smoothing-spline penalty, 0 = off (default {d.smoothing})")
    p.add_argument("--rate", type=float, default=1.0, help="speaking rate (default 1.0)")
    p.add_argument("-m", "--model", help="face model (default: the bundled speaker)")
    p.add_argument("--codebook", help="codebook (default: the bundled speaker's)")
    p.add_argument("--size", type=int, nargs=2, metavar=("H", "W"),
                   help="video size (default: the model's training size, 288 360)")
    p.set_defaults(func=run)


def timed_phones_for(args) -> tuple[list, np.ndarray | None]:
    """The target phones and, with --audio, the audio samples (16 kHz mono)."""
    from vsynth.speech import load_audio, text_to_phones, timed_phones

    if args.phones:
        return [tuple(s) for s in timed_phones(args.phones)], None
    if args.audio:
        transcript = args.text_opt or args.text
        return [tuple(s) for s in timed_phones(args.audio, transcript)], \
            load_audio(args.audio, 16000)
    if not args.text or not args.text.strip():
        raise VsynthError("nothing to say: give TEXT, --audio or --phones")
    return [tuple(s) for s in text_to_phones(args.text, rate=args.rate)], None


def run(args) -> int:
    from vsynth.codebook import load_codebook
    from vsynth.model import load_model
    from vsynth.npzfile import save_npz
    from vsynth.render import Renderer
    from vsynth.speaker import default_codebook_path, default_model_path
    from vsynth.synth import Synthesiser, SynthesisOptions
    from vsynth.video import VideoWriter

    if not args.out and not args.params:
        raise VsynthError("give -o OUT.mp4 and/or --params OUT.npz")
    t0 = time.perf_counter()
    model = load_model(args.model or default_model_path())
    cb = load_codebook(args.codebook or default_codebook_path(), model.model_id)
    phones, audio = timed_phones_for(args)
    opts = SynthesisOptions(mode=args.mode, n_best=args.n, context=args.context,
                            smoothing=args.smoothing)
    traj = Synthesiser(model, cb).trajectory(phones, opts, rest=cb.background_params)
    if audio is not None:  # cover the whole recording
        n = int(np.ceil(len(audio) / 16000 * cb.fps))
        traj = traj[:n] if len(traj) >= n else np.vstack([traj, np.repeat(traj[-1:], n - len(
            traj), 0)])
    t1 = time.perf_counter()
    log.info("%d phones -> %d frames (%.2f s) in %.0f ms", len(phones), len(traj),
             len(traj) / cb.fps, 1000 * (t1 - t0))
    if args.params:
        save_npz(args.params, {"kind": "vsynth.trajectory", "format_version": 1,
                               "model_id": model.model_id, "fps": cb.fps, "mode": args.mode,
                               "phones": [list(p) for p in phones]},
                 {"params": traj.astype(np.float32)})
    if args.out:
        r = Renderer(model, tuple(args.size) if args.size else None, background=cb.background)
        with VideoWriter(args.out, cb.fps, audio=audio, sample_rate=16000) as w:
            for frame in r.frames(traj):
                w.write(frame)
        log.info("wrote %s in %.0f ms", Path(args.out), 1000 * (time.perf_counter() - t1))
    return 0
