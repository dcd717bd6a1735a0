"""``vsynth say``: text (or a recording, or timed phones) -> a talking-face video.

By default a voice (eSpeak NG) speaks the text, the lips follow the voice's own phone
timings, the audio is muxed into the MP4, and the head moves and the eyes blink as the
speaker's did in the corpus. ``--no-audio`` gives the silent video timed by the duration
model, ``--still`` the paper's still head.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import TYPE_CHECKING

from vsynth.commands.options import (
    VIDEO,
    float_range,
    frame_dim,
    input_file,
    nonnegative_float,
    nonnegative_int,
    output_file,
    positive_int,
)
from vsynth.errors import UsageError

if TYPE_CHECKING:  # imported where used, so that `vsynth say --help` stays instant
    import numpy as np

log = logging.getLogger(__name__)


def register(sub) -> None:
    from vsynth.synth.options import SynthesisOptions

    d = SynthesisOptions()
    p = sub.add_parser(
        "say", help="synthesise a talking face saying some text, as an MP4",
        description="Speak the text with an offline voice (eSpeak NG), take the phones and "
                    "their timing from the voice, select and blend codebook units in each "
                    "phone's context, smooth, add head motion and blinks taken from the "
                    "speaker's own recordings, and render the face into a frame of the "
                    "speaker, with the speech muxed into the MP4 (AAC). With --audio a "
                    "recording is force-aligned to its transcript and the face is lip-synced "
                    "to it instead.")
    p.add_argument("text", nargs="?", help="what to say (English; numbers and letters are "
                                          "spelled out)")
    p.add_argument("-o", "--out", type=output_file(*VIDEO),
                   help="output video (.mp4, .mkv, .webm or .gif)")
    p.add_argument("--params", type=output_file(".npz"),
                   help="also (or only) write the trajectory to this .npz")
    p.add_argument("--audio", type=input_file,
                   help="a recording to lip-sync to (needs the text, or --text)")
    p.add_argument("--text", dest="text_opt", help="transcript of --audio")
    p.add_argument("--phones", type=input_file,
                   help="take timed phones from a TextGrid or HTK .lab file")
    p.add_argument("--mode", default=d.mode, choices=d.MODES,
                   help=f"driving mode (default {d.mode})")
    p.add_argument("--n", type=positive_int, default=d.n_best,
                   help=f"units blended per phone (default {d.n_best})")
    p.add_argument("--context", type=nonnegative_int, default=d.context,
                   help=f"context width C, 1 = triphones (default {d.context})")
    p.add_argument("--smoothing", type=nonnegative_float, default=d.smoothing,
                   help=f"smoothing-spline penalty, 0 = off (default {d.smoothing})")
    p.add_argument("--rate", type=float_range(0.25, 4), default=1.0,
                   help="speaking rate, 0.25 to 4; 2 = twice as fast (default 1.0)")
    p.add_argument("--voice", metavar="VOICE",
                   help="the voice: espeak-ng:LANGUAGE (default espeak-ng:en-us), or a Piper "
                        "voice file VOICE.onnx beside its VOICE.onnx.json (needs the piper "
                        "extra: pip install 'vsynth[piper]')")
    p.add_argument("--no-audio", action="store_true",
                   help="no voice: a silent video timed by the duration model")
    p.add_argument("--still", action="store_true",
                   help="keep the head still and the eyes as synthesised (the paper's "
                        "setting, for the Turing test and the evaluation)")
    p.add_argument("--seed", type=nonnegative_int, default=0,
                   help="which of the corpus's takes the head motion and blinks come from "
                        "(default 0)")
    p.add_argument("-m", "--model", type=input_file,
                   help="face model (default: the bundled speaker)")
    p.add_argument("--codebook", type=input_file,
                   help="codebook (default: the bundled speaker's)")
    p.add_argument("-s", "--speaker", metavar="DIR",
                   help="a speaker folder from 'vsynth speaker build' (its model and codebook)")
    p.add_argument("--size", type=frame_dim, nargs=2, metavar=("H", "W"),
                   help="video size (default: the model's training size, 288 360)")
    p.set_defaults(func=run)


#: Silence (s) the spoken video starts and ends with, so the face is at rest there.
EDGE_SILENCE = 0.3


class Talker:
    """The ``say`` pipeline with the speaker, voice and motion loaded once.

    Parameters
    ----------
    model : FaceModel
    codebook : Codebook
    options : SynthesisOptions
    still : bool
        No head motion or blinks (the paper's still head).
    size : (height, width), optional
        Video size (default the model's training size).
    """

    def __init__(self, model, codebook, options=None, still: bool = False, size=None):
        from vsynth.render import Renderer
        from vsynth.render.head import MovingHead
        from vsynth.synth import Synthesiser, SynthesisOptions
        from vsynth.synth.motion import NonSpeechMotion

        self.model, self.codebook = model, codebook
        self.options = options or SynthesisOptions()
        self.synthesiser = Synthesiser(model, codebook)
        self.motion = None if still else NonSpeechMotion(model, codebook)
        self.renderer = Renderer(model, size, background=codebook.background)
        self.head = None if still else MovingHead(self.renderer, codebook.background_params)

    def trajectory(self, phones, duration: float | None = None, seed: int = 0) -> np.ndarray:
        """Parameters (n_frames, n_params) for timed phones, covering ``duration`` s."""
        import numpy as np

        cb = self.codebook
        traj = self.synthesiser.trajectory(phones, self.options, rest=cb.background_params)
        if duration is not None:  # cover the whole recording
            n = int(np.ceil(duration * cb.fps))
            traj = traj[:n] if len(traj) >= n else np.vstack(
                [traj, np.repeat(traj[-1:], n - len(traj), 0)])
        if self.motion is not None:
            traj = self.motion.apply(traj, cb.background_params[:4], seed)
        return traj

    def write(self, path, trajectory: np.ndarray, audio: np.ndarray | None = None,
              sample_rate: int = 16000) -> Path:
        """Render ``trajectory`` to an MP4 at ``path`` with ``audio`` muxed in (AAC)."""
        from vsynth.progress import progress
        from vsynth.video import VideoWriter

        frames = (self.renderer.frames(trajectory) if self.head is None
                  else self.head.frames(trajectory))
        with VideoWriter(path, self.codebook.fps, audio=audio, sample_rate=sample_rate) as w:
            for frame in progress(frames, total=len(trajectory), desc="rendering",
                                  unit="frame"):
                w.write(frame)
        return Path(path)


def timed_phones_for(args) -> tuple[list, np.ndarray | None, int]:
    """The target phones, the audio to mux (float32 mono, or None) and its sample rate."""
    from vsynth.speech import load_audio, text_to_phones, timed_phones

    if (args.voice or args.no_audio) and (args.audio or args.phones):
        raise UsageError("--voice and --no-audio are for spoken text; --audio and --phones "
                          "bring their own timing")
    if args.phones:
        return [tuple(s) for s in timed_phones(args.phones)], None, 16000
    if args.audio:
        transcript = args.text_opt or args.text
        return [tuple(s) for s in timed_phones(args.audio, transcript)], \
            load_audio(args.audio, 16000), 16000
    if not args.text or not args.text.strip():
        raise UsageError("nothing to say: give TEXT, --audio or --phones")
    if args.no_audio:
        return [tuple(s) for s in text_to_phones(args.text, rate=args.rate)], None, 16000
    from vsynth.speech.voice import load_voice

    speech = load_voice(args.voice).synthesise(args.text, args.rate).padded(
        EDGE_SILENCE, EDGE_SILENCE)
    return [tuple(s) for s in speech.phones], speech.audio, speech.sample_rate


def run(args) -> int:
    import numpy as np

    from vsynth.codebook import load_codebook
    from vsynth.model import load_model
    from vsynth.npzfile import save_npz
    from vsynth.paths import default_codebook_path, default_model_path
    from vsynth.synth import SynthesisOptions

    if not args.out and not args.params:
        raise UsageError("give -o OUT.mp4 and/or --params OUT.npz")
    if args.speaker:
        from vsynth.paths import speaker_files

        m, c = speaker_files(args.speaker)
        args.model, args.codebook = args.model or m, args.codebook or c
    t0 = time.perf_counter()
    model = load_model(args.model or default_model_path())
    cb = load_codebook(args.codebook or default_codebook_path(), model.model_id)
    phones, audio, rate = timed_phones_for(args)
    opts = SynthesisOptions(mode=args.mode, n_best=args.n, context=args.context,
                            smoothing=args.smoothing)
    talker = Talker(model, cb, opts, args.still, tuple(args.size) if args.size else None)
    traj = talker.trajectory(phones, None if audio is None else len(audio) / rate, args.seed)
    t1 = time.perf_counter()
    log.info("%d phones -> %d frames (%.2f s) in %.0f ms", len(phones), len(traj),
             len(traj) / cb.fps, 1000 * (t1 - t0))
    if args.params:
        save_npz(args.params, {"kind": "vsynth.trajectory", "format_version": 1,
                               "model_id": model.model_id, "fps": cb.fps, "mode": args.mode,
                               "still": bool(args.still),
                               "phones": [list(p) for p in phones]},
                 {"params": traj.astype(np.float32)})
    if args.out:
        if audio is not None and Path(args.out).suffix.lower() == ".gif":
            log.info("%s: a GIF has no sound track; the lips keep the voice's timing",
                     args.out)
            audio = None
        talker.write(args.out, traj, audio, rate)
        log.info("wrote %s in %.0f ms", Path(args.out), 1000 * (time.perf_counter() - t1))
    return 0
