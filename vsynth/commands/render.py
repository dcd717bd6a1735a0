"""``vsynth render``: model parameters, a trajectory or a mode sweep -> PNG or video."""

from __future__ import annotations

from vsynth.commands.options import (
    IMAGE,
    VIDEO,
    frame_dim,
    input_file,
    int_range,
    output_file,
    positive_float,
)


def register(sub) -> None:
    p = sub.add_parser(
        "render", help="render parameters, a trajectory or a mode sweep to PNG / MP4",
        description="Render a face model. Give --params (a .npz with a 'params' array of "
                    "shape (n_frames, n_params) in the model's separate layout, e.g. a track "
                    "file) or --sweep (each main mode from -2.5 to +2.5 SD). Output is a PNG "
                    "montage for .png, otherwise an H.264 video.")
    p.add_argument("-m", "--model", type=input_file,
                   help="model file (default: the bundled speaker)")
    p.add_argument("--params", type=input_file,
                   help="a .npz holding 'params' (n_frames, n_params)")
    p.add_argument("--sweep", choices=["combined", "shape", "appearance"], nargs="?",
                   const="combined", help="sweep the first modes of this model part")
    p.add_argument("--modes", type=int_range(1, 20), default=3,
                   help="modes to sweep (default 3)")
    p.add_argument("--background", type=input_file,
                   help="an image or video whose first frame is the background (default: "
                        "black)")
    p.add_argument("--size", type=frame_dim, nargs=2, metavar=("H", "W"),
                   help="output size (default: the model's training size)")
    p.add_argument("--fps", type=positive_float, default=25.0)
    p.add_argument("-o", "--out", type=output_file(*IMAGE, *VIDEO), required=True,
                   help="output .png (a montage) or video (.mp4, .mkv, .webm, .gif)")
    p.set_defaults(func=run)


def run(args) -> int:
    # here, not at the top: --help stays free of numpy
    from vsynth.pipelines.render import render_file

    render_file(args.out, args.model, args.params, args.sweep or "combined", args.modes,
                args.background, tuple(args.size) if args.size else None, args.fps)
    return 0
