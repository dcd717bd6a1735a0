"""Refining a model on tracked frames: an appearance model that generalises, and a detail bank.

A model built from ~100 labelled frames has an appearance basis of ~100 faces: a new frame
of the speaker is reconstructed only as well as those faces span it (36-37 dB in the mouth
on GRID s1). Once the model tracks the speaker's recordings, thousands of frames come with
landmarks for free. :func:`refine_model` re-fits the appearance PCA (as many components as
before, so the parameter stream keeps its size) and the combined model on them, keeping the
shape model, and builds a :class:`~vsynth.model.appearance.DetailBank` from real frames
around the mouth. The number of exemplars averaged per texture is chosen on frames of
validation clips held out of the fit: the one whose detail energy best matches the frames'
own (the variance of the Laplacian of luma inside the detail region, ratio nearest 1).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from vsynth.geometry import ImagePyramid
from vsynth.model.appearance import AppearanceModel, DetailBank, normalise_texture
from vsynth.model.combined import fit_combined_model
from vsynth.model.face import FaceModel
from vsynth.model.pca import fit_pca_rows

__all__ = ["refine_model", "refine_from_textures", "sample_textures", "DetailOptions",
           "detail_region"]

log = logging.getLogger(__name__)

_GREY = np.array([0.114, 0.587, 0.299], np.float32)   # BGR luma weights


def detail_region(model: FaceModel, reach: float = 0.35, feather: float = 0.1
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Reference-frame pixels near the mouth, and their feathered weights.

    The region is every pixel within ``reach`` mouth widths of the outer lip outline (iBUG
    48-59): lips, teeth, chin and the folds beside the mouth, where speech changes the face.

    Returns
    -------
    region : ndarray, shape (n_region,), int64
        Indices into ``model.frame.pixels``.
    weights : ndarray, shape (n_region,), float32
        1 inside, falling to 0 over the outer ``feather`` mouth widths.
    """
    f = model.frame
    lips = f.shape[48:60]
    width = float(np.ptp(lips[:, 0]))
    inside = np.ones(f.size, np.uint8)
    cv2.fillPoly(inside, [np.round(lips).astype(np.int32)], 0)
    dist = cv2.distanceTransform(inside, cv2.DIST_L2, 3)[f.pixels[:, 1], f.pixels[:, 0]]
    w = np.clip((reach * width - dist) / (feather * width), 0, 1)
    region = np.flatnonzero(w > 0)
    return region, w[region].astype(np.float32)


def _sharpness(model: FaceModel, lumas: np.ndarray, region: np.ndarray) -> np.ndarray:
    """Variance of the Laplacian (n,) of luma textures (n, n_pixels) inside ``region``."""
    f = model.frame
    inner = np.zeros(f.n_pixels, bool)
    inner[region] = True
    out = []
    for t in lumas:
        img = f.texture_image(t[:, None])[..., 0]
        lap = cv2.Laplacian(img, cv2.CV_32F)[f.pixels[inner, 1], f.pixels[inner, 0]]
        out.append(float(lap.var()))
    return np.array(out)


@dataclass(frozen=True)
class DetailOptions:
    """The detail bank :func:`refine_model` builds, and how its ``k`` is chosen.

    Attributes
    ----------
    n_exemplars : int
        Frames in the bank (drawn at random, ``seed``, from the fit's frames).
    n_key : int
        Appearance parameters compared to find a texture's nearest exemplars.
    ks : tuple of int
        Candidate numbers of exemplars averaged per texture.
    validation_every : int
        Every this many-th clip (sorted by name) is held out of the fit to choose ``k``.
    seed : int
    """

    n_exemplars: int = 1000
    n_key: int = 30
    ks: tuple[int, ...] = (1, 2, 3, 5)
    validation_every: int = 7
    seed: int = 0


def sample_textures(model: FaceModel, images, landmarks: np.ndarray) -> np.ndarray:
    """Shape-free textures (n, n_pixels, channels) float32 of images and their landmarks."""
    return np.stack([model.frame.sample(ImagePyramid(im), lm) for im, lm in
                     zip(images, np.asarray(landmarks, np.float64), strict=True)])


def refine_model(model: FaceModel, images, landmarks: np.ndarray, groups, *,
                 n_appearance: int | None = None, combined_variance: float = 0.98,
                 detail: DetailOptions = DetailOptions()) -> tuple[FaceModel, dict]:
    """Re-fit the appearance and combined models on tracked frames and add a detail bank.

    :func:`refine_from_textures` of the images' textures (:func:`sample_textures`).

    Parameters
    ----------
    model : FaceModel
        Its shape model and reference frame are kept.
    images : sequence of ndarray, each (H, W, 3) uint8 BGR
    landmarks : ndarray, shape (n_frames, n_points, 2)
        The tracked landmarks of each image.
    groups : sequence of str
        The clip of each frame.
    n_appearance, combined_variance, detail
        As :func:`refine_from_textures`.
    """
    if not len(images) == len(landmarks) == len(groups):
        raise ValueError("images, landmarks and groups differ in length")
    return refine_from_textures(model, sample_textures(model, images, landmarks), landmarks,
                                groups, n_appearance=n_appearance,
                                combined_variance=combined_variance, detail=detail)


def _normalise_in_place(g: np.ndarray, block: int = 256) -> np.ndarray:
    """:func:`normalise_texture` of float32 textures ``g`` (n, n_features), written over
    them block by block (statistics in float64); returns ``(α, β)`` (n, 2)."""
    photo = np.empty((len(g), 2))
    for i in range(0, len(g), block):
        gn, photo[i:i + block] = normalise_texture(g[i:i + block])
        g[i:i + block] = gn
    return photo


def _lumas(gn: np.ndarray, rows: np.ndarray, pca, ba: np.ndarray, channels: int,
           block: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """Luma (len(rows), n_pixels) float32 of normalised textures ``gn[rows]`` and of their
    PCA reconstructions from ``ba[rows]``, by blocks."""
    n_pix = gn.shape[1] // channels
    own = np.empty((len(rows), n_pix), np.float32)
    rec = np.empty((len(rows), n_pix), np.float32)
    for i in range(0, len(rows), block):
        r = rows[i:i + block]
        own[i:i + len(r)] = gn[r].reshape(len(r), n_pix, channels) @ _GREY
        rec[i:i + len(r)] = pca.reconstruct(ba[r].astype(np.float32)).reshape(
            len(r), n_pix, channels) @ _GREY
    return own, rec


def _project(gn: np.ndarray, pca, block: int = 256) -> np.ndarray:
    """Appearance parameters (n, k) float64 of normalised textures ``gn`` (n, n_features)."""
    return np.concatenate([pca.project(gn[i:i + block]) for i in range(0, len(gn), block)]
                          ).astype(np.float64)


def _split_validation(groups: np.ndarray, every: int) -> tuple[list[str], set[str]]:
    names = sorted(set(groups.tolist()))
    every = max(2, min(every, len(names)))    # a few clips: still hold one out
    return names, set(names[every - 1::every]) if len(names) > 1 else set()


def refine_from_textures(model: FaceModel, textures: np.ndarray, landmarks: np.ndarray,
                         groups, *, n_appearance: int | None = None,
                         combined_variance: float = 0.98,
                         detail: DetailOptions = DetailOptions()) -> tuple[FaceModel, dict]:
    """Re-fit the appearance and combined models on tracked frames' textures and add a
    detail bank, in memory bounded by the textures themselves.

    Parameters
    ----------
    model : FaceModel
        Its shape model and reference frame are kept.
    textures : ndarray, shape (n_frames, n_pixels, channels), float32
        The frames' shape-free textures (:func:`sample_textures`). **Overwritten** with
        their normalised values: the fit keeps no second copy (float32 throughout; the
        PCA reads float64 blocks, :func:`~vsynth.model.pca.fit_pca_rows`).
    landmarks : ndarray, shape (n_frames, n_points, 2)
        The tracked landmarks of each frame.
    groups : sequence of str
        The clip of each frame: every ``detail.validation_every``-th clip (sorted by name)
        is held out of the fit and used only to choose the detail's ``k``.
    n_appearance : int, optional
        Appearance components; default as many as ``model`` has.
    combined_variance : float
        Share of variance the combined model keeps.
    detail : DetailOptions

    Returns
    -------
    model : FaceModel
        A new model (new id) without ``extras``: the caller re-calibrates tracking and
        re-fits anything else that depends on the appearance basis.
    report : dict
        Frames used, validation sharpness ratio per ``k``, the ``k`` chosen.
    """
    landmarks = np.asarray(landmarks, np.float64)
    groups = np.asarray(groups)
    if not len(textures) == len(landmarks) == len(groups):
        raise ValueError("textures, landmarks and groups differ in length")
    o = detail
    names, held = _split_validation(groups, o.validation_every)
    val = np.isin(groups, list(held))
    if val.all() or (~val).sum() < 10:
        raise ValueError(f"refinement needs at least 10 frames outside the validation clips "
                         f"(got {(~val).sum()})")
    frame, channels = model.frame, textures.shape[2]
    gn = textures.reshape(len(textures), -1)
    if gn.dtype != np.float32:
        gn = gn.astype(np.float32)
    _normalise_in_place(gn)
    train = np.flatnonzero(~val)
    pca = fit_pca_rows(gn, train, None, n_appearance or model.n_appearance, np.float32)
    app = AppearanceModel(frame, pca, channels)
    bs = np.stack([model.shape.project(lm)[0] for lm in landmarks])
    ba = _project(gn, pca)
    comb = fit_combined_model(bs[~val], ba[~val], model.shape.pca.variances,
                              app.pca.variances, combined_variance)
    # Detail: what the new basis misses, as luma, around the mouth.
    trial = FaceModel(model.shape, app, comb, dict(model.settings))
    region, weights = detail_region(trial)
    rng = np.random.default_rng(o.seed)
    ex = np.sort(rng.choice(train, min(o.n_exemplars, len(train)), replace=False))
    own, rec = _lumas(gn, ex, pca, ba, channels)
    res = (own - rec)[:, region]
    del own, rec
    scale = float(np.percentile(np.abs(res), 99.9)) / 127.0 or 1.0
    q = np.clip(np.round(res / scale), -127, 127).astype(np.int8)
    keys = ba[ex, :o.n_key].astype(np.float32)
    report = {"frames": int(len(train)), "validation_frames": int(val.sum()),
              "clips": len(names) - len(held), "validation_clips": len(held),
              "clip_names": [n for n in names if n not in held],
              "validation_clip_names": sorted(held),
              "exemplars": int(len(ex)), "region_pixels": int(len(region))}
    if val.any():
        ratios = _validation_ratios(trial, gn, np.flatnonzero(val), ba, (keys, q, scale),
                                    (region, weights), o.ks)
        k_best = min(o.ks, key=lambda k: abs(np.log(ratios[int(k)])))
        report["validation_sharpness_ratio"] = ratios
    else:
        k_best = o.ks[len(o.ks) // 2]
    report["k"] = int(k_best)
    bank = DetailBank(keys, q, scale, region, weights, int(k_best))
    app = AppearanceModel(frame, app.pca, app.channels, bank)
    settings = dict(model.settings)
    settings.update({"refined": report, "refined_from": model.model_id})
    refined = FaceModel(model.shape, app, comb, settings)
    log.info("refined model %s: %d appearance components from %d frames of %d clips; detail "
             "from %d exemplars, k = %d (validation sharpness ratio %s)", refined.model_id,
             app.n_params, report["frames"], report["clips"], len(ex), k_best,
             report.get("validation_sharpness_ratio"))
    return refined, report


def _validation_ratios(trial: FaceModel, gn: np.ndarray, rows: np.ndarray, ba: np.ndarray,
                       bank_parts: tuple, region_parts: tuple, ks) -> dict[int, float]:
    """Median sharpness ratio (drawn / own) of the validation frames ``rows`` without
    detail (key 0) and with the detail of each ``k`` of ``ks``."""
    keys, q, scale = bank_parts
    region, weights = region_parts
    gl, rl = _lumas(gn, rows, trial.appearance.pca, ba, trial.appearance.channels)
    own = _sharpness(trial, gl, region)
    ratios = {}
    for k in ks:
        bank = DetailBank(keys, q, scale, region, weights, int(k))
        with_detail = rl.copy()
        for i, b in enumerate(ba[rows]):
            with_detail[i, region] += bank.detail(b)
        ratios[int(k)] = float(np.median(_sharpness(trial, with_detail, region) / own))
    ratios[0] = float(np.median(_sharpness(trial, rl, region) / own))
    return ratios
