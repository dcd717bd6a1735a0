"""Landmark files and the iBUG 68-point markup.

One convention everywhere in vsynth: ``(n_points, 2)`` float64 arrays, columns ``(x, y)`` in
pixels, 0-based. Conversion happens here, at the edges: iBUG ``.pts`` files are 1-based, menpo
``.ljson`` files store ``[y, x]``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from vsynth.errors import LandmarkError
from vsynth.npzfile import atomic_write_bytes

__all__ = ["IBUG68", "read_pts", "write_pts", "read_ljson", "write_ljson", "read_landmarks",
           "inter_ocular", "OUTER_EYE_CORNERS"]

#: Index sets of the 68-point iBUG markup (0-based).
IBUG68: dict[str, np.ndarray] = {
    "jaw": np.arange(0, 17),
    "right_brow": np.arange(17, 22),
    "left_brow": np.arange(22, 27),
    "nose": np.arange(27, 36),
    "right_eye": np.arange(36, 42),
    "left_eye": np.arange(42, 48),
    "outer_lips": np.arange(48, 60),
    "inner_lips": np.arange(60, 68),
    "mouth": np.arange(48, 68),
    "brows": np.arange(17, 27),
    "eyes": np.arange(36, 48),
}
#: Outer eye corners in the iBUG markup, for normalising point errors.
OUTER_EYE_CORNERS = (36, 45)


def inter_ocular(points: np.ndarray, corners: tuple[int, int] = OUTER_EYE_CORNERS) -> float:
    """Distance between the outer eye corners of ``points`` (n, 2)."""
    i, j = corners
    return float(np.linalg.norm(points[i] - points[j]))


def _check(points, path) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) == 0:
        raise LandmarkError(f"{path}: landmarks must be (n, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise LandmarkError(f"{path}: landmarks contain non-finite values")
    return p


def read_pts(path: str | os.PathLike) -> np.ndarray:
    """Read an iBUG ``.pts`` file.

    Returns
    -------
    points : ndarray, shape (n_points, 2), float64, 0-based ``(x, y)``

    Raises
    ------
    LandmarkError
        Naming the file and line for a missing header, brace, bad number or wrong count.
    """
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise LandmarkError(f"{path}: cannot read ({e})") from e
    n = None
    start = None
    for i, line in enumerate(lines):
        s = line.strip()
        if s.lower().startswith("n_points"):
            try:
                n = int(s.split(":", 1)[1])
            except (IndexError, ValueError) as e:
                raise LandmarkError(f"{path}:{i + 1}: bad n_points line {s!r}") from e
        elif s == "{":
            start = i + 1
            break
    if n is None:
        raise LandmarkError(f"{path}: no 'n_points:' header")
    if start is None:
        raise LandmarkError(f"{path}: no opening '{{'")
    pts = []
    for i in range(start, len(lines)):
        s = lines[i].strip()
        if s == "}":
            break
        if not s:
            continue
        parts = s.split()
        if len(parts) != 2:
            raise LandmarkError(f"{path}:{i + 1}: expected 'x y', got {s!r}")
        try:
            pts.append((float(parts[0]), float(parts[1])))
        except ValueError as e:
            raise LandmarkError(f"{path}:{i + 1}: not a number in {s!r}") from e
    else:
        raise LandmarkError(f"{path}: no closing '}}'")
    if len(pts) != n:
        raise LandmarkError(f"{path}: header says {n} points, file has {len(pts)}")
    return _check(np.array(pts) - 1.0, path)


def write_pts(path: str | os.PathLike, points: np.ndarray) -> None:
    """Write ``points`` (n, 2), 0-based, as an iBUG ``.pts`` file (1-based), atomically."""
    p = _check(points, path) + 1.0
    body = "\n".join(f"{x:.3f} {y:.3f}" for x, y in p)
    text = f"version: 1\nn_points: {len(p)}\n{{\n{body}\n}}\n"
    atomic_write_bytes(path, text.encode())


def read_ljson(path: str | os.PathLike, group: str | None = None) -> np.ndarray:
    """Read a menpo ``.ljson`` file (points stored as ``[y, x]``).

    Version 3 files hold named groups (``groups.NAME.landmarks.points``): ``group`` picks one,
    by default the first. Version 2 files hold ``landmarks.points``.

    Returns
    -------
    points : ndarray, shape (n_points, 2), float64, ``(x, y)``
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise LandmarkError(f"{path}: not readable JSON ({e})") from e
    try:
        if "groups" in doc:
            groups = doc["groups"]
            name = group if group is not None else next(iter(groups))
            raw = groups[name]["landmarks"]["points"]
        else:
            raw = doc["landmarks"]["points"]
        arr = np.array(raw, dtype=np.float64)
    except (KeyError, TypeError, ValueError, StopIteration) as e:
        raise LandmarkError(f"{path}: no numeric landmarks.points array "
                            f"({type(e).__name__}: {e})") from e
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise LandmarkError(f"{path}: landmarks.points must be [[y, x], ...], got {arr.shape}")
    return _check(arr[:, ::-1], path)


def write_ljson(path: str | os.PathLike, points: np.ndarray) -> None:
    """Write ``points`` (n, 2) ``(x, y)`` as menpo ``.ljson`` (``[y, x]``), atomically."""
    p = _check(points, path)
    doc = {"version": 3, "groups": {"LJSON": {"labels": [], "landmarks": {
        "points": p[:, ::-1].tolist(), "connectivity": []}}}}
    atomic_write_bytes(path, json.dumps(doc).encode())


def read_landmarks(path: str | os.PathLike) -> np.ndarray:
    """Read ``.pts`` or ``.ljson`` by extension; see :func:`read_pts`, :func:`read_ljson`."""
    suffix = Path(path).suffix.lower()
    if suffix == ".pts":
        return read_pts(path)
    if suffix == ".ljson":
        return read_ljson(path)
    raise LandmarkError(f"{path}: unknown landmark format {suffix!r} (use .pts or .ljson)")
