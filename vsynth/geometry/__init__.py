"""Landmarks (one convention), similarity transforms, Procrustes, triangulation, warps.

Landmarks are ``(n_points, 2)`` float64 arrays of ``(x, y)`` pixels, 0-based.
"""

from vsynth.geometry.landmarks import (
    IBUG68,
    OUTER_EYE_CORNERS,
    inter_ocular,
    read_landmarks,
    read_ljson,
    read_pts,
    write_ljson,
    write_pts,
)
from vsynth.geometry.pyramid import ImagePyramid, octave_for_scale
from vsynth.geometry.transform import (
    IDENTITY,
    apply_similarity,
    compose_similarity,
    fit_similarity,
    generalised_procrustes,
    invert_similarity,
    similarity_matrix,
)
from vsynth.geometry.triangulation import triangulate
from vsynth.geometry.warp import ReferenceFrame, remap_points

__all__ = [
    "IBUG68", "OUTER_EYE_CORNERS", "inter_ocular", "read_landmarks", "read_ljson", "read_pts",
    "write_ljson", "write_pts", "IDENTITY", "apply_similarity", "compose_similarity",
    "fit_similarity", "generalised_procrustes", "invert_similarity", "similarity_matrix",
    "triangulate", "ReferenceFrame", "remap_points", "ImagePyramid", "octave_for_scale",
]
