"""A head that moves with its background: hair, outline and neck follow the face's pose.

The synthesised face is drawn into a still frame of the speaker. When the face's pose moves
away from that frame's pose, :class:`MovingHead` moves the frame's head with it: the
frame is warped by the similarity that takes the still head to the moving one (the face's
pose composed with the inverse of the frame's pose) inside a soft head region (face, hair
and ears, with a margin of plain background around them), blended into the still frame
outside it. The region fades out over the neck, so the shoulders stay where they are and
the neck bends a little, as a real neck does; its edge elsewhere lies on the plain
background, where the warped and the still frame agree, so no seam shows.
"""

from __future__ import annotations

from collections.abc import Iterator

import cv2
import numpy as np

from vsynth.geometry.transform import compose_similarity, invert_similarity, similarity_matrix
from vsynth.render.frames import Renderer

__all__ = ["MovingHead", "head_region"]


def head_region(points: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Soft mask (H, W) float32 in [0, 1] of the head around 68 face landmarks (n, 2).

    An ellipse from the hair above the brows (as high again as the face below them) to just
    under the chin, 1.5 face widths wide, feathered over a fifth of the face width.
    """
    jaw_w = float(np.linalg.norm(points[16] - points[0]))
    brow = points[17:27, 1].mean()
    chin = points[8, 1]
    h = chin - brow
    top, bottom = brow - 1.05 * h, chin + 0.05 * h
    cx = 0.5 * (points[0, 0] + points[16, 0])
    m = np.zeros(size, np.uint8)
    cv2.ellipse(m, (int(round(cx)), int(round(0.5 * (top + bottom)))),
                (int(round(0.75 * jaw_w)), int(round(0.5 * (bottom - top)))), 0, 0, 360, 255, -1)
    sigma = 0.1 * jaw_w
    return cv2.GaussianBlur(m.astype(np.float32) / 255.0, (0, 0), sigma)


class MovingHead:
    """Frames of a trajectory whose head pose moves, the background head moving with it.

    Parameters
    ----------
    renderer : Renderer
        Draws the faces; its ``background`` is the still frame.
    rest : ndarray, shape (n_params,)
        The parameters of the face in the background frame (its pose is the still pose).
    """

    def __init__(self, renderer: Renderer, rest: np.ndarray):
        if renderer.background is None:
            raise ValueError("a moving head needs the renderer's background frame")
        self.renderer = renderer
        rest = renderer.scaled(np.asarray(rest, np.float32)[None])[0]
        self._rest_inv = invert_similarity(rest[:4].astype(np.float64))
        pts = renderer.model.landmarks(rest)
        bg = renderer.background
        self._bg = bg
        mask = head_region(pts, bg.shape[:2])
        # Only where the region weighs enough to change a grey level is anything warped:
        # the head's box, not the frame (the same picture at a fraction of the work).
        ys, xs = np.nonzero(mask > 1e-4)
        self._box = (slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1)) \
            if len(ys) else (slice(0, 0), slice(0, 0))
        self._w_moved = np.ascontiguousarray(mask[self._box], np.float32)
        self._w_still = 1.0 - self._w_moved

    def background(self, pose: np.ndarray) -> np.ndarray:
        """The still frame with its head moved to ``pose`` (4,) (output-size pixels)."""
        t = compose_similarity(np.asarray(pose, np.float64), self._rest_inv)
        if np.abs(t - [1, 0, 0, 0]).max() < 1e-4 or not self._w_moved.size:  # still: itself
            return self._bg
        ys, xs = self._box
        m = similarity_matrix(t)
        m[:, 2] -= (xs.start, ys.start)              # into the box's own pixels
        moved = cv2.warpAffine(self._bg, m, (xs.stop - xs.start, ys.stop - ys.start),
                               flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        out = self._bg.copy()
        out[self._box] = cv2.blendLinear(moved, np.ascontiguousarray(self._bg[self._box]),
                                         self._w_moved, self._w_still)
        return out

    @property
    def still(self) -> np.ndarray:
        """The still frame itself (H, W, 3) uint8 at the output size."""
        return self._bg

    def frame(self, params: np.ndarray) -> np.ndarray:
        """One frame (H, W, 3) uint8 of a separate-layout parameter vector."""
        r = self.renderer
        return r.frame(params, self.background(r.scaled(params[None])[0][:4]))

    def frames(self, trajectory: np.ndarray) -> Iterator[np.ndarray]:
        """Frames (H, W, 3) uint8 of a separate-layout trajectory (n_frames, n_params);
        the textures made a batch of frames at a time, as :meth:`Renderer.frames` makes
        them."""
        r = self.renderer
        for p, texture in r.textured(trajectory):
            yield r.draw(p, self.background(p[:4]), texture)
