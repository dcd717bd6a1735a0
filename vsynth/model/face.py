"""``FaceModel``: parameters <-> (landmarks, texture) <-> image, and its ``.npz`` file.

A parameter vector has the model's *separate* layout::

    [ pose (4) | photometric (2) | shape bs (n_shape) | appearance ba (n_appearance) ]

``pose = (a, b, tx, ty)`` is the similarity from the model frame to the image,
``photometric = (α, β)`` the texture gain and offset. The *combined* layout replaces
``bs, ba`` by ``c`` (n_combined): ``[pose | photometric | c]``.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass, field

import cv2
import numpy as np

from vsynth.errors import ModelError
from vsynth.geometry import ReferenceFrame
from vsynth.model.appearance import AppearanceModel, DetailBank
from vsynth.model.combined import CombinedModel
from vsynth.model.pca import PCA
from vsynth.model.shape import ShapeModel
from vsynth.npzfile import load_npz, save_npz

__all__ = ["FaceModel", "load_model", "N_POSE", "N_PHOTO"]

N_POSE, N_PHOTO = 4, 2
#: 2: the header names the warps' interpolation (format 1 files are bilinear), and the
#: model may hold a detail bank (``detail_*`` arrays).
FORMAT_VERSION = 2
_KIND = "vsynth.face_model"
_INTERPOLATIONS = {"linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC}


@dataclass
class FaceModel:
    """A speaker's face model: shape PDM, shape-free appearance model and combined model.

    Attributes
    ----------
    shape, appearance, combined
        The three models.
    settings : dict
        How the model was built (JSON-able): variances retained, training frames, etc.
    extras : dict of str to ndarray
        Per-model data that upper layers attach and persist with the model (e.g. the
        fitter's detector-to-shape map or the codec's quantisation table).
    """

    shape: ShapeModel
    appearance: AppearanceModel
    combined: CombinedModel
    settings: dict = field(default_factory=dict)
    extras: dict = field(default_factory=dict)

    # ---- layout ---------------------------------------------------------------------
    @property
    def n_shape(self) -> int:
        return self.shape.n_params

    @property
    def n_appearance(self) -> int:
        return self.appearance.n_params

    @property
    def n_combined(self) -> int:
        return self.combined.n_params

    @property
    def n_params(self) -> int:
        """Length of a separate-layout parameter vector."""
        return N_POSE + N_PHOTO + self.n_shape + self.n_appearance

    @property
    def layout(self) -> dict[str, slice]:
        """Slices of the separate layout: pose, photometric, shape, appearance."""
        s = N_POSE + N_PHOTO
        return {"pose": slice(0, N_POSE), "photometric": slice(N_POSE, s),
                "shape": slice(s, s + self.n_shape),
                "appearance": slice(s + self.n_shape, s + self.n_shape + self.n_appearance)}

    @property
    def frame(self) -> ReferenceFrame:
        return self.appearance.frame

    @property
    def interpolation(self) -> str:
        """How textures are sampled and drawn: ``"linear"`` or ``"cubic"``."""
        return next(k for k, v in _INTERPOLATIONS.items() if v == self.frame.interpolation)

    @property
    def model_id(self) -> str:
        """A content hash: two models with the same id map parameters identically."""
        if "_id" not in self.__dict__:
            h = hashlib.sha256()
            for _, a in sorted(self._arrays(include_extras=False).items()):
                h.update(np.ascontiguousarray(a).tobytes())
            if self.interpolation != "linear":   # format 1 ids (all bilinear) stay as they were
                h.update(f"interpolation={self.interpolation}".encode())
            self.__dict__["_id"] = h.hexdigest()[:16]
        return self.__dict__["_id"]

    def pack(self, pose, photometric, bs, ba) -> np.ndarray:
        """One separate-layout vector (n_params,) float32 from its parts."""
        return np.concatenate([pose, photometric, bs, ba]).astype(np.float32)

    def mean_params(self, pose=None) -> np.ndarray:
        """The mean face at ``pose`` (default: as in the training images)."""
        p = np.zeros(self.n_params, np.float32)
        p[self.layout["pose"]] = self.settings.get("mean_pose", [1, 0, 0, 0]) if pose is None \
            else pose
        p[self.layout["photometric"]] = self.settings.get("mean_photometric", [1, 0])
        return p

    def to_combined(self, params: np.ndarray) -> np.ndarray:
        """Separate layout (..., n_params) -> combined layout (..., 6 + n_combined)."""
        L = self.layout
        c = self.combined.from_separate(params[..., L["shape"]], params[..., L["appearance"]])
        return np.concatenate([params[..., :N_POSE + N_PHOTO], c], -1).astype(np.float32)

    def from_combined(self, cparams: np.ndarray) -> np.ndarray:
        """Combined layout (..., 6 + n_combined) -> separate layout (..., n_params)."""
        bs, ba = self.combined.to_separate(cparams[..., N_POSE + N_PHOTO:])
        return np.concatenate([cparams[..., :N_POSE + N_PHOTO], bs, ba], -1).astype(np.float32)

    # ---- parameters -> face ---------------------------------------------------------
    def landmarks(self, params: np.ndarray) -> np.ndarray:
        """Image landmarks (n_points, 2) of a separate-layout vector."""
        L = self.layout
        return self.shape.to_image(params[L["shape"]], params[L["pose"]])

    def texture(self, params: np.ndarray, detail: bool = True) -> np.ndarray:
        """Shape-free texture (n_pixels, channels) float32 of a separate-layout vector
        (``detail=False``: without the detail bank's exemplar detail)."""
        L = self.layout
        return self.appearance.texture(params[L["appearance"]], params[L["photometric"]],
                                       detail)

    def textures(self, params: np.ndarray, detail: bool = True) -> np.ndarray:
        """:meth:`texture` of separate-layout vectors (n, n_params) at once: (n, n_pixels,
        channels) float32 (see :meth:`AppearanceModel.textures`)."""
        L = self.layout
        params = np.asarray(params)
        return self.appearance.textures(params[:, L["appearance"]], params[:, L["photometric"]],
                                        detail)

    def render(self, params: np.ndarray, out: np.ndarray | None = None,
               size: tuple[int, int] | None = None, alpha: np.ndarray | None = None,
               detail: bool = True, texture: np.ndarray | None = None) -> np.ndarray:
        """Draw the face of ``params`` into ``out`` (or a black image of ``size`` (H, W));
        ``texture``: its texture if already made (:meth:`textures`).

        Returns
        -------
        image : ndarray, shape (H, W, channels), uint8
        """
        if out is None:
            h, w = size if size is not None else self.settings.get("image_size", (288, 360))
            out = np.zeros((h, w, self.appearance.channels), np.uint8)
        if texture is None:
            texture = self.texture(params, detail)
        return self.frame.render(texture, self.landmarks(params), out, alpha)

    # ---- image -> parameters --------------------------------------------------------
    def project(self, image, points: np.ndarray) -> np.ndarray:
        """Parameters (n_params,) of a face whose landmarks ``points`` (n, 2) are known.

        ``image`` is a BGR image or its :class:`~vsynth.geometry.ImagePyramid`.
        """
        bs, pose = self.shape.project(points)
        texture = self.frame.sample(image, points)
        ba, photo = self.appearance.project(texture)
        return self.pack(pose, photo, bs, ba)

    # ---- persistence ----------------------------------------------------------------
    def _arrays(self, include_extras: bool = True) -> dict[str, np.ndarray]:
        out = {}
        for name, pca in (("shape", self.shape.pca), ("app", self.appearance.pca),
                          ("comb", self.combined.pca)):
            out[f"{name}_mean"] = pca.mean
            out[f"{name}_components"] = pca.components
            out[f"{name}_variances"] = pca.variances
        f = self.frame
        out["ref_shape"] = f.shape
        out["triangles"] = f.triangles
        d = self.appearance.detail
        if d is not None:
            out.update({"detail_keys": d.keys, "detail_residuals": d.residuals,
                        "detail_region": d.region, "detail_weights": d.weights})
        if include_extras:
            out.update({f"x_{k}": np.asarray(v) for k, v in self.extras.items()})
        return out

    def save(self, path: str | os.PathLike, float16: bool = False) -> None:
        """Write the model atomically; ``float16`` halves the appearance basis on disk."""
        arrays = self._arrays()
        if float16:
            arrays["app_components"] = arrays["app_components"].astype(np.float16)
            arrays["app_mean"] = arrays["app_mean"].astype(np.float16)
        header = {"kind": _KIND, "format_version": FORMAT_VERSION, "model_id": self.model_id,
                  "ref_size": list(self.frame.size), "channels": self.appearance.channels,
                  "interpolation": self.interpolation,
                  "detail": None if self.appearance.detail is None else
                  {"k": self.appearance.detail.k, "scale": self.appearance.detail.scale},
                  "combined_r": self.combined.r,
                  "total_variance": {"shape": self.shape.pca.total_variance,
                                     "app": self.appearance.pca.total_variance,
                                     "comb": self.combined.pca.total_variance},
                  "settings": self.settings}
        save_npz(path, header, arrays)

    def info(self) -> dict:
        """Summary numbers for ``vsynth model info``."""
        return {"model_id": self.model_id, "n_points": self.shape.n_points,
                "n_shape": self.n_shape, "n_appearance": self.n_appearance,
                "n_combined": self.n_combined,
                "variance_retained": {"shape": self.shape.pca.variance_retained,
                                      "appearance": self.appearance.pca.variance_retained,
                                      "combined": self.combined.pca.variance_retained},
                "reference_frame": {"height": self.frame.size[0], "width": self.frame.size[1],
                                    "pixels": self.frame.n_pixels,
                                    "interpolation": self.interpolation,
                  "detail": None if self.appearance.detail is None else
                  {"k": self.appearance.detail.k, "scale": self.appearance.detail.scale},
                                    "triangles": len(self.frame.triangles)},
                "extras": sorted(self.extras), "settings": self.settings}


_REQUIRED = tuple(f"{m}_{k}" for m in ("shape", "app", "comb")
                  for k in ("mean", "components", "variances")) + ("ref_shape", "triangles")


def load_model(path: str | os.PathLike) -> FaceModel:
    """Load a model written by :meth:`FaceModel.save`.

    Raises
    ------
    ModelError
        For a missing, truncated, corrupt, wrong-kind, wrong-version or inconsistent file.
    """
    header, a = load_npz(path, _KIND, (1, FORMAT_VERSION), ModelError, _REQUIRED)
    try:
        interpolation = _INTERPOLATIONS[header.get("interpolation", "linear")]
        tv = header["total_variance"]
        ref_size = tuple(int(v) for v in header["ref_size"])
        channels = int(header["channels"])
        r = float(header["combined_r"])
        settings = dict(header.get("settings", {}))
        for k in _REQUIRED:
            if a[k].dtype.kind not in "fiu" or not np.all(np.isfinite(a[k])):
                raise ModelError(f"{path}: array {k} is not finite numbers")
        n_pts = len(a["ref_shape"])
        ns, na = len(a["shape_variances"]), len(a["app_variances"])

        def pca(p, total, dtype):
            return PCA(a[f"{p}_mean"].astype(dtype), a[f"{p}_components"].astype(dtype),
                       a[f"{p}_variances"].astype(dtype), float(total))

        shape = ShapeModel(pca("shape", tv["shape"], np.float64))
        frame = ReferenceFrame(a["ref_shape"], a["triangles"], ref_size, interpolation)
        app = AppearanceModel(frame, pca("app", tv["app"], np.float32), channels,
                              _detail(path, header, a, frame.n_pixels, na))
        comb = CombinedModel(pca("comb", tv["comb"], np.float64), r, ns)
        checks = [
            (a["shape_mean"].shape == (2 * n_pts,), "shape_mean length"),
            (a["shape_components"].shape == (ns, 2 * n_pts), "shape_components shape"),
            (a["app_mean"].shape == (frame.n_pixels * channels,), "app_mean length"),
            (a["app_components"].shape == (na, frame.n_pixels * channels), "app_components"),
            (a["comb_mean"].shape == (ns + na,), "comb_mean length"),
            (a["comb_components"].shape[1:] == (ns + na,), "comb_components shape"),
            (a["triangles"].min() >= 0 and a["triangles"].max() < n_pts, "triangle indices"),
        ]
    except ModelError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise ModelError(f"{path}: inconsistent model ({type(e).__name__}: {e})") from e
    bad = [what for ok, what in checks if not ok]
    if bad:
        raise ModelError(f"{path}: inconsistent model: {', '.join(bad)}")
    extras = {k[2:]: v for k, v in a.items() if k.startswith("x_")}
    model = FaceModel(shape, app, comb, settings, extras)
    if header.get("model_id") not in (None, model.model_id) and not _lossy(a):
        raise ModelError(f"{path}: model_id {header.get('model_id')} does not match its "
                         f"contents ({model.model_id}): the file was altered")
    model.__dict__["_id"] = header.get("model_id", model.model_id)
    return model


def _detail(path, header: dict, a: dict, n_pixels: int, n_app: int) -> DetailBank | None:
    """The detail bank of a model file, or None; raises ModelError if inconsistent."""
    hd = header.get("detail")
    if hd is None:
        return None
    keys, res = a["detail_keys"], a["detail_residuals"]
    region, weights = a["detail_region"], a["detail_weights"]
    ok = (keys.ndim == 2 and res.ndim == 2 and len(keys) == len(res) > 0
          and keys.shape[1] <= n_app and res.dtype == np.int8
          and region.shape == weights.shape == (res.shape[1],)
          and region.dtype.kind in "iu" and (region.size == 0 or
                                             (region.min() >= 0 and region.max() < n_pixels))
          and np.all(np.isfinite(keys)) and np.all(np.isfinite(weights)))
    k, scale = int(hd["k"]), float(hd["scale"])
    if not ok or k < 1 or not np.isfinite(scale):
        raise ModelError(f"{path}: inconsistent model: detail bank arrays")
    return DetailBank(keys.astype(np.float32), res, scale, region.astype(np.int64),
                      weights.astype(np.float32), k)


def _lossy(a) -> bool:
    """Whether the appearance basis went through float16: stored so, or (a model loaded
    from a float16 file and saved again in float32) holding only float16 values. Its id
    is that of the float32 model it was rounded from, which its contents cannot reproduce."""
    return all(a[k].dtype == np.float16
               or np.array_equal(a[k].astype(np.float16).astype(a[k].dtype), a[k])
               for k in ("app_components", "app_mean"))
