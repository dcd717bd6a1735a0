"""``vsynth render``: model parameters, a trajectory or a mode sweep -> PNG or video."""

from __future__ import annotations

import logging
from pathlib import Path

from vsynth.commands.options import (
    IMAGE,
    VIDEO,
    frame_dim,
    input_file,
    int_range,
    output_file,
    positive_float,
)

log = logging.getLogger(__name__)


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
    import zipfile

    import cv2
    import numpy as np

    from vsynth.errors import VsynthError
    from vsynth.model import load_model
    from vsynth.npzfile import atomic_path
    from vsynth.paths import default_model_path
    from vsynth.progress import progress
    from vsynth.render import Renderer, mode_sweep
    from vsynth.video import iter_frames, write_video

    model = load_model(args.model or default_model_path())
    if args.params:
        if not zipfile.is_zipfile(args.params):
            raise VsynthError(f"{args.params}: not an .npz file")
        try:
            with np.load(args.params, allow_pickle=False) as z:
                if "params" not in z.files:
                    raise VsynthError(f"{args.params}: no 'params' array")
                traj = np.asarray(z["params"], np.float32)
        except (OSError, ValueError, zipfile.BadZipFile) as e:
            raise VsynthError(f"{args.params}: unreadable ({e})") from e
        if traj.ndim != 2 or traj.shape[1] != model.n_params:
            raise VsynthError(f"{args.params}: params must be (n_frames, {model.n_params}), "
                              f"got {traj.shape}")
    else:
        traj = mode_sweep(model, args.sweep or "combined", args.modes)
    bg = None
    if args.background:
        img = cv2.imread(args.background)
        bg = img if img is not None else next(iter_frames(args.background))
    r = Renderer(model, tuple(args.size) if args.size else None, background=bg)
    frames = progress(r.frames(traj), total=len(traj), desc="rendering", unit="frame")
    out = Path(args.out)
    if out.suffix.lower() == ".png":
        frames = list(frames)
        pick = np.linspace(0, len(frames) - 1, min(8, len(frames))).astype(int)
        tmp, final = atomic_path(out, ".png")
        cv2.imwrite(str(tmp), np.hstack([frames[i] for i in pick]))
        tmp.replace(final)
    else:
        write_video(out, frames, fps=args.fps)
    log.info("wrote %s (%d frames)", out, len(traj))
    return 0
