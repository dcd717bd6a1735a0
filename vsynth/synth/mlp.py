"""A small multilayer perceptron in numpy: ReLU hidden layers, linear output, trained with
Adam on a (optionally weighted) squared error, with dropout and weight decay.

Deterministic: the initial weights, the mini-batch order and the dropout masks all come
from one seeded generator, and every operation is float32 numpy on one thread of work, so
the same data and seed give the same weights.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["init_layers", "forward", "train_mlp", "Training"]

Layers = list[tuple[np.ndarray, np.ndarray]]


def init_layers(sizes: list[int], rng: np.random.Generator) -> Layers:
    """He-initialised ``(W (n_in, n_out), b (n_out,))`` per layer; the output layer small."""
    out = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        scale = np.sqrt(2.0 / a) * (0.1 if i == len(sizes) - 2 else 1.0)
        out.append(((rng.standard_normal((a, b)) * scale).astype(np.float32),
                    np.zeros(b, np.float32)))
    return out


def forward(layers: Layers, X: np.ndarray) -> np.ndarray:
    """Outputs (n, n_out) of inputs (n, n_in): ReLU between layers, linear at the end."""
    h = np.asarray(X, np.float32)
    for i, (W, b) in enumerate(layers):
        h = h @ W + b
        if i < len(layers) - 1:
            np.maximum(h, 0, out=h)
    return h


@dataclass(frozen=True)
class Training:
    """An MLP's shape and how :func:`train_mlp` trains it.

    Attributes
    ----------
    hidden : tuple of int
        Width of each hidden layer.
    epochs : int
        Passes over the data; the learning rate decays linearly to a tenth over them.
    seed : int
        Seeds the initial weights, the mini-batch order and the dropout masks.
    lr : float
        Initial Adam learning rate.
    batch : int
        Mini-batch size.
    dropout : float
        Share of hidden units dropped in training (inverted dropout).
    weight_decay : float
        L2 penalty on the weights (not the biases), decoupled from Adam's scaling (AdamW).
    """

    hidden: tuple[int, ...]
    epochs: int
    seed: int = 0
    lr: float = 1e-3
    batch: int = 128
    dropout: float = 0.0
    weight_decay: float = 0.0


def train_mlp(X: np.ndarray, Y: np.ndarray, training: Training,
              sample_weight: np.ndarray | None = None,
              on_epoch: Callable[[int, Layers], None] | None = None) -> Layers:
    """Fit an MLP to ``Y`` from ``X`` by mini-batch Adam on the mean squared error.

    Parameters
    ----------
    X : ndarray, shape (n, n_in)
        Standardised inputs.
    Y : ndarray, shape (n, n_out)
    training : Training
    sample_weight : ndarray, shape (n,), optional
        Weight of each row in the loss (mean 1).
    on_epoch : callable, optional
        ``on_epoch(epoch, layers)`` after each epoch (epoch counted from 1).

    Returns
    -------
    layers : list of (W, b)
    """
    t = training
    lr, batch, dropout, weight_decay = t.lr, t.batch, t.dropout, t.weight_decay
    rng = np.random.default_rng(t.seed)
    X = np.asarray(X, np.float32)
    Y = np.asarray(Y, np.float32)
    w = None if sample_weight is None else np.asarray(sample_weight, np.float32)
    layers = init_layers([X.shape[1], *t.hidden, Y.shape[1]], rng)
    params = [p for layer in layers for p in layer]
    m1 = [np.zeros_like(p) for p in params]
    m2 = [np.zeros_like(p) for p in params]
    b1, b2, eps, step = 0.9, 0.999, 1e-8, 0
    n = len(X)
    steps = t.epochs * int(np.ceil(n / batch))
    for epoch in range(1, t.epochs + 1):
        order = rng.permutation(n)
        for i in range(0, n, batch):
            idx = order[i:i + batch]
            grads = _gradients(layers, X[idx], Y[idx], None if w is None else w[idx],
                               dropout, rng)
            step += 1
            rate = lr * (1.0 - 0.9 * (step - 1) / max(steps - 1, 1))
            corr = np.sqrt(1 - b2 ** step) / (1 - b1 ** step)
            for k, (p, g) in enumerate(zip(params, grads, strict=True)):
                m1[k] *= b1
                m1[k] += (1 - b1) * g
                m2[k] *= b2
                m2[k] += (1 - b2) * g * g
                p -= (rate * corr) * m1[k] / (np.sqrt(m2[k]) + eps)
                if weight_decay and k % 2 == 0:  # weights, not biases
                    p -= (rate * weight_decay) * p
        if on_epoch is not None:
            on_epoch(epoch, layers)
    return layers


def _gradients(layers: Layers, x: np.ndarray, y: np.ndarray, w: np.ndarray | None,
               dropout: float, rng: np.random.Generator) -> list[np.ndarray]:
    """Gradients of the batch's mean weighted squared error, in ``params`` order."""
    acts, masks, h = [x], [], x
    for i, (W, b) in enumerate(layers):
        h = h @ W + b
        if i < len(layers) - 1:
            np.maximum(h, 0, out=h)
            if dropout > 0:
                mk = (rng.random(h.shape, np.float32) >= dropout) / np.float32(1 - dropout)
                h = h * mk
            else:
                mk = None
            masks.append(mk)
            acts.append(h)
    g = (2.0 / len(x)) * (h - y)
    if w is not None:
        g *= w[:, None]
    grads: list[np.ndarray] = [None] * (2 * len(layers))
    for i in range(len(layers) - 1, -1, -1):
        grads[2 * i] = acts[i].T @ g
        grads[2 * i + 1] = g.sum(0)
        if i > 0:
            g = g @ layers[i][0].T
            g *= acts[i] > 0  # ReLU (and dropped units: their activation is 0)
            if masks[i - 1] is not None:
                g *= masks[i - 1]
    return grads
