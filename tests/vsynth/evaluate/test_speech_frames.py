"""Scoring that can fail: speech frames only, and the within-take bound."""

import numpy as np
import pytest

from tests.vsynth.synth_fixtures import eval_sentences
from vsynth.evaluate.machine_test import within_take
from vsynth.evaluate.protocol import SPEECH_METRICS, Evaluator, _landmarks
from vsynth.synth.features import speech_frames

PHONES = [("sil", 0.0, 0.3), ("B", 0.3, 0.4), ("IH", 0.4, 0.6), ("sp", 0.6, 0.7),
          ("N", 0.7, 0.8), ("sil", 0.8, 1.2)]


@pytest.fixture(scope="module")
def sentences(model):
    return eval_sentences(model, 2)


def test_the_speech_mask_excludes_silence_and_pauses():
    mask = speech_frames(PHONES, 30, 25.0)
    t = (np.arange(30) + 0.5) / 25
    np.testing.assert_array_equal(mask, ((t >= 0.3) & (t < 0.6)) | ((t >= 0.7) & (t < 0.8)))
    assert mask.sum() == 11 and not mask[:7].any() and not mask[20:].any()
    assert not speech_frames([("sil", 0.0, 1.0)], 25, 25.0).any()


def test_speech_metrics_see_only_speech_frames(model, sentences):
    ev = Evaluator(model, sentences[2:], sentences[:2], pixel_every=0)
    s = sentences[0]
    real = np.asarray(s.params, np.float64)
    mask = speech_frames(s.phones, len(real), 25.0)
    assert 0 < mask.sum() < len(real)
    rng = np.random.default_rng(0)
    wrong_in_silence = real.copy()
    wrong_in_silence[~mask, 6:] += rng.normal(size=((~mask).sum(), real.shape[1] - 6)) * 3
    m = ev.metrics(real, wrong_in_silence, phones=s.phones)
    for k in SPEECH_METRICS:
        assert f"{k}_speech" in m or "amplitude" in k  # amplitude: 68-point models only
    assert m["corr_shape5_mean_speech"] == pytest.approx(1.0)
    assert m["rms_landmarks_mouth_px_speech"] == pytest.approx(0.0, abs=1e-9)
    assert m["corr_shape5_mean"] < 0.95 and m["rms_landmarks_mouth_px"] > 0
    wrong_in_speech = real.copy()
    wrong_in_speech[mask, 6:] += rng.normal(size=(mask.sum(), real.shape[1] - 6)) * 3
    m = ev.metrics(real, wrong_in_speech, phones=s.phones)
    assert m["corr_shape5_mean_speech"] < 0.9
    assert m["rms_landmarks_mouth_px_speech"] > m["rms_landmarks_mouth_px"]


def test_within_take_bound_is_one_for_the_same_track_and_falls_with_noise(model, sentences):
    ev = Evaluator(model, sentences[2:], sentences[:2], pixel_every=0)
    same = {s.name: _landmarks(model, s.params) for s in sentences[:2]}
    res = within_take(ev, same)
    assert res["takes"] == 2
    assert res["agreement"]["mean"] == pytest.approx(1.0)
    assert res["bound_speech"]["mean"] == pytest.approx(1.0)
    rng = np.random.default_rng(1)
    noisy = {k: v + rng.normal(scale=1.0, size=v.shape) for k, v in same.items()}
    res = within_take(ev, noisy)
    assert res["agreement"]["mean"] < 0.9
    assert res["agreement"]["mean"] < res["bound"]["mean"] < 1.0
    assert within_take(ev, {"elsewhere": same["s00"]})["takes"] == 0
