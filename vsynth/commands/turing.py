"""``vsynth turing``: prepare, serve and report the Turing test of section 6.1."""

from __future__ import annotations

import argparse
import logging
import sys

from vsynth.commands.options import (
    fraction,
    input_dir,
    input_file,
    nonnegative_float,
    nonnegative_int,
    output_dir,
    port,
    positive_float,
    positive_int,
)
from vsynth.errors import VsynthError

__all__ = ["register"]

log = logging.getLogger("vsynth.turing")

DEFAULT_MODES = "shape,separate,combined"


def _modes(text: str) -> list[str]:
    modes = [m.strip() for m in text.split(",") if m.strip()]
    if not modes or len(set(modes)) != len(modes):
        raise argparse.ArgumentTypeError(f"{text!r}: give distinct modes, comma-separated")
    return modes


def _accuracies(text: str) -> dict[str, float]:
    out = {}
    for part in text.split(","):
        name, sep, value = part.partition("=")
        try:
            out[name.strip()] = fraction(value)
        except argparse.ArgumentTypeError:
            sep = ""
        if not sep or not name.strip():
            raise argparse.ArgumentTypeError(f"{part!r}: expected MODE=P with P from 0 to 1, "
                                             "e.g. shape=0.72")
    return out


def register(subparsers) -> None:
    """Add ``turing`` and its subcommands to the ``vsynth`` parser."""
    p = subparsers.add_parser(
        "turing", help="Turing test: real vs synthetic clips judged by viewers",
        description="The Turing test of the paper (section 6.1): real and synthetic clips of "
                    "the same sentences, masked above the eyes and played without audio in a "
                    "seeded random order; viewers say which are real.")
    sub = p.add_subparsers(dest="turing_command", metavar="SUBCOMMAND", required=True)

    q = sub.add_parser("prepare", help="render or collect the clips and write a study folder",
                       description="Write a study folder: masked clips under opaque ids, "
                                   "manifest.json (seeded order) and key.json (the answers, "
                                   "never served).")
    src = q.add_mutually_exclusive_group(required=True)
    src.add_argument("--corpus", type=input_dir, metavar="DIR",
                     help="recorded corpus (video/NAME.mpg, align/NAME.align): its clips that "
                          "the codebook does not hold are tracked, force-aligned, rendered "
                          "through the model (real) and synthesised on their own timings "
                          "(held-out)")
    src.add_argument("--from-clips", type=input_dir, metavar="DIR",
                     help="existing clips laid out as DIR/<sentence>/real.mp4 and "
                          "DIR/<sentence>/<mode>.mp4")
    q.add_argument("--sentences", "-k", type=positive_int, default=None, metavar="K",
                   help="number of sentences (default: 10 with --corpus, all with "
                        "--from-clips)")
    q.add_argument("--modes", type=_modes, default=None,
                   help="synthesis modes, comma-separated: shape, separate, combined, learned "
                        "or auto (default with --corpus: the codebook's chosen default mode "
                        f"and {DEFAULT_MODES}; with --from-clips: the clips found)")
    q.add_argument("--mask-above", type=nonnegative_float, default=None, metavar="Y",
                   help="eye line in pixels: rows above it become grey (--from-clips)")
    q.add_argument("--mask-fraction", type=fraction, default=0.5, metavar="F",
                   help="eye line as a fraction of the frame height when --mask-above is "
                        "not given (default 0.5)")
    q.add_argument("--seed", type=nonnegative_int, default=0,
                   help="seed of the clip order (default 0)")
    q.add_argument("-m", "--model", type=input_file,
                   help="with --corpus: face model (default: the bundled one)")
    q.add_argument("--codebook", type=input_file,
                   help="with --corpus: the codebook to synthesise from (default: the "
                        "bundled speaker's)")
    q.add_argument("--work", type=output_dir, metavar="DIR",
                   help="with --corpus: keep the new clips' tracks and alignments here and "
                        "reuse them (default: a temporary folder)")
    q.add_argument("--fps", type=positive_float, default=None,
                   help="frame rate of the clips (default: that of the clips found, or 25)")
    q.add_argument("--same-order", action="store_true",
                   help="every viewer sees the manifest order (default: a per-viewer order "
                        "seeded by the study seed and the viewer id)")
    q.add_argument("-o", "--output", type=output_dir, required=True, metavar="STUDY",
                   help="study folder to create (must not exist or be empty)")
    q.set_defaults(func=_prepare)

    s = sub.add_parser("serve", help="serve the study to viewers in a browser",
                       description="A local web app: one clip at a time, 'real or "
                                   "synthetic?', answers stored in STUDY/answers.sqlite.")
    s.add_argument("study", type=input_dir, metavar="STUDY")
    s.add_argument("--host", default="127.0.0.1",
                   help="address to bind (default 127.0.0.1, this machine only)")
    s.add_argument("--port", type=port, default=8000, help="port (default 8000; 0 = any)")
    s.set_defaults(func=_serve)

    r = sub.add_parser("report", help="statistics of the answers (Table 1), CSV and chart",
                       description="Per mode: judgements, %% correct with a 95%% Wilson "
                                   "interval, chi-square against chance and p; per-viewer "
                                   "consistency; answers.csv and report.png.")
    r.add_argument("study", type=input_dir, metavar="STUDY")
    r.add_argument("-o", "--output", type=output_dir, metavar="DIR", default=None,
                   help="folder for report.txt/json, answers.csv, report.png "
                        "(default STUDY/report)")
    r.set_defaults(func=_report)

    m = sub.add_parser("simulate", help="add answers of simulated viewers of known accuracy",
                       description="Answer every clip for N simulated viewers, each correct "
                                   "on a mode's synthetic clips with the given probability; "
                                   "for checking the report.")
    m.add_argument("study", type=input_dir, metavar="STUDY")
    m.add_argument("--viewers", type=positive_int, default=12)
    m.add_argument("--accuracy", type=_accuracies, required=True,
                   help="per mode, e.g. shape=0.72,combined=0.6,separate=0.53")
    m.add_argument("--real-accuracy", type=fraction, default=0.5,
                   help="probability of calling a real clip real (default 0.5)")
    m.add_argument("--seed", type=nonnegative_int, default=0)
    m.set_defaults(func=_simulate)


def _prepare(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.evaluate.turing import clips_from_folder, folder_fps, make_clips, write_study

    if args.from_clips:
        clips = clips_from_folder(args.from_clips, modes=args.modes,
                                  mask_above=args.mask_above,
                                  mask_fraction=args.mask_fraction, sentences=args.sentences)
        fps = args.fps or folder_fps(args.from_clips)
    else:
        clips = make_clips(args.corpus, args.sentences or 10, args.modes, args.seed,
                           args.model, args.codebook, args.work)
        fps = args.fps or 25.0
    if fps <= 0:
        raise VsynthError(f"--fps {fps}: must be positive")
    study = write_study(args.output, clips, seed=args.seed, fps=fps,
                        per_viewer_shuffle=not args.same_order)
    log.info("wrote study %s to %s: %d sentences, %d clips, modes %s", study.study_id,
             study.path, len(study.sentences), len(study.order), ",".join(study.modes))
    return 0


def _serve(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.evaluate.turing import serve

    try:
        serve(args.study, args.host, args.port)
    except OSError as e:
        if isinstance(e, FileNotFoundError):
            raise
        raise VsynthError(f"cannot serve on {args.host}:{args.port}: {e}") from e
    return 0


def _report(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.evaluate.turing import write_report

    _, text, paths = write_report(args.study, args.output)
    sys.stdout.write(text)
    for name, path in paths.items():
        log.info("%s: %s", name, path)
    return 0


def _simulate(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.evaluate.turing import AnswerStore, load_study, simulate_viewers

    study = load_study(args.study)
    store = AnswerStore(study, synchronous="NORMAL")
    viewers = simulate_viewers(study, store, args.viewers, args.accuracy,
                               args.real_accuracy, args.seed)
    log.info("added %d simulated viewers, %d answers", len(viewers),
             len(viewers) * len(study.order))
    return 0
