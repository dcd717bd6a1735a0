"""``vsynth render``: model parameters, a trajectory or a mode sweep -> a PNG or a video."""

from __future__ import annotations

import logging
import os
import zipfile
from pathlib import Path

import cv2
import numpy as np

from vsynth.errors import VsynthError
from vsynth.model import FaceModel, load_model
from vsynth.npzfile import atomic_path
from vsynth.paths import default_model_path
from vsynth.progress import progress
from vsynth.render import Renderer, mode_sweep
from vsynth.video import iter_frames, write_video

__all__ = ["read_trajectory", "render_file"]

log = logging.getLogger(__name__)


def read_trajectory(path: str | os.PathLike, model: FaceModel) -> np.ndarray:
    """The ``params`` array (n_frames, n_params) float32 of a ``.npz`` (a track or
    trajectory file), checked against the model's layout."""
    if not zipfile.is_zipfile(path):
        raise VsynthError(f"{path}: not an .npz file")
    try:
        with np.load(path, allow_pickle=False) as z:
            if "params" not in z.files:
                raise VsynthError(f"{path}: no 'params' array")
            traj = np.asarray(z["params"], np.float32)
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        raise VsynthError(f"{path}: unreadable ({e})") from e
    if traj.ndim != 2 or traj.shape[1] != model.n_params:
        raise VsynthError(f"{path}: params must be (n_frames, {model.n_params}), "
                          f"got {traj.shape}")
    return traj


def render_file(out: str | os.PathLike, model_path=None, params=None,
                sweep: str = "combined", modes: int = 3, background=None, size=None,
                fps: float = 25.0) -> Path:
    """Render a trajectory file ``params`` (or, without one, a sweep of the first
    ``modes`` modes of the ``sweep`` model part) into ``out``: a montage of eight frames
    for ``.png``, else a video.

    Parameters
    ----------
    out : path
    model_path : path, optional
        Default: the bundled model.
    params : path, optional
        A ``.npz`` holding ``params`` (n_frames, n_params) (:func:`read_trajectory`).
    sweep : {"combined", "shape", "appearance"}
    modes : int
    background : path, optional
        An image or video whose first frame is the background (default: black).
    size : (height, width), optional
        Default: the model's training size.
    fps : float

    Returns
    -------
    Path
    """
    model = load_model(model_path or default_model_path())
    traj = read_trajectory(params, model) if params else mode_sweep(model, sweep, modes)
    bg = None
    if background:
        img = cv2.imread(str(background))
        bg = img if img is not None else next(iter_frames(background))
    r = Renderer(model, size, background=bg)
    frames = progress(r.frames(traj), total=len(traj), desc="rendering", unit="frame")
    out = Path(out)
    if out.suffix.lower() == ".png":
        frames = list(frames)
        pick = np.linspace(0, len(frames) - 1, min(8, len(frames))).astype(int)
        tmp, final = atomic_path(out, ".png")
        cv2.imwrite(str(tmp), np.hstack([frames[i] for i in pick]))
        tmp.replace(final)
    else:
        write_video(out, frames, fps=fps)
    log.info("wrote %s (%d frames)", out, len(traj))
    return out
