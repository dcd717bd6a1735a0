"""``vsynth speech``: the speech front end from the command line.

- ``vsynth speech phones "text"``: timed phones for text (or ``--audio FILE`` aligned).
- ``vsynth speech pronounce WORD...``: lexicon look-up with letter-to-sound fallback.
- ``vsynth speech inventory DIR``: phone and triphone counts of aligned TextGrids.
- ``vsynth speech durations DIR -o model.json``: fit (and evaluate) a duration model.
"""

from __future__ import annotations

import argparse
import json

from vsynth.commands.options import (
    float_range,
    input_dir,
    input_file,
    nonnegative_float,
    nonnegative_int,
    output_file,
    positive_int,
)

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("speech", help="text to phones, lexicon, inventory, durations",
                              description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="speech_command", metavar="ACTION", required=True)

    ph = sub.add_parser("phones", help="timed phones for a text (or a recording)")
    ph.add_argument("text", help="the text to say (the transcript with --audio)")
    ph.add_argument("--rate", type=float_range(0.25, 4), default=1.0,
                    help="speaking rate, 0.25 to 4 (2 = twice as fast)")
    ph.add_argument("--durations", type=input_file, default=None, help="duration model JSON")
    ph.add_argument("--audio", type=input_file, default=None,
                    help="align the text to this recording instead of predicting durations")
    ph.add_argument("--textgrid", type=output_file(".textgrid"), default=None,
                    help="also write a TextGrid")
    ph.add_argument("--json", action="store_true", help="print JSON instead of a table")
    ph.set_defaults(func=_phones)

    pr = sub.add_parser("pronounce", help="pronunciations of words")
    pr.add_argument("words", nargs="+")
    pr.add_argument("--no-g2p", action="store_true",
                    help="fail on words not in the dictionary instead of guessing")
    pr.set_defaults(func=_pronounce)

    inv = sub.add_parser("inventory", help="phone and triphone counts of aligned TextGrids")
    inv.add_argument("folder", type=input_dir, help="folder of *.TextGrid (from vsynth align)")
    inv.add_argument("--top", type=positive_int, default=20, help="triphones to list")
    inv.add_argument("--json", type=output_file(".json"), default=None,
                     help="write the full counts here")
    inv.set_defaults(func=_inventory)

    du = sub.add_parser("durations", help="fit a duration model to aligned TextGrids")
    du.add_argument("folder", type=input_dir, help="folder of *.TextGrid (from vsynth align)")
    du.add_argument("-o", "--output", type=output_file(".json"), default=None,
                    help="model JSON to write")
    du.add_argument("--holdout", type=nonnegative_int, default=5,
                    help="hold out every Nth clip (sorted by name) for evaluation; 0 = none")
    du.add_argument("--ridge", type=nonnegative_float, default=1.0)
    du.add_argument("--source", default=None,
                    help="description (and credit) of the corpus, stored in the model")
    du.set_defaults(func=_durations)


def _phones(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.speech import text_phones

    phones = text_phones(args.text, args.rate, args.durations, args.audio, args.textgrid)
    if args.json:
        print(json.dumps([[p, round(a, 4), round(b, 4)] for p, a, b in phones]))
    else:
        for p, a, b in phones:
            print(f"{a:8.3f} {b:8.3f}  {p}")
    return 0


def _pronounce(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.speech import pronunciations

    for token, pron, known in pronunciations(args.words, g2p=not args.no_g2p):
        print(f"{token}\t{' '.join(pron)}{'' if known else '  (letter-to-sound)'}")
    return 0


def _inventory(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.speech import inventory_file

    print(inventory_file(args.folder, args.top, args.json))
    return 0


def _durations(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.speech import durations_file

    res = durations_file(args.folder, args.output, args.holdout, args.ridge, args.source)
    if res is not None:
        print(json.dumps(res))
    return 0
