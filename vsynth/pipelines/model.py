"""Face models from files: ``vsynth calibrate``, ``vsynth model build|refine|info``.

:func:`build_from_folder` builds a model from a labelled folder (IMAGE + IMAGE.pts) and
calibrates tracking and chooses the model's still on the same frames, so every model file
can track, and be drawn whole at the far end, straight away; :func:`calibrate_corpus`
first chooses and labels the frames of a corpus; :func:`refine_file` re-fits a model's
appearance on its tracked frames (:func:`vsynth.model.refine_from_textures`; the speaker
build samples each clip's textures as a job of its own, :func:`textures_file`, and fits on
them, :func:`refine_from_files`) and calibrates again; :func:`still_file` chooses a
model's still anew (``vsynth model still``).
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
from vsynth.geometry import ImagePyramid
from vsynth.model import (
    DEFAULT_REFERENCE_PIXELS,
    DetailOptions,
    FaceModel,
    build_face_model,
    load_model,
    refine_from_textures,
)
from vsynth.model.build import Components
from vsynth.model.still import attach_still, choose_still, still_from_frames
from vsynth.npzfile import load_npz, save_npz
from vsynth.paths import default_model_path
from vsynth.pipelines.track import ClipTracker
from vsynth.progress import progress
from vsynth.video import iter_frames, read_clip

__all__ = ["Labelling", "RefineOptions", "Components", "build_from_folder",
           "calibrate_corpus", "calibrate_on_labelled", "refine_file",
           "refine_selection", "clip_textures", "textures_file", "refine_from_files",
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


def refine_selection(counts, n_frames: int) -> tuple[int, dict[str, int]]:
    """Which tracked frames refinement uses: every ``stride``-th converged frame counted
    over the clips in order, so about ``n_frames`` spread evenly over every clip.

    Parameters
    ----------
    counts : sequence of (str, int)
        Each clip's name and number of converged frames, in corpus order.
    n_frames : int

    Returns
    -------
    stride : int
    offsets : dict of str to int
        The converged frames before each clip (where its count starts).
    """
    total = sum(c for _, c in counts)
    stride = max(1, total // max(1, n_frames))
    offsets, seen = {}, 0
    for name, c in counts:
        offsets[name] = seen
        seen += c
    return stride, offsets


def clip_textures(model: FaceModel, video, track, stride: int, offset: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The textures of one clip's chosen tracked frames (see :func:`refine_selection`),
    decoded one frame at a time.

    Returns
    -------
    textures : ndarray, shape (n, n_pixels, channels), float32
    landmarks : ndarray, shape (n, n_points, 2), float64
    """
    textures, lms, seen = [], [], offset
    for i, frame in enumerate(iter_frames(video)):
        if i >= track.n_frames or not track.converged[i]:
            continue
        if seen % stride == 0:
            lm = np.asarray(track.landmarks[i], np.float64)
            textures.append(model.frame.sample(ImagePyramid(frame), lm))
            lms.append(lm)
        seen += 1
    n_pts, ch = model.shape.n_points, model.appearance.channels
    if not textures:
        return (np.zeros((0, model.frame.n_pixels, ch), np.float32),
                np.zeros((0, n_pts, 2)))
    return np.stack(textures), np.stack(lms)


def textures_file(model_path, video, track_path, out, stride: int, offset: int) -> dict:
    """:func:`clip_textures` of one clip, saved to ``out`` (``vsynth.refine_textures``,
    atomically) for :func:`refine_from_files`; returns ``{"frames": n}``."""
    model = load_model(model_path)
    track = load_track(track_path, model.model_id)
    textures, lms = clip_textures(model, video, track, stride, offset)
    save_npz(out, {"kind": TEXTURES_KIND, "format_version": 1, "model_id": model.model_id,
                   "clip": Path(video).stem, "stride": stride, "offset": offset},
             {"textures": textures, "landmarks": lms}, compress=False)
    return {"frames": len(textures)}


TEXTURES_KIND = "vsynth.refine_textures"


def _gather(files) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The textures, landmarks and clip names of :func:`textures_file` outputs ``files``
    ((name, path) in corpus order), in one preallocated float32 array."""
    sizes = []
    for _, f in files:
        with np.load(f, allow_pickle=False) as z:
            sizes.append(z["landmarks"].shape)
    textures = lms = None
    groups, at = [], 0
    for (name, f), (n, *_) in zip(files, sizes, strict=True):
        if not n:
            continue
        _, arrays = load_npz(f, TEXTURES_KIND, (1,))
        if textures is None:
            total = sum(s[0] for s in sizes)
            textures = np.empty((total, *arrays["textures"].shape[1:]), np.float32)
            lms = np.empty((total, *arrays["landmarks"].shape[1:]))
        textures[at:at + n] = arrays["textures"]
        lms[at:at + n] = arrays["landmarks"]
        groups += [name] * n
        at += n
    if textures is None:
        raise VsynthError("no tracked frames to refine on")
    return textures, lms, groups


def refine_from_files(model_path, texture_files, labelled, out,
                      options: RefineOptions = RefineOptions(), detector: str | None = None,
                      float16: bool = False) -> FaceModel:
    """Refine a model on its clips' textures (:func:`textures_file` outputs, ``(name,
    path)`` in corpus order), re-calibrate tracking on ``labelled`` and save it to ``out``."""
    model = load_model(model_path)
    textures, landmarks, groups = _gather(texture_files)
    return _refine_and_save(model, textures, landmarks, groups, labelled, out, options,
                            detector, float16)


def _refine_and_save(model, textures, landmarks, groups, labelled, out, options, detector,
                     float16) -> FaceModel:
    o = options
    refined, report = refine_from_textures(model, textures, landmarks, groups,
                                           n_appearance=o.components,
                                           detail=DetailOptions(n_exemplars=o.exemplars))
    del textures
    _, lab_images, lab_shapes = read_labelled(Path(labelled))
    calibrate_on_labelled(refined, lab_images, lab_shapes, detector)
    refined.save(Path(out), float16=float16)
    log.info("wrote %s (model id %s, refined from %s on %d frames)", out,
             refined.model_id, model.model_id, report["frames"])
    return refined


def refine_file(model_path, corpus, tracks, labelled, out,
                options: RefineOptions = RefineOptions(), detector: str | None = None,
                float16: bool = False) -> FaceModel:
    """Refine a model on its tracked frames of a corpus, re-calibrate tracking on the
    ``labelled`` folder and save it to ``out``; returns the refined model.

    The same frames and arithmetic as the speaker build's per-clip texture jobs and its
    refine job (:func:`textures_file`, :func:`refine_from_files`): the same model."""
    model = load_model(model_path)
    clips = [(c, Path(tracks) / f"{c.name}.npz") for c in list_clips(Path(corpus))]
    found = [(c, load_track(p, model.model_id)) for c, p in clips if p.is_file()]
    if not found:
        raise FileNotFoundError(f"{tracks}: no tracks of model {model.model_id} for the clips "
                                f"of {corpus}")
    stride, offsets = refine_selection([(c.name, int(t.converged.sum())) for c, t in found],
                                       options.frames)
    parts = [(c.name, *clip_textures(model, c.video, t, stride, offsets[c.name]))
             for c, t in progress(found, desc="sampling frames", unit="clip")]
    groups = [n for n, tex, _ in parts for _ in range(len(tex))]
    textures = np.concatenate([tex for _, tex, _ in parts])
    landmarks = np.concatenate([lm for _, _, lm in parts])
    del parts
    return _refine_and_save(model, textures, landmarks, groups, labelled, out, options,
                            detector, float16)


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
