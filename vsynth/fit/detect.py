"""Face detection for initialisation, and the learned map from a detector box to a pose.

Two detectors: OpenCV's YuNet (``cv2.FaceDetectorYN``, given the path of its ``.onnx``
model) and, when no path is given, the Haar cascade bundled with OpenCV. Both search the
frame's pyramid octave at most ``detect_width`` pixels wide (the cost does not grow with the
camera's resolution), and the Haar cascade gets a replicated border, as it misses faces
that fill the picture (a head-mounted camera's close-up). A box is not a
shape: :func:`learn_init_map` fits, on training images, how the mean shape's scale and
centroid relate to the box, and :meth:`FaceDetector.initial_pose` applies it.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from vsynth.errors import VsynthError
from vsynth.geometry import ImagePyramid, fit_similarity

__all__ = ["FaceDetector", "learn_init_map", "init_map_key", "haar_cascade_path"]


def haar_cascade_path() -> Path:
    """The frontal-face Haar cascade bundled with OpenCV."""
    roots = []
    if hasattr(cv2, "data") and hasattr(cv2.data, "haarcascades"):
        roots.append(Path(cv2.data.haarcascades))
    roots.append(Path(cv2.__file__).parent / "data")
    for r in roots:
        p = r / "haarcascade_frontalface_default.xml"
        if p.is_file():
            return p
    raise VsynthError("OpenCV's haarcascade_frontalface_default.xml was not found; pass a "
                      "YuNet model with --detector PATH")


def init_map_key(kind: str) -> str:
    """The ``model.extras`` key of the box-to-pose map learned for a detector kind."""
    return f"fit_init_map_{kind}"


class FaceDetector:
    """Find the face in a BGR image.

    Parameters
    ----------
    path : path-like, optional
        A YuNet ``.onnx`` model for ``cv2.FaceDetectorYN``; without it the Haar cascade.
    score_threshold : float
        YuNet's detection score threshold.
    detect_width : int
        Search the largest pyramid octave at most this wide.

    Attributes
    ----------
    kind : str
        ``"yunet"`` or ``"haar"`` (the init map is learned per kind).
    """

    def __init__(self, path: str | os.PathLike | None = None, score_threshold: float = 0.6,
                 detect_width: int = 400):
        self.path = None if path is None else Path(path)
        self.detect_width = int(detect_width)
        if self.path is not None:
            if not self.path.is_file():
                raise FileNotFoundError(f"{self.path}: no such face detector model")
            try:
                self._yn = cv2.FaceDetectorYN.create(str(self.path), "", (320, 320),
                                                     score_threshold, 0.3, 5)
            except cv2.error as e:
                raise VsynthError(f"{self.path}: not a YuNet model OpenCV can load ({e})") from e
            self._size = None
            self.kind = "yunet"
        else:
            self._haar = cv2.CascadeClassifier(str(haar_cascade_path()))
            if self._haar.empty():
                raise VsynthError("OpenCV's Haar cascade failed to load")
            self.kind = "haar"

    def detect(self, image) -> np.ndarray | None:
        """The largest face's box ``(x, y, w, h)`` float64 in full-frame pixels, or None.

        ``image`` is a BGR or grey image, or its :class:`~vsynth.geometry.ImagePyramid`.
        """
        pyr = image if isinstance(image, ImagePyramid) else ImagePyramid(image)
        octave = 0
        while pyr.size[1] / 2 ** octave > self.detect_width:
            octave += 1
        if pyr.channels == 3:
            image, (a, b) = pyr.colour(octave)
        else:
            image, (a, b) = pyr.grey(octave)
            image = image.astype(np.uint8)
        box = self._detect(image)
        if box is None:
            return None
        return np.array([(box[0] - b) / a, (box[1] - b) / a, box[2] / a, box[3] / a])

    def _detect(self, image: np.ndarray) -> np.ndarray | None:
        h, w = image.shape[:2]
        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        if self.kind == "yunet":
            if self._size != (w, h):
                self._yn.setInputSize((w, h))
                self._size = (w, h)
            _, faces = self._yn.detect(image)
            if faces is None or len(faces) == 0:
                return None
            boxes = faces[:, :4].astype(np.float64)
        else:
            pad = h // 4
            grey = cv2.copyMakeBorder(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), pad, pad, pad,
                                      pad, cv2.BORDER_REPLICATE)
            m = max(24, min(w, h) // 8)
            boxes = self._haar.detectMultiScale(grey, 1.1, 4, minSize=(m, m))
            if len(boxes) == 0:
                return None
            boxes = np.asarray(boxes, np.float64) - [pad, pad, 0, 0]
        return boxes[np.argmax(boxes[:, 2] * boxes[:, 3])]

    def initial_pose(self, box: np.ndarray, model) -> np.ndarray:
        """The pose (4,) of the mean shape for a box, by the map learned on training images.

        Uses ``model.extras[init_map_key(kind)]`` or, if absent, a default that puts the mean
        shape's bounding box on the detector box.
        """
        key = init_map_key(self.kind)
        if key in model.extras:
            k_s, theta, u, v = np.asarray(model.extras[key], np.float64)
        else:
            mean = model.shape.mean
            k_s, theta, u, v = 1.0 / float(np.ptp(mean[:, 0])), 0.0, 0.0, 0.1
        return _pose_from_map(box, model.shape.mean, (k_s, theta, u, v))

    def __call__(self, image, model) -> np.ndarray | None:
        """Initial pose (4,) of the mean shape in ``image`` (or its pyramid), or None."""
        box = self.detect(image)
        return None if box is None else self.initial_pose(box, model)


def _pose_from_map(box, mean: np.ndarray, m) -> np.ndarray:
    k_s, theta, u, v = m
    x, y, w, h = box
    s = k_s * w
    a, b = s * np.cos(theta), s * np.sin(theta)
    c = mean.mean(0)
    cx, cy = x + w / 2 + u * w, y + h / 2 + v * w
    return np.array([a, b, cx - (a * c[0] - b * c[1]), cy - (b * c[0] + a * c[1])])


def learn_init_map(detector: FaceDetector, images, shapes, model,
                   boxes: list | None = None) -> tuple[np.ndarray, int]:
    """Learn the box-to-pose map of ``detector`` on labelled images.

    For each image where a face is found, the pose of the mean shape fitted to the labels
    gives a scale, a rotation and a centroid; the map is their least-squares relation to
    the box: ``scale = k_s w``, ``angle = theta``, ``centroid = box centre + (u, v) w``.

    Parameters
    ----------
    detector : FaceDetector
    images : sequence of ndarray
    shapes : sequence of ndarray, each (68, 2)
        The labels.
    model : FaceModel
    boxes : list of (ndarray (4,) or None), optional
        ``detector.detect`` of each image, when the caller has them already.

    Returns
    -------
    init_map : ndarray, (4,)
        ``(k_s, theta, u, v)``; store it in ``model.extras[init_map_key(detector.kind)]``.
    n_used : int
        Images where the detector found the face.
    """
    mean = model.shape.mean
    rows = []
    boxes = [detector.detect(im) for im in images] if boxes is None else boxes
    for box, pts in zip(boxes, shapes, strict=True):
        if box is None:
            continue
        pts = np.asarray(pts, np.float64)
        q = fit_similarity(mean, pts)
        x, y, w, h = box
        c = pts.mean(0)
        # The box must overlap the labelled face: reject detections elsewhere.
        if not (x <= c[0] <= x + w and y <= c[1] <= y + h):
            continue
        rows.append((np.hypot(q[0], q[1]), np.arctan2(q[1], q[0]), (c[0] - x - w / 2),
                     (c[1] - y - h / 2), w))
    if len(rows) < 3:
        raise VsynthError(f"the {detector.kind} detector found the face in only {len(rows)} "
                          "training images; cannot learn its box-to-shape map")
    r = np.array(rows)
    w = r[:, 4]
    k_s = float((r[:, 0] * w).sum() / (w * w).sum())
    theta = float(np.median(r[:, 1]))
    u = float((r[:, 2] * w).sum() / (w * w).sum())
    v = float((r[:, 3] * w).sum() / (w * w).sum())
    return np.array([k_s, theta, u, v]), len(rows)
