"""Gaussian image pyramids: a frame at every octave, so a face is sampled near its model's scale.

Octave ``o`` is the frame at ``1 / 2**o`` of its size. A pyramid may start above octave 0:
a camera that decodes its JPEG at half or quarter size (``cv2.IMREAD_REDUCED_COLOR_2``)
hands over octave 1 or 2 directly, and the full-size frame is never made. Levels are built
lazily: grey ones by ``cv2.pyrDown`` (the blur the fitters' templates get), colour ones
(for appearance textures) by 2x2 averaging, which is four times cheaper on a 720x576 frame.

Coordinates in and out are full-frame pixels. Each level knows where its pixels sit:
``level = a * full + b``. Decimation that keeps every other pixel's centre (pyrDown)
halves both; averaging 2x2 blocks (``INTER_AREA``, libjpeg's scaled decode) puts a level
pixel between two source pixels, ``b' = (b - 0.5) / 2`` -- ignoring that would shift a
quarter-size face by 1.5 pixels.
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["ImagePyramid", "octave_for_scale"]


def octave_for_scale(scale: float) -> int:
    """The octave at which a face drawn ``scale`` times its model size is nearest that size."""
    return max(0, int(np.round(np.log2(max(float(scale), 1e-6)))))


class ImagePyramid:
    """Colour and grey float32 pyramid of one frame, built lazily octave by octave.

    Parameters
    ----------
    image : ndarray, shape (h, w, 3) uint8 BGR, or (h, w) grey
        The frame at octave ``octave0``.
    octave0 : int
        The octave ``image`` is at (0: full size), decimated by 2x2 block averages (as
        libjpeg's scaled decode and ``cv2.INTER_AREA`` do).
    size : (H, W), optional
        The full frame's size; default ``image``'s size times ``2**octave0``.
    """

    def __init__(self, image: np.ndarray, octave0: int = 0,
                 size: tuple[int, int] | None = None):
        self.image = image
        self.octave0 = int(octave0)
        f = 2 ** self.octave0
        self.size = tuple(size) if size is not None else (image.shape[0] * f, image.shape[1] * f)
        base = (1.0 / f, -(f - 1) / (2.0 * f))
        self._colour = [(image, base)] if image.ndim == 3 else None
        g = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        self._grey = [(np.ascontiguousarray(g, np.float32), base)]

    @staticmethod
    def _level(levels: list, octave: int, octave0: int, colour: bool):
        i = max(0, int(octave) - octave0)
        while len(levels) <= i:
            prev, (a, b) = levels[-1]
            if min(prev.shape[:2]) < 8:
                break
            if colour:
                h, w = prev.shape[:2]
                nxt = cv2.resize(prev, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
                levels.append((nxt, (a / 2, (b - 0.5) / 2)))
            else:
                levels.append((cv2.pyrDown(prev), (a / 2, b / 2)))
        return levels[min(i, len(levels) - 1)]

    def grey(self, octave: int) -> tuple[np.ndarray, tuple[float, float]]:
        """The grey float32 frame at ``octave`` (or the nearest octave it holds) and its map
        ``(a, b)``: level coordinates are ``a * full + b``."""
        return self._level(self._grey, octave, self.octave0, False)

    def colour(self, octave: int) -> tuple[np.ndarray, tuple[float, float]]:
        """The BGR uint8 frame at ``octave`` (or the nearest it holds) and its map."""
        if self._colour is None:
            raise ValueError("a grey image has no colour levels")
        return self._level(self._colour, octave, self.octave0, True)

    @property
    def channels(self) -> int:
        return 1 if self._colour is None else self.image.shape[2]
