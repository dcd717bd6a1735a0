"""``vsynth evaluate``: objective evaluation of synthesis (the paper's Figs. 3 and 4)."""

from __future__ import annotations

import argparse
import json

from vsynth.commands.options import input_dir, input_file, nonnegative_int, output_dir
from vsynth.synth.options import SynthesisOptions

MODES = ("shape", "separate", "combined")


def _ints(text: str, lo: int = 0) -> list[int]:
    """``1-10`` or ``1,3,5`` (or both) as a list of integers >= ``lo``."""
    out = []
    try:
        for part in text.split(","):
            if "-" in part:
                a, b = part.split("-")
                out += list(range(int(a), int(b) + 1))
            elif part:
                out.append(int(part))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected e.g. 1-10 or 1,3,5") from None
    if not out or min(out) < lo:
        raise argparse.ArgumentTypeError(f"{text!r}: give integers >= {lo}")
    return out


def _modes(text: str) -> list[str]:
    modes = text.split(",")
    bad = [m for m in modes if m not in MODES]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown mode(s) {', '.join(bad)} (choose from "
                                         f"{', '.join(MODES)})")
    return modes


def register(sub) -> None:
    p = sub.add_parser(
        "evaluate", help="measure synthesis against tracked sentences (correlation, RMS)",
        description="Synthesise held-out test sentences with their real phone timings and "
                    "compare with their tracks: correlation of parameter trajectories "
                    "(full-face shape, appearance and mouth parameters), RMS landmark and "
                    "pixel errors, mouth amplitude, lip closure at /p b m/ and audio-visual "
                    "lag. Every setting (unit selection's mode, n and C; the learned "
                    "model's features, windows, regulariser, epochs, gain and closure; the "
                    "default mode) is chosen on validation sentences split from the training "
                    "sentences; the test sentences only measure. Every metric is also taken "
                    "over speech frames only. Where the tracked videos are there to hear, "
                    "the audio-driven models are chosen and measured too. A machine Turing "
                    "test trains fixed discriminators (logistic regression, a 64-unit MLP) "
                    "on 1 s windows of mouth parameters of validation sentences, real "
                    "against each mode's synthesis, and reports their held-out accuracy "
                    "(0.5 is chance). Writes results.json, PNG plots, contact sheets of "
                    "mouths, report.md and a side-by-side video into --out.")
    p.add_argument("-m", "--model", type=input_file, required=True,
                   help="face model the tracks used")
    p.add_argument("--tracks", type=input_dir, required=True,
                   help="folder of training track files NAME.npz")
    p.add_argument("--alignments", type=input_dir, required=True,
                   help="folder of NAME.TextGrid phone files")
    p.add_argument("--test-tracks", type=input_dir,
                   help="held-out track folder (never in the codebook)")
    p.add_argument("--test-alignments", type=input_dir,
                   help="held-out alignments (default: --alignments)")
    p.add_argument("--holdout-every", type=nonnegative_int, default=0, metavar="K",
                   help="without --test-tracks: hold out every K-th training sentence")
    p.add_argument("--loo", type=nonnegative_int, default=0, metavar="N",
                   help="also run unit selection leave-one-sentence-out on N training "
                        "sentences (loo.json)")
    p.add_argument("-o", "--out", type=output_dir, required=True, help="output folder")
    p.add_argument("--n", type=lambda t: _ints(t, 1), default="1-10",
                   help="values of n, e.g. 1-10 or 1,3,5")
    p.add_argument("--modes", type=_modes, default="shape,separate,combined")
    p.add_argument("--contexts", type=_ints, default="0,1,2", help="context widths C")
    p.add_argument("--grid", choices=["full", "quick"], default="full",
                   help="learned settings searched on validation (quick: two small ones)")
    p.add_argument("--no-test-sweep", action="store_true",
                   help="measure only the chosen settings, baselines and diagnostics on the "
                        "test (not the whole unit-selection sweep)")
    p.add_argument("--pixel-every", type=nonnegative_int, default=10, metavar="K",
                   help="pixel errors on every K-th frame (0: none; default 10)")
    p.add_argument("--no-centre", action="store_true",
                   help="do not centre units on their sentence mean (the paper's raw joins)")
    p.add_argument("--video", metavar="NAME", help="side-by-side video of this test sentence")
    p.add_argument("--no-audio", action="store_true",
                   help="leave out the audio-driven models (default: measured where the "
                        "tracked videos can be heard)")
    p.set_defaults(func=run)


def run(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.evaluate import Sentences, Sweep, evaluate_folders

    data = Sentences(args.tracks, args.alignments, args.test_tracks, args.test_alignments,
                     args.holdout_every)
    sweep = Sweep(args.n, args.modes, args.contexts,
                  base=SynthesisOptions(centre=not args.no_centre),
                  on_test=not args.no_test_sweep)
    line = evaluate_folders(args.model, data, args.out, sweep, args.grid, args.pixel_every,
                            args.loo, args.video, audio=not args.no_audio)
    if line is not None:
        print(json.dumps(line))
    return 0
