"""``vsynth say``: text (or a recording, or timed phones) -> a talking-face video.

By default a neural voice (Piper, en_US-joe-medium, offline) speaks the text, the lips
follow the voice's own phone timings, the audio is muxed into the MP4, and the head moves
and the eyes blink as the speaker's did in the corpus. ``--no-audio`` gives the silent
video timed by the duration model, ``--still`` the paper's still head.

The command runs numpy's BLAS on one thread (unless ``OPENBLAS_NUM_THREADS`` /
``OMP_NUM_THREADS`` / ``MKL_NUM_THREADS`` say otherwise): its matrix products are small
(a frame's texture is one 84 x 30567 product), and idle OpenBLAS workers spinning between
them cost several times the work itself (measured on two busy cores: 7 ms of CPU a frame
against 0.3 ms with one thread; the whole command 4.8-6.7 s of CPU against 3.3-3.9 s).
"""

from __future__ import annotations

import os
import sys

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
from vsynth.paths import speaker_files
from vsynth.synth.options import SynthesisOptions


def register(sub) -> None:
    d = SynthesisOptions()
    p = sub.add_parser(
        "say", help="synthesise a talking face saying some text, as an MP4",
        description="Speak the text with an offline neural voice (Piper), take the phones "
                    "and their timing from the voice, select and blend codebook units in each "
                    "phone's context, smooth, add head motion and blinks taken from the "
                    "speaker's own recordings, and render the face into a frame of the "
                    "speaker, with the speech muxed into the MP4 (AAC). With --audio a "
                    "recording is force-aligned to its transcript and the face is lip-synced "
                    "to it instead.")
    p.add_argument("text", nargs="?", help="what to say (English; numbers, abbreviations "
                                          "and symbols are read as words)")
    p.add_argument("-o", "--out", type=output_file(*VIDEO),
                   help="output video (.mp4, .mkv, .webm or .gif)")
    p.add_argument("--params", type=output_file(".npz"),
                   help="also (or only) write the trajectory to this .npz")
    p.add_argument("--audio", type=input_file,
                   help="a recording to lip-sync to: with a codebook that has an audio model the "
                        "mouth follows its sound (--text optional, adds the phones); else "
                        "it is force-aligned to --text")
    p.add_argument("--text", dest="text_opt", help="transcript of --audio")
    p.add_argument("--phones", type=input_file,
                   help="take timed phones from a TextGrid or HTK .lab file")
    p.add_argument("--mode", default=d.mode, choices=d.MODES,
                   help=f"driving mode (default {d.mode}: the codebook's choice on validation, "
                        "with its own --n, --context and --smoothing; blend: unit selection "
                        "and the learned model mixed at the codebook's chosen weight)")
    p.add_argument("--n", type=positive_int, default=d.n_best,
                   help=f"units blended per phone (default {d.n_best})")
    p.add_argument("--context", type=nonnegative_int, default=d.context,
                   help=f"context width C, 1 = triphones (default {d.context})")
    p.add_argument("--smoothing", type=nonnegative_float, default=d.smoothing,
                   help=f"smoothing-spline penalty, 0 = off (default {d.smoothing})")
    p.add_argument("--smooth", action="store_true",
                   help="the learned model's smooth predicted mouth, without the fast motion "
                        "that the codebook adds back")
    p.add_argument("--rate", type=float_range(0.25, 4), default=1.0,
                   help="speaking rate, 0.25 to 4; 2 = twice as fast (default 1.0)")
    p.add_argument("--voice", metavar="VOICE",
                   help="the voice: default the neural Piper voice en_US-joe-medium; "
                        "espeak-ng[:LANGUAGE] for eSpeak NG (en-us unless given: en, de, fr, "
                        "...); or another Piper voice file VOICE.onnx beside its "
                        "VOICE.onnx.json")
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


def single_blas_thread() -> None:
    """One BLAS thread for this process (see the module docstring), unless the
    environment chooses; effective only before numpy loads, so nothing is set when it
    already has (``main`` called from a program of its own)."""
    if "numpy" not in sys.modules:
        for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(name, "1")


def run(args) -> int:
    if not args.out and not args.params:
        raise UsageError("give -o OUT.mp4 and/or --params OUT.npz")
    single_blas_thread()
    speaking = None
    if args.text and args.text.strip() and not (args.audio or args.phones or args.no_audio):
        # here, not at the top: --help stays free of numpy
        from vsynth.pipelines.speech import speak_in_background

        # the voice speaks while the speaker's code and files load
        speaking = speak_in_background(args.voice, args.text, args.rate)
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.say import Talker, Utterance

    model, codebook = args.model, args.codebook
    if args.speaker:
        m, c = speaker_files(args.speaker)
        model, codebook = model or m, codebook or c
    opts = SynthesisOptions(mode=args.mode, n_best=args.n, context=args.context,
                            smoothing=args.smoothing, fast_motion=not args.smooth)
    talker = Talker.load(model, codebook, opts, args.still,
                         tuple(args.size) if args.size else None)
    talker.say(Utterance(args.text, args.text_opt, args.audio, args.phones, args.voice,
                         args.rate, args.no_audio), args.out, args.params, args.seed,
               speech=speaking.result() if speaking else None)
    return 0
