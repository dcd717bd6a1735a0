"""``vsynth codec``: attach the stream coding to a model, show it.

    vsynth codec fit TRACK.npz... [-m MODEL] -o MODEL_OUT [--bitrate 1300]
    vsynth codec info [-m MODEL]

``fit`` measures the model's render Jacobian, fits the image-metric decorrelating coding
of :mod:`vsynth.evaluate.stream.coding` on the tracks, calibrates its rate on them and
writes a copy of the model with the coding in its extras (both ends of a link load it and
build the same codec table).  ``info`` prints the coding a model carries.
"""

from __future__ import annotations

import json
import logging

log = logging.getLogger(__name__)


def register(sub) -> None:
    p = sub.add_parser("codec", help="fit / show the face-parameter stream coding of a model",
                       description=__doc__.split("\n\n")[-1])
    s = p.add_subparsers(dest="codec_command", metavar="ACTION", required=True)
    f = s.add_parser("fit", help="fit the stream coding on tracks; write the model with it")
    f.add_argument("tracks", nargs="+", help="track files (vsynth track output)")
    f.add_argument("-m", "--model", help="model file (default: the bundled speaker)")
    f.add_argument("-o", "--out", required=True, help="output model file")
    f.add_argument("--bitrate", type=float, default=1300.0, help="payload bit/s (1300)")
    f.add_argument("--fps", type=float, default=25.0)
    f.add_argument("--keyframe-interval", type=int, default=50)
    f.add_argument("--bundle", type=int, default=4, help="frames a packet (4)")
    f.add_argument("--calibrate-tracks", type=int, default=30,
                   help="tracks coded to calibrate the rate (30)")
    f.set_defaults(func=run_fit)
    i = s.add_parser("info", help="print the stream coding a model carries")
    i.add_argument("-m", "--model", help="model file (default: the bundled speaker)")
    i.set_defaults(func=run_info)


def _model(path):
    from vsynth.model import load_model
    from vsynth.speaker import default_model_path
    return load_model(path or default_model_path())


def run_fit(args) -> int:
    import numpy as np

    from vsynth.evaluate.stream.coding import StreamCoding
    from vsynth.evaluate.stream.sensitivity import render_jacobian, render_metric
    from vsynth.fit import load_track

    model = _model(args.model)
    tracks = [np.asarray(load_track(t).params, np.float32) for t in args.tracks]
    log.info("render Jacobian of %d parameters", model.n_params)
    G = render_metric(model, render_jacobian(model))
    c = StreamCoding.fit(model, tracks, bitrate=args.bitrate, fps=args.fps, G=G,
                         calibrate=False, keyframe_interval=args.keyframe_interval)
    step = max(1, len(tracks) // max(1, args.calibrate_tracks))
    c = c.calibrated(tracks[::step][: args.calibrate_tracks], args.bitrate, args.bundle)
    model.extras.update(c.to_extras())
    model.save(args.out)
    print(json.dumps({"model_id": model.model_id, "table_model_id": c.table.model_id,
                      "table_hash": c.table.hash, "build": c.build, "out": str(args.out)}))
    return 0


def run_info(args) -> int:
    from vsynth.evaluate.stream.coding import StreamCoding
    model = _model(args.model)
    c = StreamCoding.from_model(model)
    print(json.dumps({"model_id": model.model_id, "table_model_id": c.table.model_id,
                      "table_hash": c.table.hash, "build": c.build,
                      "table_info": c.table.info}, indent=1))
    return 0
