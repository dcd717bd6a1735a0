"""Per-frame features of a timed phone sequence, for the learned synthesis mode.

After Taylor et al., "A deep learning approach for generalized speech animation" (SIGGRAPH
2017): every frame is described by the phones around it, so a regression can learn
coarticulation from data. Three groups of columns, each optional (:class:`FeatureSpec`):

- *frame window*: the phone (one-hot over :data:`~vsynth.speech.PHONES`) and viseme class
  (one-hot over :data:`~vsynth.speech.VISEME_CLASSES`) at each frame ``f + j``,
  ``j = -W .. W`` (Taylor's input window); frames beyond the sentence count as silence;
- *phone context*: for the frame's phone and ``R`` phones either side, the viseme class,
  the log duration, the log of that duration over the phone's typical one (a stress and
  emphasis cue the timings carry), and the signed time from the frame to the phone's
  centre, as a few Gaussian bumps, so a linear model can place each neighbour's influence;
- *position*: where the frame lies in its phone (fraction, time since the start and to
  the end), and whether the phone is a pause;
- *pause edges*: in a pause, Gaussian bumps of the time to the next speech onset and since
  the last speech offset (up to a second): the mouth opens for breath before speaking and
  settles after it, on a time course longer than any phone window.

Everything is a plain function of ``(phones, n_frames, fps)``: the same features are built
for training sentences (forced-aligned timings) and for synthesis (predicted timings).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from vsynth.codebook import frame_times
from vsynth.errors import SpeechError
from vsynth.speech import PHONES, SILENCES, VISEME_CLASSES, VISEMES

__all__ = ["FeatureSpec", "frame_phones", "phone_features", "phone_ids", "speech_frames",
           "VISEME_OF", "N_PHONES", "N_VISEMES"]

N_PHONES = len(PHONES)
_VISEME_NAMES = list(VISEME_CLASSES)
N_VISEMES = len(_VISEME_NAMES)
#: Index into the viseme classes of each phone of :data:`~vsynth.speech.PHONES`.
VISEME_OF = np.array([_VISEME_NAMES.index(VISEMES[p]) for p in PHONES])
_SILENT = np.array([p in ("sil", "sp") for p in PHONES])
_SIL = PHONES.index("sil")
_INDEX = {p: i for i, p in enumerate(PHONES)}
#: Centres (s) and width of the Gaussian bumps of the time to a context phone's centre.
_BUMPS = np.array([-0.12, -0.06, 0.0, 0.06, 0.12])
_BUMP_WIDTH = 0.05
#: Centres (s) and width of the bumps of the time to / since speech within a pause.
_EDGE_BUMPS = np.array([0.04, 0.12, 0.2, 0.3, 0.45, 0.65, 0.9])
_EDGE_WIDTH = 0.08


@dataclass(frozen=True)
class FeatureSpec:
    """Which features, over which windows.

    Attributes
    ----------
    frame_window : int
        W: phone and viseme one-hots at frames ``f - W .. f + W`` (0: only the frame's own).
    frame_step : int
        Stride of the frame window (1: every frame).
    phone_context : int
        R: phone-level context of the frame's phone and R phones either side (-1: none).
    identity_context : int
        Phone identity (not only the viseme class) for context phones within this many
        phones of the frame's own.
    pause_edges : bool
        The pause-edge bumps.
    """

    frame_window: int = 5
    frame_step: int = 1
    phone_context: int = 2
    identity_context: int = 1
    pause_edges: bool = True

    def to_dict(self) -> dict:
        return asdict(self)


def frame_phones(phones: Sequence[tuple[str, float, float]], n_frames: int, fps: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The phone each frame's sample time falls in, and the fraction of it elapsed.

    Returns
    -------
    index : ndarray, shape (n_frames,), int
        Index into ``phones``; frames past the last phone get the last one.
    position : ndarray, shape (n_frames,)
        ``(t - start) / (end - start)``, clipped to [0, 1].
    """
    t = frame_times(n_frames, fps)
    ends = np.array([b for _, _, b in phones])
    starts = np.array([a for _, a, _ in phones])
    k = np.minimum(np.searchsorted(ends, t, side="right"), len(phones) - 1)
    dur = np.maximum(ends[k] - starts[k], 1e-6)
    return k, np.clip((t - starts[k]) / dur, 0.0, 1.0)


def speech_frames(phones, n_frames: int, fps: float) -> np.ndarray:
    """Which frames are speech: their sample time falls inside a phone that is not a
    pause (``sil``, ``sp``).

    Half of a GRID clip is silence: every metric is also taken over these frames only
    (a whole-sentence one partly rewards telling speech from silence), and the fast
    motion is louder in them than in pauses.

    Parameters
    ----------
    phones : sequence of (label, start_s, end_s)
    n_frames : int
    fps : float

    Returns
    -------
    mask : ndarray, shape (n_frames,), bool
    """
    t = frame_times(n_frames, fps)
    mask = np.zeros(n_frames, bool)
    for label, a, b in phones:
        if label not in SILENCES:
            mask |= (t >= a) & (t < b)
    return mask


def phone_ids(phones: Sequence[tuple[str, float, float]]) -> np.ndarray:
    """Indices into :data:`~vsynth.speech.PHONES` of timed phones (SpeechError for a label
    not in the phone set)."""
    try:
        return np.array([_INDEX[p] for p, _, _ in phones], np.int64)
    except KeyError as e:
        raise SpeechError(f"phone {e.args[0]!r} is not in the phone set") from None


def phone_features(phones: Sequence[tuple[str, float, float]], n_frames: int, fps: float,
                   spec: FeatureSpec = FeatureSpec(), phone_map: np.ndarray | None = None,
                   typical: np.ndarray | None = None) -> np.ndarray:
    """The feature matrix of a timed phone sequence.

    Parameters
    ----------
    phones : sequence of (label, start_s, end_s)
        Contiguous phones of :data:`~vsynth.speech.PHONES`.
    n_frames : int
    fps : float
    spec : FeatureSpec
    phone_map : ndarray, shape (N_PHONES,), int, optional
        Stand-in phone for each phone (a codebook's ``phone_map``: phones never seen in
        training borrow a similar phone's identity column).
    typical : ndarray, shape (N_PHONES,), optional
        Typical (training) duration of each phone, s; default 0.08 s for all.

    Returns
    -------
    X : ndarray, shape (n_frames, n_features), float32
    """
    ids = phone_ids(phones)
    if phone_map is not None:
        ids = np.asarray(phone_map)[ids]
    starts = np.array([a for _, a, _ in phones], np.float64)
    ends = np.array([b for _, _, b in phones], np.float64)
    dur = np.maximum(ends - starts, 1e-3)
    typ = np.full(N_PHONES, 0.08) if typical is None else np.asarray(typical, np.float64)
    k, u = frame_phones(phones, n_frames, fps)
    t = frame_times(n_frames, fps)
    cols = []
    # Frame window: phone and viseme one-hots of the frames around each frame.
    W, step = spec.frame_window, max(1, spec.frame_step)
    eye_p, eye_v = np.eye(N_PHONES, dtype=np.float32), np.eye(N_VISEMES, dtype=np.float32)
    for j in range(-W, W + 1, step):
        f = np.arange(n_frames) + j
        inside = (f >= 0) & (f < n_frames)
        pid = np.where(inside, ids[k[np.clip(f, 0, n_frames - 1)]], _SIL)
        cols += [eye_p[pid], eye_v[VISEME_OF[pid]]]
    # Phone context: the frame's phone and R neighbours either side.
    R = spec.phone_context
    centres = (starts + ends) / 2
    for r in range(-R, R + 1):
        q = k + r
        inside = (q >= 0) & (q < len(phones))
        qc = np.clip(q, 0, len(phones) - 1)
        pid = np.where(inside, ids[qc], _SIL)
        d = np.where(inside, t - centres[qc], -np.sign(r) * 0.3)
        logd = np.where(inside, np.log(dur[qc]), np.log(0.3))
        rel = np.where(inside, np.log(dur[qc] / typ[pid]), 0.0)
        cols.append(eye_v[VISEME_OF[pid]])
        if abs(r) <= spec.identity_context:
            cols.append(eye_p[pid])
        bumps = np.exp(-0.5 * ((d[:, None] - _BUMPS[None]) / _BUMP_WIDTH) ** 2)
        cols += [np.stack([logd - np.log(0.08), rel], 1), bumps]
    # Position in the frame's own phone.
    silent = _SILENT[ids[k]]
    cols.append(np.stack([u, u * u, np.minimum(t - starts[k], 0.3) / 0.3,
                          np.minimum(ends[k] - t, 0.3) / 0.3, silent * 1.0], 1))
    if spec.pause_edges:
        cols += _pause_edges(ids, starts, ends, t, k, silent)
    return np.concatenate([np.asarray(c, np.float32) for c in cols], 1)


def _pause_edges(ids, starts, ends, t, k, silent) -> list[np.ndarray]:
    """Bumps of the time to the next speech onset and since the last speech offset, for
    frames in pauses (zero elsewhere and where there is no speech on that side)."""
    speech = ~_SILENT[ids]
    onsets = np.where(speech, starts, np.inf)  # next onset: the first speech phone after k
    offsets = np.where(speech, ends, -np.inf)
    nxt = np.minimum.accumulate(onsets[::-1])[::-1]
    prv = np.maximum.accumulate(offsets)
    to_on = nxt[k] - t
    since = t - prv[k]
    out = []
    for d in (to_on, since):
        ok = silent & np.isfinite(d)
        b = np.exp(-0.5 * ((np.where(ok, d, 1e3)[:, None] - _EDGE_BUMPS[None]) / _EDGE_WIDTH)
                   ** 2)
        out.append(b * ok[:, None])
    return out
