"""``vsynth align CORPUS_DIR -o OUT``: force-align every clip of a corpus to phones."""

from __future__ import annotations

import argparse
import json
import logging
import sys

from vsynth.commands.options import (
    input_dir,
    output_dir,
    output_file,
    partial_failure,
    positive_int,
)

__all__ = ["register"]

log = logging.getLogger("vsynth.align")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "align", help="force-align the clips of a corpus to phones (pocketsphinx)",
        description="Align every clip of a corpus folder (video/NAME.mpg with align/NAME.align "
                    "in the GRID layout, or media files with NAME.txt transcripts) to words "
                    "and phones, in parallel, and write NAME.TextGrid files. Clips that fail "
                    "are listed with the reason; the exit status is then 1.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("corpus", type=input_dir, help="corpus folder")
    p.add_argument("-o", "--output", type=output_dir, required=True,
                   help="folder for the TextGrid files")
    p.add_argument("-j", "--jobs", type=positive_int, default=None,
                   help="worker processes (default: one per core)")
    p.add_argument("--constrain", action="store_true",
                   help="keep the word boundaries of the .align files and align only the "
                        "phones inside each word")
    p.add_argument("--limit", type=positive_int, default=None,
                   help="align only the first N clips")
    p.add_argument("--report", type=output_file(".json"), default=None,
                   help="write a JSON report (summary, failures) here")
    p.set_defaults(func=run)


def run(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.align import align_folder

    summary, failures, n = align_folder(args.corpus, args.output, args.jobs, args.constrain,
                                        args.limit, args.report)
    print(json.dumps(summary), file=sys.stdout)
    return partial_failure(failures, log, "clips", n)
