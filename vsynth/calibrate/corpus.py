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
    for each (candidates without a face are skipped and counted);
    :func:`~vsynth.calibrate.select.select_frames` picks the varied subset, which is written
    to ``out_dir`` as ``CLIP_fNNN.png`` + ``.pts`` (existing ``.pts`` files, which may have
    been corrected by hand, are kept), with ``montage.png`` for review. Only the landmarks
    of the candidates are held in memory; the chosen frames are decoded again to be written.

    Returns
    -------
    names : list of str
        The frames written.
    """
    labeller = labeller or DlibLabeller()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cands, cand_shapes, no_face = [], [], 0
    for v in progress(videos, desc="proposing landmarks", unit="clip"):
        try:
            for i, frame in enumerate(iter_frames(v)):
                if i % stride:
                    continue
                pts = labeller(frame)
                if pts is None:
                    no_face += 1
                    continue
                cands.append((Path(v), i))
                cand_shapes.append(pts)
        except VideoError as e:
            log.warning("skipping %s: %s", v, e)
    if no_face:
        log.warning("no face found in %d of %d candidate frames (skipped)", no_face,
                    no_face + len(cands))
    if len(cand_shapes) < 3:
        raise VideoError(f"only {len(cand_shapes)} frames with a detectable face in "
                         f"{len(videos)} videos")
    idx = select_frames(np.stack(cand_shapes), n_frames, seed)
    chosen = {cands[i]: cand_shapes[i] for i in idx}
    names, frames, shapes = [], [], []
    for v in dict.fromkeys(c[0] for c in chosen):
        for i, frame in enumerate(iter_frames(v)):
            if (v, i) in chosen:
                names.append(f"{v.stem}_f{i:03d}")
                frames.append(frame)
                shapes.append(chosen[v, i])
                write_labelled(out_dir, names[-1], frame, shapes[-1])
    montage(out_dir / "montage.png", frames, shapes, names)
    log.info("wrote %d labelled frames (of %d candidates) to %s", len(names), len(cands),
             out_dir)
    return names
