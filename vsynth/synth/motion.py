"""Non-speech motion from the corpus: head pose, eyes and brows (with their blinks).

Real people move while they talk. :class:`NonSpeechMotion` takes that motion from the
codebook's own takes: each take's head pose relative to its mean pose, and its eye and brow
state relative to its mean, with the blinks the speaker made. Whole takes are stitched end
to end (the next take chosen, among a few drawn at random, for the smallest jump in pose and
for keeping the blink count on the corpus's rate; joins are never inside a blink, and the
remaining jump is blended away over a few frames). :meth:`NonSpeechMotion.apply` puts that
motion onto a synthesised trajectory: the pose becomes the rest pose moved by the take's
relative pose, and the eye/brow part of the shape and appearance parameters is replaced by
the take's, through a weighted least-squares transfer that leaves the mouth and jaw alone.

Blinks are found from the eye opening (:func:`eye_opening`, the eye aspect ratio of the
68-point landmarks) by :func:`detect_blinks`, with a numpy peak finder (:func:`find_dips`)
that gives what ``scipy.signal.find_peaks`` gives for its arguments: importing
``scipy.signal`` alone cost ``vsynth say`` more than half a second.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vsynth.codebook import Codebook
from vsynth.geometry.transform import apply_similarity, compose_similarity, invert_similarity
from vsynth.model import FaceModel

__all__ = ["NonSpeechMotion", "MotionTrack", "eye_opening", "detect_blinks",
           "detect_blinks_in_takes", "find_dips", "head_position", "EYE_POINTS",
           "BROW_POINTS"]

#: iBUG 68-point indices of the eyes (right then left eye, six points each) and brows.
EYE_POINTS = np.arange(36, 48)
BROW_POINTS = np.arange(17, 27)
_MOUTH_JAW = np.r_[4:13, 48:68]  # held still by the eye/brow transfer


def eye_opening(points: np.ndarray) -> np.ndarray:
    """Eye aspect ratio, mean of both eyes, of landmarks (..., 68, 2) -> (...,).

    Lid-to-lid distance over corner-to-corner width (about 0.3 open, under 0.2 closed).
    """
    return _eyes_opening(points[..., EYE_POINTS, :])


def _eyes_opening(eyes: np.ndarray) -> np.ndarray:
    """:func:`eye_opening` of the eye points alone (..., 12, 2): landmarks 36-47."""
    def ear(e):
        h = np.linalg.norm(e[..., 1, :] - e[..., 5, :], axis=-1) + np.linalg.norm(
            e[..., 2, :] - e[..., 4, :], axis=-1)
        return h / (2 * np.linalg.norm(e[..., 0, :] - e[..., 3, :], axis=-1) + 1e-12)
    return 0.5 * (ear(eyes[..., 0:6, :]) + ear(eyes[..., 6:12, :]))


def detect_blinks(opening: np.ndarray, fps: float, depth: float = 0.25,
                  max_s: float = 0.5) -> np.ndarray:
    """Blinks in one take's eye opening (n_frames,).

    A blink is a dip of the opening, relative to the take's open level (its 75th
    percentile), at least ``depth`` deep and at most ``max_s`` wide at half depth.

    Returns
    -------
    blinks : ndarray, shape (n_blinks, 3), int
        ``(start, lowest, end)`` frames; ``end`` exclusive. The span runs from where the
        lids start to close to where they are open again.
    """
    opening = np.asarray(opening)
    return detect_blinks_in_takes(opening, [0, len(opening)], fps, depth, max_s)[0]


def detect_blinks_in_takes(opening: np.ndarray, offsets, fps: float, depth: float = 0.25,
                           max_s: float = 0.5) -> list[np.ndarray]:
    """:func:`detect_blinks` of each take ``opening[offsets[s]:offsets[s + 1]]``, all
    takes at once (a corpus of hundreds of takes in one pass, not one pass a take).

    The takes are laid end to end with a sample higher than any between them, where every
    walk of the peak finder stops as it stops at a lone take's ends: each take's blinks
    are the ones it has alone.
    """
    opening = np.asarray(opening)
    offsets = np.asarray(offsets, np.intp)
    lengths = np.diff(offsets)
    if not len(lengths):
        return []
    # Each take's open level, one percentile call per take length (the same numbers).
    level = np.empty(len(lengths))
    for n in sorted(set(lengths.tolist())):
        which = np.flatnonzero(lengths == n)
        if n == 0:
            level[which] = 1e-9
            continue
        rows = opening[offsets[which][:, None] + np.arange(n)]
        level[which] = np.maximum(np.percentile(rows, 75, axis=1), 1e-9)
    # -opening / level per take, with a wall (+inf) after each take.
    take_of = np.repeat(np.arange(len(lengths)), lengths)
    starts = offsets[:-1] - offsets[0] + np.arange(len(lengths))  # each take's start in x
    x = np.full(len(take_of) + len(lengths), np.inf)
    x[np.arange(len(take_of)) + take_of] = -(
        np.asarray(opening[offsets[0]:offsets[-1]], np.float64) / level[take_of])
    peaks = _local_peaks(x)
    peaks = peaks[np.isfinite(x[peaks])]                      # not the walls
    pk, lo, hi = _prominent_narrow(x, peaks, depth, int(round(fps)) | 1, max_s * fps)
    take = np.searchsorted(starts, pk, side="right") - 1
    first, lowest = np.maximum(lo, pk - int(0.2 * fps)), pk
    stop = np.minimum(hi, pk + int(0.3 * fps)) + 1
    spans = np.stack([first, lowest, stop], 1).astype(np.int64) - starts[take][:, None]
    cut = np.searchsorted(take, np.arange(1, len(lengths)))
    return [b.reshape(-1, 3) for b in np.split(spans, cut)]


def find_dips(x: np.ndarray, prominence: float, wlen: int, max_width: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The peaks of ``x`` at least ``prominence`` prominent within a window of ``wlen``
    samples and at most ``max_width`` wide at half their prominence, with their bases.

    The same peaks and bases as ``scipy.signal.find_peaks(x, prominence=prominence,
    wlen=wlen, width=(None, max_width))`` (tests compare them), in numpy:

    - a peak is a sample (the middle one of a flat top) higher than its neighbours;
    - its bases are the lowest samples on either side, looking no further than ``wlen // 2``
      samples nor past a higher sample (the nearest one of equal lowest values); its
      prominence is its height over the higher base;
    - its width is measured at half its prominence, between the crossings of the signal
      (linearly interpolated) found walking out from the peak, no further than its bases.

    Returns
    -------
    peaks, left_bases, right_bases : ndarray, shape (n_peaks,), int
    """
    x = np.ascontiguousarray(x, np.float64)
    return _prominent_narrow(x, _local_peaks(x), prominence, wlen, max_width)


def _local_peaks(x: np.ndarray) -> np.ndarray:
    """Samples of ``x`` (float64) higher than both neighbours: the middle of a flat top."""
    n = len(x)
    if n < 3:
        return np.zeros(0, np.intp)
    # Runs of equal samples; a run higher than the runs either side is a peak (its middle).
    start = np.flatnonzero(np.r_[True, x[1:] != x[:-1]])
    stop = np.r_[start[1:], n] - 1
    v = x[start]
    top = np.flatnonzero((v[1:-1] > v[:-2]) & (v[1:-1] > v[2:])) + 1
    return (start[top] + stop[top]) // 2


def _prominent_narrow(x: np.ndarray, peaks: np.ndarray, prominence: float, wlen: int,
                      max_width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``peaks`` of ``x`` prominent and narrow enough, and their bases (see
    :func:`find_dips`)."""
    n = len(x)
    none = np.zeros(0, np.intp)
    if not len(peaks):
        return none, none, none
    half = max(int(wlen), 2) // 2
    h = x[peaks]
    steps = np.arange(half + 1)

    def base(direction):
        # Samples walking out from each peak (n_peaks, half + 1), until the signal's end,
        # the window's edge or a higher sample; the lowest of them (first met of equals).
        idx = peaks[:, None] + direction * steps
        inside = (idx >= 0) & (idx < n)
        vals = np.where(inside, x[np.clip(idx, 0, n - 1)], np.inf)
        reach = np.cumprod(inside & (vals <= h[:, None]), axis=1).astype(bool)
        k = np.argmin(np.where(reach, vals, np.inf), axis=1)
        return peaks + direction * k, vals[np.arange(len(peaks)), k]

    left, left_min = base(-1)
    right, right_min = base(1)
    prom = h - np.maximum(left_min, right_min)
    keep = prom >= prominence
    peaks, h, prom, left, right = peaks[keep], h[keep], prom[keep], left[keep], right[keep]
    if not len(peaks):
        return none, none, none
    height = h - prom * 0.5

    def crossing(direction, bound):
        # Walk out from the peak while above ``height`` and short of the base; interpolate.
        idx = peaks[:, None] + direction * steps
        go = (direction * (bound[:, None] - idx) > 0)
        go &= x[np.clip(idx, 0, n - 1)] > height[:, None]
        i = peaks + direction * np.argmin(np.c_[go, np.zeros(len(peaks), bool)], axis=1)
        xi = x[i]
        below = xi < height
        nxt = x[np.clip(i - direction, 0, n - 1)]
        step = np.divide(height - xi, nxt - xi, out=np.zeros(len(i)), where=below)
        return i.astype(np.float64) - direction * step

    width = crossing(1, right) - crossing(-1, left)
    keep = width <= max_width
    return peaks[keep], left[keep], right[keep]


def head_position(model: FaceModel, params: np.ndarray) -> np.ndarray:
    """Image position (n_frames, 2) of the mean shape's centre under each frame's pose."""
    pose = np.asarray(params, np.float64)[:, :4]
    return apply_similarity(pose.T, model.shape.mean.mean(0)[None]).reshape(-1, 2)


@dataclass(frozen=True)
class MotionTrack:
    """Non-speech motion for ``n`` frames, relative to a take's mean.

    Attributes
    ----------
    pose : ndarray, shape (n, 4)
        Similarity in the model frame: the head's pose is ``rest ∘ pose[t]``.
    face : ndarray, shape (n, n_shape + n_appearance)
        Deviation of the shape and appearance parameters from the take's mean (only its
        eye/brow part is used).
    takes : list of (sentence, first, stop)
        The codebook frames the track was stitched from, in order.
    """

    pose: np.ndarray
    face: np.ndarray
    takes: list


def _compose(q2: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """``q2 ∘ q1`` for one similarity ``q2`` (4,) and a row of them ``q1`` (n, 4)."""
    return compose_similarity(q2, q1.T).T


class NonSpeechMotion:
    """Head pose and eye/brow motion drawn from a codebook's real takes.

    Parameters
    ----------
    model : FaceModel
    codebook : Codebook
    blend : int
        Frames over which the jump at a join between takes is blended away.
    candidates : int
        Takes drawn at random for each join; the best continuation is used.
    """

    def __init__(self, model: FaceModel, codebook: Codebook, blend: int = 8,
                 candidates: int = 24):
        self.model, self.codebook = model, codebook
        self.fps = float(codebook.fps)
        self.blend, self.candidates = blend, candidates
        L = model.layout
        self._face = slice(L["shape"].start, L["appearance"].stop)
        P = np.asarray(codebook.params, np.float64)
        # Only the eyes' 12 points of every corpus frame (a sixth of the work of all 68;
        # the same numbers as shape.instance's)
        bs, cols = P[:, L["shape"]], np.r_[2 * EYE_POINTS[0]:2 * EYE_POINTS[-1] + 2]
        pca = model.shape.pca
        eyes = pca.mean[cols] + bs @ pca.components[:bs.shape[1], cols]
        opening = _eyes_opening(eyes.reshape(len(P), -1, 2))
        position = head_position(model, P)
        self.takes, self.blinks, spread = [], [], []
        all_blinks = detect_blinks_in_takes(opening, codebook.offsets, self.fps)
        for s, blinks in enumerate(all_blinks):
            rows = slice(codebook.offsets[s], codebook.offsets[s + 1])
            pose = P[rows, :4]
            rel = _compose(invert_similarity(pose.mean(0)), pose)
            face = P[rows, self._face] - P[rows, self._face].mean(0)
            self.takes.append((rel, face, blinks))
            self.blinks.append(blinks)
            spread.append(_rms_spread(position[rows]))
        n_blinks = sum(len(b) for b in self.blinks)
        #: The corpus's blink rate (per minute) and the RMS spread of the head's image
        #: position within a take (pixels of the training image), median over takes.
        self.blinks_per_min = 60.0 * n_blinks * self.fps / len(P)
        self.head_motion_px = float(np.median(spread))
        # How far each take's head motion is from the typical take's (log ratio): takes
        # where the speaker shifts posture are used less.
        self._atypical = np.abs(np.log(np.maximum(spread, 1e-6) / self.head_motion_px))
        self._K_shape, self._K_app = _eye_transfer(model)

    def _usable(self, s: int) -> tuple[int, int]:
        """First and stop frame of take ``s`` cut so that no blink crosses its ends."""
        n = len(self.takes[s][0])
        first, stop = 0, n
        for a, _, b in self.blinks[s]:
            if a <= first < b:
                first = b
            if a < stop <= b + 1:
                stop = a
        return first, max(stop, first)

    def track(self, n_frames: int, seed: int = 0) -> MotionTrack:
        """Stitch takes into ``n_frames`` of non-speech motion (deterministic per ``seed``)."""
        rng = np.random.default_rng(seed)
        n_takes = len(self.takes)
        poses, faces, used = [], [], []
        have, n_blinks = 0, 0
        radius = float(np.linalg.norm(self.model.shape.mean - self.model.shape.mean.mean(0),
                                      axis=1).mean())
        recent: list[int] = []
        while have < n_frames:
            pool = [s for s in rng.choice(n_takes, min(self.candidates, n_takes),
                                          replace=False) if s not in recent]
            best, best_cost = None, np.inf
            for s in pool:
                first, stop = self._usable(s)
                if stop - first < 2 * self.blend:
                    continue
                rel, face, blinks = self.takes[s]
                take_n = min(stop - first, n_frames - have)
                jump = 0.0
                if poses:
                    d = poses[-1][-1] - rel[first]
                    jump = float(np.hypot(*d[2:]) + radius * np.hypot(*d[:2]))
                count = int(((blinks[:, 1] >= first) & (blinks[:, 1] < first + take_n)).sum())
                want = self.blinks_per_min * (have + take_n) / self.fps / 60.0
                cost = (jump / max(self.head_motion_px, 1e-6) + abs(n_blinks + count - want)
                        + self._atypical[s])
                if cost < best_cost:
                    best, best_cost = (s, first, first + take_n, count), cost
            if best is None:  # every candidate too short: draw again
                continue
            s, first, stop, count = best
            rel, face = self.takes[s][0][first:stop].copy(), self.takes[s][1][first:stop].copy()
            if poses:  # blend the jump away: continuous pose and eyes at the join
                w = _fade(len(rel), self.blend)[:, None]
                rel += w * (poses[-1][-1] - rel[0])
                face += w * (faces[-1][-1] - face[0])
            poses.append(rel)
            faces.append(face)
            used.append((int(s), int(first), int(stop)))
            have += len(rel)
            n_blinks += count
            recent = (recent + [int(s)])[-8:]
        return MotionTrack(np.concatenate(poses)[:n_frames], np.concatenate(faces)[:n_frames],
                           used)

    def apply(self, trajectory: np.ndarray, rest_pose: np.ndarray | None = None,
              seed: int = 0, track: MotionTrack | None = None) -> np.ndarray:
        """A trajectory (n_frames, n_params) with the head, eyes and brows in motion.

        Parameters
        ----------
        trajectory : ndarray, shape (n_frames, n_params)
            Separate layout, e.g. from :meth:`vsynth.synth.Synthesiser.trajectory`.
        rest_pose : ndarray, shape (4,), optional
            The still head's pose (default: the trajectory's first frame's).
        seed : int
            Chooses the takes (see :meth:`track`), unless ``track`` is given.

        Returns
        -------
        ndarray, shape (n_frames, n_params), float32
            Pose moved by the takes' relative pose; eye/brow part of the face parameters
            replaced by the takes' about the trajectory's mean.
        """
        traj = np.asarray(trajectory, np.float64)
        n = len(traj)
        mt = track if track is not None else self.track(n, seed)
        rest = np.asarray(traj[0, :4] if rest_pose is None else rest_pose, np.float64)
        out = traj.copy()
        out[:, :4] = _compose(rest, mt.pose)
        face = traj[:, self._face]
        delta = face.mean(0) + mt.face - face
        ns = self.model.n_shape
        out[:, self._face.start:self._face.start + ns] += delta[:, :ns] @ self._K_shape.T
        out[:, self._face.start + ns:self._face.stop] += delta[:, ns:] @ self._K_app.T
        return out.astype(np.float32)


def _fade(n: int, width: int) -> np.ndarray:
    """Weights (n,) falling smoothly from 1 to 0 over ``width`` frames, then 0."""
    t = np.clip(np.arange(n) / max(width, 1), 0, 1)
    return 1 - t * t * (3 - 2 * t)


def _rms_spread(xy: np.ndarray) -> float:
    """RMS distance (px) of positions (n, 2) from their mean."""
    return float(np.sqrt(((xy - xy.mean(0)) ** 2).sum(1).mean()))


def _eye_transfer(model: FaceModel, hold: float = 1.0, other: float = 0.1
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Matrices taking a parameter change to the change that moves only the eyes and brows.

    For a change ``d`` of the shape (or appearance) parameters, ``K @ d`` is the weighted
    least-squares change whose landmarks (texture) match ``d``'s on the eyes and brows and
    stay where they were elsewhere, the mouth and jaw weighted ``hold``, the rest
    ``other``: ``K = (C W C^T)^-1 C M C^T`` with ``C`` the orthonormal PCA rows. A PCA
    couples the eyes with the rest of the face, so holding the mouth hard costs the blinks:
    at ``hold`` 10 over half the takes' blinks were too shallow to see in GRID s1's output;
    at 1 (and ``other`` 0.1) nine in ten remain and the lips move under 0.1 px.

    Returns
    -------
    K_shape : ndarray, shape (n_shape, n_shape)
    K_app : ndarray, shape (n_appearance, n_appearance)
    """
    n_pts = model.shape.n_points
    eye = np.zeros(n_pts, bool)
    eye[np.r_[EYE_POINTS, BROW_POINTS]] = True
    w = np.where(eye, 1.0, other)
    w[_MOUTH_JAW] = hold
    C = model.shape.pca.components.astype(np.float64)
    K_shape = np.linalg.solve((C * np.repeat(w, 2)) @ C.T,
                              (C * np.repeat(eye, 2).astype(np.float64)) @ C.T)
    # The same in the reference frame's pixels: soft eye/brow regions, a held mouth region.
    f = model.frame
    ref = f.shape

    def region(idx, grow):
        m = np.zeros(f.size, np.uint8)
        for part in idx:
            cv2.fillConvexPoly(m, cv2.convexHull(np.round(ref[part]).astype(np.int32)), 1)
        d = cv2.distanceTransform(1 - m, cv2.DIST_L2, 3)
        soft = np.clip(1 - d / grow, 0, 1)
        return soft[f.pixels[:, 1], f.pixels[:, 0]]

    grow = 0.06 * float(np.ptp(ref[:, 0]))
    eye_px = region([np.r_[36:42, 17:22], np.r_[42:48, 22:27]], grow)
    hold_px = region([np.r_[48:68], np.r_[4:13]], grow)
    wp = np.maximum(np.maximum(eye_px, other), hold * hold_px)
    ch = model.appearance.channels
    Ca = model.appearance.pca.components.astype(np.float32)  # 28791 features: float32 is 3x faster
    K_app = np.linalg.solve(((Ca * np.repeat(wp, ch).astype(np.float32)) @ Ca.T).astype(
        np.float64), ((Ca * np.repeat(eye_px, ch).astype(np.float32)) @ Ca.T).astype(np.float64))
    return K_shape, K_app
