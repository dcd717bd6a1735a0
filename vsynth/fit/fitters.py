"""AAM search: the paper's gradient-descent search and a project-out inverse-compositional one.

Both fitters share one interface, ``fit(image, initial) -> FitResult``, where ``initial`` is
either landmarks ``(n_points, 2)`` or a pose ``(4,)`` (the mean shape at that pose, e.g. from
:class:`vsynth.fit.FaceDetector`). Both search on grey, photometrically normalised textures
in a coarse-to-fine pyramid of the reference frame (see :mod:`vsynth.fit._levels`) with
fewer shape and appearance components than the model may have, and both return parameters
in the model's full separate layout (the converged landmarks and the image texture projected
onto the whole model), so track files do not depend on the fitter's settings.

The residual reported (and compared with the failure threshold) is the RMS, over the
finest-level pixels, of the part of the normalised grey texture that the appearance model
does not explain: 0 for a perfect fit, about 1 for no face at all.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from vsynth.fit._levels import Level, similarity_basis, vertex_triangle_mean
from vsynth.geometry import ImagePyramid, compose_similarity, fit_similarity

__all__ = ["FitResult", "AAMFitter", "CootesGradientDescent", "ProjectOutInverseCompositional",
           "FITTERS", "DEFAULT_THRESHOLD"]

#: Failure threshold used when the model carries no calibrated ``fit_failure_threshold``.
DEFAULT_THRESHOLD = 0.45


@dataclass
class FitResult:
    """The outcome of one fit.

    Attributes
    ----------
    params : ndarray, (n_params,), float32
        The model's full separate layout ``[pose | photometric | bs | ba]``.
    landmarks : ndarray, (n_points, 2), float64
    iterations : int
        Search iterations run, over all pyramid levels.
    residual : float
        RMS unexplained normalised texture at the finest level (0 perfect, ~1 no face).
    converged : bool
        ``residual <= threshold`` and the shape stayed finite and on the image.
    """

    params: np.ndarray
    landmarks: np.ndarray
    iterations: int
    residual: float
    converged: bool


class AAMFitter(ABC):
    """Shared machinery of the AAM searches (not used directly).

    Parameters
    ----------
    model : FaceModel
    n_shape, n_appearance : int
        Components the search uses (capped at the model's).
    octaves : sequence of int
        Pyramid octaves of a full fit, coarse to fine (0 = the model's reference frame).
    iterations : sequence of int
        Iteration budget per octave of a full fit.
    threshold : float, optional
        Failure threshold on the residual; default ``model.extras["fit_failure_threshold"]``
        or :data:`DEFAULT_THRESHOLD`.
    tol : float
        Stop a level when no landmark moves more than this (image pixels per face scale).
    checkerboard : bool
        Use every other pixel (a checkerboard) of the finest level: half the work.
    """

    name = "aam"

    def __init__(self, model, n_shape: int = 15, n_appearance: int = 30,
                 octaves=(2, 1, 0), iterations=(12, 8, 6), threshold: float | None = None,
                 tol: float = 0.02, checkerboard: bool = True):
        if len(octaves) != len(iterations):
            raise ValueError("octaves and iterations must have the same length")
        self.model = model
        self.n_shape = min(int(n_shape), model.n_shape)
        self.n_appearance = min(int(n_appearance), model.n_appearance)
        self.octaves = tuple(int(o) for o in octaves)
        self.iterations = tuple(int(i) for i in iterations)
        self.tol = float(tol)
        if threshold is None:
            threshold = float(np.asarray(model.extras.get("fit_failure_threshold",
                                                           DEFAULT_THRESHOLD)).ravel()[0])
        self.threshold = float(threshold)
        ref = model.frame.shape
        self._n_points = len(ref)
        self._ref = ref
        Q, self._centroid = similarity_basis(ref)
        comps = model.shape.pca.components
        self._S = np.ascontiguousarray(comps[: self.n_shape], np.float64)
        self._sd = np.sqrt(model.shape.pca.variances[: self.n_shape])
        self._mean = model.shape.pca.mean.astype(np.float64)
        self._Q = Q
        self.B = np.concatenate([Q, self._S], 0)  # (n_warp, 2 n_points)
        self.n_warp = len(self.B)
        self._full_S = np.ascontiguousarray(comps, np.float64)
        self.checkerboard = bool(checkerboard)
        self._levels = {o: self._make_level(o) for o in sorted(set(self.octaves) | {0})}
        tri = model.frame.triangles
        self._tri = tri
        r = ref[tri]
        Er = np.stack([r[:, 1] - r[:, 0], r[:, 2] - r[:, 0]], 2)  # (t, 2, 2) columns = edges
        self._Er_inv = np.linalg.pinv(Er)  # pinv: a collapsed triangle gives no inf
        self._vt_mean = vertex_triangle_mean(tri, ref)
        app = model.appearance
        self._app_C = np.ascontiguousarray(app.pca.components, np.float32)
        self._app_mean = app.pca.mean.astype(np.float32)
        self._prepare()

    def level_components(self, octave: int) -> tuple[int, int]:
        """Shape and appearance components searched at an octave: halved per octave.

        Coarse levels have few pixels; fewer modes there keep the search from fitting
        detail it cannot see (as menpofit's multi-scale AAMs do).
        """
        f = 2 ** octave
        return (min(self.n_shape, max(2, -(-self.n_shape // f))),
                min(self.n_appearance, max(4, -(-self.n_appearance // f))))

    def _make_level(self, octave: int) -> Level:
        return Level(self.model, octave, self.B, self.level_components(octave)[1],
                     checkerboard=self.checkerboard and octave == 0)

    # ---- to be provided by the algorithms ------------------------------------------
    def _prepare(self) -> None:  # noqa: B027 - optional hook, most algorithms need none
        """Precompute what the algorithm needs beyond the levels (optional)."""

    @abstractmethod
    def _run_level(self, level: Level, grey: np.ndarray, tf: tuple[float, float], pose, bs,
                   n_iter: int):
        """Search one level; returns ``(pose, bs, iterations, mean squared residual or None)``.

        ``grey`` is the image's pyramid level and ``tf = (a, b)`` its map: landmarks ``L``
        (full-frame pixels) sit at ``a * L + b`` in it."""

    # ---- shape helpers ---------------------------------------------------------------
    def instance(self, bs: np.ndarray) -> np.ndarray:
        """Model-frame shape (n_points, 2) of the search's shape parameters ``bs``."""
        return (self._mean + bs @ self._S).reshape(-1, 2)

    def project_shape(self, points: np.ndarray, bs: np.ndarray | None = None, n_iter: int = 3):
        """``(pose, bs)`` of image landmarks in the search's shape space (bs clipped to 3 sd)."""
        bs = np.zeros(self.n_shape) if bs is None else bs
        lim = 3.0 * self._sd
        for _ in range(n_iter):
            pose = fit_similarity(self.instance(bs), points)
            a, b, tx, ty = pose
            d = a * a + b * b
            x, y = points[:, 0] - tx, points[:, 1] - ty
            local = np.stack([(a * x + b * y) / d, (-b * x + a * y) / d], 1)
            bs = np.clip(self._S @ (local.ravel() - self._mean), -lim, lim)
        pose = fit_similarity(self.instance(bs), points)
        return pose, bs

    def landmarks_of(self, pose: np.ndarray, bs: np.ndarray) -> np.ndarray:
        a, b, tx, ty = pose
        s = self.instance(bs)
        return np.stack([a * s[:, 0] - b * s[:, 1] + tx, b * s[:, 0] + a * s[:, 1] + ty], 1)

    def _pose_update(self, pose: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """``pose ∘ T`` for the similarity ``T`` of displacement ``Q.T @ dq`` (model frame)."""
        norm = np.linalg.norm(self._ref - self._centroid)
        n = self._n_points
        a = 1.0 + dq[0] / norm
        b = dq[1] / norm
        t = np.array([dq[2], dq[3]]) / np.sqrt(n)
        c = self._centroid
        tx = c[0] - (a * c[0] - b * c[1]) + t[0]
        ty = c[1] - (b * c[0] + a * c[1]) + t[1]
        return compose_similarity(pose, np.array([a, b, tx, ty]))

    def _compose_inverse(self, L: np.ndarray, delta: np.ndarray) -> np.ndarray:
        """Landmarks of ``W(p) ∘ W(Δp)^-1``: ``s0 - Δs`` mapped by the current warp."""
        li = L[self._tri]
        El = np.stack([li[:, 1] - li[:, 0], li[:, 2] - li[:, 0]], 2)
        A = (El @ self._Er_inv).reshape(-1, 4)  # ref -> image linear part per triangle
        Av = (self._vt_mean @ A).reshape(-1, 2, 2)
        return L - np.einsum("nij,nj->ni", Av, delta)

    # ---- the search ------------------------------------------------------------------
    def _start(self, initial) -> tuple[np.ndarray, np.ndarray]:
        init = np.asarray(initial, np.float64)
        if init.shape == (4,):
            return init.copy(), np.zeros(self.n_shape)
        if init.shape == (self._n_points, 2):
            last = getattr(self, "_last", None)
            if last is not None and np.array_equal(last[0], init):
                # Our own last result (a warm start): its parameters are known exactly.
                return last[1].copy(), last[2].copy()
            return self.project_shape(init)
        raise ValueError(f"initial must be a pose (4,) or landmarks ({self._n_points}, 2), "
                         f"got {init.shape}")

    def fit(self, image: np.ndarray, initial, octaves=None, iterations=None) -> FitResult:
        """Fit the model to ``image`` from ``initial`` landmarks (n, 2) or pose (4,).

        Parameters
        ----------
        image : ndarray, (H, W, 3) uint8 BGR or (H, W) grey
        initial : ndarray
            Landmarks ``(n_points, 2)`` or a pose ``(a, b, tx, ty)`` of the mean shape.
        octaves, iterations : sequence of int, optional
            Override the pyramid schedule (e.g. a warm-started tracking step uses ``(0,)``).

        Returns
        -------
        FitResult
        """
        octaves = self.octaves if octaves is None else tuple(octaves)
        iterations = self.iterations if iterations is None else tuple(iterations)
        pyr = image if isinstance(image, ImagePyramid) else ImagePyramid(image)
        pose, bs = self._start(initial)
        total = 0
        msr = None
        for octave, n_iter in zip(octaves, iterations, strict=True):
            level = self._levels.get(octave)
            if level is None:
                level = self._levels[octave] = self._make_level(octave)
                self._prepare()
            img_oct = self._image_octave(pose, octave)
            grey, tf = pyr.grey(img_oct)
            pose, bs, it, msr = self._run_level(level, grey, tf, pose, bs, n_iter)
            msr = msr if octave == 0 else None
            total += it
        L = self.landmarks_of(pose, bs)
        return self._finish(pyr, L, total, msr, (pose, bs))

    @staticmethod
    def _image_octave(pose, octave: int) -> int:
        scale = float(np.hypot(pose[0], pose[1]))
        return max(0, octave + int(np.round(np.log2(max(scale, 1e-6)))))

    def residual(self, pyr, L: np.ndarray) -> float:
        """The failure residual of landmarks ``L`` on an image (or its :class:`ImagePyramid`)."""
        pyr = pyr if isinstance(pyr, ImagePyramid) else ImagePyramid(pyr)
        level = self._levels[0]
        pose = fit_similarity(self._ref, L)
        o = self._image_octave(pose, 0)
        grey, (a, b) = pyr.grey(o)
        t = level.sample(grey, a * L + b)
        E, _ = level.error(t)
        return float(np.sqrt(E / level.n_pixels)) if np.isfinite(E) else 1.0

    def _finish(self, pyr, L, iterations, msr=None, shape=None) -> FitResult:
        ok = bool(np.all(np.isfinite(L)))
        if ok:
            # The last level's own error is the residual when that level was the finest.
            res = float(np.sqrt(msr)) if msr is not None else self.residual(pyr, L)
            H, W = pyr.size
            c = L.mean(0)
            on_image = 0 <= c[0] < W and 0 <= c[1] < H
            params = self.full_params(pyr, L, shape)
            if shape is not None:
                self._last = (L.copy(), np.array(shape[0]), np.array(shape[1]))
        else:
            res, on_image = float("inf"), False
            L = np.full((self._n_points, 2), np.nan)
            params = np.full(self.model.n_params, np.nan, np.float32)
        conv = ok and on_image and res <= self.threshold
        return FitResult(params, L, int(iterations), float(res), bool(conv))

    def full_params(self, image, L: np.ndarray, shape=None) -> np.ndarray:
        """The model's full separate-layout parameters (n_params,) of landmarks on an image.

        ``image`` is an image or its :class:`ImagePyramid`. Equivalent to
        ``model.project(image, L)``, computed faster.
        """
        m = self.model
        pose, bs_k = shape if shape is not None else self.project_shape(L, n_iter=2)
        if np.abs(self.landmarks_of(pose, bs_k) - L).max() < 1e-3:
            # Landmarks from the search are an instance of its truncated PDM: the remaining
            # components (orthogonal) are zero, and the projection is exact.
            bs = np.zeros(m.n_shape)
            bs[: self.n_shape] = bs_k
        else:
            S, mean = self._full_S, self._mean
            bs = np.zeros(len(S))
            for _ in range(3):
                pose = fit_similarity((mean + bs @ S).reshape(-1, 2), L)
                a, b, tx, ty = pose
                d = a * a + b * b
                x, y = L[:, 0] - tx, L[:, 1] - ty
                local = np.stack([(a * x + b * y) / d, (-b * x + a * y) / d], 1)
                bs = S @ (local.ravel() - mean)
            pose = fit_similarity((mean + bs @ S).reshape(-1, 2), L)
        pyr = image if isinstance(image, ImagePyramid) else ImagePyramid(image)
        if pyr.channels != m.appearance.channels:
            ba = np.zeros(m.n_appearance, np.float32)
            photo = np.asarray(m.settings.get("mean_photometric", [1.0, 0.0]))
        else:
            tex = m.frame.sample(pyr, L).reshape(-1)
            beta = float(tex.mean())
            tex -= beta
            alpha = float(np.sqrt((tex * tex).mean()))
            alpha = alpha if alpha > 1e-6 else 1.0
            ba = self._app_C @ (tex / alpha - self._app_mean)
            photo = np.array([alpha, beta])
        return m.pack(pose, photo, bs, ba)


class ProjectOutInverseCompositional(AAMFitter):
    """Project-out inverse-compositional AAM search (Matthews & Baker 2004).

    The appearance variation is projected out of the steepest-descent images, so each
    iteration is one warp, one residual and one fixed matrix product: ``Δp = H⁻¹ SDᵀ e``
    with ``H`` and ``SD`` precomputed per pyramid level at construction. The warp update
    ``W(p) ← W(p) ∘ W(Δp)⁻¹`` is applied to the mesh (the reference vertices moved by
    ``-Δs`` are mapped through the current piecewise-affine warp, averaging over the
    triangles at each vertex) and the result is projected back onto the similarity + PDM.
    The appearance is solved after the shape converges (by projection, in
    :meth:`full_params`).
    """

    name = "project-out-ic"
    #: Weight of the Gaussian shape prior (the residual's per-pixel noise variance).
    prior = 0.05

    def _prepare(self) -> None:
        self._R, self._P = {}, {}
        for o, lv in self._levels.items():
            k = 4 + self.level_components(o)[0]
            D = np.zeros((k, k))
            D[4:, 4:] = np.diag(1.0 / self._sd[: k - 4] ** 2)
            SD = lv.SD_po[:, :k].astype(np.float64)
            H = SD.T @ SD + self.prior * D
            H += 1e-6 * np.eye(k) * np.trace(H) / k
            R = np.zeros((self.n_warp, lv.n_pixels), np.float32)
            R[:k] = np.linalg.solve(H, SD.T)
            P = np.zeros((self.n_warp, self.n_shape))
            P[:k, : k - 4] = np.linalg.solve(H, self.prior * D[:, 4:])
            self._R[o], self._P[o] = R, P

    def _run_level(self, level, grey, tf, pose, bs, n_iter):
        R = self._R[level.octave]
        P = self._P[level.octave]
        tol = self.tol * float(np.hypot(pose[0], pose[1]))
        L = self.landmarks_of(pose, bs)
        prev = None  # (E, L, pose, bs, delta) of the last accepted estimate
        it = 0
        # Each pass evaluates the current estimate; n_iter steps need n_iter + 1 passes, and
        # the result is always an evaluated estimate, never an unchecked last step.
        for _ in range(2 * n_iter + 1):
            t = level.sample(grey, tf[0] * L + tf[1])
            E, s = level.error(t)  # squared norm of the projected-out normalised residual
            if prev is not None and not E < prev[0]:
                # The step made things worse: go back and take half of it.
                E0, L0, pose0, bs0, delta0 = prev
                delta0 = 0.5 * delta0
                if np.abs(delta0).max() < tol or it >= n_iter:
                    return pose0, bs0, it, E0 / level.n_pixels
                prev = (E0, L0, pose0, bs0, delta0)
                pose, bs = self.project_shape(self._compose_inverse(L0, delta0), bs0, n_iter=1)
                L = self.landmarks_of(pose, bs)
                it += 1
                continue
            if not np.isfinite(E) or it >= n_iter:
                break
            # R is orthogonal to the appearance subspace (which holds the template T):
            # R @ (t / s - T) == R @ t / s.
            dp = (R @ t) / s + P @ bs
            delta = (dp.astype(np.float64) @ self.B).reshape(-1, 2)
            prev = (E, L, pose, bs, delta)
            pose2, bs2 = self.project_shape(self._compose_inverse(L, delta), bs, n_iter=1)
            L2 = self.landmarks_of(pose2, bs2)
            moved = float(np.abs(L2 - L).max())
            it += 1
            if not np.isfinite(moved):
                break
            L, pose, bs = L2, pose2, bs2
            if moved < tol:
                tol = np.inf  # evaluate this last small step, then stop
        if prev is not None and not E <= prev[0]:
            return prev[2], prev[3], it, prev[0] / level.n_pixels
        return pose, bs, it, (E / level.n_pixels if np.isfinite(E) else None)


class CootesGradientDescent(AAMFitter):
    """The AAM search of Cootes, Edwards & Taylor (1998, 2001), used by the paper.

    The texture residual ``r = g_image(p) - g_model(λ)`` is assumed to change linearly with
    the parameters, ``δ = -R r`` with the regression ``R = (JᵀJ)⁻¹Jᵀ`` precomputed from a
    fixed Jacobian ``J = [∂g/∂(pose, bs), -U]`` per pyramid level (here computed from the
    model's mean texture rather than by numerical differentiation over the training
    images). The pose is updated in the model frame (``T ← T ∘ δT``), the shape parameters
    additively, and each step is damped: ``k = 1, 0.5, 0.25`` are tried in turn and the
    first that lowers the texture error is kept; when none does, the level has converged.
    The error of a candidate is measured with the appearance re-fitted to its sample
    (the sample projected onto the appearance model), so the appearance parameters are
    solved, not carried, and the regression's appearance rows are not needed.
    """

    name = "cootes-gd"
    steps = (1.0, 0.5, 0.25)

    def _prepare(self) -> None:
        self._R = {}
        for o, lv in self._levels.items():
            k = 4 + self.level_components(o)[0]
            J = np.concatenate([lv.SD[:, :k].astype(np.float64),
                                -lv.U.T.astype(np.float64)], 1)
            JTJ = J.T @ J
            JTJ += 1e-6 * np.eye(len(JTJ)) * np.trace(JTJ) / len(JTJ)
            # Only the pose and shape rows are used: the appearance is re-fitted per sample.
            R = np.zeros((self.n_warp, lv.n_pixels), np.float32)
            R[:k] = np.linalg.solve(JTJ, J.T)[:k]
            self._R[o] = R

    def _residual(self, level, grey, tf, pose, bs):
        """The regression's input and the squared error at (pose, bs), the appearance fitted
        to the sample. The regression's rows are orthogonal to the appearance subspace, so
        ``R @ residual == R @ sample / s``: the residual image itself is never formed."""
        L = self.landmarks_of(pose, bs)
        t = level.sample(grey, tf[0] * L + tf[1])
        E, s = level.error(t)
        if not np.isfinite(E):
            return None, np.inf
        t /= s
        return t, E

    def _run_level(self, level, grey, tf, pose, bs, n_iter):
        R = self._R[level.octave]
        nw = self.n_warp
        lim = 3.0 * self._sd
        r, E = self._residual(level, grey, tf, pose, bs)
        if r is None:
            return pose, bs, 0, None
        it = 0
        for it in range(1, n_iter + 1):  # noqa: B007
            d = -(R @ r).astype(np.float64)
            accepted = False
            for k in self.steps:
                p2 = self._pose_update(pose, k * d[:4])
                b2 = np.clip(bs + k * d[4:nw], -lim, lim)
                r2, E2 = self._residual(level, grey, tf, p2, b2)
                if E2 < E:
                    pose, bs, r, E = p2, b2, r2, E2
                    accepted = True
                    break
            if not accepted:
                break
        return pose, bs, it, E / level.n_pixels


#: The fitting algorithms by name.
FITTERS = {cls.name: cls for cls in (ProjectOutInverseCompositional, CootesGradientDescent)}
