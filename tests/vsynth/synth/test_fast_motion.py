"""Fast motion: the residual's high band, restored as a seeded process whose amplitude follows
speech."""

import numpy as np
import pytest
from scipy.signal import welch

from vsynth.synth.fast_motion import (
    RAMP_HZ,
    FastMotion,
    fit_fast_motion,
    motion_seed,
    speech_envelope,
)

FPS = 25.0


def _residuals(n=80, frames=75, seed=0):
    """Coloured noise in 3 correlated dimensions: a known process to fit."""
    rng = np.random.default_rng(seed)
    mix = np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.3], [0.2, 0.0, 0.5]])
    out = []
    for _ in range(n):
        w = rng.standard_normal((frames + 2, 3))
        out.append((w[2:] + 0.6 * w[1:-1] + 0.3 * w[:-2]) @ mix)  # a moving average
    return out


def _psd(x):
    f, p = welch(x, FPS, nperseg=50, axis=0)
    return f, p


def test_fast_motion_restores_the_high_band_and_adds_nothing_below_it():
    res = _residuals()
    fm = fit_fast_motion(res, FPS, cutoff_hz=6.0)
    x = fm.sample(20000, seed=1)
    f, got = _psd(x)
    _, want = _psd(np.concatenate(res))
    high, low = f >= 7.0, f <= 6.0 - RAMP_HZ - 0.5
    ratio = got[high].sum(0) / want[high].sum(0)
    assert np.all((ratio > 0.8) & (ratio < 1.2)), ratio
    assert np.all(got[low].sum(0) < 0.02 * got[high].sum(0))
    # The directions' covariance is the residual's (high band): the mixing is kept.
    hp = np.cov(x.T)
    assert hp[0, 1] > 0.2 * np.sqrt(hp[0, 0] * hp[1, 1])


def test_strength_scales_the_amplitude_and_zero_adds_nothing():
    fm = fit_fast_motion(_residuals(), FPS, cutoff_hz=4.0)
    a = fm.sample(500, seed=3)
    np.testing.assert_allclose(fm.with_strength(0.5).sample(500, seed=3), 0.5 * a)
    assert not fm.with_strength(0.0).sample(500, seed=3).any()
    assert fm.sample(1).shape == (1, 3) and fm.sample(0).shape == (0, 3)


def test_the_same_sentence_gets_the_same_fast_motion_and_another_another():
    fm = fit_fast_motion(_residuals(), FPS, cutoff_hz=6.0)
    p = [("sil", 0.0, 0.3), ("B", 0.3, 0.4), ("sil", 0.4, 0.8)]
    q = [("sil", 0.0, 0.3), ("M", 0.3, 0.4), ("sil", 0.4, 0.8)]
    s = motion_seed(p, 20)
    np.testing.assert_array_equal(fm.sample(20, s), fm.sample(20, motion_seed(p, 20)))
    assert s != motion_seed(q, 20) and s != motion_seed(p, 21)
    assert motion_seed(None, 20) == motion_seed(None, 20)


def test_record_round_trips_and_a_bad_one_is_refused():
    fm = fit_fast_motion(_residuals(), FPS, cutoff_hz=6.0).with_strength(0.75)
    header, arrays = fm.to_record()
    back = FastMotion.from_record(header, arrays)
    np.testing.assert_allclose(back.sample(40, 2), fm.sample(40, 2), rtol=1e-5, atol=1e-6)
    for change in ({"fast_motion_psd": -arrays["fast_motion_psd"]},
                   {"fast_motion_basis": arrays["fast_motion_basis"][:, :1, None]},
                   {"fast_motion_psd": arrays["fast_motion_psd"][:1]}):
        with pytest.raises(ValueError):
            FastMotion.from_record(header, {**arrays, **change})
    for bad in ({"strength": -1.0}, {"pause_gain": -0.5}, {"speech_gain": float("nan")}):
        with pytest.raises(ValueError):
            FastMotion.from_record(dict(header, **bad), arrays)
    old = {k: v for k, v in header.items() if k not in ("speech_gain", "pause_gain")}
    assert FastMotion.from_record(old, arrays).pause_gain == 1.0  # a version-3 record
    with pytest.raises(ValueError):
        fit_fast_motion([np.zeros((10, 3))], FPS, 6.0)  # shorter than one segment


def test_the_amplitude_follows_speech_as_the_residual_did():
    """Residuals three times as strong in speech as in pauses: the fitted gains say so,
    and a draw over a speech mask has that contrast; without a mask it is stationary."""
    masks = [np.arange(75) % 50 < 25 for _ in range(80)]
    res = [r * np.where(m, 3.0, 1.0)[:, None] for r, m in zip(_residuals(), masks, strict=True)]
    fm = fit_fast_motion(res, FPS, cutoff_hz=4.0, speech=masks)
    assert 2.5 < fm.speech_gain / fm.pause_gain < 3.5
    assert FastMotion.from_record(*fm.to_record()).speech_gain == pytest.approx(
        fm.speech_gain, rel=1e-6)
    speech = np.arange(20000) % 500 < 250
    inside = speech_envelope(speech, FPS) == 1.0
    outside = speech_envelope(speech, FPS) == 0.0
    x = fm.sample(20000, seed=5, speech=speech)
    ratio = np.sqrt((x[inside] ** 2).mean() / (x[outside] ** 2).mean())
    assert 2.5 < ratio < 3.5
    flat = fm.sample(20000, seed=5)
    assert np.sqrt((flat[inside] ** 2).mean() / (flat[outside] ** 2).mean()) == \
        pytest.approx(1.0, abs=0.1)
    stationary = fit_fast_motion(res, FPS, cutoff_hz=4.0)
    assert stationary.speech_gain == stationary.pause_gain == 1.0


def test_the_envelope_crossfades_between_pause_and_speech():
    speech = np.r_[np.zeros(20, bool), np.ones(20, bool), np.zeros(20, bool)]
    e = speech_envelope(speech, FPS)
    assert e.shape == (60,) and e[0] == 0.0 and e[30] == 1.0 and e[-1] == 0.0
    assert np.all(np.diff(e[:30]) >= 0) and 0.0 < e[19] < 1.0 and 0.0 < e[20] < 1.0
