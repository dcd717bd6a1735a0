"""The machine Turing test: it must detect a real difference and see none where there is
none."""

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from vsynth.evaluate.discriminate import (
    CLASSIFIERS,
    discriminate,
    fit_classifier,
    window_features,
    windows,
)


def _mouths(n_sentences, seed, n_frames=75):
    """Band-limited random mouth trajectories (n_frames, 3): jittery like tracks."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_sentences):
        x = gaussian_filter1d(rng.standard_normal((n_frames, 3)), 1.0, axis=0) * 3
        out.append(x + 0.3 * rng.standard_normal((n_frames, 3)))
    return out


def test_windows_are_one_second_with_differences():
    x = np.arange(75 * 3, dtype=float).reshape(75, 3)
    w = windows(x, 25.0)
    assert w.shape == (11, 25, 3)  # starts 0, 5, ..., 50
    np.testing.assert_array_equal(w[1, 0], x[5])
    assert window_features(w).shape == (11, (25 + 24 + 23) * 3)
    assert windows(x[:20], 25.0).shape == (0, 25, 3)


def test_smoothed_real_is_told_apart():
    real_tr, real_te = _mouths(30, 1), _mouths(30, 2)
    smooth = [gaussian_filter1d(r, 2.0, axis=0) for r in real_tr]
    smooth_te = [gaussian_filter1d(r, 2.0, axis=0) for r in real_te]
    res = discriminate(real_tr, smooth, real_te, smooth_te)
    # Roughness is a quadratic property of the window: the perceptron sees it; logistic
    # regression, linear in the window, only partly (through the smoothed ends).
    assert res["mlp64"]["accuracy"]["mean"] > 0.8, res["mlp64"]["accuracy"]
    assert res["best"]["classifier"] == "mlp64"
    assert res["best"]["accuracy"]["lo"] > 0.75


def test_real_against_real_is_chance():
    # "synthetic" = other real sentences of the same process: nothing to find
    res = discriminate(_mouths(30, 3), _mouths(30, 4), _mouths(40, 5), _mouths(40, 6))
    for k in CLASSIFIERS:
        acc = res[k]["accuracy"]
        assert 0.38 < acc["mean"] < 0.62, (k, acc)
        assert acc["lo"] < 0.5 + 0.05  # the interval does not claim a difference


def test_classifiers_are_deterministic_and_fixed():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((200, 10))
    y = (X[:, 0] + 0.3 * rng.standard_normal(200) > 0).astype(int)
    for k in CLASSIFIERS:
        a, b = fit_classifier(X, y, k), fit_classifier(X, y, k)
        np.testing.assert_array_equal(a.logit(X), b.logit(X))
        assert (a.predict(X) == y).mean() > 0.85
    with pytest.raises(ValueError):
        fit_classifier(X, y, "svm")
