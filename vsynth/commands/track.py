"""``vsynth track``: fit the face model to every frame of video clips, one track file a clip.

Exit code 0 when every clip was tracked with no lost frame; 1 when some clip failed (its
error is reported and the others still finish) or lost frames (the clips and frame counts
are reported; their track files are written, with the lost frames flagged).
"""

from __future__ import annotations

import logging
import os
from concurrent.futures import as_completed
from pathlib import Path

from vsynth.commands.options import (
    input_dir,
    input_file,
    input_path,
    output_dir,
    output_path,
    positive_int,
)
from vsynth.parallel import process_pool

__all__ = ["register", "run", "track_clip"]

log = logging.getLogger("vsynth.track")


def register(sub) -> None:
    p = sub.add_parser(
        "track", help="track video clips into model parameters (one track file a clip)",
        description="Fit the face model to every frame of each VIDEO (files, or corpus "
                    "folders with video/*.mpg) and write OUTPUT/NAME.npz per clip. Finished "
                    "clips (a readable track file made with the same model) are skipped, so "
                    "an interrupted run resumes. Exit 1 if a clip failed or lost frames.")
    p.add_argument("videos", nargs="+", type=input_path, metavar="VIDEO",
                   help="video files or corpus folders")
    p.add_argument("-m", "--model", type=input_file, required=True, help="face model .npz")
    p.add_argument("-o", "--output", type=output_dir, default="tracks",
                   help="folder for track files")
    p.add_argument("--detector", type=input_file, metavar="PATH",
                   help="YuNet .onnx for cv2.FaceDetectorYN (default: OpenCV's Haar cascade)")
    p.add_argument("--algorithm", default=None,
                   help="fitting algorithm: cootes-gd (the paper's, default) or "
                        "project-out-ic")
    p.add_argument("-j", "--jobs", type=positive_int, default=None,
                   help="parallel worker processes (default: the available cores)")
    p.add_argument("--force", action="store_true", help="re-track clips already done")
    p.add_argument("--min-frames", type=positive_int, default=1, metavar="N",
                   help="refuse (as truncated) a clip decoding fewer than N frames "
                        "(e.g. 74 for GRID)")
    p.add_argument("--calibrate", type=input_dir, metavar="DIR",
                   help="first learn the detector's box-to-shape map and the failure "
                        "threshold from labelled images in DIR (IMAGE + IMAGE.pts, e.g. the "
                        "model's training frames) and store them in the model file")
    p.add_argument("--overlay", type=output_path, metavar="PATH",
                   help="also draw the fitted landmarks on the video: a .mp4 file for one "
                        "clip, else a folder receiving NAME.mp4 per clip")
    p.set_defaults(func=run)


def _expand(videos) -> list[Path]:
    from vsynth.corpus import list_clips

    out = []
    for v in videos:
        p = Path(v)
        if p.is_dir():
            out.extend(c.video for c in list_clips(p))
        else:
            out.append(p)
    return out


# ---- worker side ---------------------------------------------------------------------
_W: dict = {}


def _init_worker(model_path, detector_path, algorithm) -> None:
    import cv2

    cv2.setNumThreads(1)
    from vsynth.fit import DEFAULT_ALGORITHM, FaceDetector, Tracker, make_fitter
    from vsynth.model import load_model

    model = load_model(model_path)
    fitter = make_fitter(model, algorithm or DEFAULT_ALGORITHM)
    _W["tracker"] = Tracker(fitter, FaceDetector(detector_path))
    _W["model"] = model


def read_clip(path, min_frames: int = 1):
    """Decode every frame of a video, refusing a corrupt or truncated stream.

    Returns ``(frames (n, H, W, 3) uint8 BGR, fps)``. Raises :class:`VideoError` naming the
    file when decoding fails, when frames are missing (a gap in the presentation
    timestamps, where a corrupt stretch was skipped), or when fewer than ``min_frames``
    frames decode (a truncated file).
    """
    import av
    import numpy as np

    from vsynth.errors import VideoError, missing_file

    path = Path(path)
    if not path.is_file():
        raise missing_file(path, VideoError)
    frames, pts = [], []
    try:
        with av.open(str(path)) as c:
            if not c.streams.video:
                raise VideoError(f"{path}: no video stream")
            s = c.streams.video[0]
            fps = float(s.average_rate or s.guessed_rate or 25)
            tb = float(s.time_base) if s.time_base else None
            for fr in c.decode(s):
                frames.append(np.ascontiguousarray(fr.to_ndarray(format="bgr24")))
                pts.append(fr.pts)
    except av.error.FFmpegError as e:
        raise VideoError(f"{path}: cannot decode video ({e})") from e
    if not frames:
        raise VideoError(f"{path}: no frames decoded")
    if tb and all(p is not None for p in pts) and len(pts) > 1:
        d = np.diff(np.array(pts, np.float64)) * tb * fps
        bad = np.flatnonzero((d > 1.5) | (d <= 0))
        if len(bad):
            i = int(bad[0])
            raise VideoError(f"{path}: corrupt stream: frames missing or out of order after "
                             f"frame {i} (t = {pts[i] * tb:.2f} s, next frame "
                             f"{d[i]:.1f} frame periods later)")
    if len(frames) < max(1, min_frames):
        raise VideoError(f"{path}: truncated or empty stream: {len(frames)} frames decoded, "
                         f"expected at least {min_frames}")
    return np.stack(frames), fps


def track_clip(video, out_path, overlay=None, min_frames: int = 1) -> dict:
    """Track one clip in a worker set up by ``_init_worker``; never raises for bad input."""
    from vsynth.errors import VsynthError
    from vsynth.fit import Track, save_track

    name = Path(video).stem
    try:
        frames, fps = read_clip(video, min_frames)
        tracker = _W["tracker"]
        steps = tracker.track(frames)
        res = [s.result for s in steps]
        track = Track(params=[r.params for r in res], landmarks=[r.landmarks for r in res],
                      residual=[r.residual for r in res], converged=[r.converged for r in res],
                      fps=fps, model_id=_W["model"].model_id, source=str(video),
                      algorithm=tracker.fitter.name,
                      info={"starts": [s.start for s in steps]})
        save_track(out_path, track)
        if overlay is not None:
            write_overlay(overlay, frames, track)
        return {"name": name, "frames": track.n_frames, "lost": track.lost.tolist(),
                "error": None}
    except (VsynthError, OSError, ValueError) as e:
        return {"name": name, "frames": 0, "lost": [], "error": f"{type(e).__name__}: {e}"}


def draw_landmarks(frame, landmarks, converged=True):
    """A copy of ``frame`` with the landmarks drawn (green converged, red lost)."""
    import cv2
    import numpy as np

    out = frame.copy()
    colour = (0, 220, 0) if converged else (0, 0, 255)
    if np.all(np.isfinite(landmarks)):
        scale = max(1, round(frame.shape[0] / 288))
        for x, y in np.round(landmarks).astype(int):
            cv2.circle(out, (int(x), int(y)), scale, colour, -1, cv2.LINE_AA)
    if not converged:
        cv2.putText(out, "LOST", (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, colour, 2)
    return out


def write_overlay(path, frames, track) -> None:
    """Write the frames with the track's landmarks drawn to an MP4."""
    from vsynth.video import write_video

    write_video(path, (draw_landmarks(f, lm, c) for f, lm, c in
                       zip(frames, track.landmarks, track.converged, strict=False)), track.fps)


# ---- parent side ---------------------------------------------------------------------
def _done(out_path: Path, model_id: str) -> bool:
    from vsynth.fit import TrackError, load_track

    if not out_path.is_file():
        return False
    try:
        load_track(out_path, model_id)
        return True
    except TrackError:
        return False


def run(args) -> int:
    from vsynth.model import load_model
    from vsynth.progress import progress

    model = load_model(args.model)
    if args.calibrate:
        _calibrate(model, args)
    videos = _expand(args.videos)
    out_dir = Path(args.output)
    out_dir.mkdir(parents=True, exist_ok=True)
    if args.detector and not Path(args.detector).is_file():
        raise FileNotFoundError(f"{args.detector}: no such face detector model")
    overlay_for = {}
    if args.overlay:
        ov = Path(args.overlay)
        if len(videos) == 1 and ov.suffix.lower() in (".mp4", ".mkv", ".mov"):
            overlay_for[videos[0]] = ov
        else:
            ov.mkdir(parents=True, exist_ok=True)
            overlay_for = {v: ov / f"{v.stem}.mp4" for v in videos}
    todo, skipped = [], 0
    for v in videos:
        out = out_dir / f"{v.stem}.npz"
        if not args.force and _done(out, model.model_id):
            if v in overlay_for:
                _overlay_existing(v, out, overlay_for[v])
            skipped += 1
            continue
        todo.append((v, out))
    if skipped:
        log.info("%d clips already tracked with model %s: skipped", skipped, model.model_id)
    cores = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
             else os.cpu_count() or 1)
    jobs = args.jobs or cores
    jobs = max(1, min(jobs, len(todo) or 1))
    results = []
    init = (args.model, args.detector, args.algorithm)
    bar = progress(total=len(todo), desc="track", unit="clip")
    if jobs == 1:
        _init_worker(*init)
        for v, out in todo:
            results.append(track_clip(v, out, overlay_for.get(v), args.min_frames))
            bar.update()
    else:
        with process_pool(jobs, _init_worker, init) as ex:
            futs = [ex.submit(track_clip, v, out, overlay_for.get(v), args.min_frames)
                    for v, out in todo]
            for f in as_completed(futs):
                results.append(f.result())
                bar.update()
    bar.close()
    failed = [r for r in results if r["error"]]
    lossy = [r for r in results if not r["error"] and r["lost"]]
    for r in sorted(failed, key=lambda r: r["name"]):
        log.error("%s: %s", r["name"], r["error"])
    for r in sorted(lossy, key=lambda r: r["name"]):
        log.warning("%s: %d of %d frames lost (%s)", r["name"], len(r["lost"]), r["frames"],
                    _ranges(r["lost"]))
    n_frames = sum(r["frames"] for r in results)
    n_lost = sum(len(r["lost"]) for r in results)
    print(f"tracked {len(results) - len(failed)} clips ({n_frames} frames, {n_lost} lost), "
          f"{skipped} already done, {len(failed)} failed; tracks in {out_dir}")
    return 1 if failed or lossy else 0


def _calibrate(model, args) -> None:
    import cv2

    from vsynth.errors import VsynthError
    from vsynth.fit import DEFAULT_ALGORITHM, FaceDetector, calibrate_fitter, make_fitter
    from vsynth.geometry import read_landmarks

    folder = Path(args.calibrate)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder of labelled images")
    ims, shapes = [], []
    for p in sorted(folder.iterdir()):
        lm = p.with_suffix(".pts")
        if p.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp") and lm.is_file():
            im = cv2.imread(str(p))
            if im is None:
                raise VsynthError(f"{p}: not an image OpenCV can read")
            ims.append(im)
            shapes.append(read_landmarks(lm))
    if len(ims) < 3:
        raise VsynthError(f"{folder}: needs at least 3 labelled images (IMAGE + .pts), "
                          f"found {len(ims)}")
    fitter = make_fitter(model, args.algorithm or DEFAULT_ALGORITHM)
    summary = calibrate_fitter(fitter, ims, shapes, FaceDetector(args.detector))
    model.save(args.model)
    log.info("calibrated on %d images (detector found %d): failure threshold %.3f; saved "
             "to %s", len(ims), summary["n_detected"], summary["threshold"], args.model)


def _overlay_existing(video, track_path, out) -> None:
    from vsynth.fit import load_track

    write_overlay(out, read_clip(video)[0], load_track(track_path))


def _ranges(idx) -> str:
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
