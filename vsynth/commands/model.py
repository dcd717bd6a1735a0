"""``vsynth model build|info``."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

from vsynth.commands.options import (
    fraction,
    input_dir,
    input_file,
    int_range,
    output_file,
    positive_int,
)

log = logging.getLogger(__name__)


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


def build_from_folder(folder: Path, out: Path, float16: bool = False, detector=None,
                      provenance: dict | None = None, **variances) -> None:
    """Build a model from a labelled folder and calibrate tracking on the same frames.

    The model's settings record portable provenance: the labelled folder's name, the frame
    names and ``provenance`` (e.g. the corpus name and counts), never absolute paths.
    """
    from vsynth.calibrate import read_labelled
    from vsynth.model import build_face_model

    names, images, shapes = read_labelled(folder)
    if variances.get("reference_pixels", 0) is None:
        variances.pop("reference_pixels")          # not given: the model layer's default
    settings = {"source": Path(folder).resolve().name, "frames": names, **(provenance or {})}
    model = build_face_model(images, shapes, settings=settings, **variances)
    calibrate_tracking(model, images, shapes, detector)
    model.save(out, float16=float16)
    log.info("wrote %s (%d images, model id %s)", out, len(names), model.model_id)


def calibrate_tracking(model, images, shapes, detector=None) -> None:
    """Learn the detectors' box-to-shape maps and the failure threshold on labelled frames.

    Done whenever a model is built or refined, so every model file can track straight away.
    """
    from vsynth.fit import FaceDetector, calibrate_fitter, make_fitter

    fitter = make_fitter(model)
    for det in [FaceDetector()] + ([FaceDetector(detector)] if detector else []):
        summary = calibrate_fitter(fitter, images, shapes, det)
        log.info("%s detector: found %d of %d faces; failure threshold %.4g", det.kind,
                 summary["n_detected"], len(images), summary["threshold"])


def tracked_frames(corpus, tracks_dir: Path, model_id: str, n_frames: int):
    """Up to ``n_frames`` converged tracked frames spread evenly over a corpus's clips.

    Returns
    -------
    images : list of ndarray (H, W, 3) uint8
    landmarks : ndarray, shape (n, n_points, 2)
    groups : list of str
        The clip of each frame.
    """
    import numpy as np

    from vsynth.corpus import list_clips
    from vsynth.fit.trackfile import load_track
    from vsynth.progress import progress
    from vsynth.video import iter_frames

    clips, tracks = [], []
    for c in list_clips(corpus):
        p = tracks_dir / f"{c.name}.npz"
        if p.is_file():
            clips.append(c)
            tracks.append(load_track(p, model_id))
    total = sum(int(t.converged.sum()) for t in tracks)
    if not total:
        raise FileNotFoundError(f"{tracks_dir}: no tracks of model {model_id} for the clips "
                                f"of {corpus}")
    stride = max(1, total // max(1, n_frames))
    images, lms, groups, seen = [], [], [], 0
    for clip, tr in progress(list(zip(clips, tracks, strict=True)), desc="reading frames",
                             unit="clip"):
        for i, frame in enumerate(iter_frames(clip.video)):
            if i >= tr.n_frames or not tr.converged[i]:
                continue
            if seen % stride == 0:
                images.append(frame)
                lms.append(tr.landmarks[i])
                groups.append(clip.name)
            seen += 1
    return images, np.stack(lms), groups


def run_build(args) -> int:
    build_from_folder(Path(args.folder), Path(args.out), args.float16, args.detector,
                      reference_pixels=args.reference_pixels,
                      shape_variance=args.shape_variance,
                      appearance_variance=args.appearance_variance,
                      combined_variance=args.combined_variance)
    return 0


def refine_file(model_path, corpus, tracks, labelled, out, frames: int = 2000,
                components=None, exemplars: int = 1000, float16: bool = False,
                detector=None):
    """Refine a model on its tracked frames of a corpus and save it; returns the model."""
    from vsynth.calibrate import read_labelled
    from vsynth.model import load_model, refine_model

    model = load_model(model_path)
    images, landmarks, groups = tracked_frames(Path(corpus), Path(tracks), model.model_id,
                                               frames)
    refined, report = refine_model(model, images, landmarks, groups,
                                   n_appearance=components, n_exemplars=exemplars)
    del images
    _, lab_images, lab_shapes = read_labelled(Path(labelled))
    calibrate_tracking(refined, lab_images, lab_shapes, detector)
    refined.save(Path(out), float16=float16)
    log.info("wrote %s (model id %s, refined from %s on %d frames)", out,
             refined.model_id, model.model_id, report["frames"])
    return refined


def run_refine(args) -> int:
    refine_file(args.model, args.corpus, args.tracks, args.labelled, args.out, args.frames,
                args.components, args.exemplars, args.float16, args.detector)
    return 0


def run_info(args) -> int:
    from vsynth.model import load_model
    from vsynth.paths import default_model_path

    info = load_model(args.model or default_model_path()).info()
    info["settings"].pop("frames", None)
    if isinstance(info["settings"].get("source"), str):  # older files hold a build path
        info["settings"]["source"] = Path(info["settings"]["source"]).name
    json.dump(info, sys.stdout, indent=2)
    print()
    return 0
