"""``vsynth model build|info``."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

log = logging.getLogger(__name__)


def register(sub) -> None:
    p = sub.add_parser("model", help="build a face model from labelled images, or describe one",
                       description="Build or inspect a face model (shape PDM, shape-free "
                                   "appearance model, combined model).")
    s = p.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    b = s.add_parser("build", help="build a model from IMAGE + IMAGE.pts pairs in a folder",
                     description="Build shape, appearance and combined models from every "
                                 "image in FOLDER that has a .pts landmark file beside it.")
    b.add_argument("folder")
    b.add_argument("-o", "--out", required=True, help="model file (.npz) to write")
    b.add_argument("--shape-variance", type=float, default=0.98,
                   help="share of shape variance kept (default 0.98)")
    b.add_argument("--appearance-variance", type=float, default=0.98,
                   help="share of appearance variance kept (default 0.98)")
    b.add_argument("--combined-variance", type=float, default=0.98,
                   help="share of combined variance kept (default 0.98)")
    b.add_argument("--float16", action="store_true",
                   help="store the appearance basis as float16 (half the size)")
    b.add_argument("--detector", metavar="YUNET.onnx",
                   help="also learn the start-shape map for this YuNet face detector (the "
                        "Haar cascade's is always learned)")
    b.set_defaults(func=run_build)
    i = s.add_parser("info", help="print a model's components, variance and reference frame")
    i.add_argument("model", nargs="?", help="model file (default: the bundled speaker)")
    i.set_defaults(func=run_info)


def build_from_folder(folder: Path, out: Path, float16: bool = False, detector=None,
                      **variances) -> None:
    """Build a model from a labelled folder and calibrate tracking on the same frames."""
    from vsynth.calibrate import read_labelled
    from vsynth.fit import FaceDetector, calibrate_fitter, make_fitter
    from vsynth.model import build_face_model

    names, images, shapes = read_labelled(folder)
    model = build_face_model(images, shapes, settings={"source": str(folder),
                                                       "frames": names}, **variances)
    # Tracking needs the detector's box-to-shape map and the failure threshold, learned on
    # the labelled frames: do it here so every built model can track straight away.
    fitter = make_fitter(model)
    for det in [FaceDetector()] + ([FaceDetector(detector)] if detector else []):
        summary = calibrate_fitter(fitter, images, shapes, det)
        log.info("%s detector: found %d of %d faces; failure threshold %.4g", det.kind,
                 summary["n_detected"], len(images), summary["threshold"])
    model.save(out, float16=float16)
    log.info("wrote %s (%d images, model id %s)", out, len(names), model.model_id)


def run_build(args) -> int:
    build_from_folder(Path(args.folder), Path(args.out), args.float16, args.detector,
                      shape_variance=args.shape_variance,
                      appearance_variance=args.appearance_variance,
                      combined_variance=args.combined_variance)
    return 0


def run_info(args) -> int:
    from vsynth.model import load_model
    from vsynth.speaker import default_model_path

    info = load_model(args.model or default_model_path()).info()
    info["settings"].pop("frames", None)
    json.dump(info, sys.stdout, indent=2)
    print()
    return 0
