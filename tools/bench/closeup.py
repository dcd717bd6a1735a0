#!/usr/bin/env python3
"""The wearer's camera: calibrate, track and run the sender on close-up recordings.

    python tools/bench/closeup.py --corpus DIR [--detector YUNET.onnx] [--out WORK] \\
        [--every 8] [--sender-frames 500] [--grid ../shared/data/grid_s1]

DIR is a corpus in the GRID layout (``video/NAME.mp4`` or ``.mpg``, ``align/NAME.align``) of
one speaker filmed close up (e.g. made by ``tools/make_closeup.py``), optionally with
``reference/NAME.npy`` landmarks (float32 (n_frames, 68, 2), 0-based (x, y)). The bench

1. calibrates a model from the corpus exactly as ``vsynth calibrate`` does: 100 frames
   of every ``--every``-th clip labelled by dlib, the model built and its tracking
   calibrated (``build_s``: the model build and tracker calibration; ``label_s`` beside it);
2. tracks every clip at its full resolution as the box does: each frame JPEG-encoded as
   the camera sends it (quality 85) and handed to the sender's tracking stage, which
   decodes it at the octave the face needs and tracks it (CPU of one core, decode and
   tracking timed apart); ``lost_frac`` over every frame, ``median_error_iod`` (mean
   point error over the outer-eye-corner distance, median over frames) against
   ``reference/`` on the clips the calibration did not use (``median_error_iod_all``: every
   clip); with ``--grid``, as many 360x288 GRID s1 clips are tracked the same way with the
   bundled model, one after each close-up clip, as the baseline
   (``grid_ms_per_frame_tracking_median``; ``tracking_cost_ratio`` = close-up over GRID);
3. runs the appliance's sender on a mock camera playing the clips as MJPEG at their own
   resolution, over UDP to a receiver (``sender_cpu_ms_per_frame``: the whole sender
   process's CPU per frame, decode + tracking + coding; ``fps_sustained``).

The last line is one JSON object.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools" / "bench"))

from appliance import run_pipeline  # noqa: E402

from firmware_host.camera.base import Frame, encode_frame  # noqa: E402
from firmware_host.capture.tracking import CameraTracker  # noqa: E402
from vsynth.calibrate import label_videos  # noqa: E402
from vsynth.corpus import list_clips  # noqa: E402
from vsynth.model import load_model  # noqa: E402
from vsynth.model.provenance import clips_seen  # noqa: E402
from vsynth.paths import default_model_path  # noqa: E402
from vsynth.pipelines.model import build_from_folder  # noqa: E402
from vsynth.video import iter_frames  # noqa: E402

ALGORITHM = "project-out-ic"        # the sender's default ([tracker] algorithm)


def iod_error(found: np.ndarray, truth: np.ndarray) -> float:
    return float(np.linalg.norm(found - truth, axis=-1).mean()
                 / np.linalg.norm(truth[36] - truth[45]))


def track_clip(tracker: CameraTracker, video: Path):
    """Track one clip as the box does; yields (image, result, the stage times in ms)."""
    tracker.reset()
    for i, img in enumerate(iter_frames(video)):
        f = Frame(encode_frame(img, "MJPG"), i, 0.0, 0, "MJPG", img.shape[1], img.shape[0])
        r = tracker.track(f)
        yield img, r, dict(tracker.last_ms)


def grid_clips(folder: Path | None, n: int) -> list:
    """Up to ``n`` clips of the bundled speaker's corpus, spread over it (none without it)."""
    if folder is None:
        return []
    every = list_clips(folder)
    return every[:: max(1, len(every) // n)][:n]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--corpus", required=True, type=Path)
    ap.add_argument("--detector", type=Path, default=None, help="YuNet .onnx (default Haar)")
    ap.add_argument("--out", type=Path, default=None, help="work folder (default: temporary)")
    ap.add_argument("--every", type=int, default=8, help="calibrate on every K-th clip")
    ap.add_argument("--frames", type=int, default=100, help="calibration frames")
    ap.add_argument("--sender-frames", type=int, default=500)
    ap.add_argument("--grid", type=Path, default=None,
                    help="the bundled speaker's corpus (GRID s1): its 360x288 clips are "
                         "tracked with the bundled model, interleaved, as the baseline cost")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    out = args.out or Path(tempfile.mkdtemp(prefix="closeup-bench-"))
    clips = list_clips(args.corpus)
    calib_clips = clips[:: args.every]
    calib = out / "calibration"
    t = time.perf_counter()
    label_videos([c.video for c in calib_clips], calib, args.frames, 3)
    label_s = time.perf_counter() - t
    t = time.perf_counter()
    build_from_folder(calib, calib / "model.npz", detector=args.detector)
    build_s = time.perf_counter() - t
    model = load_model(calib / "model.npz")
    used = {c.name for c in calib_clips} | clips_seen(model)   # what the model learned from

    tracker = CameraTracker(model, ALGORITHM, str(args.detector) if args.detector else None)
    grid = grid_clips(args.grid, len(clips))
    grid_tracker = CameraTracker(load_model(default_model_path()), ALGORITHM,
                               str(args.detector) if args.detector else None)
    track_ms, decode_ms, grid_ms, lost, n_frames = [], [], [], 0, 0
    err_held, err_all, widths, size = [], [], [], None
    for k, c in enumerate(clips):
        ref_path = args.corpus / "reference" / f"{c.name}.npy"
        ref = np.load(ref_path, allow_pickle=False) if ref_path.is_file() else None
        for i, (img, r, ms) in enumerate(track_clip(tracker, c.video)):
            size = img.shape[1::-1]
            if i:                             # the first frame starts from the detector
                track_ms.append(ms["track"])
            decode_ms.append(ms["decode"])
            n_frames += 1
            lost += not r.converged
            widths.append(float(np.ptp(r.landmarks[:17, 0])))
            if ref is not None and i < len(ref) and np.all(np.isfinite(ref[i])):
                e = iod_error(r.landmarks, ref[i]) if r.converged else np.inf
                err_all.append(e)
                if c.name not in used:
                    err_held.append(e)
        if k < len(grid):                     # interleaved, so both see the same load
            grid_ms += [ms["track"] for i, (_, _, ms) in
                        enumerate(track_clip(grid_tracker, grid[k].video)) if i]

    pipe = run_pipeline(args.corpus, calib / "model.npz", args.sender_frames,
                        camera_options=f"n={min(len(clips), 8)}&fps=25&format=MJPG")
    if pipe is None:
        return 1
    result = {"clips": len(clips), "frames": n_frames, "image_size": list(size),
              "face_width_px_median": float(np.median(widths)),
              "model_pixels": model.frame.n_pixels, "build_s": round(build_s, 2),
              "label_s": round(label_s, 2),
              "ms_per_frame_tracking_median": float(np.median(track_ms)),
              "grid_ms_per_frame_tracking_median": (float(np.median(grid_ms))
                                                     if grid_ms else None),
              "tracking_cost_ratio": (float(np.median(track_ms) / np.median(grid_ms))
                                      if grid_ms else None),
              "decode_ms_per_frame_median": float(np.median(decode_ms)),
              "lost_frac": lost / max(n_frames, 1),
              "median_error_iod": float(np.median(err_held)) if err_held else None,
              "median_error_iod_all": float(np.median(err_all)) if err_all else None,
              "heldout_clips": len([c for c in clips if c.name not in used]),
              "sender_cpu_ms_per_frame": pipe["sender_cpu_ms_per_frame"],
              "fps_sustained": pipe["fps_sustained"], "sender_frames": pipe["frames"],
              "sender_dropped": pipe["dropped"], "algorithm": ALGORITHM,
              "timing": "CPU ms of one thread (time.thread_time)",
              "load_avg": os.getloadavg()[0]}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
