"""``vsynth render``: model parameters, a trajectory or a mode sweep -> PNG or video."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)


def register(sub) -> None:
    p = sub.add_parser(
        "render", help="render parameters, a trajectory or a mode sweep to PNG / MP4",
        description="Render a face model. Give --params (a .npz with a 'params' array of "
                    "shape (n_frames, n_params) in the model's separate layout, e.g. a track "
                    "file) or --sweep (each main mode from -2.5 to +2.5 SD). Output is a PNG "
                    "montage for .png, otherwise an H.264 video.")
    p.add_argument("-m", "--model", help="model file (default: the bundled speaker)")
    p.add_argument("--params", help="a .npz holding 'params' (n_frames, n_params)")
    p.add_argument("--sweep", choices=["combined", "shape", "appearance"], nargs="?",
                   const="combined", help="sweep the first modes of this model part")
    p.add_argument("--modes", type=int, default=3, help="modes to sweep (default 3)")
    p.add_argument("--background", help="an image or video whose first frame is the "
                                        "background (default: black)")
    p.add_argument("--size", type=int, nargs=2, metavar=("H", "W"),
                   help="output size (default: the model's training size)")
    p.add_argument("--fps", type=float, default=25.0)
    p.add_argument("-o", "--out", required=True, help="output .png or .mp4")
    p.set_defaults(func=run)


def run(args) -> int:
    import cv2

    from vsynth.errors import VsynthError
    from vsynth.model import load_model
    from vsynth.npzfile import atomic_path
    from vsynth.progress import progress
    from vsynth.render import Renderer, mode_sweep
    from vsynth.speaker import default_model_path
    from vsynth.video import iter_frames, write_video

    model = load_model(args.model or default_model_path())
    if args.params:
        with np.load(args.params, allow_pickle=False) as z:
            if "params" not in z.files:
                raise VsynthError(f"{args.params}: no 'params' array")
            traj = np.asarray(z["params"], np.float32)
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
