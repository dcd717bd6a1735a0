"""The machine Turing test of a corpus evaluation: discriminators trained on validation
synthesis, tested on held-out synthesis, per mode (:mod:`vsynth.evaluate.discriminate`).

For each mode the validation sentences are synthesised by that mode's models as chosen
and trained on the *fit* sentences (so the validation sentences are as unseen as the test
sentences are to the final models), and the held-out sentences by the final models. The
discriminators see mouth parameters (the evaluation's :class:`MouthBasis`) of real and
synthetic tracks of the same sentences; the head pose and photometric values are the real
track's in both, so only the mouth can give a track away.
"""

from __future__ import annotations

import logging

import numpy as np

from vsynth.evaluate.discriminate import discriminate
from vsynth.evaluate.metrics import correlation, mean_ci
from vsynth.evaluate.protocol import Evaluator, Setting, _landmarks
from vsynth.synth.features import speech_frames

__all__ = ["machine_turing_test", "within_take"]

log = logging.getLogger(__name__)


def _mouths(ev: Evaluator, basis_ev: Evaluator, setting: Setting | None) -> list[np.ndarray]:
    """Mouth parameters (n_frames, 3) of ``ev``'s test sentences: real (``setting`` None)
    or synthesised by ``setting``; in ``basis_ev``'s mouth basis."""
    out = []
    for s, excl in ev.tests:
        P = s.params if setting is None else ev.synthetic_track(setting, s, excl)
        out.append(basis_ev.mouth.params(_landmarks(ev.model, P)))
    return out


def machine_turing_test(val_ev: Evaluator, test_ev: Evaluator,
                        modes: dict[str, tuple[Setting, Setting]], fps: float = 25.0) -> dict:
    """Discriminator accuracy per mode.

    Parameters
    ----------
    val_ev : Evaluator
        Fit sentences in its codebook, validation sentences as its tests.
    test_ev : Evaluator
        Training sentences in its codebook, held-out sentences as its tests.
    modes : dict
        Mode name -> ``(validation setting, held-out setting)``: the fit-trained and the
        final model (or the chosen unit-selection setting twice).

    Returns
    -------
    dict
        Mode -> :func:`~vsynth.evaluate.discriminate.discriminate`'s result.
    """
    real_val = _mouths(val_ev, test_ev, None)
    real_test = _mouths(test_ev, test_ev, None)
    out = {}
    for name, (sv, st) in modes.items():
        res = discriminate(real_val, _mouths(val_ev, test_ev, sv), real_test,
                           _mouths(test_ev, test_ev, st), fps)
        for k in ("logistic", "mlp64"):
            res[k].pop("per_sentence")
        out[name] = res
        a = res["best"]["accuracy"]
        log.info("machine Turing test, %s: %s accuracy %.3f [%.3f, %.3f]", name,
                 res["best"]["classifier"], a["mean"], a["lo"], a["hi"])
    return out


def within_take(test_ev: Evaluator, alternative: dict[str, np.ndarray], fps: float = 25.0
                ) -> dict:
    """How well two independent tracks of the same take agree: the within-take bound.

    For every held-out take with a second track, the correlation ``r`` of the two tracks'
    mouth parameters (mean over the three; the second track's mouth points are put in the
    same Procrustes-aligned mouth basis), over the whole sentence and over its speech
    frames. If each track is the true mouth plus its own independent tracking error of
    equal size, the true mouth correlates ``sqrt(r)`` with either track: no prediction,
    however good, can be expected to correlate better with a track. That is the bound (a
    reference, like the cross-take repeatability, but of one take, so nothing of the
    predictor's task, timing, context or warp, enters it). What it can see depends on how
    independent the second track is: another fitter of the same appearance model shares
    the model's own errors (the bound then measures fitting noise only, and comes out
    high); a tracker of its own (dlib's landmarks) shares none, but has larger errors of
    its own, which pull ``sqrt(r)`` below the true bound.

    Parameters
    ----------
    alternative : dict
        Sentence name -> image landmarks (n_frames, n_points, 2) of the second track.

    Returns
    -------
    dict
        ``agreement``, ``bound`` (whole sentences) and ``agreement_speech``,
        ``bound_speech`` (speech frames): ``{mean, lo, hi, n}`` over takes; ``takes``.
    """
    rows = {"agreement": [], "agreement_speech": []}
    for s, _ in test_ev.tests:
        alt = alternative.get(s.name)
        if alt is None:
            continue
        n = min(len(alt), len(s.params))
        a = test_ev.mouth.params(_landmarks(test_ev.model, s.params[:n]))
        b = test_ev.mouth.params(np.asarray(alt, np.float64)[:n])
        mask = speech_frames(s.phones, n, fps)
        rows["agreement"].append(float(np.nanmean(correlation(a, b))))
        rows["agreement_speech"].append(float(np.nanmean(correlation(a[mask], b[mask]))))
    out: dict = {"takes": len(rows["agreement"])}
    for k, v in rows.items():
        out[k] = mean_ci(v)
        out[k.replace("agreement", "bound")] = mean_ci(np.sqrt(np.clip(v, 0, 1)))
    return out
