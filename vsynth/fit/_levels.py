"""What the fitters precompute per model: pyramid levels of the grey appearance model.

A *level* is the model's reference frame scaled by ``2**-octave`` (a smaller mesh, fewer
pixels) holding the grey mean texture, an orthonormal basis of the grey appearance
subspace, and the steepest-descent images of the template with respect to the warp
parameters. The image is sampled from the matching octave of a Gaussian pyramid
(``cv2.pyrDown``), and the template was made by the same pyrDown of the reference texture,
so both sides are blurred alike.

Warp parameters are vertex displacements in reference-frame pixels, ``Δs = B Δp`` with
``B = [Q | S]``: ``Q`` an orthonormal basis of the similarity transforms of the mean shape
about its centroid (Matthews & Baker 2004, section 4.3), ``S`` the first shape components.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import sparse

from vsynth.geometry import ReferenceFrame, remap_points

__all__ = ["Level", "similarity_basis", "GREY_WEIGHTS", "fill_outside"]

#: BGR -> grey weights of cv2.COLOR_BGR2GRAY.
GREY_WEIGHTS = np.array([0.114, 0.587, 0.299], np.float64)


def similarity_basis(mean: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal similarity basis (4, 2n) of a shape (n, 2) about its centroid, and it."""
    c = mean.mean(0)
    d = mean - c
    n = len(mean)
    q1 = d.ravel()
    q2 = np.stack([-d[:, 1], d[:, 0]], 1).ravel()
    norm = np.linalg.norm(q1)
    q3 = np.tile([1.0, 0.0], n) / np.sqrt(n)
    q4 = np.tile([0.0, 1.0], n) / np.sqrt(n)
    return np.stack([q1 / norm, q2 / norm, q3, q4]), c


def fill_outside(img: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Copy of ``img`` (H, W[, C]) with every pixel outside ``mask`` set to its nearest inside."""
    _, labels = cv2.distanceTransformWithLabels(
        (~mask).astype(np.uint8), cv2.DIST_L2, 3, labelType=cv2.DIST_LABEL_PIXEL)
    ys, xs = np.nonzero(mask)
    lookup = np.zeros(labels.max() + 1, np.int64)
    flat = ys * mask.shape[1] + xs
    lookup[labels[ys, xs]] = flat
    src = lookup[labels.ravel()]
    out = img.reshape(mask.size, -1)[src]
    return out.reshape(img.shape)


def _normalise(t: np.ndarray) -> np.ndarray:
    t = t - t.mean()
    s = np.sqrt((t * t).mean())
    return t / s if s > 1e-6 else t


class Level:
    """The model at one pyramid octave (see the module docstring).

    Attributes
    ----------
    octave : int
    frame : ReferenceFrame
        The reference mesh scaled by ``2**-octave``.
    W : scipy.sparse.csr_matrix, (n_pixels, n_points)
        Barycentric weights: pixel source positions are ``W @ landmarks``.
    template : ndarray, (n_pixels,), float32
        Normalised (zero mean, unit RMS) grey mean texture.
    U : ndarray, (n_u, n_pixels), float32
        Orthonormal basis of span{1, template, grey appearance components}.
    SD : ndarray, (n_pixels, n_warp), float32
        Steepest-descent images ``∇T · ∂W/∂p`` (reference-pixel units).
    SD_po : ndarray, (n_pixels, n_warp), float32
        The same with the appearance subspace projected out.
    """

    def __init__(self, model, octave: int, basis: np.ndarray, n_appearance: int,
                 checkerboard: bool = False):
        self.octave = octave
        f = 2.0 ** -octave
        ref = model.frame
        h, w = ref.size
        for _ in range(octave):  # the size cv2.pyrDown gives
            h, w = (h + 1) // 2, (w + 1) // 2
        size = (h, w)
        self.frame = ReferenceFrame(ref.shape * f, ref.triangles, size)
        px = self.frame.pixels
        # A checkerboard keeps every other pixel: half the work, the same extent and edges.
        keep = ((px[:, 0] + px[:, 1]) % 2 == 0) if checkerboard else np.ones(len(px), bool)
        self.W = self.frame.weights.tocsr()[np.flatnonzero(keep)].astype(np.float64)
        self.pixels = px = px[keep]
        self.n_pixels = len(px)
        app = model.appearance
        ch = app.channels
        k = min(n_appearance, app.n_params)
        weights = GREY_WEIGHTS if ch == 3 else np.ones(ch) / ch
        stack = np.concatenate([app.pca.mean[None], app.pca.components[:k]], 0)
        grey = (stack.reshape(k + 1, -1, ch).astype(np.float64) @ weights)  # (k+1, n_ref)
        imgs = [self._to_level(ref, g, octave) for g in grey]
        samples = np.stack([im[px[:, 1], px[:, 0]] for im in imgs])  # (k+1, n_pixels)
        t = _normalise(samples[0])
        self.template = t.astype(np.float32)
        span = np.concatenate([np.ones((1, self.n_pixels)), t[None], samples[1:]], 0)
        q, r = np.linalg.qr(span.T)
        keep = np.abs(np.diag(r)) > 1e-6 * np.abs(r[0, 0])
        self.U = np.ascontiguousarray(q[:, keep].T, np.float32)
        # Gradient of the template image at this level (central differences on a filled image).
        timg = fill_outside(imgs[0], self.frame.mask)
        mu = samples[0].mean()
        timg = (timg - mu) / np.sqrt(((samples[0] - mu) ** 2).mean())
        gx = cv2.Sobel(timg, cv2.CV_64F, 1, 0, ksize=1, scale=0.5)[px[:, 1], px[:, 0]]
        gy = cv2.Sobel(timg, cv2.CV_64F, 0, 1, ksize=1, scale=0.5)[px[:, 1], px[:, 0]]
        # ∂(pixel source position)/∂p in level pixels: W @ (f * B_j reshaped (n, 2)).
        n_pts = len(ref.shape)
        Bx = basis.reshape(-1, n_pts, 2)[:, :, 0].T * f  # (n_points, n_warp)
        By = basis.reshape(-1, n_pts, 2)[:, :, 1].T * f
        dx, dy = self.W @ Bx, self.W @ By
        SD = gx[:, None] * dx + gy[:, None] * dy
        self.SD = np.ascontiguousarray(SD, np.float32)
        U64 = self.U.astype(np.float64)
        SD_po = SD - U64.T @ (U64 @ SD)
        self.SD_po = np.ascontiguousarray(SD_po, np.float32)
        self.H_po = SD_po.T @ SD_po

    @staticmethod
    def _to_level(ref: ReferenceFrame, values: np.ndarray, octave: int) -> np.ndarray:
        img = np.zeros(ref.size, np.float64)
        img[ref.pixels[:, 1], ref.pixels[:, 0]] = values
        img = fill_outside(img, ref.mask)
        for _ in range(octave):
            img = cv2.pyrDown(img)
        return img

    def error(self, t: np.ndarray) -> tuple[float, float]:
        """``(E, s)`` of a raw sample ``t`` (n_pixels,), centred in place.

        ``s`` is its standard deviation, ``E`` the squared norm of the part of the
        normalised sample ``t / s`` outside the appearance subspace (``U`` spans the constant,
        so ``E = (|t|² - |U t|²) / s²`` needs no explicit normalisation or residual image).
        ``E = inf`` for a flat sample.
        """
        t -= t.mean()
        tt = float(t @ t)
        var = tt / self.n_pixels
        if not var > 1e-6:
            return np.inf, 0.0
        c = self.U @ t
        return max(tt - float(c @ c), 0.0) / var, float(np.sqrt(var))

    def sample(self, grey: np.ndarray, points: np.ndarray) -> np.ndarray:
        """Grey values (n_pixels,) float32 of ``grey`` at this level's pixels for ``points``."""
        return remap_points(grey, self.W @ points)


def vertex_triangle_mean(triangles: np.ndarray, shape: np.ndarray) -> sparse.csr_matrix:
    """(n_points, n_triangles) matrix averaging over the triangles at each vertex.

    Weighted by triangle area, so slivers (whose affine maps are ill-conditioned) count for
    little.
    """
    n_points = len(shape)
    p = shape[triangles]
    area = 0.5 * np.abs((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                        - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0]))
    rows = triangles.ravel()
    cols = np.repeat(np.arange(len(triangles)), 3)
    vals = np.repeat(area, 3)
    M = sparse.csr_matrix((vals, (rows, cols)), shape=(n_points, len(triangles)))
    deg = np.asarray(M.sum(1)).ravel()
    deg[deg == 0] = 1
    return sparse.diags(1.0 / deg) @ M
