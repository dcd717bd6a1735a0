"""A fixed triangulation of the mean shape."""

from __future__ import annotations

import numpy as np

__all__ = ["triangulate"]


def triangulate(shape: np.ndarray, min_angle_deg: float = 0.0) -> np.ndarray:
    """Delaunay triangulation of a shape's points.

    Every triangle inside the convex hull is kept, including those spanning the inner mouth,
    so the texture between the lips is modelled and the mouth can open.

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
    min_angle_deg : float
        Drop triangles whose smallest angle is below this (hull slivers); 0 keeps all.

    Returns
    -------
    triangles : ndarray, shape (n_triangles, 3), int32
        Vertex indices, counter-clockwise in ``(x, y)`` with y down.
    """
    # here: only building a model triangulates, and scipy.spatial costs ~0.5 s to import
    from scipy.spatial import Delaunay

    tri = Delaunay(shape).simplices.astype(np.int32)
    p = shape[tri]
    cross = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
             - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0]))
    tri[cross < 0] = tri[cross < 0][:, [0, 2, 1]]
    if min_angle_deg > 0:
        tri = tri[_min_angles(shape[tri]) >= np.deg2rad(min_angle_deg)]
    return tri


def _min_angles(p: np.ndarray) -> np.ndarray:
    angles = []
    for i in range(3):
        u = p[:, (i + 1) % 3] - p[:, i]
        v = p[:, (i + 2) % 3] - p[:, i]
        cos = (u * v).sum(1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
        angles.append(np.arccos(np.clip(cos, -1, 1)))
    return np.min(angles, axis=0)
