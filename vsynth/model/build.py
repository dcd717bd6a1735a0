"""Building a :class:`FaceModel` from labelled images."""

from __future__ import annotations

import logging

import numpy as np

from vsynth.geometry import ReferenceFrame, triangulate
from vsynth.model.appearance import fit_appearance_model
from vsynth.model.combined import fit_combined_model
from vsynth.model.face import N_PHOTO, N_POSE, FaceModel
from vsynth.model.shape import fit_shape_model

__all__ = ["build_face_model"]

log = logging.getLogger(__name__)


def build_face_model(images, shapes: np.ndarray, shape_variance: float = 0.98,
                     appearance_variance: float = 0.98, combined_variance: float = 0.98,
                     n_shape: int | None = None, n_appearance: int | None = None,
                     n_combined: int | None = None, margin: int = 2,
                     settings: dict | None = None) -> FaceModel:
    """Build shape, appearance and combined models from labelled images.

    Parameters
    ----------
    images : sequence of ndarray, each (H, W, 3) uint8 BGR
    shapes : ndarray, shape (n_images, n_points, 2)
        The landmarks of each image (any markup; every image the same).
    shape_variance, appearance_variance, combined_variance : float
        Share of variance each PCA keeps (ignored where ``n_*`` is given).
    margin : int
        Pixels of reference frame around the mean shape.

    Returns
    -------
    FaceModel
        Its ``settings`` record the build options, the image size and the mean pose and
        photometric parameters of the training set.
    """
    shapes = np.asarray(shapes, np.float64)
    if len(images) != len(shapes):
        raise ValueError(f"{len(images)} images but {len(shapes)} shapes")
    if len(shapes) < 3:
        raise ValueError("a model needs at least 3 labelled images")
    smodel = fit_shape_model(shapes, shape_variance, n_shape)
    offset = margin - smodel.mean.min(0)
    ref_shape = smodel.mean + offset
    h, w = (np.ceil(ref_shape.max(0)).astype(int) + margin + 1)[::-1]
    frame = ReferenceFrame(ref_shape, triangulate(ref_shape), (h, w))
    textures = np.stack([frame.sample(im, s) for im, s in zip(images, shapes, strict=True)])
    amodel = fit_appearance_model(frame, textures, appearance_variance, n_appearance)
    # The model frame is the reference frame: the mean shape sits where the texture does.
    smodel = smodel.translated(offset)
    proj = [smodel.project(s) for s in shapes]
    bs = np.stack([p[0] for p in proj])
    poses = np.stack([p[1] for p in proj])
    ba_photo = [amodel.project(t) for t in textures]
    ba = np.stack([p[0] for p in ba_photo]).astype(np.float64)
    photo = np.stack([p[1] for p in ba_photo])
    cmodel = fit_combined_model(bs, ba, smodel.pca.variances, amodel.pca.variances,
                                combined_variance, n_combined)
    st = dict(settings or {})
    st.update({"n_images": len(shapes), "n_points": int(shapes.shape[1]),
               "shape_variance": shape_variance, "appearance_variance": appearance_variance,
               "combined_variance": combined_variance,
               "image_size": [int(images[0].shape[0]), int(images[0].shape[1])],
               "mean_pose": poses.mean(0).tolist(), "mean_photometric": photo.mean(0).tolist(),
               "layout": {"pose": N_POSE, "photometric": N_PHOTO}})
    model = FaceModel(smodel, amodel, cmodel, st)
    log.info("model %s: %d shape, %d appearance, %d combined components, %d pixels",
             model.model_id, model.n_shape, model.n_appearance, model.n_combined,
             frame.n_pixels)
    return model
