"""Parameters <-> codec coordinates: the stream coding both ends build from the model file.

The codec codes each coordinate of a frame separately (dead-zone quantiser, adaptive
binary contexts per coordinate) with one step per coordinate.  Face parameters are a poor
choice of coordinates for that: their effects on the image are not orthogonal (pose scale
and the first shape mode both scale the face), and they move together (opening the mouth
moves several shape and appearance modes at once).  :class:`StreamCoding` therefore maps
a parameter vector ``x`` to codec coordinates

    ``z = (x - origin) @ F``,   ``F = L B``,   ``G = L L^T``,

``G`` the image metric of the model (``e^T G e`` is the mean squared luma change of a
parameter error ``e``; measured by :func:`vsynth.render.sensitivity.render_metric`,
which needs the renderer, so it is an *input* here), ``L`` its whitening (an error of
``|e|`` in any ``z`` coordinate costs the same image MSE) and ``B`` the orthonormal
eigenbasis (Karhunen-Loeve transform) of the frame-to-frame differences of
``(x - origin) @ L`` on training tracks.  The codec table is built over ``z`` with unit
weights: every coordinate gets the same step, the image-MSE optimal high-rate allocation.

The map, spreads and build settings are stored in a model's ``extras``
(:meth:`StreamCoding.to_extras`, keys ``stream_*``); :func:`coding_for_model` rebuilds the
identical coding from them on both ends of a link, or falls back to the plain
per-parameter coding (identity map, PCA spreads and fixed pose spreads) when the model
carries none.  The table's ``model_id`` is ``"<model id>:<digest of the map>"``, so a
receiver holding another map refuses the stream at the handshake (its table hash
differs anyway).

This module depends on numpy and the codec only; a model is used through a few duck-typed
attributes (see :func:`coding_for_model`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from vsynth.codec.coder import TRAIN_BUNDLE, measure_bits, train_priors
from vsynth.codec.table import LINK_BITRATE, CodecTable, TableSettings
from vsynth.errors import CodecError

__all__ = ["StreamCoding", "CodingDesign", "coding_for_model", "model_spread",
           "EXTRAS_PREFIX", "POSE_STD", "PHOTO_STD"]

EXTRAS_PREFIX = "stream_"
#: Spread of the pose ``(a, b, tx, ty)`` when no tracks were measured (a head-mounted
#: camera keeps the face nearly still).
POSE_STD = (0.05, 0.05, 8.0, 8.0)
#: Spread of the photometric ``(alpha, beta)`` when no tracks were measured.
PHOTO_STD = (5.0, 10.0)
_KEYS = ("origin", "matrix", "z_std", "z_delta_std", "build")
_PRIOR_KEYS = ("prior_delta", "prior_intra")
#: Per-coordinate momentum: fitted on the training tracks, kept where the open-loop
#: prediction gain exceeds this (dB), and shrunk by MOMENTUM_SHRINK (the closed loop
#: predicts from quantised frames, whose last step is noisier than the track's).
MOMENTUM_MIN_GAIN_DB = 0.25
MOMENTUM_SHRINK = 0.75
#: Build settings a stored coding may carry (anything else is refused): the table's, the
#: payload rate its bitrate target was calibrated for, and the measured rate curve.
_BUILD_KEYS = {f.name for f in dataclasses.fields(TableSettings)} | {"bitrate_requested",
                                                                     "rate_curve"}
#: Rate-model targets (times the calibrated one) at which :meth:`StreamCoding.calibrated`
#: measures the payload rate with the final priors, for :meth:`StreamCoding.at_rate`.
RATE_CURVE_FACTORS = (0.3, 0.45, 0.6, 0.75, 0.9, 1.0, 1.15, 1.35, 1.7, 2.2, 3.0)
_MAX_CURVE = 32


def _fix_signs(b: np.ndarray) -> np.ndarray:
    """Make each column's largest-magnitude entry positive (a deterministic basis)."""
    idx = np.argmax(np.abs(b), axis=0)
    s = np.sign(b[idx, np.arange(b.shape[1])])
    s[s == 0] = 1.0
    return b * s


def model_spread(model) -> np.ndarray:
    """Parameter spreads from the model alone: fixed pose/photometric spreads, then the
    square roots of the shape and appearance PCA variances.

    Parameters
    ----------
    model : FaceModel
        Uses ``model.shape.pca.variances``, ``model.appearance.pca.variances`` and
        ``model.n_params``.

    Returns
    -------
    std : ndarray of float64, shape (n_params,)
    """
    std = np.concatenate([POSE_STD, PHOTO_STD, np.sqrt(model.shape.pca.variances),
                          np.sqrt(model.appearance.pca.variances)]).astype(np.float64)
    if std.size != model.n_params:
        raise CodecError(f"model layout has {model.n_params} parameters, the spreads "
                         f"{std.size}")
    return std


@dataclass(frozen=True)
class CodingDesign:
    """How :meth:`StreamCoding.from_metric` fits the map.

    Attributes
    ----------
    metric : {"full", "diag"}
        Whiten the full image metric or only scale by ``sqrt(diag(G))``.
    basis : {"klt", "identity"}
        Decorrelate the frame-to-frame differences, or not.
    momentum : bool
        Fit a per-coordinate momentum (least squares of each coordinate's step on its
        previous step, kept where it gains at least ``MOMENTUM_MIN_GAIN_DB``, shrunk by
        ``MOMENTUM_SHRINK``).
    """

    metric: str = "full"
    basis: str = "klt"
    momentum: bool = True


@dataclass(frozen=True, eq=False)
class StreamCoding:
    """Parameters <-> codec coordinates, and the codec table over those coordinates.

    Attributes
    ----------
    table : CodecTable
        Over ``z`` (mean 0); its ``model_id`` is ``"<model id>:<digest>"``.
    origin : ndarray, shape (n_params,)
        The model's mean face.
    matrix : ndarray, shape (n_params, n_params)
        ``F``: ``z = (x - origin) @ F``.
    z_std, z_delta_std : ndarray, shape (n_params,)
        Spreads of ``z`` and of its frame-to-frame differences the table was built from.
    build : dict
        The :class:`~vsynth.codec.table.TableSettings` given (``bitrate`` is the
        rate-model target), and ``bitrate_requested``, the payload rate it was calibrated
        for.
    priors : tuple of two uint16 ndarrays, optional
        Context priors trained on tracks (:meth:`trained`) that replace the table's
        Gaussian-model ones; they belong to this build (a coding with other settings
        drops them).
    momentum : ndarray, shape (n_params,), optional
        Per-coordinate momentum of the predictor (the table's ``momentum_k``).
    """

    table: CodecTable
    origin: np.ndarray
    matrix: np.ndarray
    z_std: np.ndarray
    z_delta_std: np.ndarray
    build: dict = field(default_factory=dict)
    priors: tuple | None = None
    momentum: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "_inv", np.linalg.inv(self.matrix))

    @property
    def n_params(self) -> int:
        return int(self.origin.size)

    # --- the map ---------------------------------------------------------------------------
    @property
    def jump_scale(self) -> np.ndarray:
        """Each coordinate's frame-to-frame step (n_params,) that a cut is measured in: the
        coding's own, at least 1% of the coordinate's spread (some never moved in the
        tracks the coding was fitted on); see :class:`~vsynth.codec.Packetiser`."""
        return np.maximum(self.z_delta_std, 0.01 * self.z_std)

    def forward(self, x: np.ndarray) -> np.ndarray:
        """Parameters (..., n_params) -> codec coordinates (..., n_params) float32."""
        return ((np.asarray(x, np.float64) - self.origin) @ self.matrix).astype(np.float32)

    def inverse(self, z: np.ndarray) -> np.ndarray:
        """Codec coordinates (..., n_params) -> parameters (..., n_params) float32."""
        return (self.origin + np.asarray(z, np.float64) @ self._inv).astype(np.float32)

    @staticmethod
    def _digest(origin: np.ndarray, matrix: np.ndarray) -> str:
        h = hashlib.sha256()
        for a in (origin, matrix):
            h.update(np.ascontiguousarray(a, "<f8").tobytes())
        return h.hexdigest()[:8]

    # --- construction ----------------------------------------------------------------------
    @classmethod
    def _make(cls, model_id: str, origin, matrix, z_std, z_dstd, build: dict,
              priors: tuple | None = None, momentum: np.ndarray | None = None
              ) -> StreamCoding:
        origin, matrix = np.asarray(origin, np.float64), np.asarray(matrix, np.float64)
        z_std, z_dstd = np.asarray(z_std, np.float64), np.asarray(z_dstd, np.float64)
        n = origin.size
        if matrix.shape != (n, n) or z_std.shape != (n,) or z_dstd.shape != (n,):
            raise CodecError("stream coding: inconsistent shapes")
        for name, a in (("origin", origin), ("matrix", matrix), ("z_std", z_std),
                        ("z_delta_std", z_dstd)):
            if not np.all(np.isfinite(a)):
                raise CodecError(f"stream coding: {name} is not finite")
        if abs(np.linalg.det(matrix)) < 1e-300 or np.linalg.cond(matrix) > 1e12:
            raise CodecError("stream coding: the matrix is singular")
        bad = sorted(set(build) - _BUILD_KEYS)
        if bad:
            raise CodecError(f"stream coding: unknown build settings {bad}")
        curve = build.get("rate_curve")
        if curve is not None:
            c = np.asarray(curve, dtype=np.float64) if isinstance(curve, list) else None
            if c is None or c.ndim != 2 or c.shape[1] != 2 or not 2 <= len(c) <= _MAX_CURVE \
                    or not np.all(np.isfinite(c)) or not np.all(c > 0) \
                    or not np.all(np.diff(c[:, 0]) > 0):
                raise CodecError("stream coding: rate_curve must be 2 to 32 [target, bit/s] "
                                 "pairs of positive numbers, targets increasing")
        if momentum is not None:
            momentum = np.asarray(momentum, np.float64)
            if momentum.shape != (n,) or not np.all(np.abs(momentum) <= 1.0):
                raise CodecError("stream coding: momentum must be n_params numbers in "
                                 "[-1, 1]")
        settings = TableSettings(**{k: v for k, v in build.items()
                                    if k not in ("bitrate_requested", "rate_curve")})
        table = CodecTable.build(f"{model_id}:{cls._digest(origin, matrix)}", z_std, settings,
                                 delta_std=z_dstd, momentum_k=momentum)
        if priors is not None:
            pd, pi = (np.asarray(p) for p in priors)
            if pd.shape != table.prior_delta.shape or pi.shape != table.prior_intra.shape:
                raise CodecError("stream coding: stored priors have the wrong shape")
            if pd.dtype.kind not in "iu" or pi.dtype.kind not in "iu":
                raise CodecError("stream coding: stored priors are not integers")
            table = dataclasses.replace(table, prior_delta=pd, prior_intra=pi,
                                        info=dict(table.info, priors_trained=True))
            priors = (table.prior_delta, table.prior_intra)
        return cls(table, origin, matrix, z_std, z_dstd, dict(build), priors, momentum)

    @classmethod
    def plain(cls, model_id: str, origin: np.ndarray, param_std: np.ndarray,
              bitrate: float = LINK_BITRATE, fps: float = 25.0, **build_kw) -> StreamCoding:
        """Per-parameter coding: identity map, spreads ``param_std``, frame-to-frame
        spreads from the table's default correlation model (``rho``)."""
        origin = np.asarray(origin, np.float64)
        std = np.asarray(param_std, np.float64)
        rho = float(build_kw.pop("rho", 0.95))
        dstd = std * np.sqrt(2.0 * (1.0 - rho))
        return cls._make(model_id, origin, np.eye(origin.size), std, dstd,
                         {"bitrate": float(bitrate), "fps": float(fps), **build_kw})

    @classmethod
    def from_metric(cls, model_id: str, origin: np.ndarray, G: np.ndarray,
                    tracks: list[np.ndarray], floor_std: np.ndarray | None = None,
                    bitrate: float = LINK_BITRATE, fps: float = 25.0,
                    design: CodingDesign = CodingDesign(), **build_kw) -> StreamCoding:
        """Fit the map on training tracks, given the model's image metric.

        Parameters
        ----------
        model_id : str
        origin : ndarray, shape (n_params,)
            The mean face.
        G : ndarray, shape (n_params, n_params)
            Image metric (symmetric positive semi-definite).
        tracks : list of ndarray, each (n_frames, n_params)
            Training tracks of the speaker (not the clips the coding is evaluated on).
        floor_std : ndarray, shape (n_params,), optional
            Model-only parameter spreads: the spread of each ``z`` coordinate is at least
            what they imply (so the clip range covers other sessions).
        bitrate, fps : float
            Rate-model target (bit/s) and frame rate.
        design : CodingDesign
            Which metric is whitened, which basis decorrelates, whether momentum is fitted.
        **build_kw
            Other :class:`~vsynth.codec.table.TableSettings` (``offset``, ``leak``,
            ``keyframe_interval``).

        Returns
        -------
        StreamCoding
        """
        G = np.asarray(G, np.float64)
        n = G.shape[0]
        if G.shape != (n, n) or not np.all(np.isfinite(G)):
            raise CodecError("stream coding: G must be a finite square matrix")
        metric, basis = design.metric, design.basis
        if metric == "full":
            g = G + np.eye(n) * (1e-6 * np.trace(G) / n)
            ev, V = np.linalg.eigh(g)
            L = (V * np.sqrt(np.maximum(ev, 0.0))) @ V.T   # symmetric square root
        elif metric == "diag":
            L = np.diag(np.sqrt(np.maximum(np.diag(G), 1e-12)))
        else:
            raise ValueError(f"metric must be 'full' or 'diag', not {metric!r}")
        origin = np.asarray(origin, np.float64)
        u = [(np.asarray(t, np.float64) - origin) @ L for t in tracks]
        d = np.concatenate([np.diff(a, axis=0) for a in u])
        if basis == "klt":
            ev, vec = np.linalg.eigh(d.T @ d / len(d))
            B = _fix_signs(vec[:, np.argsort(ev)[::-1]])
        elif basis == "identity":
            B = np.eye(n)
        else:
            raise ValueError(f"basis must be 'klt' or 'identity', not {basis!r}")
        F = L @ B
        z = np.concatenate(u) @ B
        dz = d @ B
        z_std = np.sqrt(np.mean(z ** 2, axis=0))
        if floor_std is not None:
            z_std = np.maximum(z_std, np.sqrt((np.asarray(floor_std) ** 2) @ (F ** 2)))
        z_dstd = np.sqrt(np.mean(dz ** 2, axis=0))
        mom = None
        if design.momentum:
            zs = [a @ B for a in u if len(a) >= 3]
            d1 = np.concatenate([np.diff(a, axis=0)[1:] for a in zs])
            d0 = np.concatenate([np.diff(a, axis=0)[:-1] for a in zs])
            m = np.sum(d1 * d0, axis=0) / np.maximum(np.sum(d0 ** 2, axis=0), 1e-300)
            with np.errstate(divide="ignore", invalid="ignore"):
                gain = 10 * np.log10(np.var(d1, axis=0) / np.var(d1 - m * d0, axis=0))
            keep = np.isfinite(gain) & (gain > MOMENTUM_MIN_GAIN_DB)
            mom = np.round(np.clip(np.where(keep, m * MOMENTUM_SHRINK, 0.0), 0.0, 0.9), 4)
        build = {"bitrate": float(bitrate), "fps": float(fps), **build_kw}
        return cls._make(model_id, origin, F, z_std, z_dstd, build, momentum=mom)

    def _rebuilt(self, build: dict, priors: tuple | None) -> StreamCoding:
        """The same map with ``build`` settings and ``priors`` (None: the Gaussian ones)."""
        return self._make(self.table.model_id.rsplit(":", 1)[0], self.origin, self.matrix,
                          self.z_std, self.z_delta_std, build, priors, self.momentum)

    def with_build(self, **changes) -> StreamCoding:
        """The same map with other table settings (e.g. ``bitrate``); trained priors and
        the measured rate curve are kept only when nothing changes."""
        build = {**self.build, **changes}
        if build == self.build:
            return self
        build.pop("rate_curve", None)
        return self._rebuilt(build, None)

    def trained(self, tracks: list[np.ndarray], weight: float = 8.0,
                bundle: int = TRAIN_BUNDLE) -> StreamCoding:
        """This coding with context priors trained on ``tracks`` (each (n_frames,
        n_params) parameters, coded from a keyframe as a clip is, in bundles of
        ``bundle``); see :func:`~vsynth.codec.coder.train_priors`."""
        plain = self._rebuilt(self.build, None)   # the Gaussian-model priors
        t = train_priors(plain.table, [self.forward(x) for x in tracks], weight, bundle)
        return self._rebuilt(self.build, (t.prior_delta, t.prior_intra))

    def at_rate(self, bitrate: float) -> StreamCoding:
        """This coding at another payload rate (bit/s); itself when ``bitrate`` is the one
        it was calibrated for.

        The rate-model target is read off the measured rate curve (log-log between its
        points; beyond its ends, and without one, the calibrated target scaled by the
        rate).  Trained priors are kept: they only start the adaptive contexts, and at a
        neighbouring step they start them far closer than the Gaussian model's."""
        req = float(self.build.get("bitrate_requested", self.build["bitrate"]))
        if float(bitrate) == req:
            return self
        target = self.build["bitrate"] * float(bitrate) / req
        curve = np.asarray(self.build.get("rate_curve", []), dtype=np.float64)
        if len(curve):
            t, r = np.log(curve[:, 0]), np.log(np.maximum.accumulate(curve[:, 1]))
            x = np.log(float(bitrate))
            if r[0] <= x <= r[-1]:
                target = float(np.exp(np.interp(x, r, t)))
            else:
                end = 0 if x < r[0] else -1
                target = float(curve[end, 0] * bitrate / np.exp(r[end]))
        return self._rebuilt({**self.build, "bitrate": target,
                              "bitrate_requested": float(bitrate)}, self.priors)

    def calibrated(self, tracks: list[np.ndarray], bitrate: float, bundle: int = TRAIN_BUNDLE,
                   iterations: int = 7, train: list[np.ndarray] | None = None
                   ) -> StreamCoding:
        """This coding with the rate-model target bisected (in ``log2``) so that the
        *measured* payload rate of ``tracks`` (bundles of ``bundle`` frames) is at most
        ``bitrate``; ``build["bitrate_requested"]`` records ``bitrate``.  With ``train``
        every candidate gets context priors trained on those tracks (:meth:`trained`)."""
        zt = [self.forward(t) for t in tracks]
        n = sum(len(t) for t in zt)
        fps = self.table.fps

        def make(target: float) -> StreamCoding:
            c = self.with_build(bitrate=float(target), bitrate_requested=float(bitrate))
            return c if train is None else c.trained(train, bundle=bundle)

        def rate(t: CodecTable) -> float:
            return sum(measure_bits(t, x, bundle=bundle) * len(x) for x in zt) / n * fps

        def measured(target: float) -> float:
            return rate(make(target).table)

        lo, hi = np.log2(bitrate) - 1.0, np.log2(bitrate) + 1.5
        while measured(2 ** lo) > bitrate and lo > -10:
            lo -= 1.0
        while measured(2 ** hi) <= bitrate and hi < 30:
            hi += 1.0
        for _ in range(iterations):
            mid = 0.5 * (lo + hi)
            if measured(2 ** mid) <= bitrate:
                lo = mid
            else:
                hi = mid
        best = make(float(2 ** lo))
        # The rate at other targets with these priors (what at_rate gives a link)
        curve = []
        for f in RATE_CURVE_FACTORS:
            t = best.table if f == 1.0 else best.at_rate(bitrate * f).table
            curve.append([round(float(t.info["bitrate_target"]), 3), round(rate(t), 1)])
        return self._rebuilt({**best.build, "rate_curve": curve}, best.priors)

    # --- persistence -----------------------------------------------------------------------
    def to_extras(self) -> dict[str, np.ndarray]:
        """Arrays for ``model.extras`` (prefixed ``stream_``) that :meth:`from_extras` reads.

        The build settings are stored as a JSON string in a uint8 array.
        """
        meta = json.dumps(self.build, sort_keys=True).encode()
        out = {f"{EXTRAS_PREFIX}origin": self.origin, f"{EXTRAS_PREFIX}matrix": self.matrix,
               f"{EXTRAS_PREFIX}z_std": self.z_std,
               f"{EXTRAS_PREFIX}z_delta_std": self.z_delta_std,
               f"{EXTRAS_PREFIX}build": np.frombuffer(meta, np.uint8).copy()}
        if self.momentum is not None:
            out[f"{EXTRAS_PREFIX}momentum"] = np.array(self.momentum)
        if self.priors is not None:
            out.update({f"{EXTRAS_PREFIX}{k}": np.array(p)
                        for k, p in zip(_PRIOR_KEYS, self.priors, strict=True)})
        return out

    @staticmethod
    def in_extras(extras) -> bool:
        """Whether ``extras`` carries a stream coding (all of its ``stream_*`` keys)."""
        return all(f"{EXTRAS_PREFIX}{k}" in extras for k in _KEYS)

    @classmethod
    def from_extras(cls, model_id: str, extras, bitrate: float | None = None,
                    fps: float | None = None) -> StreamCoding:
        """Rebuild the coding stored by :meth:`to_extras`.

        Parameters
        ----------
        model_id : str
        extras : mapping of str to ndarray
        bitrate : float, optional
            Rescale the calibrated rate-model target to this payload rate (bit/s).
        fps : float, optional
            Build the table for this frame rate instead of the stored one.

        Raises
        ------
        CodecError
            When keys are missing or inconsistent.
        """
        try:
            arr = {k: np.asarray(extras[f"{EXTRAS_PREFIX}{k}"]) for k in _KEYS}
        except KeyError as e:
            raise CodecError(f"model {model_id} has no stream coding ({e} missing "
                             "from its extras)") from e
        try:
            b = arr.pop("build")
            if b.dtype != np.uint8 or b.ndim != 1 or b.size > 4096:
                raise ValueError("not a short uint8 string")
            build = json.loads(bytes(b).decode())
            if not isinstance(build, dict) or "bitrate" not in build:
                raise ValueError("not a settings object with a bitrate")
        except (ValueError, UnicodeDecodeError) as e:
            raise CodecError(f"model {model_id}: stream coding settings unreadable ({e})"
                             ) from e
        priors = None
        if all(f"{EXTRAS_PREFIX}{k}" in extras for k in _PRIOR_KEYS):
            priors = tuple(np.asarray(extras[f"{EXTRAS_PREFIX}{k}"]) for k in _PRIOR_KEYS)
        if fps is not None and float(fps) != float(build.get("fps", 25.0)):
            build["fps"] = float(fps)     # other steps: the stored priors and rates do not
            priors = None                 # apply
            build.pop("rate_curve", None)
        mom = extras.get(f"{EXTRAS_PREFIX}momentum") if hasattr(extras, "get") else None
        try:
            c = cls._make(model_id, arr["origin"], arr["matrix"], arr["z_std"],
                          arr["z_delta_std"], build, priors, mom)
        except (TypeError, ValueError) as e:
            raise CodecError(f"model {model_id}: bad stream coding ({e})") from e
        return c if bitrate is None else c.at_rate(bitrate)

    @classmethod
    def from_model(cls, model, bitrate: float | None = None,
                   fps: float | None = None) -> StreamCoding:
        """:meth:`from_extras` of ``model.extras`` (raises when it carries none)."""
        return cls.from_extras(model.model_id, model.extras, bitrate, fps)


def coding_for_model(model, bitrate: float | None = None, fps: float | None = None
                     ) -> StreamCoding:
    """The coding both ends of a link build for ``model``.

    The stream coding stored in the model's extras when it carries one (rescaled to
    ``bitrate`` when given and different from the one it was calibrated for), otherwise
    the plain per-parameter coding (:meth:`StreamCoding.plain` with :func:`model_spread`)
    at ``bitrate`` (default ``LINK_BITRATE``).  Deterministic: the same model file and
    arguments give the same table hash.

    Parameters
    ----------
    model : FaceModel
        Uses ``model_id``, ``extras``, ``mean_params()`` and, for the fallback,
        :func:`model_spread`'s attributes.
    bitrate : float, optional
    fps : float, optional
        Frame rate (default: the stored one, or 25).

    Returns
    -------
    StreamCoding
    """
    if StreamCoding.in_extras(model.extras):
        return StreamCoding.from_model(model, bitrate, fps)
    return StreamCoding.plain(model.model_id, model.mean_params(), model_spread(model),
                              bitrate=LINK_BITRATE if bitrate is None else float(bitrate),
                              fps=25.0 if fps is None else float(fps))
