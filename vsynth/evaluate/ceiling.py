"""How repeatable is the real mouth? Another take of the same words, warped onto this one.

A phone-driven synthesiser can at best predict what every take of the same words in the
same context has in common. This diagnostic measures that directly. For each test
sentence, each word with its neighbours (three words; two at a sentence edge) is a *span*;
every training sentence that says the same words with the same phones is *another take* of
it. The other take's mouth parameters, warped phone by phone onto this take's timing, are
correlated with this take's over the span's frames (``take``). Each synthetic track is
scored over the same spans the same way. If takes were one common trajectory plus
independent variation of equal size, the common trajectory, the best any prediction from
the phones can do, would correlate about ``sqrt(take)`` with a take (``ceiling``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from vsynth.codebook import frame_times

__all__ = ["spans", "warp_onto", "repeatability"]


def spans(words, phones) -> list[tuple[tuple[str, ...], float, float, list]]:
    """Three-word spans (two at the edges) of a sentence: ``(words, start, end, phones)``.

    ``words`` and ``phones`` are (label, start_s, end_s) sequences; pauses are not words.
    """
    ws = [w for w in words if w[0] not in ("sil", "sp")]
    out = []
    for i in range(len(ws)):
        part = ws[max(i - 1, 0):i + 2]
        a, b = part[0][1], part[-1][2]
        ph = [p for p in phones if p[1] >= a - 1e-6 and p[2] <= b + 1e-6]
        out.append((tuple(w[0] for w in part), a, b, ph))
    return out


def warp_onto(target_phones, source_phones, times: np.ndarray) -> np.ndarray:
    """Map times inside ``target_phones`` to the same relative place in the corresponding
    ``source_phones`` (the same phone sequence), phone by phone."""
    starts = np.array([p[1] for p in target_phones])
    k = np.clip(np.searchsorted(starts, times, side="right") - 1, 0, len(starts) - 1)
    a = np.array([p[1] for p in target_phones])[k]
    b = np.array([p[2] for p in target_phones])[k]
    u = np.clip((times - a) / np.maximum(b - a, 1e-6), 0, 1)
    sa = np.array([p[1] for p in source_phones])[k]
    sb = np.array([p[2] for p in source_phones])[k]
    return sa + u * (sb - sa)


def _corr(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a - a.mean(0)
    b = b - b.mean(0)
    den = np.sqrt((a * a).sum(0) * (b * b).sum(0))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 1e-12, (a * b).sum(0) / den, np.nan)


def repeatability(train: Sequence, test: Sequence, mouth: dict, synthetic: dict,
                  fps: float = 25.0, min_frames: int = 8) -> dict:
    """Take-to-take correlation of the mouth parameters, and each synthetic track's, over
    the same spans.

    Parameters
    ----------
    train, test : sequences of EvalSentence
        With ``words`` (their word tiers).
    mouth : dict of str to ndarray, shape (n_frames, k)
        Real mouth parameters of every train and test sentence, by name.
    synthetic : dict of str to dict of str to ndarray, shape (n_frames, k)
        Label -> test sentence name -> synthetic mouth parameters.
    min_frames : int
        Spans shorter than this are skipped.

    Returns
    -------
    dict
        ``pairs`` (span, other take) compared, ``take`` (k,) mean take-to-take r,
        ``ceiling`` (k,) its square root, and for each synthetic label the mean r (k,) over
        the same pairs; ``*_mean`` the means over the k parameters.
    """
    index: dict = {}
    for s in train:
        for key, _, _, ph in spans(s.words, s.phones):
            index.setdefault(key, []).append((s.name, ph))
    take, syn = [], {lab: [] for lab in synthetic}
    for s in test:
        t = frame_times(len(mouth[s.name]), fps)
        for key, a, b, ph in spans(s.words, s.phones):
            f = np.nonzero((t >= a) & (t < b))[0]
            if len(f) < min_frames:
                continue
            labels = [p[0] for p in ph]
            for name, oph in index.get(key, []):
                if [p[0] for p in oph] != labels:
                    continue
                other = mouth[name]
                tb = warp_onto(ph, oph, t[f])
                ot = frame_times(len(other), fps)
                warped = np.stack([np.interp(tb, ot, other[:, j])
                                   for j in range(other.shape[1])], 1)
                take.append(_corr(mouth[s.name][f], warped))
                for lab, tracks in synthetic.items():
                    syn[lab].append(_corr(mouth[s.name][f], tracks[s.name][f]))
    out = {"pairs": len(take)}
    if not take:
        return out
    r = np.nanmean(np.array(take), 0)
    out.update(take=r.tolist(), take_mean=float(np.mean(r)),
               ceiling=np.sqrt(np.clip(r, 0, 1)).tolist(),
               ceiling_mean=float(np.mean(np.sqrt(np.clip(r, 0, 1)))))
    for lab, v in syn.items():
        m = np.nanmean(np.array(v), 0)
        out[lab] = m.tolist()
        out[f"{lab}_mean"] = float(np.mean(m))
    return out
