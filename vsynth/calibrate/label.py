"""Landmark proposals from dlib's 68-point predictor (the ``calibrate`` extra)."""

from __future__ import annotations

import cv2
import numpy as np

from vsynth.errors import ConfigError

__all__ = ["DlibLabeller"]


class DlibLabeller:
    """dlib's HOG face detector plus its 68-point shape predictor (iBUG markup).

    The detector runs on the frame halved until it is at most ``detect_width`` pixels wide
    (a close-up face stays far above dlib's 80-pixel minimum, and the search is 4-16x
    cheaper); the shape predictor refines the landmarks on the full-size frame.
    """

    def __init__(self, upsample: int = 0, detect_width: int = 400):
        try:
            import dlib
            import face_recognition_models
        except ImportError as e:
            raise ConfigError("landmark proposal needs dlib: pip install 'vsynth[calibrate]' "
                              f"({e})") from e
        self._detector = dlib.get_frontal_face_detector()
        self._predictor = dlib.shape_predictor(
            face_recognition_models.pose_predictor_model_location())
        self._upsample = upsample
        self._detect_width = detect_width
        self._rect = dlib.rectangle

    def __call__(self, image: np.ndarray) -> np.ndarray | None:
        """68 landmarks (68, 2) of the largest face in a BGR image, or None if none is found."""
        rgb = np.ascontiguousarray(image[..., ::-1])  # dlib needs contiguous RGB
        small, f = rgb, 1
        while small.shape[1] > self._detect_width:
            small, f = np.ascontiguousarray(cv2.pyrDown(small)), 2 * f
        faces = self._detector(small, self._upsample)
        if len(faces) == 0:
            return None
        r = max(faces, key=lambda r: r.width() * r.height())
        face = self._rect(r.left() * f, r.top() * f, r.right() * f, r.bottom() * f)
        s = self._predictor(rgb, face)
        return np.array([[p.x, p.y] for p in s.parts()], np.float64)
