"""``vsynth codec``: measure the face-parameter codec on a track or on synthetic data.

    vsynth codec rate TRACK.npz [--key params] [--bitrate 1300] [--fps 25] [--bundle 6]
    vsynth codec synthetic [--params 25] [--frames 3000] [--rho 0.9] [--order 2]
    vsynth codec fit TRACK.npz... [-m MODEL] -o MODEL_OUT [--bitrate 1300]
    vsynth codec info [-m MODEL]

``rate`` takes the parameter standard deviations from the track itself unless ``--std``
names a ``.npy`` file (the model's sqrt eigenvalues), chooses the steps by coding the
first half, and reports payload bits a frame, on-the-wire bits a frame and the
parameter-space SNR on the second half.

``fit`` measures the model's render Jacobian, fits the image-metric decorrelating stream
coding of :mod:`vsynth.codec.transform` on the tracks (:mod:`vsynth.evaluate.stream.coding`),
calibrates its rate on them and writes a copy of the model with the coding in its extras
(atomically; the model id is unchanged, extras are not part of it); both ends of a link
load it and build the same codec table.  ``info`` prints the coding a model gives the
link (its stream coding, or the plain per-parameter fallback).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from typing import TYPE_CHECKING

from vsynth.commands.options import (
    float_range,
    input_file,
    int_range,
    nonnegative_int,
    output_file,
    positive_int,
)

if TYPE_CHECKING:  # imported where used, so that `vsynth codec --help` stays instant
    import numpy as np

    from vsynth.codec import CodecTable

__all__ = ["register"]

log = logging.getLogger(__name__)


def _load_track(path: str, key: str | None) -> np.ndarray:
    import zipfile

    import numpy as np

    from vsynth.errors import CodecError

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


def _measure(table: CodecTable, x: np.ndarray, bundle: int) -> dict:
    import numpy as np

    from vsynth.codec import Packetiser as Sender
    from vsynth.codec import encode_track, frame

    y, nbytes = encode_track(table, x, bundle)
    err = np.sum((y - x) ** 2)
    snr = 10 * np.log10(np.sum((x - x.mean(0)) ** 2) / err) if err > 0 else float("inf")
    now = [0.0]
    s = Sender(table, bundle=bundle, clock=lambda: now[0])
    wire = 0
    for f in x:
        now[0] += 1.0 / table.fps
        wire += sum(len(frame(p)) for p in s.push(f))
    wire += sum(len(frame(p)) for p in s.flush())
    return {"payload": 8.0 * nbytes / len(x), "wire": 8.0 * wire / len(x), "snr": snr}


def _report(table: CodecTable, x: np.ndarray, bundle: int) -> None:
    m = _measure(table, x, bundle)
    print(f"frames {len(x)}, parameters {x.shape[1]}, {table.fps:g} fps, table {table.hash}")
    print(f"target        {table.info['bits_per_frame_target']:.1f} bits/frame "
          f"({table.info['bitrate_target']:g} bit/s)")
    print(f"payload       {m['payload']:.1f} bits/frame ({m['payload'] * table.fps:.0f} bit/s)")
    print(f"on the wire   {m['wire']:.1f} bits/frame (serial framing, bundles of {bundle}, "
          "HELLO every 5 s, no tag)")
    print(f"param SNR     {m['snr']:.1f} dB (signal variance / quantisation error)")


def _rate(args) -> int:
    import numpy as np

    from vsynth.codec import CodecTable
    from vsynth.errors import CodecError

    x = _load_track(args.track, args.key)
    std = x.std(axis=0)
    if args.std:
        try:
            std = np.load(args.std, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise CodecError(f"{args.std}: not a .npy array ({e})") from e
        if not isinstance(std, np.ndarray) or std.shape != (x.shape[1],):
            raise CodecError(f"{args.std}: expected a .npy of {x.shape[1]} standard "
                             "deviations")
    std = np.maximum(np.asarray(std, dtype=np.float64), 1e-6)
    half = len(x) // 2
    t = CodecTable.build(args.model_id, std, bitrate=args.bitrate, fps=args.fps,
                         mean=x.mean(axis=0) if not args.std else None, train=x[:half],
                         train_bundle=args.bundle, keyframe_interval=args.keyframe_interval)
    _report(t, x[half:], args.bundle)
    return 0


def _synthetic(args) -> int:
    import numpy as np

    from vsynth.codec import CodecTable, smooth_trajectory

    std = 3.0 * 0.85 ** np.arange(args.params)
    x = smooth_trajectory(std, args.frames, rho=args.rho, order=args.order, seed=args.seed)
    t = CodecTable.build("synthetic", std, bitrate=args.bitrate, fps=args.fps,
                         train=x[:len(x) // 2], train_bundle=args.bundle,
                         keyframe_interval=args.keyframe_interval)
    _report(t, x[len(x) // 2:], args.bundle)
    return 0


def _model(path):
    from vsynth.model import load_model
    from vsynth.paths import default_model_path
    return load_model(path or default_model_path())


def fit_file(model_path, track_paths, out, bitrate: float = 1300.0, fps: float = 25.0,
             bundle: int = 4, keyframe_interval: int = 25, calibrate_tracks: int = 30,
             quant_offset: float = 0.25, float16: bool = False) -> dict:
    """Fit the stream coding on tracks and save the model with it; returns its summary."""
    import numpy as np

    from vsynth.evaluate.stream.coding import fit_coding
    from vsynth.evaluate.stream.sensitivity import render_jacobian, render_metric
    from vsynth.fit import load_track

    model = _model(model_path)
    tracks = [np.asarray(load_track(t).params, np.float32) for t in track_paths]
    log.info("render Jacobian of %d parameters", model.n_params)
    G = render_metric(model, render_jacobian(model))
    step = max(1, len(tracks) // max(1, calibrate_tracks))
    c = fit_coding(model, tracks, bitrate=bitrate, fps=fps, G=G, bundle=bundle,
                   calibrate_tracks=tracks[::step][:calibrate_tracks],
                   keyframe_interval=keyframe_interval, offset=quant_offset)
    model.extras.update(c.to_extras())
    model.save(out, float16=float16)
    return {"model_id": model.model_id, "table_model_id": c.table.model_id,
            "table_hash": c.table.hash, "build": c.build, "out": str(out)}


def run_fit(args) -> int:
    print(json.dumps(fit_file(args.model, args.tracks, args.out, args.bitrate, args.fps,
                              args.bundle, args.keyframe_interval, args.calibrate_tracks,
                              args.quant_offset, args.float16)))
    return 0


def run_info(args) -> int:
    from vsynth.codec.transform import StreamCoding, coding_for_model
    model = _model(args.model)
    c = coding_for_model(model)
    print(json.dumps({"model_id": model.model_id,
                      "coding": "stream" if StreamCoding.in_extras(model.extras) else "plain",
                      "table_model_id": c.table.model_id,
                      "table_hash": c.table.hash, "build": c.build,
                      "table_info": c.table.info}, indent=1))
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("codec", help="measure the face-parameter codec",
                              description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="codec_command", metavar="ACTION", required=True)

    def common(q: argparse.ArgumentParser) -> None:
        q.add_argument("--bitrate", type=float_range(50, 1e6), default=1300.0,
                       help="payload target in bit/s (default 1300)")
        q.add_argument("--fps", type=float_range(1, 120), default=25.0)
        q.add_argument("--bundle", type=int_range(1, 8), default=6,
                       help="frames a packet, 1 to 8 (default 6: 200 ms at 25 fps)")
        q.add_argument("--keyframe-interval", type=positive_int, default=25)

    r = sub.add_parser("rate", help="bits a frame on a recorded track")
    r.add_argument("track", type=input_file,
                   help=".npy or .npz holding an (n_frames, n_params) array")
    r.add_argument("--key", help="array name inside the .npz")
    r.add_argument("--std", type=input_file,
                   help=".npy of per-parameter std (sqrt eigenvalues) of the model")
    r.add_argument("--model-id", default="track")
    common(r)
    r.set_defaults(func=_rate)
    s = sub.add_parser("synthetic", help="bits a frame on a synthetic smooth track")
    s.add_argument("--params", type=int_range(1, 1000), default=25)
    s.add_argument("--frames", type=int_range(8), default=3000)
    s.add_argument("--rho", type=float_range(0, 1, hi_open=True), default=0.9)
    s.add_argument("--order", type=int, choices=(1, 2), default=2)
    s.add_argument("--seed", type=nonnegative_int, default=0)
    common(s)
    s.set_defaults(func=_synthetic)
    f = sub.add_parser("fit", help="fit the stream coding on tracks; write the model with it")
    f.add_argument("tracks", nargs="+", type=input_file,
                   help="track files (vsynth track output)")
    f.add_argument("-m", "--model", type=input_file,
                   help="model file (default: the bundled speaker)")
    f.add_argument("-o", "--out", type=output_file(".npz"), required=True,
                   help="output model file")
    f.add_argument("--calibrate-tracks", type=positive_int, default=30,
                   help="tracks coded to calibrate the rate (30)")
    f.add_argument("--quant-offset", type=float_range(0, 0.5), default=0.25,
                   help="quantiser rounding offset (default 0.25)")
    f.add_argument("--float16", action="store_true",
                   help="store the appearance basis as float16 (as the bundled model)")
    common(f)
    f.set_defaults(func=run_fit)
    i = sub.add_parser("info", help="print the coding a model gives the link")
    i.add_argument("-m", "--model", type=input_file,
                   help="model file (default: the bundled speaker)")
    i.set_defaults(func=run_info)
