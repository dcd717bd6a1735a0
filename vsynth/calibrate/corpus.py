"""Calibration from recorded video: candidates -> diverse selection -> labelled frames."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from vsynth.calibrate.label import DlibLabeller
from vsynth.calibrate.select import select_frames
from vsynth.calibrate.store import montage, write_labelled
from vsynth.errors import VideoError
from vsynth.progress import progress
from vsynth.video import iter_frames

__all__ = ["label_videos"]

log = logging.getLogger(__name__)


def label_videos(videos: list[os.PathLike], out_dir: os.PathLike, n_frames: int = 100,
                 stride: int = 3, seed: int = 0, labeller=None) -> list[str]:
    """Choose ``n_frames`` varied frames from ``videos`` and write them with proposed labels.

    Every ``stride``-th frame of each video is a candidate; the labeller proposes landmarks
    for each; :func:`~vsynth.calibrate.select.select_frames` picks the varied subset, which
    is written to ``out_dir`` as ``CLIP_fNNN.png`` + ``.pts`` (existing ``.pts`` files, which
    may have been corrected by hand, are kept), with ``montage.png`` for review.

    Returns
    -------
    names : list of str
        The frames written.
    """
    labeller = labeller or DlibLabeller()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cand_names, cand_frames, cand_shapes = [], [], []
    for v in progress(videos, desc="proposing landmarks", unit="clip"):
        try:
            for i, frame in enumerate(iter_frames(v)):
                if i % stride:
                    continue
                pts = labeller(frame)
                if pts is None:
                    continue
                cand_names.append(f"{Path(v).stem}_f{i:03d}")
                cand_frames.append(frame)
                cand_shapes.append(pts)
        except VideoError as e:
            log.warning("skipping %s: %s", v, e)
    if len(cand_shapes) < 3:
        raise VideoError(f"only {len(cand_shapes)} frames with a detectable face in "
                         f"{len(videos)} videos")
    idx = select_frames(np.stack(cand_shapes), n_frames, seed)
    names = [cand_names[i] for i in idx]
    for i in idx:
        write_labelled(out_dir, cand_names[i], cand_frames[i], cand_shapes[i])
    montage(out_dir / "montage.png", [cand_frames[i] for i in idx],
            [cand_shapes[i] for i in idx], names)
    log.info("wrote %d labelled frames (of %d candidates) to %s", len(idx), len(cand_shapes),
             out_dir)
    return names
