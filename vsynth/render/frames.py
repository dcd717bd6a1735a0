"""Rendering model parameters to video frames."""

from __future__ import annotations

from collections.abc import Iterator

import cv2
import numpy as np

from vsynth.model import FaceModel

__all__ = ["Renderer", "mode_sweep", "BATCH"]

#: Frames whose textures :meth:`Renderer.frames` makes together (one matrix product): a
#: second of video at 25 fps, 3 MB of float32 textures at the bundled model's size.
BATCH = 25


class Renderer:
    """Draws a face model's parameters into frames of a fixed size.

    The face is composited into ``background`` (a frame of the speaker, as the paper
    re-composites synthesised mouths into original footage) with an edge feathered over
    ``feather`` reference pixels so no seam shows; without a background it is drawn on
    black.

    Parameters
    ----------
    model : FaceModel
    size : (height, width), optional
        Output size; default the training image size. Poses are scaled from the training
        size, so a model built at 360x288 renders at 720x576 with the face twice as large.
    background : ndarray, shape (H, W, 3) uint8, optional
    feather : float
        Width in reference pixels of the soft edge (0: hard edge).
    """

    def __init__(self, model: FaceModel, size: tuple[int, int] | None = None,
                 background: np.ndarray | None = None, feather: float = 4.0):
        self.model = model
        train = tuple(model.settings.get("image_size", (288, 360)))
        self.size = tuple(size) if size is not None else train
        self.scale = self.size[0] / train[0]
        if background is not None and background.shape[:2] != self.size:
            background = cv2.resize(background, self.size[::-1], interpolation=cv2.INTER_LINEAR)
        self.background = background
        self.alpha = _edge_alpha(model, feather) if feather > 0 else None

    def scaled(self, params: np.ndarray) -> np.ndarray:
        """``params`` with the pose scaled from the training image size to the output size."""
        if self.scale == 1.0:
            return params
        p = np.array(params, np.float32, copy=True)
        p[..., :4] *= self.scale
        return p

    def frame(self, params: np.ndarray, background: np.ndarray | None = None) -> np.ndarray:
        """One frame (H, W, 3) uint8 from a separate-layout parameter vector."""
        return self.draw(self.scaled(params), background)

    def draw(self, scaled: np.ndarray, background: np.ndarray | None = None,
             texture: np.ndarray | None = None) -> np.ndarray:
        """One frame of parameters already :meth:`scaled` (and their texture if made)."""
        bg = background if background is not None else self.background
        out = bg.copy() if bg is not None else np.zeros((*self.size, 3), np.uint8)
        return self.model.render(scaled, out=out, alpha=self.alpha, texture=texture)

    def frames(self, trajectory: np.ndarray, backgrounds=None) -> Iterator[np.ndarray]:
        """Frames of a trajectory (n_frames, n_params); ``backgrounds`` optional per frame.

        Textures are made :data:`BATCH` frames at a time (:meth:`FaceModel.textures`: a
        frame may differ from :meth:`frame`'s by a grey level at a few pixels in a
        million, float rounding).
        """
        for i, (p, texture) in enumerate(self.textured(trajectory)):
            yield self.draw(p, None if backgrounds is None else backgrounds[i], texture)

    def textured(self, trajectory: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """``(scaled parameters, texture)`` of each frame of a trajectory, the textures
        made :data:`BATCH` frames at a time."""
        for start in range(0, len(trajectory), BATCH):
            chunk = self.scaled(np.asarray(trajectory[start:start + BATCH]))
            yield from zip(chunk, self.model.textures(chunk), strict=True)


def _edge_alpha(model: FaceModel, feather: float) -> np.ndarray:
    """Opacity per reference pixel: 1 inside, ramping to 0 over ``feather`` px at the edge."""
    f = model.frame
    dist = cv2.distanceTransform(np.pad(f.mask, 1).astype(np.uint8), cv2.DIST_L2, 3)[1:-1, 1:-1]
    d = dist[f.pixels[:, 1], f.pixels[:, 0]]
    return np.clip(d / feather, 0, 1).astype(np.float32)


def mode_sweep(model: FaceModel, kind: str = "combined", n_modes: int = 3, sd: float = 2.5,
               steps: int = 25) -> np.ndarray:
    """A trajectory that sweeps each of the first modes from -sd to +sd standard deviations.

    Parameters
    ----------
    kind : {"shape", "appearance", "combined"}
    n_modes : int
    sd : float
    steps : int
        Frames per half-sweep.

    Returns
    -------
    trajectory : ndarray, shape (n_frames, model.n_params), float32
    """
    base = model.mean_params()
    t = np.concatenate([np.linspace(0, 1, steps), np.linspace(1, -1, 2 * steps),
                        np.linspace(-1, 0, steps)])
    out = []
    if kind == "combined":
        cbase = model.to_combined(base)
        for m in range(min(n_modes, model.n_combined)):
            c = np.repeat(cbase[None], len(t), 0)
            c[:, 6 + m] = t * sd * np.sqrt(model.combined.pca.variances[m])
            out.append(model.from_combined(c))
    else:
        sl = model.layout["shape" if kind == "shape" else "appearance"]
        var = (model.shape if kind == "shape" else model.appearance).pca.variances
        for m in range(min(n_modes, len(var))):
            p = np.repeat(base[None], len(t), 0)
            p[:, sl.start + m] = t * sd * np.sqrt(var[m])
            out.append(p)
    return np.concatenate(out).astype(np.float32)
