"""Video tracking: warm starts, a fixed iteration budget, failure detection, re-detection."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsynth.fit.detect import FaceDetector
from vsynth.fit.fitters import AAMFitter, FitResult
from vsynth.geometry import ImagePyramid

__all__ = ["Tracker", "TrackStep"]


@dataclass
class TrackStep:
    """One frame's outcome: the fit, and how it was started (``"warm"`` or ``"detector"``)."""

    result: FitResult
    start: str


class Tracker:
    """Track a face through video frames with an AAM fitter.

    Each frame is first fitted from the previous good frame's landmarks with a fixed
    budget (``warm_iterations`` at the finest ``warm_octaves``). If the residual says the fit
    failed, the detector restarts a full coarse-to-fine fit; a frame whose fits all fail is
    *lost* (``converged=False``) and the next frame tries the last good shape, then the
    detector, again. Nothing random is involved: the same frames give the same track.

    Parameters
    ----------
    fitter : AAMFitter
    detector : FaceDetector, optional
        Default: the Haar cascade.
    warm_octaves, warm_iterations : sequence of int
        The pyramid schedule of a warm-started step.
    """

    def __init__(self, fitter: AAMFitter, detector: FaceDetector | None = None,
                 warm_octaves=(0,), warm_iterations=(3,)):
        self.fitter = fitter
        self.detector = detector if detector is not None else FaceDetector()
        self.warm_octaves = tuple(warm_octaves)
        self.warm_iterations = tuple(warm_iterations)
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame (the next frame starts from the detector)."""
        self._last: np.ndarray | None = None

    def step(self, frame) -> TrackStep:
        """Fit one frame: (H, W, 3) uint8 BGR, or its :class:`~vsynth.geometry.ImagePyramid`
        (e.g. decoded straight at half size); landmarks are in full-frame pixels."""
        f = self.fitter
        pyr = frame if isinstance(frame, ImagePyramid) else ImagePyramid(frame)
        warm = None
        if self._last is not None:
            warm = self._fit(pyr, self._last, self.warm_octaves, self.warm_iterations)
            if warm.converged:
                self._last = warm.landmarks
                return TrackStep(warm, "warm")
        pose = self.detector(pyr, f.model)
        best, start = warm, "warm"
        if pose is not None:
            det = self._fit(pyr, pose, None, None)
            if best is None or det.converged or det.residual < best.residual:
                best, start = det, "detector"
        if best is None:  # no previous shape and no face found: report the mean face, lost
            pose0 = np.asarray(f.model.settings.get("mean_pose", [1.0, 0.0, 0.0, 0.0]))
            best = self._fit(pyr, pose0, f.octaves, [0] * len(f.octaves))
            best.converged = False
            start = "none"
        if best.converged:
            self._last = best.landmarks
        return TrackStep(best, start)

    def _fit(self, pyr, init, octaves, iterations) -> FitResult:
        f = self.fitter
        octaves = f.octaves if octaves is None else octaves
        iterations = f.iterations if iterations is None else iterations
        return f.fit(pyr, init, octaves, iterations)

    def track(self, frames, progress=None):
        """Track an iterable of frames from a fresh start.

        Returns
        -------
        results : list of TrackStep
        """
        self.reset()
        out = []
        for fr in frames:
            out.append(self.step(fr))
            if progress is not None:
                progress()
        return out
