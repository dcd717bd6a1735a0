"""Building a :class:`FaceModel` from labelled images."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from vsynth.errors import VsynthError
from vsynth.geometry import ImagePyramid, ReferenceFrame, triangulate
from vsynth.model.appearance import fit_appearance_model
from vsynth.model.combined import fit_combined_model
from vsynth.model.face import N_PHOTO, N_POSE, FaceModel
from vsynth.model.shape import fit_shape_model

__all__ = ["build_face_model", "Components", "DEFAULT_REFERENCE_PIXELS"]

log = logging.getLogger(__name__)

#: Texture pixels of a model's reference frame unless asked otherwise: about the GRID s1
#: face at 360x288 (100 px across), enough for its mouth and small enough to track in 3 ms.
DEFAULT_REFERENCE_PIXELS = 10_000


@dataclass(frozen=True)
class Components:
    """How many principal components each of a model's PCAs keeps.

    Attributes
    ----------
    shape_variance, appearance_variance, combined_variance : float
        Share of variance kept.
    n_shape, n_appearance, n_combined : int, optional
        A number of components instead (overrides the share).
    """

    shape_variance: float = 0.98
    appearance_variance: float = 0.98
    combined_variance: float = 0.98
    n_shape: int | None = None
    n_appearance: int | None = None
    n_combined: int | None = None


def frame_scales(smodel, shapes: np.ndarray) -> np.ndarray:
    """How many times larger than the model's mean shape each face (n, n_points, 2) is."""
    def radius(x):
        c = x - x.mean(-2, keepdims=True)
        return np.sqrt((c * c).sum(-1).mean(-1))
    return radius(shapes) / radius(smodel.mean)


def _check_face_size(scales: np.ndarray, reference_pixels) -> None:
    """Refuse faces far smaller than the reference frame (textures would be upsampled blur)."""
    s = float(np.median(scales))
    if s < 0.35:
        raise VsynthError(f"the training faces are {s:.2f} times the size of the model's "
                          f"reference frame ({reference_pixels} pixels): too small to fill "
                          f"it; build with about {int(reference_pixels * s * s)} reference "
                          "pixels or film the face closer")
    if s < 0.7:
        log.warning("the training faces are %.2f times the size of the reference frame: "
                    "their textures are upsampled (consider %d reference pixels)", s,
                    int(reference_pixels * s * s))


def _mesh_area(shape: np.ndarray, triangles: np.ndarray) -> float:
    p = shape[triangles]
    return float(0.5 * np.abs((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                              - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])).sum())


def build_face_model(images, shapes: np.ndarray, components: Components = Components(),
                     margin: int = 2, reference_pixels: int | None = DEFAULT_REFERENCE_PIXELS,
                     settings: dict | None = None) -> FaceModel:
    """Build shape, appearance and combined models from labelled images.

    Parameters
    ----------
    images : sequence of ndarray, each (H, W, 3) uint8 BGR
    shapes : ndarray, shape (n_images, n_points, 2)
        The landmarks of each image (any markup; every image the same).
    components : Components
        Share of variance, or number of components, each PCA keeps.
    margin : int
        Pixels of reference frame around the mean shape.
    reference_pixels : int, optional
        Size of the reference frame (the shape-free texture) in pixels, whatever the size
        of the training faces; None keeps the training faces' own size (models before
        format 2). Textures of larger faces are sampled from the image pyramid octave
        nearest this scale, so they do not alias.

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
    k = components
    smodel = fit_shape_model(shapes, k.shape_variance, k.n_shape)
    triangles = triangulate(smodel.mean)
    if reference_pixels is not None:
        if reference_pixels < 500:
            raise ValueError(f"reference_pixels {reference_pixels} is too small for a face "
                             "(at least 500)")
        smodel = smodel.scaled(np.sqrt(reference_pixels / _mesh_area(smodel.mean, triangles)))
    _check_face_size(frame_scales(smodel, shapes), reference_pixels)
    offset = margin - smodel.mean.min(0)
    ref_shape = smodel.mean + offset
    h, w = (np.ceil(ref_shape.max(0)).astype(int) + margin + 1)[::-1]
    frame = ReferenceFrame(ref_shape, triangles, (h, w), interpolation=cv2.INTER_CUBIC)
    textures = np.stack([frame.sample(ImagePyramid(im), s)
                         for im, s in zip(images, shapes, strict=True)])
    amodel = fit_appearance_model(frame, textures, k.appearance_variance, k.n_appearance)
    # The model frame is the reference frame: the mean shape sits where the texture does.
    smodel = smodel.translated(offset)
    proj = [smodel.project(s) for s in shapes]
    bs = np.stack([p[0] for p in proj])
    poses = np.stack([p[1] for p in proj])
    ba_photo = [amodel.project(t) for t in textures]
    ba = np.stack([p[0] for p in ba_photo]).astype(np.float64)
    photo = np.stack([p[1] for p in ba_photo])
    cmodel = fit_combined_model(bs, ba, smodel.pca.variances, amodel.pca.variances,
                                k.combined_variance, k.n_combined)
    st = dict(settings or {})
    st.update({"n_images": len(shapes), "n_points": int(shapes.shape[1]),
               "shape_variance": k.shape_variance,
               "appearance_variance": k.appearance_variance,
               "combined_variance": k.combined_variance, "reference_pixels": reference_pixels,
               "image_size": [int(images[0].shape[0]), int(images[0].shape[1])],
               "mean_pose": poses.mean(0).tolist(), "mean_photometric": photo.mean(0).tolist(),
               "layout": {"pose": N_POSE, "photometric": N_PHOTO}})
    model = FaceModel(smodel, amodel, cmodel, st)
    log.info("model %s: %d shape, %d appearance, %d combined components, %d pixels",
             model.model_id, model.n_shape, model.n_appearance, model.n_combined,
             frame.n_pixels)
    return model
