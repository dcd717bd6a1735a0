"""The capture box's tracking step: camera frame -> model parameters (:class:`vsynth.fit.Tracker`).

A camera frame arrives as the device sent it (an MJPEG buffer, usually). It is decoded at
the pyramid octave where the face is nearest the model's own scale (never smaller): a
400-pixel close-up face and a model of 10,000 texture pixels need a quarter-size decode,
which costs a third of a full one, and the tracker then searches that octave and coarser
ones. So the cost per frame is set by the model, not by the camera's resolution.

The tracker reports landmarks in camera pixels; the pose in the parameters is expressed for
the model's training image size (``model.settings["image_size"]``), the convention every
receiver renders from (:class:`vsynth.render.Renderer` scales the pose to its output).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from firmware_host.camera import Frame
from vsynth.fit import FAILURE_KEY, FaceDetector, Tracker, make_fitter
from vsynth.geometry import ImagePyramid

__all__ = ["CameraTracker", "TrackedFrame"]

log = logging.getLogger(__name__)


@dataclass
class TrackedFrame:
    """One tracked frame: ``params`` (n_params,) float32, ``converged``, ``residual``,
    ``landmarks`` (n_points, 2) in camera pixels."""

    params: np.ndarray
    converged: bool
    residual: float
    landmarks: np.ndarray


class CameraTracker:
    """Camera frames -> parameters: :class:`vsynth.fit.Tracker` on each frame decoded at the
    model's scale, the pose expressed for the model's training image size.

    Parameters
    ----------
    model : FaceModel
    algorithm : str
        A name from :data:`vsynth.fit.FITTERS`.
    detector : str, optional
        YuNet ``.onnx``; default the Haar cascade.
    decode_octave : int
        Decode frames at ``1 / 2**decode_octave`` of their size (0-3); -1 chooses it per
        frame from the face's size in the previous frame.
    """

    def __init__(self, model, algorithm: str = "project-out-ic", detector: str | None = None,
                 decode_octave: int = -1) -> None:
        self.model = model
        if FAILURE_KEY not in model.extras:
            log.warning("model %s has no calibrated failure threshold (run the box "
                        "calibration tool); tracking uses the default", model.model_id)
        self.tracker = Tracker(make_fitter(model, algorithm), FaceDetector(detector or None))
        self.train_height = float(model.settings.get("image_size", (288, 360))[0])
        pose = model.settings.get("mean_pose", [1.0, 0.0])
        self._train_scale = float(np.hypot(pose[0], pose[1]))
        self.decode_octave = int(decode_octave)
        self._scale: float | None = None     # face scale (camera px per model px), last frame
        #: CPU (this thread) of the last frame's decode and tracking, milliseconds.
        self.last_ms = {"decode": 0.0, "track": 0.0}
        self._warned_small = False

    def octave(self, height: int) -> int:
        """The decode octave for a frame ``height`` pixels high."""
        if self.decode_octave >= 0:
            return min(self.decode_octave, 3)
        scale = self._scale if self._scale is not None else \
            self._train_scale * height / self.train_height
        # The largest octave keeping the face at >= ~0.93 of the model's scale.
        return int(np.clip(np.floor(np.log2(max(scale, 1e-6) * 1.07)), 0, 3))

    def track(self, frame: Frame | np.ndarray) -> TrackedFrame:
        """Track one camera frame (a :class:`Frame` or an (H, W, 3) uint8 BGR image).

        Raises
        ------
        firmware_host.camera.CorruptFrame
            If the frame does not decode (the caller drops and counts it).
        """
        if isinstance(frame, np.ndarray):
            frame = Frame(frame, 0, 0.0)
        o = self.octave(frame.height)
        t0 = time.thread_time()
        image = frame.decode(o)
        t1 = time.thread_time()
        r = self.tracker.step(ImagePyramid(image, o, (frame.height, frame.width))).result
        self.last_ms = {"decode": 1000 * (t1 - t0), "track": 1000 * (time.thread_time() - t1)}
        ok = bool(r.converged) and bool(np.all(np.isfinite(r.params)))
        self._scale = self.model.frame.scale_of(r.landmarks) if ok else None
        if self._scale is not None and self._scale < 0.35 and not self._warned_small:
            self._warned_small = True
            log.warning("the face is %.0f px across, %.2f times the model's reference frame: "
                        "too small to track well (move the camera closer, or calibrate a "
                        "model with fewer reference pixels)", np.ptp(r.landmarks[:, 0]),
                        self._scale)
        params = np.array(r.params, np.float32)
        params[:4] *= self.train_height / frame.height
        return TrackedFrame(params, ok, float(r.residual), r.landmarks)

    def reset(self) -> None:
        """Forget the previous frame (after a camera outage)."""
        self.tracker.reset()
        self._scale = None
