"""Tracking video clips into track files (``vsynth track``; the speaker build's tracks).

A :class:`ClipTracker` fits one model to every frame of a clip (:class:`vsynth.fit.Tracker`)
and writes the clip's track file. A process keeps one, built on first use for its
:class:`TrackerSetup` by :func:`clip_tracker` (a worker tracks many clips with the same
model, so the model is loaded once a process); :func:`track_clip` is the task that
``vsynth track``'s process pool and the speaker build's workers run, and
:func:`track_videos` the whole command: skip finished clips, track the rest in parallel,
report the failed and the lossy ones.
"""

from __future__ import annotations

import functools
import logging
import os
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from vsynth.calibrate import draw_landmarks, read_labelled
from vsynth.corpus import list_clips
from vsynth.errors import VsynthError
from vsynth.fit import (
    DEFAULT_ALGORITHM,
    FaceDetector,
    Track,
    Tracker,
    TrackError,
    calibrate_fitter,
    load_track,
    make_fitter,
    save_track,
)
from vsynth.model import FaceModel, load_model
from vsynth.parallel import process_pool
from vsynth.progress import progress
from vsynth.video import clip_fps, read_clip, stream_clip, write_video

__all__ = ["TrackerSetup", "ClipTracker", "clip_tracker", "track_clip", "TrackOptions",
           "track_videos", "calibrate_model_file", "write_overlay"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrackerSetup:
    """What a process's tracker is made from (hashable: the key of :func:`clip_tracker`).

    Attributes
    ----------
    model : str
        The model file.
    model_id : str
        Its id: a model rewritten at the same path gets a new tracker.
    detector : str, optional
        A YuNet ``.onnx`` (default: OpenCV's Haar cascade).
    algorithm : str, optional
        Fitting algorithm (default :data:`vsynth.fit.DEFAULT_ALGORITHM`).
    """

    model: str
    model_id: str
    detector: str | None = None
    algorithm: str | None = None


class ClipTracker:
    """Tracks whole clips with one model, face detector and fitting algorithm.

    Parameters
    ----------
    model : FaceModel
    detector : str, optional
        A YuNet ``.onnx`` (default: OpenCV's Haar cascade).
    algorithm : str, optional
    """

    def __init__(self, model: FaceModel, detector: str | None = None,
                 algorithm: str | None = None):
        self.model = model
        self.tracker = Tracker(make_fitter(model, algorithm or DEFAULT_ALGORITHM),
                               FaceDetector(detector))

    def track(self, video, out_path, overlay=None, min_frames: int = 1) -> dict:
        """Track one clip into ``out_path`` (and its landmarks drawn into ``overlay``).

        Never raises for bad input: a clip that cannot be read or tracked is reported.

        Returns
        -------
        dict
            ``name``, ``frames``, ``lost`` (list of frame indices) and ``error`` (None, or
            ``"ErrorType: message"``).
        """
        name = Path(video).stem
        try:
            if overlay is None:  # one frame at a time
                fps, frames = clip_fps(video), stream_clip(video, min_frames)
            else:                # the overlay draws on the frames again
                frames, fps = read_clip(video, min_frames)
            track = Track.from_steps(self.tracker.track(frames), fps, self.model.model_id,
                                     str(video), self.tracker.fitter.name)
            save_track(out_path, track)
            if overlay is not None:
                write_overlay(overlay, frames, track)
            return {"name": name, "frames": track.n_frames, "lost": track.lost.tolist(),
                    "error": None}
        except (VsynthError, OSError, ValueError) as e:
            return {"name": name, "frames": 0, "lost": [], "error": f"{type(e).__name__}: {e}"}


@functools.lru_cache(maxsize=1)
def clip_tracker(setup: TrackerSetup) -> ClipTracker:
    """This process's tracker for ``setup`` (made once; a new setup replaces it)."""
    cv2.setNumThreads(1)   # one single-threaded tracker a process: the pool is the parallelism
    return ClipTracker(load_model(setup.model), setup.detector, setup.algorithm)


def track_clip(setup: TrackerSetup, video, out_path, overlay=None, min_frames: int = 1
               ) -> dict:
    """Track one clip with this process's tracker (:meth:`ClipTracker.track`)."""
    return clip_tracker(setup).track(video, out_path, overlay, min_frames)


def _overlay_frame(frame: np.ndarray, landmarks: np.ndarray, converged: bool) -> np.ndarray:
    """A copy of ``frame`` (H, W, 3) with ``landmarks`` (n, 2) drawn: green, or red and
    marked LOST where the fit did not converge."""
    colour = (0, 220, 0) if converged else (0, 0, 255)
    out = frame.copy()
    if np.all(np.isfinite(landmarks)):
        out = draw_landmarks(frame, landmarks, colour, max(1, round(frame.shape[0] / 288)))
    if not converged:
        cv2.putText(out, "LOST", (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, colour, 2)
    return out


def write_overlay(path, frames: np.ndarray, track: Track) -> None:
    """Write ``frames`` (n, H, W, 3) with the track's landmarks drawn to a video."""
    write_video(path, (_overlay_frame(f, lm, c) for f, lm, c in
                       zip(frames, track.landmarks, track.converged, strict=False)), track.fps)


@dataclass(frozen=True)
class TrackOptions:
    """How :func:`track_videos` runs.

    Attributes
    ----------
    jobs : int, optional
        Worker processes (default: the available cores).
    force : bool
        Re-track clips already done.
    min_frames : int
        Refuse (as truncated) a clip decoding fewer frames.
    overlay : path, optional
        Also draw the landmarks: a video file for one clip, else a folder of NAME.mp4.
    calibrate : path, optional
        First calibrate tracking on this labelled folder (:func:`calibrate_model_file`).
    """

    jobs: int | None = None
    force: bool = False
    min_frames: int = 1
    overlay: str | None = None
    calibrate: str | None = None


def calibrate_model_file(model_path, folder, detector: str | None = None,
                         algorithm: str | None = None) -> dict:
    """Learn the detector's box-to-shape map and the failure threshold from a labelled
    folder (IMAGE + IMAGE.pts) and store them in the model file; returns the summary of
    :func:`vsynth.fit.calibrate_fitter`."""
    model = load_model(model_path)
    _, images, shapes = read_labelled(folder)
    if len(images) < 3:
        raise VsynthError(f"{folder}: needs at least 3 labelled images (IMAGE + .pts), "
                          f"found {len(images)}")
    fitter = make_fitter(model, algorithm or DEFAULT_ALGORITHM)
    summary = calibrate_fitter(fitter, images, shapes, FaceDetector(detector))
    model.save(model_path)
    log.info("calibrated on %d images (detector found %d): failure threshold %.3f; saved "
             "to %s", len(images), summary["n_detected"], summary["threshold"], model_path)
    return summary


def _videos(paths) -> list[Path]:
    """Video files, and the clips of corpus folders."""
    out = []
    for v in paths:
        p = Path(v)
        if p.is_dir():
            out.extend(c.video for c in list_clips(p))
        else:
            out.append(p)
    return out


def _done(out_path: Path, model_id: str) -> bool:
    """Whether ``out_path`` is a readable track of model ``model_id``."""
    if not out_path.is_file():
        return False
    try:
        load_track(out_path, model_id)
        return True
    except TrackError:
        return False


def _overlays(videos: list[Path], overlay) -> dict[Path, Path]:
    """Where each video's overlay goes: the file itself for one clip, else FOLDER/NAME.mp4."""
    if not overlay:
        return {}
    ov = Path(overlay)
    if len(videos) == 1 and ov.suffix.lower() in (".mp4", ".mkv", ".mov"):
        return {videos[0]: ov}
    ov.mkdir(parents=True, exist_ok=True)
    return {v: ov / f"{v.stem}.mp4" for v in videos}


def _ranges(idx) -> str:
    """``0-3, 7`` for frame indices ``[0, 1, 2, 3, 7]``."""
    out, start, prev = [], None, None
    for i in idx:
        if start is None:
            start = prev = i
        elif i == prev + 1:
            prev = i
        else:
            out.append(f"{start}-{prev}" if prev > start else f"{start}")
            start = prev = i
    if start is not None:
        out.append(f"{start}-{prev}" if prev > start else f"{start}")
    return ", ".join(out)


def track_videos(videos, model_path, out_dir, detector: str | None = None,
                 algorithm: str | None = None, options: TrackOptions = TrackOptions()
                 ) -> dict:
    """Track video files (or corpus folders' clips) into ``out_dir/NAME.npz``.

    Clips with a readable track of the same model are skipped (an interrupted run
    resumes); failed clips are logged and the others still finish.

    Returns
    -------
    dict
        ``results`` (one :meth:`ClipTracker.track` dict a clip tracked), ``skipped``,
        ``failed`` and ``lossy`` (the clips that lost frames).
    """
    o = options
    if o.calibrate:
        calibrate_model_file(model_path, o.calibrate, detector, algorithm)
    model = load_model(model_path)
    videos = _videos(videos)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if detector and not Path(detector).is_file():
        raise FileNotFoundError(f"{detector}: no such face detector model")
    overlay_for = _overlays(videos, o.overlay)
    todo, skipped = [], 0
    for v in videos:
        out = out_dir / f"{v.stem}.npz"
        if not o.force and _done(out, model.model_id):
            if v in overlay_for:
                write_overlay(overlay_for[v], read_clip(v)[0], load_track(out))
            skipped += 1
            continue
        todo.append((v, out))
    if skipped:
        log.info("%d clips already tracked with model %s: skipped", skipped, model.model_id)
    cores = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
             else os.cpu_count() or 1)
    jobs = max(1, min(o.jobs or cores, len(todo) or 1))
    setup = TrackerSetup(str(model_path), model.model_id, detector, algorithm)
    results = []
    bar = progress(total=len(todo), desc="track", unit="clip")
    if jobs == 1:
        for v, out in todo:
            results.append(track_clip(setup, v, out, overlay_for.get(v), o.min_frames))
            bar.update()
    else:
        with process_pool(jobs) as ex:
            futs = [ex.submit(track_clip, setup, v, out, overlay_for.get(v), o.min_frames)
                    for v, out in todo]
            for f in as_completed(futs):
                results.append(f.result())
                bar.update()
    bar.close()
    failed = sorted((r for r in results if r["error"]), key=lambda r: r["name"])
    lossy = sorted((r for r in results if not r["error"] and r["lost"]),
                   key=lambda r: r["name"])
    for r in failed:
        log.error("%s: %s", r["name"], r["error"])
    for r in lossy:
        log.warning("%s: %d of %d frames lost (%s)", r["name"], len(r["lost"]), r["frames"],
                    _ranges(r["lost"]))
    return {"results": results, "skipped": skipped, "failed": failed, "lossy": lossy}
