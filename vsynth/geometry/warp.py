"""Fast piecewise-affine warps between an image and a fixed reference frame.

What is fixed per model is precomputed once: the reference frame's mask pixels, the triangle
each lies in and its barycentric coordinates (a sparse matrix taking the shape's vertices
to every pixel's source position, made when sampling first needs it: drawing does not, and
``vsynth say`` need not import scipy). Per frame only what depends on the shape is
computed, and OpenCV does the pixel work (``cv2.remap``, ``cv2.fillConvexPoly``).

A face far larger than the reference frame is sampled from the octave of its
:class:`~vsynth.geometry.pyramid.ImagePyramid` nearest the reference scale (blurred and
decimated first, so its fine texture does not alias). Both directions interpolate with the
frame's ``interpolation``: bicubic keeps the lips and teeth as sharp as the camera saw them
(bilinear, twice, halves their high-frequency energy); old models keep bilinear.
"""

from __future__ import annotations

import cv2
import numpy as np

from vsynth.geometry.pyramid import ImagePyramid, octave_for_scale

__all__ = ["ReferenceFrame", "remap_points"]

#: Width of the 2-D maps :func:`remap_points` hands OpenCV (its maps must stay below 32767).
_MAP_COLS = 1024


def remap_points(image: np.ndarray, points: np.ndarray,
                 interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Sample ``image`` at sub-pixel ``points`` (edge pixels replicated outside it).

    OpenCV refuses maps with 32767 or more columns, so the points are laid out as rows of
    ``_MAP_COLS``: any number of points works.

    Parameters
    ----------
    image : ndarray, shape (H, W) or (H, W, C)
    points : ndarray, shape (m, 2)
        ``(x, y)`` positions in pixels.
    interpolation : int
        An OpenCV interpolation flag.

    Returns
    -------
    values : ndarray, shape (m,) or (m, C), the image's dtype
    """
    m = len(points)
    rows = max(1, -(-m // _MAP_COLS))
    maps = np.zeros((2, rows * _MAP_COLS), np.float32)
    maps[:, :m] = np.asarray(points, np.float32).T
    maps = maps.reshape(2, rows, _MAP_COLS)
    out = cv2.remap(image, maps[0], maps[1], interpolation, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(rows * _MAP_COLS, *out.shape[2:])[:m]


class ReferenceFrame:
    """The shape-free frame: a reference shape drawn in a small image, and the warps to it.

    Parameters
    ----------
    shape : ndarray, shape (n_points, 2)
        The reference (mean) shape in reference-frame pixels.
    triangles : ndarray, shape (n_triangles, 3), int
    size : (height, width)
    interpolation : int
        OpenCV interpolation of both warps (``cv2.INTER_LINEAR`` or ``cv2.INTER_CUBIC``).

    Attributes
    ----------
    pixels : ndarray, shape (n_pixels, 2), int32
        ``(x, y)`` of the mask pixels, row-major order.
    mask : ndarray, shape (height, width), bool
    """

    def __init__(self, shape: np.ndarray, triangles: np.ndarray, size: tuple[int, int],
                 interpolation: int = cv2.INTER_LINEAR):
        self.shape = np.asarray(shape, np.float64)
        self.interpolation = int(interpolation)
        self.triangles = np.asarray(triangles, np.int32)
        self.size = (int(size[0]), int(size[1]))
        h, w = self.size
        ids = _triangle_ids(self.shape, self.triangles, (0, 0, w, h))
        ys, xs = np.nonzero(ids >= 0)
        self.mask = ids >= 0
        self.pixels = np.stack([xs, ys], 1).astype(np.int32)
        t = ids[ys, xs]
        bary = _barycentric(self.shape[self.triangles[t]], self.pixels.astype(np.float64))
        m, n = len(xs), len(self.shape)
        rows = np.repeat(np.arange(m), 3)
        cols = self.triangles[t].ravel()
        # (n_pixels, n_points): pixel source position = W @ shape (see `weights`).
        self._coo = (bary.ravel(), (rows, cols), (m, n))
        self._W = None
        # For a ring of pixels outside the mask, the nearest mask pixel: rendering pads the
        # texture with it so bilinear lookups at the outline never blend in black.
        dist, labels = cv2.distanceTransformWithLabels(
            (~self.mask).astype(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL)
        lab_of_mask = labels[ys, xs]
        lookup = np.zeros(labels.max() + 1, np.int64)
        lookup[lab_of_mask] = np.arange(m)
        ring = (dist > 0) & (dist <= 3)
        # Each reference-frame pixel's texture row: its own inside the mask, the nearest
        # mask pixel's on the ring, and row n_pixels (zeros) elsewhere; a texture image is
        # one gather through it.
        self._source = np.full(h * w, m, np.intp)
        self._source[ys * w + xs] = np.arange(m)
        self._source[np.flatnonzero(ring.ravel())] = lookup[labels[ring]]
        c = self.shape - self.shape.mean(0)
        self._radius = float(np.sqrt((c * c).sum(1).mean()))

    @property
    def n_pixels(self) -> int:
        return len(self.pixels)

    @property
    def weights(self):
        """Sparse (n_pixels, n_points) barycentric matrix: pixel sources are ``W @ shape``."""
        if self._W is None:
            # here: drawing never needs it, and scipy costs `vsynth say` ~0.4 s to import
            from scipy import sparse

            values, where, shape = self._coo
            self._W = sparse.csr_matrix((values, where), shape=shape)
        return self._W

    def scale_of(self, shape: np.ndarray) -> float:
        """How many times larger than the reference shape ``shape`` (n_points, 2) is drawn."""
        c = np.asarray(shape, np.float64)
        c = c - c.mean(0)
        return float(np.sqrt((c * c).sum(1).mean())) / self._radius

    def sample(self, image, shape: np.ndarray) -> np.ndarray:
        """Sample ``image`` into the reference frame (image -> shape-free texture).

        Parameters
        ----------
        image : ndarray, shape (H, W) or (H, W, C), or ImagePyramid
            A pyramid (or a plain image, made into one) is sampled at the octave nearest
            the reference scale.
        shape : ndarray, shape (n_points, 2)
            The face's landmarks in full-frame pixels.

        Returns
        -------
        texture : ndarray, shape (n_pixels, C), float32 (C = 1 for a grey image)
        """
        shape = np.asarray(shape, np.float64)
        pyr = image if isinstance(image, ImagePyramid) else ImagePyramid(image)
        octave = octave_for_scale(self.scale_of(shape))
        level, (a, b) = pyr.colour(octave) if pyr.channels > 1 else pyr.grey(octave)
        src = self.weights @ (a * shape + b)
        return remap_points(level, src, self.interpolation).reshape(
            self.n_pixels, -1).astype(np.float32)

    def texture_image(self, texture: np.ndarray) -> np.ndarray:
        """Scatter a texture (n_pixels, C) into a (height, width, C) image, padded at the edge."""
        padded = np.zeros((self.n_pixels + 1, texture.shape[1]), np.float32)
        padded[:-1] = texture
        return self._texture_image(padded)

    def _texture_image(self, padded: np.ndarray) -> np.ndarray:
        """:meth:`texture_image` of a float32 texture (n_pixels + 1, C) whose last row is 0."""
        return np.take(padded, self._source, axis=0).reshape(*self.size, padded.shape[1])

    def render(self, texture: np.ndarray, shape: np.ndarray, out: np.ndarray,
               alpha: np.ndarray | None = None) -> np.ndarray:
        """Warp a shape-free texture onto ``out`` at ``shape`` (reference -> image), in place.

        Parameters
        ----------
        texture : ndarray, shape (n_pixels, C)
        shape : ndarray, shape (n_points, 2)
            Where the face goes in ``out``.
        out : ndarray, shape (H, W, C), uint8
            Background; overwritten inside the face.
        alpha : ndarray, shape (n_pixels,), optional
            Per-reference-pixel opacity in [0, 1] (feathered edges, mouth-only compositing).

        Returns
        -------
        out : the same array.
        """
        H, W = out.shape[:2]
        shape = np.asarray(shape, np.float64)
        x0, y0 = np.floor(shape.min(0)).astype(int)
        x1, y1 = np.ceil(shape.max(0)).astype(int) + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
        if x1 <= x0 or y1 <= y0:
            return out
        ids = _triangle_ids(shape, self.triangles, (x0, y0, x1, y1))
        # Per-triangle image -> reference affines; row -1 (outside) maps far off the frame.
        A = np.vstack([_affines(shape[self.triangles], self.shape[self.triangles]),
                       np.array([[0, 0, -10, 0, 0, -10]], np.float32)])
        a = np.take(A, ids, axis=0)  # (h, w, 6); take: several times faster than A[ids]
        fx = np.arange(x0, x1, dtype=np.float32)[None, :]
        fy = np.arange(y0, y1, dtype=np.float32)[:, None]
        mx = a[..., 0] * fx + a[..., 1] * fy + a[..., 2]
        my = a[..., 3] * fx + a[..., 4] * fy + a[..., 5]
        c = out.shape[2] if out.ndim == 3 else 1
        # The clipped texture and the opacity as one float32 image (C + 1 channels).
        padded = np.zeros((self.n_pixels + 1, c + 1), np.float32)
        np.clip(texture, 0, 255, out=padded[:-1, :c], casting="unsafe")
        padded[:-1, c] = 1.0 if alpha is None else alpha
        tex = self._texture_image(padded)
        warped = cv2.remap(tex, mx, my, self.interpolation, borderMode=cv2.BORDER_CONSTANT)
        if self.interpolation != cv2.INTER_LINEAR:   # bicubic overshoots at edges
            np.clip(warped, 0.0, 255.0, out=warped)
            np.clip(warped[..., c], 0.0, 1.0, out=warped[..., c])
        k = warped[..., c]
        roi = out[y0:y1, x0:x1]
        face = (warped[..., :c] if c > 1 else warped[..., 0]) + 0.5
        face = face.astype(np.uint8)
        blended = cv2.blendLinear(face, roi, k, 1.0 - k)
        roi[...] = blended.reshape(roi.shape)
        return out

    def coverage(self, shape: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        """Boolean (H, W) mask of the pixels ``render`` would draw at ``shape``."""
        H, W = size
        return _triangle_ids(np.asarray(shape, np.float64), self.triangles, (0, 0, W, H)) >= 0


_SHIFT = 4  # sub-pixel bits for cv2.fillConvexPoly


def _triangle_ids(shape, triangles, box) -> np.ndarray:
    """Per-pixel triangle index over ``box = (x0, y0, x1, y1)``, -1 outside every triangle."""
    x0, y0, x1, y1 = box
    ids = np.full((y1 - y0, x1 - x0), -1, np.int32)
    corners = np.round((shape - (x0, y0)) * (1 << _SHIFT)).astype(np.int32)[triangles]
    for t, tri in enumerate(corners):
        cv2.fillConvexPoly(ids, tri, t, lineType=cv2.LINE_8, shift=_SHIFT)
    return ids


def _barycentric(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (m, 3) of points p (m, 2) in triangles tri (m, 3, 2)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, c - a, p - a
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    den = np.where(np.abs(den) < 1e-12, 1e-12, den)
    l1 = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
    l2 = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
    return np.stack([1 - l1 - l2, l1, l2], 1)


def _affines(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Affine maps (t, 6) taking triangles src (t, 3, 2) onto dst (t, 3, 2), row-major 2x3."""
    t = len(src)
    S = np.concatenate([src, np.ones((t, 3, 1))], 2)  # (t, 3, 3)
    det = np.linalg.det(S)
    S[np.abs(det) < 1e-9] += np.eye(3) * 1e-6  # collapsed triangle: any finite map will do
    M = np.linalg.solve(S, dst)  # (t, 3, 2): [x y 1] @ M = dst
    return np.ascontiguousarray(M.transpose(0, 2, 1).reshape(t, 6)).astype(np.float32)
