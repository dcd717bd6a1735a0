"""Contact sheets of mouths: source video | real track rendered | synthetic, per mode.

For one held-out sentence, a grid of mouth crops: one row per source (the recorded video,
the real track rendered through the model, then each synthetic track), one column per
chosen frame. Frames are chosen where a reader can judge articulation: the closures of
/p b m/ (the real track's smallest opening in each) and the widest openings. Every
rendering is composited into the recorded frame at the real head pose, and every crop of
a column is the same box (around the real mouth), so rows compare directly.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import cv2
import numpy as np

from vsynth.npzfile import atomic_write_bytes
from vsynth.synth.features import frame_phones
from vsynth.synth.lips import bilabial_spans, lip_gap

__all__ = ["mouth_frames", "contact_sheet", "write_png"]

_LABEL_W = 150
_TITLE_H = 18


def mouth_frames(real_gap: np.ndarray, phones, fps: float, n_closed: int = 3,
                 n_open: int = 3, spacing: int = 3) -> list[int]:
    """Frames to show: up to ``n_closed`` bilabial closures (each /p b m/'s smallest real
    opening) and the ``n_open`` widest real openings at least ``spacing`` frames from any
    chosen frame, in time order."""
    gap = np.asarray(real_gap, np.float64)
    closed = [int(f[np.argmin(gap[f])]) for f in bilabial_spans(phones, len(gap), fps)]
    chosen = sorted(set(closed[:n_closed]))
    for f in np.argsort(-gap, kind="stable"):
        if len(chosen) >= len(closed[:n_closed]) + n_open:
            break
        if all(abs(int(f) - c) >= spacing for c in chosen):
            chosen.append(int(f))
    return sorted(chosen)


def _box(centre: np.ndarray, width: float, shape: tuple[int, int], aspect: float = 1.5
         ) -> tuple[int, int, int, int]:
    """A ``width`` x ``width / aspect`` box (x0, y0, x1, y1) centred on ``centre``, moved
    inside an image of ``shape`` (H, W)."""
    H, W = shape
    w = int(min(round(width), W))
    h = int(min(round(width / aspect), H))
    x0 = int(np.clip(round(centre[0] - w / 2), 0, W - w))
    y0 = int(np.clip(round(centre[1] - h / 2), 0, H - h))
    return x0, y0, x0 + w, y0 + h


def contact_sheet(model, video_frames: np.ndarray | None, tracks: dict[str, np.ndarray],
                  phones, fps: float, mouth_index: Sequence[int], title: str = "",
                  scale: int = 3) -> np.ndarray:
    """One sentence's sheet: the frames of :func:`mouth_frames` (a 68-point model; else six
    evenly spaced frames).

    Parameters
    ----------
    model : FaceModel
    video_frames : ndarray, shape (n_frames, H, W, 3) uint8 BGR, or None
        The recording (None: faces are drawn on black and the source row is left out).
    tracks : dict of str to ndarray, shape (n_frames, n_params)
        Row label -> full track, the real track first (its landmarks place the crops and
        choose the frames).
    phones : sequence of (label, start_s, end_s)
    mouth_index : sequence of int
        The mouth's landmark indices.
    scale : int
        Crops are enlarged this many times.

    Returns
    -------
    image : ndarray, shape (H, W, 3) uint8 BGR
    """
    names = list(tracks)
    real = tracks[names[0]]
    lms = {k: np.stack([model.landmarks(p) for p in v]) for k, v in tracks.items()}
    if model.shape.n_points == 68:
        frames = mouth_frames(lip_gap(lms[names[0]]), phones, fps)
    else:  # no lips to find closures by: evenly spaced frames
        frames = list(np.linspace(0, len(real) - 1, 6).round().astype(int))
    size = tuple(model.settings.get("image_size", (288, 360)))
    if video_frames is not None:
        size = video_frames.shape[1:3]
    k, _ = frame_phones(phones, len(real), fps)
    rows = ([("source video", None)] if video_frames is not None else []) + \
        [(n, tracks[n]) for n in names]
    mouths = lms[names[0]][:, list(mouth_index)]
    # One box size for the sentence (its widest mouth, padded), centred on each frame's.
    width = 2.2 * float((mouths[..., 0].max(1) - mouths[..., 0].min(1)).max())
    cells = []
    for f in frames:
        x0, y0, x1, y1 = _box(mouths[f].mean(0), width, size)
        col = []
        for _, tr in rows:
            base = (video_frames[min(f, len(video_frames) - 1)].copy()
                    if video_frames is not None else np.zeros(size + (3,), np.uint8))
            img = base if tr is None else model.render(tr[f], out=base)
            crop = cv2.resize(img[y0:y1, x0:x1], None, fx=scale, fy=scale,
                              interpolation=cv2.INTER_CUBIC)
            col.append(crop)
        cw = col[0].shape[1]
        head = np.full((_TITLE_H, cw, 3), 255, np.uint8)
        cv2.putText(head, f"f{f} {phones[k[f]][0]}", (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (0, 0, 0), 1, cv2.LINE_AA)
        cells.append(np.concatenate([head] + col, 0))
    grid = np.concatenate(cells, 1)
    h = grid.shape[0]
    row_h = (h - _TITLE_H) // len(rows)
    labels = np.full((h, _LABEL_W, 3), 255, np.uint8)
    for i, (name, _) in enumerate(rows):
        cv2.putText(labels, name[:22], (4, _TITLE_H + i * row_h + row_h // 2),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    sheet = np.concatenate([labels, grid], 1)
    if title:
        top = np.full((22, sheet.shape[1], 3), 255, np.uint8)
        cv2.putText(top, title, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1,
                    cv2.LINE_AA)
        sheet = np.concatenate([top, sheet], 0)
    return sheet


def write_png(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write a BGR image as PNG, atomically."""
    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise ValueError(f"{path}: PNG encoding failed")
    atomic_write_bytes(path, buf.tobytes())
