"""``vsynth model build|refine|still|info``."""

from __future__ import annotations

import json
import sys

from vsynth.commands.options import (
    fraction,
    input_dir,
    input_file,
    int_range,
    output_file,
    positive_int,
)


def register(sub) -> None:
    p = sub.add_parser("model", help="build a face model from labelled images, or describe one",
                       description="Build or inspect a face model (shape PDM, shape-free "
                                   "appearance model, combined model).")
    s = p.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    b = s.add_parser("build", help="build a model from IMAGE + IMAGE.pts pairs in a folder",
                     description="Build shape, appearance and combined models from every "
                                 "image in FOLDER that has a .pts landmark file beside it.")
    b.add_argument("folder", type=input_dir)
    b.add_argument("-o", "--out", type=output_file(".npz"), required=True,
                   help="model file (.npz) to write")
    b.add_argument("--shape-variance", type=fraction, default=0.98,
                   help="share of shape variance kept (default 0.98)")
    b.add_argument("--appearance-variance", type=fraction, default=0.98,
                   help="share of appearance variance kept (default 0.98)")
    b.add_argument("--combined-variance", type=fraction, default=0.98,
                   help="share of combined variance kept (default 0.98)")
    b.add_argument("--float16", action="store_true",
                   help="store the appearance basis as float16 (half the size)")
    b.add_argument("--detector", type=input_file, metavar="YUNET.onnx",
                   help="also learn the start-shape map for this YuNet face detector (the "
                        "Haar cascade's is always learned)")
    add_reference_option(b)
    b.set_defaults(func=run_build)
    r = s.add_parser(
        "refine", help="re-fit a model's appearance on its tracked frames, add mouth detail",
        description="Re-fit the appearance and combined models on up to N frames of the "
                    "corpus tracked with MODEL (the shape model is kept), build the detail "
                    "bank that draws the lips and teeth as sharp as the video, and "
                    "re-calibrate tracking on the labelled frames. The result is a new "
                    "model: track the corpus again with it.")
    r.add_argument("model", type=input_file, help="the model the tracks were made with")
    r.add_argument("--corpus", type=input_dir, required=True,
                   help="the corpus folder the tracks belong to")
    r.add_argument("--tracks", type=input_dir, required=True,
                   help="folder of NAME.npz track files")
    r.add_argument("--labelled", type=input_dir, required=True,
                   help="the labelled calibration folder (to re-calibrate tracking)")
    r.add_argument("-o", "--out", type=output_file(".npz"), required=True,
                   help="model file (.npz) to write")
    r.add_argument("--frames", type=positive_int, default=2000,
                   help="tracked frames to use, spread over every clip (default 2000)")
    r.add_argument("--components", type=positive_int, default=None,
                   help="appearance components (default: as many as MODEL has)")
    r.add_argument("--exemplars", type=positive_int, default=1000,
                   help="frames in the detail bank (default 1000)")
    r.add_argument("--float16", action="store_true",
                   help="store the appearance basis as float16 (half the size)")
    r.add_argument("--detector", type=input_file, metavar="YUNET.onnx",
                   help="also learn the start-shape map for this YuNet face detector")
    r.set_defaults(func=run_refine)
    st = s.add_parser(
        "still", help="choose the model's still: the frame a receiver draws faces into",
        description="Choose the most restful frame (mouth closed, eyes open, the head "
                    "where it usually is) among labelled frames or the tracked frames of "
                    "video clips, and store it with its parameters in the model file (the "
                    "model id is unchanged). The receiver draws every face it receives "
                    "into this still, the head moving with the face's pose.")
    st.add_argument("model", type=input_file, help="the model file")
    src = st.add_mutually_exclusive_group(required=True)
    src.add_argument("--labelled", type=input_dir, help="a folder of IMAGE + IMAGE.pts")
    src.add_argument("--video", type=input_file, nargs="+", help="video clips of the speaker")
    st.add_argument("-o", "--out", type=output_file(".npz"), required=True,
                    help="model file (.npz) to write (may be MODEL itself)")
    st.add_argument("--png", type=output_file(".png"), help="also write the still as a PNG")
    st.add_argument("--float16", action="store_true",
                    help="store the appearance basis as float16 (as the bundled model is)")
    st.set_defaults(func=run_still)
    i = s.add_parser("info", help="print a model's components, variance and reference frame")
    i.add_argument("model", nargs="?", type=input_file,
                   help="model file (default: the bundled speaker)")
    i.set_defaults(func=run_info)


def add_reference_option(parser) -> None:
    """``--reference-pixels``: the size of a model's shape-free texture (parsing it must
    not import the model layer: ``--help`` stays fast)."""
    parser.add_argument("--reference-pixels", type=int_range(1000, 1_000_000), default=None,
                        metavar="N",
                        help="texture pixels of the model's reference frame, whatever the "
                             "faces' size (default 10000; more draws sharper, costs "
                             "tracking and rendering time)")


def run_build(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.model import Components, build_from_folder

    build_from_folder(args.folder, args.out,
                      Components(args.shape_variance, args.appearance_variance,
                                 args.combined_variance),
                      args.reference_pixels, args.float16, args.detector)
    return 0


def run_refine(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.model import RefineOptions, refine_file

    refine_file(args.model, args.corpus, args.tracks, args.labelled, args.out,
                RefineOptions(args.frames, args.components, args.exemplars), args.detector,
                args.float16)
    return 0


def run_still(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.model import still_file

    print(json.dumps(still_file(args.model, args.out, args.labelled, args.video or (),
                                args.png, args.float16)))
    return 0


def run_info(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.model import model_info

    json.dump(model_info(args.model), sys.stdout, indent=2)
    print()
    return 0
