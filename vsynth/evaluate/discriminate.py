"""A Turing test a machine can run: can a fixed classifier tell real mouths from synthetic?

Every sentence's mouth parameters (n_frames, k) are cut into 1 s windows (:func:`windows`);
each window is described by its values and its first and second differences, flattened.
Two classifiers, fixed here so the test cannot be weakened by choosing a feeble one:

- logistic regression (L2 penalty :data:`PENALTY`),
- a one-hidden-layer perceptron of :data:`HIDDEN` tanh units (the same penalty),

both on features standardised on the training windows, both fitted by L-BFGS to the mean
cross-entropy from a seeded start (deterministic). They are trained on *validation*
sentences (real windows against the windows of a mode's synthesis of the same sentences)
and tested on *held-out* sentences. The accuracy is taken per test sentence (its real and
synthetic windows, equally many) and reported as the mean over sentences with a 95 % t
interval (:func:`~vsynth.evaluate.metrics.mean_ci`): 0.5 is chance, and the stronger of
the two classifiers is the headline. Logistic regression is linear in the window, so it
sees offsets and shapes of the trajectory but not its roughness (a quadratic property);
the perceptron sees both. It complements the browser Turing test for people; it
does not replace it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import minimize

from vsynth.evaluate.metrics import mean_ci

__all__ = ["WINDOW_S", "HOP_FRAMES", "HIDDEN", "PENALTY", "windows", "window_features",
           "Classifier", "fit_classifier", "discriminate", "CLASSIFIERS"]

#: Window length (s) and hop (frames) of the windows cut from each sentence.
WINDOW_S, HOP_FRAMES = 1.0, 5
#: Hidden units of the perceptron, and the L2 penalty of both classifiers (on
#: standardised features, per training window).
HIDDEN, PENALTY = 64, 1e-3
#: The fixed classifier family.
CLASSIFIERS = ("logistic", "mlp64")
_MAX_ITER = 500


def windows(track: np.ndarray, fps: float, hop: int = HOP_FRAMES) -> np.ndarray:
    """1 s windows of a trajectory.

    Parameters
    ----------
    track : ndarray, shape (n_frames, k)
        Mouth parameters of one sentence.
    fps : float
    hop : int

    Returns
    -------
    ndarray, shape (n_windows, L, k)
        ``L = round(WINDOW_S * fps)`` frames each, starting every ``hop`` frames (none for a
        sentence shorter than ``L``).
    """
    x = np.asarray(track, np.float64)
    L = int(round(WINDOW_S * fps))
    if len(x) < L:
        return np.zeros((0, L, x.shape[1]))
    starts = np.arange(0, len(x) - L + 1, hop)
    return np.stack([x[s:s + L] for s in starts])


def window_features(w: np.ndarray) -> np.ndarray:
    """Values, first and second differences of windows (n, L, k), flattened to
    (n, (3 L - 3) k)."""
    d1 = np.diff(w, axis=1)
    d2 = np.diff(d1, axis=1)
    n = len(w)
    return np.concatenate([w.reshape(n, -1), d1.reshape(n, -1), d2.reshape(n, -1)], 1)


class Classifier:
    """A fitted classifier: standardisation and weights; :meth:`predict` gives 0/1."""

    def __init__(self, kind: str, mean, scale, weights: list[np.ndarray]):
        self.kind, self.mean, self.scale, self.weights = kind, mean, scale, weights

    def logit(self, X: np.ndarray) -> np.ndarray:
        """Log-odds (n,) that each row (n, F) is real."""
        Z = (np.asarray(X, np.float64) - self.mean) / self.scale
        return _logit(self.kind, self.weights, Z)

    def predict(self, X: np.ndarray) -> np.ndarray:
        return (self.logit(X) > 0).astype(np.int64)


def _unpack(kind: str, theta: np.ndarray, F: int) -> list[np.ndarray]:
    if kind == "logistic":
        return [theta[:F], theta[F:F + 1]]
    H = HIDDEN
    i = 0
    W1 = theta[i:i + F * H].reshape(F, H)
    i += F * H
    b1 = theta[i:i + H]
    i += H
    w2 = theta[i:i + H]
    return [W1, b1, w2, theta[i + H:i + H + 1]]


def _logit(kind: str, w: list[np.ndarray], Z: np.ndarray) -> np.ndarray:
    if kind == "logistic":
        return Z @ w[0] + w[1][0]
    return np.tanh(Z @ w[0] + w[1]) @ w[2] + w[3][0]


def _loss(theta, kind, Z, y, penalty):
    """Mean cross-entropy plus the L2 penalty on the weights (not biases), and its
    gradient."""
    F = Z.shape[1]
    w = _unpack(kind, theta, F)
    n = len(Z)
    if kind == "logistic":
        s = Z @ w[0] + w[1][0]
    else:
        h = np.tanh(Z @ w[0] + w[1])
        s = h @ w[2] + w[3][0]
    # log(1 + exp(-y s)) with y in {-1, 1}, stably
    ys = y * s
    loss = np.logaddexp(0.0, -ys).mean()
    g = -y / (1.0 + np.exp(ys)) / n  # d loss / d s
    if kind == "logistic":
        loss += 0.5 * penalty * (w[0] @ w[0])
        grad = np.concatenate([Z.T @ g + penalty * w[0], [g.sum()]])
        return loss, grad
    loss += 0.5 * penalty * ((w[0] ** 2).sum() + w[2] @ w[2])
    gh = np.outer(g, w[2]) * (1 - h * h)
    grad = np.concatenate([(Z.T @ gh + penalty * w[0]).ravel(), gh.sum(0),
                           h.T @ g + penalty * w[2], [g.sum()]])
    return loss, grad


def fit_classifier(X: np.ndarray, y: np.ndarray, kind: str, seed: int = 0) -> Classifier:
    """Fit one of :data:`CLASSIFIERS` to rows ``X`` (n, F) labelled ``y`` (n,) in {0, 1}
    (1: real), deterministically."""
    if kind not in CLASSIFIERS:
        raise ValueError(f"unknown classifier {kind!r} (use one of {CLASSIFIERS})")
    X = np.asarray(X, np.float64)
    mean, scale = X.mean(0), X.std(0)
    scale = np.where(scale > 1e-9, scale, 1.0)
    Z = (X - mean) / scale
    F = Z.shape[1]
    rng = np.random.default_rng(seed)
    if kind == "logistic":
        theta0 = np.zeros(F + 1)
    else:
        theta0 = np.concatenate([rng.standard_normal(F * HIDDEN) / np.sqrt(F),
                                 np.zeros(HIDDEN), rng.standard_normal(HIDDEN) / np.sqrt(HIDDEN),
                                 [0.0]])
    res = minimize(_loss, theta0, args=(kind, Z, 2.0 * np.asarray(y) - 1.0, PENALTY),
                   jac=True, method="L-BFGS-B", options={"maxiter": _MAX_ITER})
    return Classifier(kind, mean, scale, _unpack(kind, res.x, F))


def _set(real: Sequence[np.ndarray], synth: Sequence[np.ndarray], fps: float):
    """Window features and labels of paired sentences, and each window's sentence."""
    X, y, g = [], [], []
    for i, (r, s) in enumerate(zip(real, synth, strict=True)):
        for lab, tr in ((1, r), (0, s)):
            f = window_features(windows(tr, fps))
            X.append(f)
            y.append(np.full(len(f), lab))
            g.append(np.full(len(f), i))
    return np.concatenate(X), np.concatenate(y), np.concatenate(g)


def discriminate(train_real: Sequence[np.ndarray], train_synth: Sequence[np.ndarray],
                 test_real: Sequence[np.ndarray], test_synth: Sequence[np.ndarray],
                 fps: float = 25.0, kinds: Sequence[str] = CLASSIFIERS) -> dict:
    """Train the classifiers on one set of sentences, test them on another.

    Parameters
    ----------
    train_real, train_synth : sequence of ndarray, shape (n_frames_i, k)
        Real and synthetic mouth parameters of the same (validation) sentences, paired.
    test_real, test_synth : sequence of ndarray, shape (n_frames_j, k)
        The same for the held-out sentences.
    fps : float
    kinds : sequence of str
        Which of :data:`CLASSIFIERS` (default both).

    Returns
    -------
    dict
        Per classifier ``{"accuracy": {mean, lo, hi, n}, "per_sentence": [...],
        "train_accuracy": float}``, and ``"best"``: the classifier with the higher mean
        held-out accuracy, and its ``accuracy``.
    """
    Xtr, ytr, _ = _set(train_real, train_synth, fps)
    Xte, yte, gte = _set(test_real, test_synth, fps)
    if len(Xtr) == 0 or len(Xte) == 0:
        raise ValueError("no 1 s windows to train or test on (sentences too short)")
    out = {}
    for kind in kinds:
        clf = fit_classifier(Xtr, ytr, kind)
        hit = clf.predict(Xte) == yte
        per = [float(hit[gte == i].mean()) for i in np.unique(gte)]
        out[kind] = {"accuracy": mean_ci(per), "per_sentence": per,
                     "train_accuracy": float((clf.predict(Xtr) == ytr).mean())}
    best = max(kinds, key=lambda k: out[k]["accuracy"]["mean"])
    out["best"] = {"classifier": best, "accuracy": out[best]["accuracy"]}
    return out
