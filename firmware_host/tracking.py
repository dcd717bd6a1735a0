"""The sender's tracking stage: camera frames -> model parameters with :class:`vsynth.fit.Tracker`.

The model was built at its training size (the bundled one at 360x288); the camera delivers
720x576. Frames are *downscaled* to the model's training size (``cv2.INTER_AREA``) before
tracking, so the parameters (pose included) are in the model's own frame and any receiver
renders them at its own output size (:class:`vsynth.render.Renderer` scales the pose).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from vsynth.fit import FAILURE_KEY, FaceDetector, Tracker, make_fitter

__all__ = ["FaceTracker", "TrackedFrame"]

log = logging.getLogger(__name__)


@dataclass
class TrackedFrame:
    """One tracked frame: ``params`` (n_params,) float32, ``converged``, ``residual``."""

    params: np.ndarray
    converged: bool
    residual: float
    landmarks: np.ndarray


class FaceTracker:
    """``track(frame) -> TrackedFrame`` around :class:`vsynth.fit.Tracker`.

    Parameters
    ----------
    model : FaceModel
    algorithm : str
        A name from :data:`vsynth.fit.FITTERS`.
    detector : str, optional
        YuNet ``.onnx``; default the Haar cascade.
    scale : float
        Camera -> tracker resize factor; 0 resizes to the model's training size.
    """

    def __init__(self, model, algorithm: str = "project-out-ic", detector: str | None = None,
                 scale: float = 0.0) -> None:
        self.model = model
        if FAILURE_KEY not in model.extras:
            log.warning("model %s has no calibrated failure threshold (run the box "
                        "calibration tool); tracking uses the default", model.model_id)
        self.tracker = Tracker(make_fitter(model, algorithm), FaceDetector(detector or None))
        self.train_size = tuple(model.settings.get("image_size", (288, 360)))
        self.scale = float(scale)

    def _resize(self, image: np.ndarray) -> np.ndarray:
        h, w = image.shape[:2]
        if self.scale > 0:
            size = (int(round(w * self.scale)), int(round(h * self.scale)))
        else:
            size = (self.train_size[1], self.train_size[0])
        if size == (w, h):
            return image
        return cv2.resize(image, size, interpolation=cv2.INTER_AREA)

    def track(self, image: np.ndarray) -> TrackedFrame:
        """Track one camera frame (H, W, 3) uint8 BGR."""
        r = self.tracker.step(self._resize(image)).result
        ok = bool(r.converged) and bool(np.all(np.isfinite(r.params)))
        return TrackedFrame(np.asarray(r.params, np.float32), ok, float(r.residual),
                            r.landmarks)

    def reset(self) -> None:
        """Forget the previous frame (after a camera outage)."""
        self.tracker.reset()
