"""Face models from files: ``vsynth calibrate``, ``vsynth model build|refine|info``.

:func:`build_from_folder` builds a model from a labelled folder (IMAGE + IMAGE.pts) and
calibrates tracking and chooses the model's still on the same frames, so every model file
can track, and be drawn whole at the far end, straight away; :func:`calibrate_corpus`
first chooses and labels the frames of a corpus; :func:`refine_file` re-fits a model's
appearance on its tracked frames (:func:`vsynth.model.refine_model`) and calibrates
again; :func:`still_file` chooses a model's still anew (``vsynth model still``).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vsynth.calibrate import label_videos, read_labelled
from vsynth.corpus import list_clips
from vsynth.errors import VsynthError
from vsynth.evaluate.sheet import write_png
from vsynth.fit import FaceDetector, calibrate_fitter, load_track, make_fitter
from vsynth.model import (
    DEFAULT_REFERENCE_PIXELS,
    DetailOptions,
    FaceModel,
    build_face_model,
    load_model,
    refine_model,
)
from vsynth.model.build import Components
from vsynth.model.still import attach_still, choose_still, still_from_frames
from vsynth.paths import default_model_path
from vsynth.pipelines.track import ClipTracker
from vsynth.progress import progress
from vsynth.video import iter_frames, read_clip

__all__ = ["Labelling", "RefineOptions", "Components", "build_from_folder",
           "calibrate_corpus", "calibrate_on_labelled", "tracked_frames", "refine_file",
           "still_file", "model_info"]

log = logging.getLogger(__name__)


def calibrate_on_labelled(model: FaceModel, images, shapes: np.ndarray,
                          detector: str | None = None) -> None:
    """What a model learns from its labelled frames besides the PCA, stored in its extras:
    the detectors' box-to-shape maps and the failure threshold (the Haar cascade's always,
    the YuNet ``detector``'s when given), and its still -- the most restful of the frames,
    what a receiver draws faces into (:mod:`vsynth.model.still`).

    Done whenever a model is built or refined, so every model file can track straight away.
    """
    fitter = make_fitter(model)
    for det in [FaceDetector()] + ([FaceDetector(detector)] if detector else []):
        summary = calibrate_fitter(fitter, images, shapes, det)
        log.info("%s detector: found %d of %d faces; failure threshold %.4g", det.kind,
                 summary["n_detected"], len(images), summary["threshold"])
    still = still_from_frames(model, images, np.asarray(shapes))
    attach_still(model, still.image, still.params)


def build_from_folder(folder: str | os.PathLike, out: str | os.PathLike,
                      components: Components = Components(),
                      reference_pixels: int | None = None, float16: bool = False,
                      detector: str | None = None, provenance: dict | None = None) -> None:
    """Build a model from a labelled folder and calibrate tracking on the same frames.

    Parameters
    ----------
    folder : path
        IMAGE + IMAGE.pts pairs.
    out : path
        The model file to write.
    components : Components
    reference_pixels : int, optional
        Texture pixels of the reference frame (default
        :data:`vsynth.model.DEFAULT_REFERENCE_PIXELS`).
    float16 : bool
        Store the appearance basis as float16.
    detector : str, optional
        Also calibrate tracking for this YuNet face detector.
    provenance : dict, optional
        Recorded in the model's settings (e.g. the corpus name and counts) beside the
        labelled folder's name and the frame names: portable, never absolute paths.
    """
    out = Path(out)
    names, images, shapes = read_labelled(folder)
    settings = {"source": Path(folder).resolve().name, "frames": names, **(provenance or {})}
    model = build_face_model(images, shapes, components,
                             reference_pixels=(DEFAULT_REFERENCE_PIXELS
                                               if reference_pixels is None
                                               else reference_pixels),
                             settings=settings)
    calibrate_on_labelled(model, images, shapes, detector)
    model.save(out, float16=float16)
    log.info("wrote %s (%d images, model id %s)", out, len(names), model.model_id)


@dataclass(frozen=True)
class Labelling:
    """Which frames of a corpus :func:`calibrate_corpus` labels.

    Attributes
    ----------
    frames : int
        Frames to label.
    every : int
        Every this many-th clip of the corpus (sorted by name) is used.
    stride : int
        Every this many-th frame of a clip is a candidate.
    seed : int
    """

    frames: int = 100
    every: int = 8
    stride: int = 3
    seed: int = 0


def calibrate_corpus(corpus: str | os.PathLike, out: str | os.PathLike,
                     labelling: Labelling = Labelling(), model_out=None,
                     detector: str | None = None, reference_pixels: int | None = None,
                     label_only: bool = False) -> None:
    """Choose and label frames of a corpus into ``out`` (existing ``.pts`` are kept), then
    build the model from the folder into ``model_out`` (default ``out/model.npz``)."""
    o = labelling
    clips = list_clips(corpus)[:: o.every]
    out = Path(out)
    label_videos([c.video for c in clips], out, o.frames, o.stride, o.seed)
    log.info("review %s, correct any .pts by hand, and re-run to rebuild", out / "montage.png")
    if not label_only:
        provenance = {"corpus": Path(corpus).resolve().name, "clips": len(clips),
                      "every": o.every, "stride": o.stride, "seed": o.seed}
        build_from_folder(out, Path(model_out or out / "model.npz"), detector=detector,
                          provenance=provenance, reference_pixels=reference_pixels)


def tracked_frames(corpus, tracks_dir: Path, model_id: str, n_frames: int
                   ) -> tuple[list[np.ndarray], np.ndarray, list[str]]:
    """Up to ``n_frames`` converged tracked frames spread evenly over a corpus's clips.

    Returns
    -------
    images : list of ndarray (H, W, 3) uint8
    landmarks : ndarray, shape (n, n_points, 2)
    groups : list of str
        The clip of each frame.
    """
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


@dataclass(frozen=True)
class RefineOptions:
    """How :func:`refine_file` refines.

    Attributes
    ----------
    frames : int
        Tracked frames to use, spread over every clip.
    components : int, optional
        Appearance components (default: as many as the model has).
    exemplars : int
        Frames in the mouth detail bank.
    """

    frames: int = 2000
    components: int | None = None
    exemplars: int = 1000


def refine_file(model_path, corpus, tracks, labelled, out,
                options: RefineOptions = RefineOptions(), detector: str | None = None,
                float16: bool = False) -> FaceModel:
    """Refine a model on its tracked frames of a corpus, re-calibrate tracking on the
    ``labelled`` folder and save it to ``out``; returns the refined model."""
    o = options
    model = load_model(model_path)
    images, landmarks, groups = tracked_frames(Path(corpus), Path(tracks), model.model_id,
                                               o.frames)
    refined, report = refine_model(model, images, landmarks, groups,
                                   n_appearance=o.components,
                                   detail=DetailOptions(n_exemplars=o.exemplars))
    del images
    _, lab_images, lab_shapes = read_labelled(Path(labelled))
    calibrate_on_labelled(refined, lab_images, lab_shapes, detector)
    refined.save(Path(out), float16=float16)
    log.info("wrote %s (model id %s, refined from %s on %d frames)", out,
             refined.model_id, model.model_id, report["frames"])
    return refined


def still_file(model_path, out, labelled=None, videos=(), png=None,
               float16: bool = False) -> dict:
    """Choose a model's still from a labelled folder or from video clips (tracked with the
    model; their converged frames are the candidates) and save the model to ``out`` (its
    id is unchanged: the still is an extra). ``png`` also writes the still as an image;
    ``float16`` stores the appearance basis as float16 (as the bundled model is).

    Returns
    -------
    dict
        ``model_id``, ``source`` (the frame's name) and ``size`` ``[height, width]``.
    """
    model = load_model(model_path)
    if labelled:
        names, images, shapes = read_labelled(Path(labelled))
        landmarks = np.asarray(shapes)
    else:
        names, images, landmarks = [], [], []
        tracker = ClipTracker(model)
        for video in videos:
            frames, _ = read_clip(video)
            for i, step in enumerate(tracker.tracker.track(frames)):
                if step.result.converged:
                    names.append(f"{Path(video).stem}_f{i:03d}")
                    images.append(frames[i])
                    landmarks.append(step.result.landmarks)
            tracker.tracker.reset()
        if not images:
            raise VsynthError("no frame of the videos was tracked: no still to choose")
        landmarks = np.stack(landmarks)
    i = choose_still(landmarks)
    still = still_from_frames(model, images[i:i + 1], landmarks[i:i + 1])
    attach_still(model, still.image, still.params)
    model.save(out, float16=float16)
    if png:
        write_png(png, still.image)
    log.info("still of %s: %s", model.model_id, names[i])
    return {"model_id": model.model_id, "source": names[i],
            "size": list(still.image.shape[:2])}


def model_info(path: str | os.PathLike | None) -> dict:
    """A model's components, variance and reference frame (default: the bundled model),
    without the frame names and with only the last part of a build path."""
    info = load_model(path or default_model_path()).info()
    info["settings"].pop("frames", None)
    if isinstance(info["settings"].get("source"), str):  # older files hold a build path
        info["settings"]["source"] = Path(info["settings"]["source"]).name
    return info
