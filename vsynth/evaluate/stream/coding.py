"""The stream's parameterisation for transmission: image-metric, decorrelated coordinates.

The codec codes each coordinate of a frame separately (dead-zone quantiser and adaptive
binary contexts per coordinate) with steps ``D / w_k``.  Two facts about face parameters
make coding them one by one wasteful:

* their effects on the image are not orthogonal (the pose scale and the first shape mode
  both scale the face; translation and shape modes both move the outline): the image
  error of a parameter error ``e`` is ``e^T G e`` with the *full* metric
  ``G = J^T J / n_pixels`` (:func:`~vsynth.evaluate.stream.sensitivity.render_metric`),
  not ``sum_k w_k^2 e_k^2``;
* they move together (opening the mouth moves several shape modes, the appearance modes
  of lips and teeth, the jaw): their frame-to-frame changes are strongly correlated.

:class:`StreamCoding` therefore maps a parameter vector ``x`` to codec coordinates

    ``z = (x - mean) @ F``,   ``F = L B``,   ``G = L L^T``,

``L`` whitening the image metric (an error ``e`` in ``z`` costs ``|e|^2`` of image MSE
whatever the coordinate) and ``B`` the orthonormal eigenbasis (Karhunen-Loeve transform)
of the frame-to-frame differences of ``(x - mean) @ L`` on training tracks.  The codec
table is built over ``z`` with unit weights: every coordinate gets the same step (the
image-MSE optimal high-rate allocation), and the residuals it codes are decorrelated.

``metric="diag"``, ``basis="identity"`` gives back plain per-parameter coding with steps
``D / w_k`` (``CodecTable.build(..., weights=w)``).

The matrix, origin, spreads and build settings are stored in ``model.extras``
(:meth:`StreamCoding.to_extras`), so both ends of a link rebuild the identical coding
from the model file (:meth:`StreamCoding.from_model`); the table's ``model_id`` is the
model's id plus a digest of the matrix, so a receiver holding another one refuses the
stream at the handshake.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from vsynth.codec import CodecTable, measure_bits
from vsynth.errors import CodecError
from vsynth.evaluate.stream.sensitivity import default_spread, render_metric
from vsynth.model import FaceModel

__all__ = ["StreamCoding", "EXTRAS_PREFIX"]

EXTRAS_PREFIX = "stream_"


def _fix_signs(b: np.ndarray) -> np.ndarray:
    """Make each column's largest-magnitude entry positive (a deterministic basis)."""
    idx = np.argmax(np.abs(b), axis=0)
    s = np.sign(b[idx, np.arange(b.shape[1])])
    s[s == 0] = 1.0
    return b * s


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
        :meth:`CodecTable.build` settings besides the spreads (``bitrate`` is the
        rate-model target; ``bitrate_requested`` the payload rate it was calibrated for).
    """

    table: CodecTable
    origin: np.ndarray
    matrix: np.ndarray
    z_std: np.ndarray
    z_delta_std: np.ndarray
    build: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_inv", np.linalg.inv(self.matrix))

    # --- the map ---------------------------------------------------------------------------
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
    def _make(cls, model_id: str, origin, matrix, z_std, z_dstd, build: dict) -> StreamCoding:
        origin, matrix = np.asarray(origin, np.float64), np.asarray(matrix, np.float64)
        z_std, z_dstd = np.asarray(z_std, np.float64), np.asarray(z_dstd, np.float64)
        n = origin.size
        if matrix.shape != (n, n) or z_std.shape != (n,) or z_dstd.shape != (n,):
            raise CodecError("stream coding: inconsistent shapes")
        kw = {k: v for k, v in build.items() if k != "bitrate_requested"}
        table = CodecTable.build(f"{model_id}:{cls._digest(origin, matrix)}", z_std,
                                 delta_std=z_dstd, **kw)
        return cls(table, origin, matrix, z_std, z_dstd, dict(build))

    @classmethod
    def fit(cls, model: FaceModel, tracks: list[np.ndarray], bitrate: float = 1300.0,
            fps: float = 25.0, metric: str = "full", basis: str = "klt",
            G: np.ndarray | None = None, calibrate: bool = True, bundle: int = 4,
            **build_kw) -> StreamCoding:
        """Measure the coding on training tracks.

        Parameters
        ----------
        model : FaceModel
        tracks : list of ndarray, each (n_frames, n_params)
            Training tracks of the speaker (not the clips the coding is evaluated on).
        bitrate : float
            Payload target, bit/s.
        fps : float
        metric : {"full", "diag"}
            Whiten the full image metric ``G`` or only scale by ``sqrt(diag(G))``.
        basis : {"klt", "identity"}
            Decorrelate the frame-to-frame differences, or not.
        G : ndarray, shape (n_params, n_params), optional
            :func:`render_metric` of the model (computed when omitted).
        calibrate : bool
            Pick the rate-model target so that the *measured* payload rate on ``tracks``
            (bundles of ``bundle`` frames) is at most ``bitrate``; otherwise trust the
            table's Gaussian rate model.
        bundle : int
        **build_kw
            Passed to :meth:`CodecTable.build` (``offset``, ``leak``, ``keyframe_interval``).

        Returns
        -------
        StreamCoding
        """
        G = render_metric(model) if G is None else np.asarray(G, np.float64)
        n = G.shape[0]
        if metric == "full":
            g = G + np.eye(n) * (1e-6 * np.trace(G) / n)
            ev, V = np.linalg.eigh(g)
            L = V * np.sqrt(ev)           # G = L L^T (symmetric square root up to V)
            L = L @ V.T
        elif metric == "diag":
            L = np.diag(np.sqrt(np.maximum(np.diag(G), 1e-12)))
        else:
            raise ValueError(f"metric must be 'full' or 'diag', not {metric!r}")
        origin = model.mean_params().astype(np.float64)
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
        floor = np.sqrt((default_spread(model) ** 2) @ (F ** 2))   # model-only spreads
        z_std = np.maximum(np.sqrt(np.mean(z ** 2, axis=0)), floor)
        z_dstd = np.sqrt(np.mean(dz ** 2, axis=0))
        build = {"bitrate": float(bitrate), "fps": float(fps), **build_kw}
        c = cls._make(model.model_id, origin, F, z_std, z_dstd, build)
        return c.calibrated(tracks, bitrate, bundle) if calibrate else c

    def with_build(self, **changes) -> StreamCoding:
        """The same map with other :meth:`CodecTable.build` settings (e.g. ``bitrate``)."""
        base = self.table.model_id.rsplit(":", 1)[0]
        return self._make(base, self.origin, self.matrix, self.z_std, self.z_delta_std,
                          {**self.build, **changes})

    def calibrated(self, tracks: list[np.ndarray], bitrate: float, bundle: int = 4,
                   iterations: int = 7) -> StreamCoding:
        """This coding with the rate-model target bisected (in ``log2``) so that the
        *measured* payload rate of ``tracks`` (bundles of ``bundle`` frames) is at most
        ``bitrate``; ``build["bitrate_requested"]`` records ``bitrate``."""
        zt = [self.forward(t) for t in tracks]
        n = sum(len(t) for t in zt)
        fps = self.table.fps

        def make(target: float) -> StreamCoding:
            return self.with_build(bitrate=float(target), bitrate_requested=float(bitrate))

        def measured(target: float) -> float:
            t = make(target).table
            return sum(measure_bits(t, x, bundle=bundle) * len(x) for x in zt) / n * fps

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
        return make(float(2 ** lo))

    # --- persistence -----------------------------------------------------------------------
    def to_extras(self) -> dict[str, np.ndarray]:
        """Arrays for ``model.extras`` (prefixed ``stream_``) that :meth:`from_model` reads.

        The build settings are stored as a JSON string in a uint8 array.
        """
        meta = json.dumps(self.build, sort_keys=True).encode()
        return {f"{EXTRAS_PREFIX}origin": self.origin, f"{EXTRAS_PREFIX}matrix": self.matrix,
                f"{EXTRAS_PREFIX}z_std": self.z_std,
                f"{EXTRAS_PREFIX}z_delta_std": self.z_delta_std,
                f"{EXTRAS_PREFIX}build": np.frombuffer(meta, np.uint8).copy()}

    @classmethod
    def from_model(cls, model: FaceModel, bitrate: float | None = None) -> StreamCoding:
        """Rebuild the coding stored by :meth:`to_extras` in ``model.extras``.

        ``bitrate`` (optional) rescales the calibrated rate-model target to another
        payload rate.
        """
        ex = model.extras
        try:
            arr = {k: np.asarray(ex[f"{EXTRAS_PREFIX}{k}"])
                   for k in ("origin", "matrix", "z_std", "z_delta_std", "build")}
        except KeyError as e:
            raise CodecError(f"model {model.model_id} has no stream coding ({e} missing "
                             "from its extras)") from e
        build = json.loads(bytes(arr.pop("build").astype(np.uint8)).decode())
        if bitrate is not None:
            req = build.get("bitrate_requested", build["bitrate"])
            build["bitrate"] = build["bitrate"] * float(bitrate) / req
            build["bitrate_requested"] = float(bitrate)
        return cls._make(model.model_id, arr["origin"], arr["matrix"], arr["z_std"],
                         arr["z_delta_std"], build)
