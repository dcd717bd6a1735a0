"""Calibration folders: ``NAME.png`` + ``NAME.pts`` pairs, and a review montage."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from vsynth.errors import LandmarkError
from vsynth.geometry import read_pts, write_pts
from vsynth.npzfile import atomic_path

__all__ = ["write_labelled", "read_labelled", "draw_landmarks", "montage"]


def write_labelled(folder: str | os.PathLike, name: str, image: np.ndarray,
                   points: np.ndarray, overwrite_pts: bool = False) -> None:
    """Write ``NAME.png`` and ``NAME.pts``; an existing ``.pts`` (maybe hand-corrected) is kept
    unless ``overwrite_pts``."""
    folder = Path(folder)
    _imwrite(folder / f"{name}.png", image)
    pts = folder / f"{name}.pts"
    if overwrite_pts or not pts.exists():
        write_pts(pts, points)


def read_labelled(folder: str | os.PathLike) -> tuple[list[str], list[np.ndarray], np.ndarray]:
    """Read every image with a ``.pts`` beside it.

    Returns
    -------
    names : list of str
    images : list of ndarray (H, W, 3) uint8 BGR
    shapes : ndarray, shape (n, n_points, 2)
    """
    folder = Path(folder)
    names, images, shapes = [], [], []
    for pts in sorted(folder.glob("*.pts")):
        img = None
        for ext in (".png", ".jpg", ".jpeg", ".ppm", ".bmp"):
            if (pts.with_suffix(ext)).is_file():
                img = cv2.imread(str(pts.with_suffix(ext)), cv2.IMREAD_COLOR)
                break
        if img is None:
            raise LandmarkError(f"{pts}: no readable image beside it")
        names.append(pts.stem)
        images.append(img)
        shapes.append(read_pts(pts))
    if not names:
        raise LandmarkError(f"{folder}: no .pts files")
    counts = {len(s) for s in shapes}
    if len(counts) != 1:
        raise LandmarkError(f"{folder}: landmark files disagree on the point count {counts}")
    return names, images, np.stack(shapes)


def draw_landmarks(image: np.ndarray, points: np.ndarray, color=(0, 255, 0),
                   radius: int = 1) -> np.ndarray:
    """A copy of ``image`` with ``points`` (n, 2) drawn as dots."""
    out = image.copy()
    for x, y in np.round(points).astype(int):
        cv2.circle(out, (int(x), int(y)), radius, color, -1, cv2.LINE_AA)
    return out


def montage(path: str | os.PathLike, images, shapes, names=None, cols: int = 10,
            crop_margin: float = 0.25, tile: int = 160) -> None:
    """Write a PNG grid of face crops with their landmarks drawn, for review."""
    tiles = []
    for i, (im, s) in enumerate(zip(images, shapes, strict=True)):
        x0, y0 = s.min(0)
        x1, y1 = s.max(0)
        m = crop_margin * max(x1 - x0, y1 - y0)
        x0, y0 = int(max(x0 - m, 0)), int(max(y0 - m, 0))
        x1, y1 = int(min(x1 + m, im.shape[1])), int(min(y1 + m, im.shape[0]))
        crop = draw_landmarks(im, s)[y0:y1, x0:x1]
        t = cv2.resize(crop, (tile, tile), interpolation=cv2.INTER_AREA)
        if names is not None:
            cv2.putText(t, str(names[i])[:22], (2, tile - 4), cv2.FONT_HERSHEY_PLAIN, 0.8,
                        (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(t)
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[r:r + cols]) for r in range(0, len(tiles), cols)]
    _imwrite(path, np.vstack(rows))


def _imwrite(path: Path, image: np.ndarray) -> None:
    tmp, final = atomic_path(path, Path(path).suffix)
    if not cv2.imwrite(str(tmp), image):
        tmp.unlink(missing_ok=True)
        raise OSError(f"{final}: cannot write image")
    os.replace(tmp, final)
