"""Landmark proposals from dlib's 68-point predictor (the ``calibrate`` extra)."""

from __future__ import annotations

import numpy as np

from vsynth.errors import VsynthError

__all__ = ["DlibLabeller"]


class DlibLabeller:
    """dlib's HOG face detector plus its 68-point shape predictor (iBUG markup)."""

    def __init__(self, upsample: int = 0):
        try:
            import dlib
            import face_recognition_models
        except ImportError as e:
            raise VsynthError("landmark proposal needs dlib: pip install 'vsynth[calibrate]' "
                              f"({e})") from e
        self._detector = dlib.get_frontal_face_detector()
        self._predictor = dlib.shape_predictor(
            face_recognition_models.pose_predictor_model_location())
        self._upsample = upsample

    def __call__(self, image: np.ndarray) -> np.ndarray | None:
        """68 landmarks (68, 2) of the largest face in a BGR image, or None if none is found."""
        rgb = np.ascontiguousarray(image[..., ::-1])  # dlib needs contiguous RGB
        faces = self._detector(rgb, self._upsample)
        if len(faces) == 0:
            return None
        face = max(faces, key=lambda r: r.width() * r.height())
        s = self._predictor(rgb, face)
        return np.array([[p.x, p.y] for p in s.parts()], np.float64)
