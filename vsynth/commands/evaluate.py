"""``vsynth evaluate``: objective evaluation of synthesis (the paper's Figs. 3 and 4)."""

from __future__ import annotations

import json
import logging
import sys

log = logging.getLogger(__name__)


def _ints(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        if "-" in part:
            a, b = part.split("-")
            out += list(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return out


def register(sub) -> None:
    p = sub.add_parser(
        "evaluate", help="measure synthesis against tracked sentences (correlation, RMS)",
        description="Synthesise test sentences from a codebook of training sentences with "
                    "the sentences' real phone timings and compare with their tracks: "
                    "correlation of parameter trajectories (full-face shape, appearance and "
                    "mouth parameters), RMS landmark and pixel errors, swept over n, driving "
                    "mode and context width, beside three baselines. Writes results.json, "
                    "PNG plots, report.md and a side-by-side video into --out.")
    p.add_argument("-m", "--model", required=True, help="face model the tracks used")
    p.add_argument("--tracks", required=True, help="folder of training track files NAME.npz")
    p.add_argument("--alignments", required=True, help="folder of NAME.TextGrid phone files")
    p.add_argument("--test-tracks", help="held-out track folder (never in the codebook)")
    p.add_argument("--test-alignments", help="held-out alignments (default: --alignments)")
    p.add_argument("--holdout-every", type=int, default=0, metavar="K",
                   help="without --test-tracks: hold out every K-th training sentence")
    p.add_argument("--loo", type=int, default=0, metavar="N",
                   help="also run leave-one-sentence-out on N training sentences")
    p.add_argument("-o", "--out", required=True, help="output folder")
    p.add_argument("--n", default="1-10", help="values of n, e.g. 1-10 or 1,3,5")
    p.add_argument("--modes", default="shape,separate,combined")
    p.add_argument("--contexts", default="0,1,2", help="context widths C")
    p.add_argument("--pixel-every", type=int, default=10, metavar="K",
                   help="pixel errors on every K-th frame (0: none; default 10)")
    p.add_argument("--no-centre", action="store_true",
                   help="do not centre units on their sentence mean (the paper's raw joins)")
    p.add_argument("--video", metavar="NAME", help="side-by-side video of this test sentence")
    p.set_defaults(func=run)


def run(args) -> int:
    from vsynth.evaluate.protocol import load_sentences
    from vsynth.evaluate.run import evaluate_corpus
    from vsynth.model import load_model
    from vsynth.synth import SynthesisOptions
    model = load_model(args.model)
    train = load_sentences(args.tracks, args.alignments, model_id=model.model_id)
    test = None
    if args.test_tracks:
        test = load_sentences(args.test_tracks, args.test_alignments or args.alignments,
                              model_id=model.model_id)
    elif args.holdout_every:
        test = train[::args.holdout_every]
        train = [s for i, s in enumerate(train) if i % args.holdout_every]
    if not test and not args.loo:
        print("vsynth evaluate: give --test-tracks, --holdout-every or --loo", file=sys.stderr)
        return 2
    line = evaluate_corpus(model, train, test, args.out, _ints(args.n),
                           args.modes.split(","), _ints(args.contexts), args.pixel_every,
                           args.loo, SynthesisOptions(centre=not args.no_centre),
                           video=args.video or (test[0].name if test else None))
    print(json.dumps(line))
    return 0
