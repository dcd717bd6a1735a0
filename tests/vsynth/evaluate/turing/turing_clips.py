"""Small generated clips for the Turing-test tests (imported by the tests and conftest)."""

from __future__ import annotations

import numpy as np

from vsynth.evaluate.turing import SentenceClips

__all__ = ["H", "W", "N_FRAMES", "MODES", "make_frames", "sentence_clips"]

H, W, N_FRAMES = 72, 96, 10
MODES = ["shape", "separate", "combined"]


def make_frames(seed: int, n: int = N_FRAMES, h: int = H, w: int = W) -> np.ndarray:
    """A moving colour pattern, different for every seed: (n, h, w, 3) uint8."""
    t = np.arange(n)[:, None, None]
    y = np.arange(h)[None, :, None]
    x = np.arange(w)[None, None, :]
    g = 128 + 100 * np.sin(0.3 * x + 0.2 * y + (0.4 + 0.07 * seed) * t + seed)
    g = g.astype(np.uint8)
    return np.stack([g, 255 - g, np.full_like(g, (37 * seed) % 256)], axis=-1)


def sentence_clips(k: int, modes=MODES, eye_y=30.0) -> list[SentenceClips]:
    return [SentenceClips(sentence=f"s{i:02d}", real=make_frames(10 * i),
                          synthetic={m: make_frames(10 * i + j + 1) for j, m in enumerate(modes)},
                          eye_y=eye_y)
            for i in range(k)]
