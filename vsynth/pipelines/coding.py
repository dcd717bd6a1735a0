"""The link's stream coding from files: ``vsynth codec fit``, ``rate`` and ``info``.

:func:`fit_coding` fits the decorrelating map of :mod:`vsynth.codec.transform` to a model
and its tracks. The fit needs the model's image metric, which only rendering can measure
(:mod:`vsynth.render.sensitivity`) and the codec must not import, so it is done here, above
both. :func:`fit_file` fits it on track files and writes the model with the coding in its
extras; :func:`measure_rate` codes a recorded track at a bitrate target; :func:`coding_info`
says which coding a model gives the link.
"""

from __future__ import annotations

import logging
import os
import zipfile
from dataclasses import dataclass

import numpy as np

from vsynth.codec import (
    CodecTable,
    Packetiser,
    StreamCoding,
    coding_for_model,
    encode_track,
    fit_table,
    frame,
)
from vsynth.codec.coder import TRAIN_BUNDLE
from vsynth.codec.table import LINK_BITRATE, QUANT_OFFSET, TableSettings
from vsynth.codec.transform import CodingDesign, model_spread
from vsynth.errors import CodecError
from vsynth.fit import load_track
from vsynth.model import FaceModel, load_model
from vsynth.paths import default_model_path
from vsynth.render.sensitivity import render_jacobian, render_metric

__all__ = ["CodingOptions", "LINK_BITRATE", "QUANT_OFFSET", "TableSettings", "fit_coding",
           "fit_file", "measure_rate", "coding_info"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CodingOptions:
    """What :func:`fit_file` fits the coding for (``vsynth codec fit`` and the speaker
    build's coding stage).

    Attributes
    ----------
    bitrate : float
        Payload target, bit/s.
    fps : float
    bundle : int
        Frames a packet, as the rate is measured.
    keyframe_interval : int
    calibrate_tracks : int
        Tracks (spread over all of them) coded to calibrate the rate.
    quant_offset : float
        Quantiser rounding offset.
    """

    bitrate: float = LINK_BITRATE
    fps: float = 25.0
    bundle: int = TRAIN_BUNDLE
    keyframe_interval: int = 25
    calibrate_tracks: int = 30
    quant_offset: float = QUANT_OFFSET


def fit_coding(model: FaceModel, tracks: list[np.ndarray], bitrate: float = LINK_BITRATE,
               fps: float = 25.0, design: CodingDesign = CodingDesign(),
               G: np.ndarray | None = None, bundle: int = TRAIN_BUNDLE,
               calibrate_tracks: list[np.ndarray] | None = None, **build_kw) -> StreamCoding:
    """Fit the stream coding of ``model`` on training tracks.

    The rate-model target is calibrated so that the *measured* payload rate (bundles of
    ``bundle`` frames) on ``calibrate_tracks`` is at most ``bitrate``, and the context
    priors are trained on ``tracks`` (both stored with the coding).

    Parameters
    ----------
    model : FaceModel
    tracks : list of ndarray, each (n_frames, n_params)
        Training tracks of the speaker (not the clips the coding is evaluated on).
    bitrate : float
        Payload target, bit/s.
    fps : float
    design : CodingDesign
        Metric whitening, decorrelating basis, momentum.
    G : ndarray, shape (n_params, n_params), optional
        The model's image metric (measured when omitted).
    bundle : int
    calibrate_tracks : list of ndarray, optional
        Default ``tracks``.
    **build_kw
        Other :class:`~vsynth.codec.TableSettings` (``offset``, ``leak``,
        ``keyframe_interval``).

    Returns
    -------
    StreamCoding
    """
    spread = model_spread(model)
    G = render_metric(render_jacobian(model, spread)) if G is None else np.asarray(G, np.float64)
    c = StreamCoding.from_metric(model.model_id, model.mean_params(), G, tracks,
                                 floor_std=spread, bitrate=bitrate, fps=fps, design=design,
                                 **build_kw)
    return c.calibrated(tracks if calibrate_tracks is None else calibrate_tracks, bitrate,
                        bundle, train=tracks)


def fit_file(model_path: str | os.PathLike | None, track_paths, out: str | os.PathLike,
             options: CodingOptions = CodingOptions(), float16: bool = False) -> dict:
    """Fit the stream coding on track files and save the model with it (atomically; the
    model id is unchanged, extras are not part of it).

    Returns
    -------
    dict
        ``model_id``, the table's ``table_model_id`` and ``table_hash``, the ``build``
        settings and ``out``.
    """
    o = options
    model = load_model(model_path or default_model_path())
    tracks = [np.asarray(load_track(t).params, np.float32) for t in track_paths]
    log.info("render Jacobian of %d parameters", model.n_params)
    step = max(1, len(tracks) // max(1, o.calibrate_tracks))
    c = fit_coding(model, tracks, o.bitrate, o.fps, bundle=o.bundle,
                   calibrate_tracks=tracks[::step][:o.calibrate_tracks],
                   keyframe_interval=o.keyframe_interval, offset=o.quant_offset)
    model.extras.update(c.to_extras())
    model.save(out, float16=float16)
    return {"model_id": model.model_id, "table_model_id": c.table.model_id,
            "table_hash": c.table.hash, "build": c.build, "out": str(out)}


def _read_params(path: str | os.PathLike, key: str | None) -> np.ndarray:
    """The (n_frames, n_params) float array of a ``.npy``, or of a ``.npz`` (``key``, or
    its only 2-D float array), as float32."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"{path}: no such file")
    with open(path, "rb") as f:  # else np.load would try (and refuse) to unpickle it
        if not f.read(6).startswith((b"\x93NUMPY", b"PK\x03\x04")):
            raise CodecError(f"{path}: not a .npy or .npz file")
    try:
        obj = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        raise CodecError(f"{path}: cannot read ({e})") from e
    if isinstance(obj, np.ndarray):
        x = obj
    else:
        with obj as z:
            names = [key] if key else [k for k in z.files
                                       if z[k].ndim == 2 and z[k].dtype.kind == "f"]
            if key and key not in z.files:
                raise CodecError(f"{path}: no array {key!r} (has {z.files})")
            if len(names) != 1:
                raise CodecError(f"{path}: pick the parameter array with --key "
                                 f"(2-D float arrays: {names})")
            x = z[names[0]]
    if x.ndim != 2 or x.shape[0] < 4 or x.dtype.kind != "f":
        raise CodecError(f"{path}: expected a (n_frames, n_params) float array, got "
                         f"{x.shape} {x.dtype}")
    return x.astype(np.float32)


def _read_std(path: str | os.PathLike, n_params: int) -> np.ndarray:
    """A ``.npy`` of ``n_params`` standard deviations."""
    try:
        std = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as e:
        raise CodecError(f"{path}: not a .npy array ({e})") from e
    if not isinstance(std, np.ndarray) or std.shape != (n_params,):
        raise CodecError(f"{path}: expected a .npy of {n_params} standard deviations")
    return std


def _measure(table: CodecTable, x: np.ndarray, bundle: int) -> dict:
    """Payload and serial-framed wire bits a frame, and parameter SNR, of coding ``x``."""
    y, nbytes = encode_track(table, x, bundle)
    err = np.sum((y - x) ** 2)
    snr = 10 * np.log10(np.sum((x - x.mean(0)) ** 2) / err) if err > 0 else float("inf")
    now = [0.0]
    s = Packetiser(table, bundle=bundle, clock=lambda: now[0])
    wire = 0
    for f in x:
        now[0] += 1.0 / table.fps
        wire += sum(len(frame(p)) for p in s.push(f))
    wire += sum(len(frame(p)) for p in s.flush())
    return {"payload": 8.0 * nbytes / len(x), "wire": 8.0 * wire / len(x), "snr": snr}


def measure_rate(track: str | os.PathLike, key: str | None = None,
                 std: str | os.PathLike | None = None, model_id: str = "track",
                 settings: TableSettings = TableSettings(), bundle: int = 6) -> dict:
    """Code a recorded track: the table's steps are chosen by coding its first half, the
    rate and SNR measured on the second.

    Parameters
    ----------
    track : path
        ``.npy`` or ``.npz`` holding an (n_frames, n_params) array (``key`` names it).
    std : path, optional
        ``.npy`` of per-parameter standard deviations (the model's sqrt eigenvalues);
        default the track's own (and its mean).
    model_id : str
    settings : TableSettings
    bundle : int

    Returns
    -------
    dict
        ``table`` (the CodecTable), the ``frames`` and ``params`` measured, ``payload``
        and ``wire`` bits a frame (serial framing, HELLO every 5 s, no tag) and the
        parameter ``snr`` (dB, signal variance over quantisation error).
    """
    x = _read_params(track, key)
    spread = x.std(axis=0) if std is None else _read_std(std, x.shape[1])
    spread = np.maximum(np.asarray(spread, dtype=np.float64), 1e-6)
    half = len(x) // 2
    table = fit_table(model_id, spread, x[:half], settings,
                      mean=x.mean(axis=0) if std is None else None, bundle=bundle)
    test = x[half:]
    return {"table": table, "frames": len(test), "params": test.shape[1],
            **_measure(table, test, bundle)}


def coding_info(model_path: str | os.PathLike | None) -> dict:
    """The coding a model gives the link: its stream coding, or the plain fallback."""
    model = load_model(model_path or default_model_path())
    c = coding_for_model(model)
    return {"model_id": model.model_id,
            "coding": "stream" if StreamCoding.in_extras(model.extras) else "plain",
            "table_model_id": c.table.model_id, "table_hash": c.table.hash,
            "build": c.build, "table_info": c.table.info}
