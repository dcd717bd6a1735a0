"""``vsynth calibrate``: label frames of a speaker's videos and build the face model."""

from __future__ import annotations

from vsynth.commands.model import add_reference_option
from vsynth.commands.options import (
    input_dir,
    input_file,
    int_range,
    nonnegative_int,
    output_dir,
    output_file,
    positive_int,
)


def register(sub) -> None:
    p = sub.add_parser(
        "calibrate", help="choose and label frames of a speaker, then build the face model",
        description="Choose N varied frames from a speaker's videos, propose 68 landmarks "
                    "for each with dlib (standing in for hand labelling), write them as "
                    "FRAME.png + FRAME.pts with a review montage, and build the model from "
                    "the folder. Edit any .pts and run again (or 'vsynth model build') to "
                    "rebuild from the corrected labels: existing .pts files are kept.")
    p.add_argument("corpus", type=input_dir,
                   help="a corpus folder (video/*.mpg) or a folder of videos")
    p.add_argument("-o", "--out", type=output_dir, required=True,
                   help="calibration folder to write")
    p.add_argument("--frames", type=int_range(3), default=100,
                   help="frames to label, at least 3 (default 100)")
    p.add_argument("--every", type=positive_int, default=8,
                   help="use every K-th clip of the corpus, sorted by name (default 8)")
    p.add_argument("--stride", type=positive_int, default=3,
                   help="every S-th frame of a clip is a candidate (default 3)")
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--model", type=output_file(".npz"),
                   help="model file to write (default OUT/model.npz)")
    p.add_argument("--label-only", action="store_true", help="stop after writing the labels")
    p.add_argument("--detector", type=input_file, metavar="YUNET.onnx",
                   help="also calibrate tracking for this YuNet face detector")
    add_reference_option(p)
    p.set_defaults(func=run)


def run(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.model import Labelling, calibrate_corpus

    calibrate_corpus(args.corpus, args.out,
                     Labelling(args.frames, args.every, args.stride, args.seed), args.model,
                     args.detector, args.reference_pixels, args.label_only)
    return 0
