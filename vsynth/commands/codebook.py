"""``vsynth codebook build|add|learn|info|similarity``."""

from __future__ import annotations

import json
import sys

from vsynth.commands.options import (
    fraction,
    input_dir,
    input_file,
    output_file,
    positive_float,
)


def register(sub) -> None:
    p = sub.add_parser("codebook", help="build, extend or inspect a synthesis codebook",
                       description="The codebook holds each training sentence's parameter "
                                   "trajectory (tracks), its phone segmentation (alignments) "
                                   "and the phoneme similarity matrices.")
    s = p.add_subparsers(dest="codebook_command", metavar="ACTION", required=True)
    for name, help_ in (("build", "build a codebook from tracks and phone alignments"),
                        ("add", "add newly tracked and aligned sentences to a codebook")):
        b = s.add_parser(name, help=help_, description=help_ + ". Tracks (NAME.npz from "
                         "'vsynth track') pair with alignments (NAME.TextGrid from "
                         "'vsynth align') by name.")
        if name == "add":
            b.add_argument("codebook", type=input_file, help="codebook to extend")
        b.add_argument("--tracks", type=input_dir, required=True, help="folder of track files")
        b.add_argument("--alignments", type=input_dir, required=True,
                       help="folder of TextGrid files")
        b.add_argument("-m", "--model", type=input_file, required=True,
                       help="the model the tracks used")
        b.add_argument("-o", "--out", type=output_file(".npz"), required=(name == "build"),
                       help="codebook file to write" + (" (default: in place)"
                                                        if name == "add" else ""))
        b.add_argument("--max-lost", type=fraction, default=0.2,
                       help="skip sentences with more than this share of lost frames "
                            "(default 0.2); shorter losses are interpolated")
        b.add_argument("--float16", action="store_true", help="store trajectories as float16")
        if name == "build":
            b.add_argument("--nu", type=positive_float,
                           help="similarity spread ν (default: the median phone distance "
                                "maps to 0.5)")
        b.set_defaults(func=run_build if name == "build" else run_add)
    n = s.add_parser(
        "learn", help="train the learned synthesis model and store it in the codebook",
        description="Train the learned mode (a sliding-window regression from phones to "
                    "speech parameters) on the codebook's own sentences. Every setting is "
                    "chosen on validation sentences split from them (every 5th by name): "
                    "the learned model's features, windows, regulariser and epochs, its "
                    "output gain and lip closure, the paper's unit-selection mode, n and C, "
                    "and the default mode of 'vsynth say' (learned when it beats unit "
                    "selection there). The chosen model is then trained on every sentence and "
                    "stored in the codebook (atomically; a summary is printed as JSON). "
                    "With --audio-dir the audio-driven models (the recording's sound, alone "
                    "and with the phones) are chosen and trained the same way and stored "
                    "too, for 'vsynth say --audio'. "
                    "Deterministic: the same codebook gives the same model.")
    n.add_argument("codebook", type=input_file, help="codebook to train from and write to")
    n.add_argument("-m", "--model", type=input_file, required=True,
                   help="the codebook's face model")
    n.add_argument("-o", "--out", type=output_file(".npz"),
                   help="codebook file to write (default: in place)")
    n.add_argument("--float16", action="store_true", help="store trajectories as float16 "
                   "(as the bundled speaker's codebook is)")
    n.add_argument("--grid", choices=["full", "quick"], default="full",
                   help="settings searched on validation: full (the default, minutes of "
                        "CPU) or quick (two small models, for trying things out)")
    n.add_argument("--audio-dir", metavar="DIR",
                   help="folder of the sentences' recordings (NAME.wav or the corpus's "
                        "NAME.mpg): also train the audio-driven models")
    n.add_argument("--keep-learned", action="store_true",
                   help="keep the codebook's phone-driven learned model; train only the "
                        "audio-driven models (needs --audio-dir)")
    n.set_defaults(func=run_learn)
    i = s.add_parser("info", help="summarise a codebook")
    i.add_argument("codebook", nargs="?", type=input_file,
                   help="default: the bundled speaker's")
    i.set_defaults(func=run_info)
    m = s.add_parser("similarity", help="print or draw a phoneme similarity matrix")
    m.add_argument("codebook", nargs="?", type=input_file,
                   help="default: the bundled speaker's")
    m.add_argument("--mode", default="separate", choices=["shape", "separate", "combined"])
    m.add_argument("--png", type=output_file(".png"),
                   help="draw the matrix as a heat map with phone labels")
    m.set_defaults(func=run_similarity)


def run_build(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.codebook import build_file

    _, skipped = build_file(args.tracks, args.alignments, args.model, args.out, args.max_lost,
                            args.nu, args.float16)
    return 1 if skipped else 0


def run_add(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.codebook import add_file

    skipped = add_file(args.codebook, args.tracks, args.alignments, args.model, args.out,
                       args.max_lost, args.float16)
    return 1 if skipped else 0


def run_learn(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.codebook import learn_file

    summary = learn_file(args.codebook, args.model, args.out or args.codebook, args.grid,
                         args.float16, args.audio_dir, args.keep_learned)
    json.dump(summary, sys.stdout, indent=2)
    print()
    return 0


def run_info(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.codebook import codebook_info

    json.dump(codebook_info(args.codebook), sys.stdout, indent=2)
    print()
    return 0


def run_similarity(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.codebook import plot_similarity, similarity_matrix

    if args.png:
        plot_similarity(args.codebook, args.mode, args.png)
        return 0
    labels, S, _ = similarity_matrix(args.codebook, args.mode)
    print("\t" + "\t".join(labels))
    for i, lab in enumerate(labels):
        print(lab + "\t" + "\t".join(f"{x:.2f}" for x in S[i]))
    return 0
