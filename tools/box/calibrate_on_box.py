#!/usr/bin/env python3
"""Calibrate a new speaker on the capture box.

1. *capture*: record ``--seconds`` of the head-mounted camera (any camera URL, e.g.
   ``v4l2:///dev/vsynth-camera?...`` or ``mock://...``) at its own resolution (720x576 for
   the box's camera: the model's reference frame has its own size, so the face may be any
   size) as clips of ``--clip-seconds`` in ``OUT/capture/video/``;
2. *label + build*: ``vsynth calibrate OUT/capture -o OUT/labels`` chooses varied frames,
   proposes 68 landmarks each with dlib (write them as ``.pts`` for review) and builds the
   model (``--label-only`` stops before building, to correct labels by hand first;
   ``vsynth model build`` then finishes);
3. *tracker calibration*: learns the detector-to-shape map and the tracking failure
   threshold on the labelled frames (:func:`vsynth.fit.calibrate_fitter`) for the box's
   fitting algorithm;
4. *refine*: tracks the captured clips with that model and re-fits its appearance on every
   tracked frame, with the exemplar detail that keeps the lips and teeth sharp
   (``vsynth model refine``), then calibrates tracking again;
5. *stream coding*: tracks the clips again with the refined model and fits the link's
   stream coding on those tracks (``vsynth codec fit``): without it the link codes each
   parameter on its own, and on a 720x576 close-up that coding loses about 3 dB of the
   far end's whole-frame PSNR-Y.

The model is written to ``--model`` (default ``OUT/model.npz``) for ``[model] path`` in
``/etc/vsynth/capture.toml`` (and the receiver's ``receive.toml``). Steps 2-5 run on any
folder of clips as :func:`calibrate_clips`.

Stop ``vsynth-capture`` first (it owns the camera). Example::

    tools/box/calibrate_on_box.py --camera "v4l2:///dev/vsynth-camera" -o /var/lib/vsynth/cal
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import cv2
import numpy as np

__all__ = ["capture_video", "label_frames", "calibrate_tracker", "calibrate_clips", "main"]

log = logging.getLogger("vsynth.box.calibrate")


def capture_video(camera_url: str, out: Path, seconds: float, size=None) -> int:
    """Record ``seconds`` of the camera to ``out`` (MP4); frames written.

    ``size`` (h, w) rescales the frames; default the camera's own size. A frame that does
    not decode is skipped.
    """
    from firmware_host.camera import CameraError, CameraGone, CorruptFrame, open_camera
    from vsynth.video import VideoWriter

    out.parent.mkdir(parents=True, exist_ok=True)
    cam = open_camera(camera_url)
    n = 0
    try:
        with VideoWriter(out, cam.fps) as w:
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                try:
                    img = cam.read(1.0).image
                except CorruptFrame:
                    continue
                except CameraGone as e:  # unplugged, or the end of a file camera
                    log.warning("camera: %s; capture stopped", e)
                    break
                except CameraError as e:  # a timeout: keep trying until the time is up
                    log.warning("camera: %s", e)
                    continue
                if size is not None and img.shape[:2] != tuple(size):
                    img = cv2.resize(img, (size[1], size[0]), interpolation=cv2.INTER_AREA)
                w.write(img)
                n += 1
    finally:
        cam.close()
    return n


def label_frames(frames) -> tuple[list[np.ndarray], np.ndarray]:
    """dlib landmark proposals for frames: ``(images, shapes)`` where a face was found."""
    from vsynth.calibrate import DlibLabeller

    label = DlibLabeller()
    images, shapes = [], []
    for f in frames:
        pts = label(f)
        if pts is not None:
            images.append(f)
            shapes.append(pts)
    return images, np.stack(shapes)


def calibrate_tracker(model, images, shapes, algorithm: str = "project-out-ic",
                      detector: str | None = None) -> dict:
    """Store the detector map and failure threshold for ``algorithm`` in ``model.extras``."""
    from vsynth.fit import FaceDetector, calibrate_fitter, make_fitter

    return calibrate_fitter(make_fitter(model, algorithm), images, shapes,
                            FaceDetector(detector))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--camera", required=True, help="camera URL")
    p.add_argument("-o", "--out", required=True, help="calibration folder")
    p.add_argument("--seconds", type=float, default=20.0, help="seconds to capture")
    p.add_argument("--clip-seconds", type=float, default=4.0,
                   help="length of each captured clip (refinement checks on whole clips)")
    p.add_argument("--size", default="", help="record at WxH (default the camera's size)")
    p.add_argument("--frames", type=int, default=100, help="frames to label")
    p.add_argument("--algorithm", default="project-out-ic")
    p.add_argument("--detector", help="YuNet .onnx (default: Haar cascade)")
    p.add_argument("--model", help="model to write (default OUT/model.npz)")
    p.add_argument("--label-only", action="store_true")
    p.add_argument("--skip-capture", action="store_true", help="reuse OUT/capture")
    a = p.parse_args(argv)
    from vsynth.logs import setup_logging

    setup_logging("info")
    out = Path(a.out)
    size = None
    if a.size:
        w, h = (int(x) for x in a.size.lower().split("x"))
        size = (h, w)
    corpus = out / "capture"
    if not a.skip_capture:
        from firmware_host.camera import CameraMissing

        n, k = 0, 0
        try:
            while k * a.clip_seconds < a.seconds:
                n += capture_video(a.camera, corpus / "video" / f"capture_{k:03d}.mp4",
                                   min(a.clip_seconds, a.seconds - k * a.clip_seconds), size)
                k += 1
        except (CameraMissing, ValueError) as e:  # no such camera, or a bad camera URL
            log.error("%s", e)
            return 66 if isinstance(e, CameraMissing) else 2
        log.info("captured %d frames in %d clips", n, k)
        if n < a.frames:
            log.error("only %d frames captured; need at least %d", n, a.frames)
            return 1
    return calibrate_clips(corpus, out, Path(a.model) if a.model else out / "model.npz",
                           a.frames, a.algorithm, a.detector, a.label_only)


def calibrate_clips(corpus: Path, out: Path, model_path: Path, frames: int = 100,
                    algorithm: str = "project-out-ic", detector: str | None = None,
                    label_only: bool = False) -> int:
    """Steps 2-5 (see the module docstring) on the clips of ``corpus`` (``video/``): labels
    in ``out/labels``, tracks in ``out/tracks``, the model in ``model_path``. Returns an
    exit code."""
    from vsynth.calibrate import read_labelled
    from vsynth.cli import main as vsynth_main
    from vsynth.model import load_model

    labels, tracks = out / "labels", out / "tracks"
    args = ["calibrate", str(corpus), "-o", str(labels), "--frames", str(frames),
            "--every", "1", "--model", str(model_path)]
    if label_only:
        args.append("--label-only")
    code = vsynth_main(["-v", *args])  # keeps this tool's INFO level
    if code or label_only:
        return code
    _, images, shapes = read_labelled(labels)
    det = ["--detector", detector] if detector else []
    track = ["track", str(corpus), "-m", str(model_path), "-o", str(tracks),
             "--algorithm", algorithm, "--force", *det]
    for step in ("build", "refine"):
        model = load_model(model_path)
        s = calibrate_tracker(model, images, shapes, algorithm, detector)
        model.save(model_path)
        log.info("tracker calibrated (%s): failure threshold %.3f, detector found %d/%d "
                 "faces; model %s written to %s", step, s["threshold"], s["n_detected"],
                 len(images), model.model_id, model_path)
        if vsynth_main(track) > 1:
            return 1
        if step == "refine":
            break
        if vsynth_main(["model", "refine", str(model_path), "--corpus", str(corpus),
                        "--tracks", str(tracks), "--labelled", str(labels), "-o",
                        str(model_path), *det]):
            return 1
    return vsynth_main(["-v", "codec", "fit", *map(str, sorted(tracks.glob("*.npz"))),
                        "-m", str(model_path), "-o", str(model_path)])


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    raise SystemExit(main())
