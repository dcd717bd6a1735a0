"""What a worker runs for each stage of a speaker build: the commands' own pipelines.

Every function here takes plain values (paths as strings, numbers) and returns a small dict
that says what it made; a failure caused by the data (a corrupt clip, too few faces) is
returned as ``{"error": reason}`` rather than raised, so the backend does not retry it.
Outputs are written atomically by the functions called (temp file + rename), so a worker
killed mid-task leaves no half-written file behind.
"""

from __future__ import annotations

import functools
import logging
import os
import shutil
from pathlib import Path

from vsynth.calibrate import label_videos
from vsynth.codebook import load_codebook
from vsynth.errors import VsynthError
from vsynth.fit import load_track
from vsynth.model import Components, load_model
from vsynth.npzfile import atomic_path
from vsynth.pipelines.codebook import (
    acoustics_file,
    assemble_file,
    build_file,
    learn_part_file,
)
from vsynth.pipelines.coding import CodingOptions, fit_file
from vsynth.pipelines.model import (
    RefineOptions,
    build_from_folder,
    refine_from_files,
    textures_file,
)
from vsynth.pipelines.track import TrackerSetup, clip_tracker, track_clip
from vsynth.speaker.hashing import file_sha256, npz_content_id
from vsynth.speech.batch import Clip, align_clip

__all__ = ["calibrate", "build_model", "sample_textures", "refine_model", "track", "align",
           "build_codebook", "acoustics", "learn_part", "learn_codebook", "fit_coding"]

log = logging.getLogger(__name__)


def _tracker_freed(fn):
    """Drop this worker's cached tracker before ``fn``: a stage that tracks no more
    should not carry the tracker's model and precomputed maps in its peak memory."""
    @functools.wraps(fn)
    def run(*args):
        clip_tracker.cache_clear()
        return fn(*args)
    return run


def _data_errors_returned(fn):
    @functools.wraps(fn)
    def run(*args):
        try:
            return fn(*args)
        except (VsynthError, FileNotFoundError) as e:
            return {"error": f"{type(e).__name__}: {e}"}
    return run


@_data_errors_returned
def calibrate(videos: list[str], folder: str, frames: int, stride: int, seed: int,
              edited: dict) -> dict:
    """Choose and label calibration frames (``vsynth calibrate --label-only``).

    ``label_videos`` keeps an existing ``.pts``; ``edited`` (name -> hash of the original
    proposal) says which of them were corrected by hand, so they stay known as edited."""
    names = label_videos(videos, folder, frames, stride, seed)
    proposals = {n: file_sha256(Path(folder) / f"{n}.pts") for n in names}
    return {"frames": len(names), "proposals": {**proposals, **edited}}


@_data_errors_returned
def build_model(folder: str, out: str, detector: str | None, options: dict) -> dict:
    """Build the face model from the labelled folder (``vsynth model build``); ``options``
    are :class:`~vsynth.model.Components` fields."""
    build_from_folder(folder, out, Components(**options), detector=detector)
    return {"model_id": load_model(out).model_id}


@_data_errors_returned
def sample_textures(model: str, video: str, track: str, out: str, stride: int,
                    offset: int) -> dict:
    """The textures of one clip's chosen tracked frames, for refining the model (the
    per-clip half of ``vsynth model refine``)."""
    return textures_file(model, video, track, out, stride, offset)


@_data_errors_returned
@_tracker_freed
def refine_model(model: str, textures: list, labelled: str, out: str,
                 detector: str | None, options: dict) -> dict:
    """Refine the model on its clips' textures (``textures``: [name, path] in corpus
    order), add the detail bank (the fit of ``vsynth model refine``); ``options`` are
    :class:`~vsynth.pipelines.model.RefineOptions` fields."""
    return {"model_id": refine_from_files(model, [tuple(t) for t in textures], labelled, out,
                                          RefineOptions(**options), detector).model_id}


def track(video: str, out: str, model: str, model_id: str, detector: str | None,
          algorithm: str | None, min_frames: int) -> dict:
    """Track one clip (``vsynth track``) with the worker's tracker for this model."""
    r = track_clip(TrackerSetup(model, model_id, detector, algorithm), video, out, None,
                   min_frames)
    fps = None if r["error"] else load_track(out).fps
    return {"error": r["error"], "frames": r["frames"], "lost": len(r["lost"]), "fps": fps}


def align(name: str, media: str, align_file: str | None, out_dir: str,
          constrain: bool) -> dict:
    """Force-align one clip to phones (``vsynth align``)."""
    r = align_clip(Clip(name, Path(media), Path(align_file) if align_file else None), out_dir,
                   constrain)
    return {"error": r.error, "phones": len(r.phones)}


@_data_errors_returned
@_tracker_freed
def build_codebook(tracks: str, alignments: str, model: str, out: str, max_lost: float,
                   nu: float | None, float16: bool) -> dict:
    """Build the codebook from the tracks and alignments (``vsynth codebook build``)."""
    cb, skipped = build_file(tracks, alignments, model, out, max_lost, nu, float16)
    return {"codebook_id": npz_content_id(out), "sentences": cb.n_sentences,
            "units": cb.n_units, "fps": cb.fps, "names": list(cb.names), "skipped": skipped}


@_data_errors_returned
def acoustics(video: str, out: str) -> dict:
    """The acoustic frames of one clip's recording, which the audio models hear."""
    return acoustics_file(video, out)


@_data_errors_returned
@_tracker_freed
def learn_part(codebook: str, model: str, name: str, out: str, grid: str,
               acoustics: dict | None, searched: list) -> dict:
    """One part of the learned models' validation search (``vsynth codebook learn`` does
    them all in turn): a unit-selection sweep, one configuration of a grid, or a model's
    tail (``searched``: its grid's part files)."""
    return learn_part_file(codebook, model, name, out, grid, acoustics, searched)


@_data_errors_returned
@_tracker_freed
def learn_codebook(codebook: str, model: str, out: str, float16: bool,
                   parts: dict | None) -> dict:
    """The speaker's codebook: with the learned synthesis model and the audio-driven
    models of the validation search's ``parts`` (name -> file) when it ran, else the
    built codebook as it is."""
    n = load_codebook(codebook).n_sentences
    if parts:
        learned = assemble_file(codebook, model, out, parts, float16)
    else:
        learned = None
        tmp, final = atomic_path(out, ".npz")
        shutil.copyfile(codebook, tmp)
        os.replace(tmp, final)
    return {"codebook_id": npz_content_id(out), "learned": learned, "sentences": n}


@_data_errors_returned
@_tracker_freed
def fit_coding(model: str, tracks: list[str], out: str, options: dict) -> dict:
    """Fit the stream coding and write the speaker's model with it (``vsynth codec fit``);
    ``options`` are :class:`CodingOptions` fields and ``float16``."""
    coding = {k: v for k, v in options.items() if k != "float16"}
    return fit_file(model, tracks, out, CodingOptions(**coding), options["float16"])
