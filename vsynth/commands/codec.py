"""``vsynth codec``: measure the face-parameter codec on a track, fit or show a model's coding.

    vsynth codec rate TRACK.npz [--key params] [--bitrate 1050] [--fps 25] [--bundle 6]
    vsynth codec fit TRACK.npz... [-m MODEL] -o MODEL_OUT [--bitrate 1050]
    vsynth codec info [-m MODEL]

``rate`` takes the parameter standard deviations from the track itself unless ``--std``
names a ``.npy`` file (the model's sqrt eigenvalues), chooses the steps by coding the
first half, and reports payload bits a frame, on-the-wire bits a frame and the
parameter-space SNR on the second half.

``fit`` measures the model's render Jacobian, fits the image-metric decorrelating stream
coding of :mod:`vsynth.codec.transform` on the tracks (:mod:`vsynth.pipelines.coding`),
calibrates its rate on them and writes a copy of the model with the coding in its extras
(atomically; the model id is unchanged, extras are not part of it); both ends of a link
load it and build the same codec table.  ``info`` prints the coding a model gives the
link (its stream coding, or the plain per-parameter fallback).
"""

from __future__ import annotations

import argparse
import json

from vsynth.commands.options import (
    float_range,
    given,
    input_file,
    int_range,
    output_file,
    positive_int,
)

__all__ = ["register"]


def run_rate(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.coding import TableSettings, measure_rate

    m = measure_rate(args.track, args.key, args.std, args.model_id,
                     TableSettings(**given(bitrate=args.bitrate), fps=args.fps,
                                   keyframe_interval=args.keyframe_interval), args.bundle)
    t = m["table"]
    print(f"frames {m['frames']}, parameters {m['params']}, {t.fps:g} fps, table {t.hash}")
    print(f"target        {t.info['bits_per_frame_target']:.1f} bits/frame "
          f"({t.info['bitrate_target']:g} bit/s)")
    print(f"payload       {m['payload']:.1f} bits/frame ({m['payload'] * t.fps:.0f} bit/s)")
    print(f"on the wire   {m['wire']:.1f} bits/frame (serial framing, bundles of "
          f"{args.bundle}, HELLO every 5 s, no tag)")
    print(f"param SNR     {m['snr']:.1f} dB (signal variance / quantisation error)")
    return 0


def run_fit(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.coding import CodingOptions, fit_file

    options = CodingOptions(**given(
        bitrate=args.bitrate, fps=args.fps, bundle=args.bundle,
        keyframe_interval=args.keyframe_interval, calibrate_tracks=args.calibrate_tracks,
        quant_offset=args.quant_offset))
    print(json.dumps(fit_file(args.model, args.tracks, args.out, options, args.float16)))
    return 0


def run_info(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.coding import coding_info

    print(json.dumps(coding_info(args.model), indent=1))
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("codec", help="measure the face-parameter codec",
                              description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="codec_command", metavar="ACTION", required=True)

    def common(q: argparse.ArgumentParser) -> None:
        q.add_argument("--bitrate", type=float_range(50, 1e6),
                       help="payload target in bit/s (default: the shipped link rate, "
                            "vsynth.codec.LINK_BITRATE)")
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
    r.set_defaults(func=run_rate)
    f = sub.add_parser("fit", help="fit the stream coding on tracks; write the model with it")
    f.add_argument("tracks", nargs="+", type=input_file,
                   help="track files (vsynth track output)")
    f.add_argument("-m", "--model", type=input_file,
                   help="model file (default: the bundled speaker)")
    f.add_argument("-o", "--out", type=output_file(".npz"), required=True,
                   help="output model file")
    f.add_argument("--calibrate-tracks", type=positive_int, default=30,
                   help="tracks coded to calibrate the rate (30)")
    f.add_argument("--quant-offset", type=float_range(0, 0.5),
                   help="quantiser rounding offset: the keyframes' dead zone and the rate "
                        "model's (default: the shipped one, vsynth.codec.QUANT_OFFSET)")
    f.add_argument("--float16", action="store_true",
                   help="store the appearance basis as float16 (as the bundled model)")
    common(f)
    f.set_defaults(func=run_fit)
    i = sub.add_parser("info", help="print the coding a model gives the link")
    i.add_argument("-m", "--model", type=input_file,
                   help="model file (default: the bundled speaker)")
    i.set_defaults(func=run_info)
