"""Fitting the stream coding of :mod:`vsynth.codec.transform` to a model and its tracks.

The runtime part -- the map ``z = (x - origin) @ F``, its storage in ``model.extras`` and
the codec table over ``z`` -- lives in :mod:`vsynth.codec.transform` (both ends of a link
build it from the model file).  Fitting ``F`` needs the model's image metric
``G = J^T J / n_pixels``, measured by rendering
(:func:`~vsynth.evaluate.stream.sensitivity.render_metric`), so it lives here.
"""

from __future__ import annotations

import numpy as np

from vsynth.codec.transform import EXTRAS_PREFIX, StreamCoding, coding_for_model
from vsynth.evaluate.stream.sensitivity import default_spread, render_metric
from vsynth.model import FaceModel

__all__ = ["StreamCoding", "fit_coding", "coding_for_model", "EXTRAS_PREFIX"]


def fit_coding(model: FaceModel, tracks: list[np.ndarray], bitrate: float = 1300.0,
               fps: float = 25.0, metric: str = "full", basis: str = "klt",
               G: np.ndarray | None = None, calibrate: bool = True, bundle: int = 4,
               calibrate_tracks: list[np.ndarray] | None = None,
               train_priors: bool = True, **build_kw) -> StreamCoding:
    """Measure the stream coding of ``model`` on training tracks.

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
        Pick the rate-model target so that the *measured* payload rate (bundles of
        ``bundle`` frames) on ``calibrate_tracks`` (default ``tracks``) is at most
        ``bitrate``; otherwise trust the table's Gaussian rate model.
    bundle : int
    calibrate_tracks : list of ndarray, optional
    train_priors : bool
        Train the context priors on ``tracks`` (:meth:`StreamCoding.trained`; they are
        stored with the coding) instead of keeping the table's Gaussian-model priors.
    **build_kw
        Passed to :meth:`~vsynth.codec.CodecTable.build` (``offset``, ``leak``,
        ``keyframe_interval``).

    Returns
    -------
    StreamCoding
    """
    G = render_metric(model) if G is None else np.asarray(G, np.float64)
    c = StreamCoding.from_metric(model.model_id, model.mean_params(), G, tracks,
                                 floor_std=default_spread(model), bitrate=bitrate, fps=fps,
                                 metric=metric, basis=basis, **build_kw)
    if not calibrate:
        return c.trained(tracks) if train_priors else c
    return c.calibrated(tracks if calibrate_tracks is None else calibrate_tracks, bitrate,
                        bundle, train=tracks if train_priors else None)
