"""Calibrating a fitter on the model's training images: detector map and failure threshold."""

from __future__ import annotations

import numpy as np

from vsynth.fit.detect import FaceDetector, init_map_key, learn_init_map
from vsynth.fit.fitters import AAMFitter

__all__ = ["calibrate_fitter", "blank_face", "FAILURE_KEY"]

FAILURE_KEY = "fit_failure_threshold"


def blank_face(image: np.ndarray, shape: np.ndarray, margin: float = 0.15) -> np.ndarray:
    """A copy of ``image`` with the face (the landmarks' box, enlarged) filled flat grey.

    The fill is the mean of the image border plus mild noise, so nothing face-like is left.
    """
    out = image.copy()
    h, w = image.shape[:2]
    x0, y0 = shape.min(0)
    x1, y1 = shape.max(0)
    mx, my = margin * (x1 - x0), margin * (y1 - y0)
    x0, y0 = int(max(0, x0 - mx)), int(max(0, y0 - my))
    x1, y1 = int(min(w, x1 + mx)), int(min(h, y1 + my))
    border = np.concatenate([image[0], image[-1], image[:, 0], image[:, -1]]).reshape(
        -1, image.shape[2] if image.ndim == 3 else 1).mean(0)
    rng = np.random.default_rng(0)
    noise = rng.normal(0, 4, out[y0:y1, x0:x1].shape)
    out[y0:y1, x0:x1] = np.clip(border + noise, 0, 255).astype(out.dtype)
    return out


def calibrate_fitter(fitter: AAMFitter, images, shapes, detector: FaceDetector | None = None,
                     percentile: float = 99.0) -> dict:
    """Learn the detector's box-to-shape map and the failure threshold; store both in extras.

    The threshold separates the residuals of fits on the (labelled) training images, from
    the detector start, from those of fits on the same images with the face blanked out
    (:func:`blank_face`) started at the true shape: it is placed between the
    ``percentile``-th percentile of the good residuals and the ``100 - percentile``-th of
    the failures (their midpoint), or just above the good ones if they overlap.

    Returns
    -------
    summary : dict
        ``threshold``, ``good`` and ``bad`` residual arrays, ``init_map``, ``n_detected``.
    """
    model = fitter.model
    detector = detector if detector is not None else FaceDetector()
    boxes = [detector.detect(im) for im in images]  # once: detection is most of the cost
    init_map, n_det = learn_init_map(detector, images, shapes, model, boxes)
    model.extras[init_map_key(detector.kind)] = init_map
    good, bad = [], []
    for im, pts, box in zip(images, shapes, boxes, strict=True):
        start = (np.asarray(pts, np.float64) if box is None
                 else detector.initial_pose(box, model))
        good.append(fitter.fit(im, start).residual)
        bad.append(fitter.fit(blank_face(im, pts), np.asarray(pts, np.float64)).residual)
    good, bad = np.array(good), np.array(bad)
    g = float(np.percentile(good, percentile))
    b = float(np.percentile(bad, 100 - percentile))
    threshold = 0.5 * (g + b) if b > g else g * 1.1
    model.extras[FAILURE_KEY] = np.array([threshold])
    fitter.threshold = threshold
    return {"threshold": threshold, "good": good, "bad": bad, "init_map": init_map,
            "n_detected": n_det}
