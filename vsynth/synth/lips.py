"""The lips: the inner-lip opening of landmark frames, and closing them at /p b m/.

A regression from phones to the face averages over examples, so at a bilabial it predicts
lips that nearly close; :func:`close_lips` completes the closure. The opening is linear in
the shape parameters, so one direction in speech-parameter space (the way the face moves
when the lips open, learned from tracks) moves it by a known amount.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vsynth.codebook import frame_times

__all__ = ["INNER_LIPS", "BILABIALS", "lip_gap", "bilabial_spans", "closure_bumps",
           "close_lips", "closure_geometry"]

#: iBUG inner-lip points: the corners (60, 64) and the facing upper / lower pairs.
INNER_LIPS = {"corners": (60, 64), "upper": (61, 62, 63), "lower": (67, 66, 65)}
#: The phones at which the lips close.
BILABIALS = frozenset({"P", "B", "M"})


def lip_gap(landmarks: np.ndarray, lips: dict = INNER_LIPS) -> np.ndarray:
    """Inner-lip opening of each frame (landmark units; negative where the lips overlap).

    The mean of the three upper-to-lower inner-lip distances measured along the mouth's
    vertical, the normal of the line through the inner mouth corners, so head roll does not
    count.

    Parameters
    ----------
    landmarks : ndarray, shape (n_frames, n_points, 2)
        Image (y down) or model-frame points.
    lips : dict
        ``corners`` (2 indices), ``upper`` and ``lower`` (facing triples); iBUG by default.

    Returns
    -------
    gap : ndarray, shape (n_frames,)
    """
    p = np.asarray(landmarks, np.float64)
    a, b = lips["corners"]
    across = p[:, b] - p[:, a]
    across /= np.maximum(np.linalg.norm(across, axis=1, keepdims=True), 1e-9)
    down = np.stack([-across[:, 1], across[:, 0]], 1)
    d = p[:, list(lips["lower"])] - p[:, list(lips["upper"])]
    return (d * down[:, None]).sum(-1).mean(1)


def bilabial_spans(phones: Sequence[tuple[str, float, float]], n_frames: int, fps: float
                   ) -> list[np.ndarray]:
    """Frames of each /p b m/, one frame either side included (a closure can fall between
    frame samples); empty spans are left out."""
    t = frame_times(n_frames, fps)
    out = []
    for label, a, b in phones:
        if label in BILABIALS:
            f = np.nonzero((t >= a - 1.0 / fps) & (t < b + 1.0 / fps))[0]
            if len(f):
                out.append(f)
    return out


def closure_bumps(spans: Sequence[np.ndarray], n_frames: int, taper: int = 2) -> np.ndarray:
    """One smooth window per span (n_spans, n_frames): 1 over the span, falling to 0 over
    ``taper`` frames either side along a raised cosine, so a correction made with it has no
    jump."""
    f = np.arange(n_frames)
    out = np.zeros((len(spans), n_frames))
    for i, s in enumerate(spans):
        d = np.maximum(np.maximum(s[0] - f, f - s[-1]), 0).astype(np.float64)
        out[i] = np.where(d <= taper, 0.5 + 0.5 * np.cos(np.pi * d / (taper + 1)), 0.0)
    return out


def close_lips(speech: np.ndarray, gap: np.ndarray, phones, fps: float,
               direction: np.ndarray, target: float, strength: float) -> np.ndarray:
    """Move the lips towards closure at every /p b m/.

    At each bilabial the smallest opening over its frames is compared with ``target`` (the
    closed-lip opening of the real tracks); a ``strength`` share of the excess is removed
    along ``direction`` under a smooth window (:func:`closure_bumps`). Lips already closed
    further than ``target`` are left alone.

    Parameters
    ----------
    speech : ndarray, shape (n_frames, D)
        Speech parameters (absolute).
    gap : ndarray, shape (n_frames,)
        Their opening (:func:`lip_gap` in the model frame).
    direction : ndarray, shape (D,)
        Change of the speech parameters per unit of opening.
    target : float
    strength : float
        0: no change; 1: every bilabial reaches ``target``.

    Returns
    -------
    speech : ndarray, shape (n_frames, D)
    """
    spans = bilabial_spans(phones, len(speech), fps)
    if strength <= 0 or not spans:
        return speech
    excess = np.array([max(gap[s].min() - target, 0.0) for s in spans])
    bumps = closure_bumps(spans, len(speech))
    # Overlapping windows (adjacent bilabials) share one correction: the larger wins.
    amount = (bumps * excess[:, None]).max(0)
    return speech - strength * amount[:, None] * np.asarray(direction)[None, :]


def closure_geometry(shape_model, sentences, fps: float) -> tuple[np.ndarray, float]:
    """How the face moves when the lips open, and how far closed lips are open.

    Parameters
    ----------
    shape_model : vsynth.model.ShapeModel
        The face model's shape model (iBUG 68 points).
    sentences : sequence of (speech (n_frames, D), phones)
        Tracked sentences: shape parameters in the first ``shape_model.n_params`` columns.
    fps : float

    Returns
    -------
    direction : ndarray, shape (D,)
        Regression of the within-take speech deviations on the within-take opening: the
        expected change of every speech parameter per unit of opening (model frame). Its
        own opening change is 1 (the opening is linear in the shape parameters).
    target : float
        The median, over every /p b m/, of the smallest opening over its frames.
    """
    ns = shape_model.n_params
    num, den, closed = 0.0, 0.0, []
    for speech, phones in sentences:
        sp = np.asarray(speech, np.float64)
        gap = lip_gap(shape_model.instance(sp[:, :ns]))
        g = gap - gap.mean()
        num = num + g @ (sp - sp.mean(0))
        den += float(g @ g)
        closed += [gap[f].min() for f in bilabial_spans(phones, len(sp), fps)]
    direction = np.asarray(num, np.float64) / max(den, 1e-12)
    return direction, float(np.median(closed)) if closed else 0.0
