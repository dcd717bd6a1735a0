"""Fast motion: what a regression averages away, restored as a modulated Gaussian process.

A learned model predicts the conditional mean of the speech parameters, and the mean of
many plausible mouths is a smooth one: on GRID sentences it never learned from, the
synthetic mouth has a tenth to a twentieth of the real track's power at 8 Hz (the three
mouth parameters), a thirtieth to an eightieth at 12 Hz, and a fixed classifier tells the
two apart mostly by that roughness (:mod:`vsynth.evaluate.discriminate`: the perceptron
0.90, logistic regression, which cannot see roughness, 0.54). The same
over-smoothing is known in statistical speech synthesis, where post-filters restore the
natural variance or modulation spectrum. Here the missing part is modelled, not sharpened:
the residual ``real - synthetic`` on validation sentences, high-passed at ``cutoff_hz``, is
a Gaussian process; its principal directions (``basis``) and each direction's power
spectral density (``psd``, Welch, 1 s Hann segments) are stored, and
:meth:`FastMotion.sample` draws a seeded realisation of it, scaled by ``strength``. The
real mouth's fast motion is speech's: on GRID tracks the high band carries 4 to 17 times
the power inside phones that it has in pauses. So the draw's amplitude follows the
phones: ``speech_gain`` in speech and ``pause_gain`` in pauses (their powers in the
residual over its mean), with a short crossfade (:func:`speech_envelope`); without phones
(a model that only hears) it is stationary.

What is added is uncorrelated with the true mouth, so it costs correlation (the share of
the real power it adds); :mod:`vsynth.evaluate.learn` chooses the cut-off and strength on
validation within a stated budget of that cost. Below the cut-off nothing is added.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["FastMotion", "fit_fast_motion", "motion_seed", "band_weight", "speech_envelope"]

#: Width (Hz) of the linear ramp below the cut-off, where the added power rises from 0.
RAMP_HZ = 1.0
#: Variance share of the residual's high band the basis keeps.
KEEP = 0.99
#: Half-width (s) of the crossfade between the pause and the speech amplitude: the lips
#: start to move a little before the sound and settle a little after it.
CROSSFADE_S = 0.1


def band_weight(f: np.ndarray, cutoff_hz: float) -> np.ndarray:
    """The high-band power weight at frequencies ``f`` (Hz): 0 below the ramp, 1 from the
    cut-off on."""
    return np.clip((np.asarray(f) - cutoff_hz) / RAMP_HZ + 1.0, 0.0, 1.0)


def speech_envelope(speech: np.ndarray, fps: float) -> np.ndarray:
    """Speech frames (n_frames,) bool, crossfaded over :data:`CROSSFADE_S` either side:
    (n_frames,) in [0, 1]."""
    h = max(1, int(round(CROSSFADE_S * fps)))
    win = np.hanning(2 * h + 3)[1:-1]
    x = np.pad(np.asarray(speech, np.float64), h, mode="edge")
    return np.clip(np.convolve(x, win / win.sum(), mode="valid"), 0.0, 1.0)


@dataclass(frozen=True)
class FastMotion:
    """A Gaussian model of the high band of a model's residual, its amplitude following
    speech.

    Attributes
    ----------
    basis : ndarray, shape (K, D)
        Orthonormal principal directions of the high-band residual, in parameter units.
    psd : ndarray, shape (K, n_bins)
        One-sided power spectral density of the residual along each direction, at
        ``n_bins`` frequencies evenly from 0 to ``fps / 2``.
    fps : float
    cutoff_hz : float
        Nothing is added below ``cutoff_hz - RAMP_HZ``; everything from ``cutoff_hz`` on.
    strength : float
        Amplitude scale of what is added (1: the residual's own power).
    speech_gain, pause_gain : float
        Amplitude in speech and in pauses over the stationary one (the square roots of the
        residual's high-band power there over its mean; 1 and 1: stationary).
    """

    basis: np.ndarray
    psd: np.ndarray
    fps: float
    cutoff_hz: float
    strength: float = 1.0
    speech_gain: float = 1.0
    pause_gain: float = 1.0

    def sample(self, n_frames: int, seed: int = 0, speech: np.ndarray | None = None
               ) -> np.ndarray:
        """A realisation (n_frames, D), float64: white Gaussian noise shaped in the
        frequency domain to each direction's weighted spectrum (deterministic for a
        seed), its amplitude following ``speech`` ((n_frames,) bool, the speech frames;
        None: stationary)."""
        K, D = self.basis.shape
        if n_frames < 2 or K == 0 or self.strength <= 0:
            return np.zeros((max(n_frames, 0), D))
        f = np.fft.rfftfreq(n_frames, 1.0 / self.fps)
        grid = np.linspace(0.0, self.fps / 2, self.psd.shape[1])
        power = np.stack([np.interp(f, grid, p) for p in self.psd])  # (K, F)
        power *= band_weight(f, self.cutoff_hz)
        w = np.random.default_rng(seed).standard_normal((n_frames, K))
        # Unit white noise has a one-sided density of 2 / fps: shaped by sqrt(psd) and
        # scaled by sqrt(fps / 2), its density is the psd.
        x = np.fft.irfft(np.fft.rfft(w, axis=0) * np.sqrt(power.T * self.fps / 2), n_frames,
                         axis=0)
        if speech is not None:
            e = speech_envelope(speech, self.fps)
            x *= (self.pause_gain + (self.speech_gain - self.pause_gain) * e)[:, None]
        return self.strength * x @ self.basis

    def with_strength(self, strength: float) -> FastMotion:
        return replace(self, strength=float(strength))

    # ---- persistence ----------------------------------------------------------------
    def to_record(self) -> tuple[dict, dict[str, np.ndarray]]:
        return ({"fps": self.fps, "cutoff_hz": self.cutoff_hz, "strength": self.strength,
                 "speech_gain": self.speech_gain, "pause_gain": self.pause_gain},
                {"fast_motion_basis": self.basis.astype(np.float32),
                 "fast_motion_psd": self.psd.astype(np.float32)})

    @classmethod
    def from_record(cls, header: dict, arrays: dict[str, np.ndarray]) -> FastMotion:
        """Raises KeyError, TypeError or ValueError for a malformed record."""
        basis = np.asarray(arrays["fast_motion_basis"], np.float64)
        psd = np.asarray(arrays["fast_motion_psd"], np.float64)
        t = cls(basis, psd, float(header["fps"]), float(header["cutoff_hz"]),
                float(header["strength"]), float(header.get("speech_gain", 1.0)),
                float(header.get("pause_gain", 1.0)))
        gains = np.array([t.strength, t.speech_gain, t.pause_gain])
        if (basis.ndim != 2 or psd.ndim != 2 or psd.shape[0] != basis.shape[0]
                or psd.shape[1] < 2 or not (np.all(np.isfinite(basis)) and np.all(psd >= 0))
                or not (t.fps > 0 and np.isfinite(t.cutoff_hz) and np.all(gains >= 0)
                        and np.all(np.isfinite(gains)))):
            raise ValueError("fast-motion arrays or constants are inconsistent")
        return t


def fit_fast_motion(residuals: Sequence[np.ndarray], fps: float, cutoff_hz: float,
                    segment_s: float = 1.0, speech: Sequence[np.ndarray] | None = None
                    ) -> FastMotion:
    """Fit the high band of residuals ``real - synthetic``.

    Parameters
    ----------
    residuals : sequence of ndarray, shape (n_frames_i, D)
        One per validation sentence.
    fps : float
    cutoff_hz : float
    segment_s : float
        Welch segment length (s); half-overlapping Hann segments.
    speech : sequence of ndarray, shape (n_frames_i,) bool, optional
        Each sentence's speech frames: the amplitudes in speech and in pauses are fitted
        (else both are 1, a stationary process).

    Returns
    -------
    FastMotion
        At strength 1.
    """
    n = max(2, int(round(segment_s * fps)))
    win = np.hanning(n + 2)[1:-1]
    norm = fps * (win ** 2).sum()
    D = residuals[0].shape[1]
    S = np.zeros((n // 2 + 1, D, D))  # cross-spectral density, real part
    count = 0
    for r in residuals:
        r = np.asarray(r, np.float64)
        for s in range(0, len(r) - n + 1, max(1, n // 2)):
            seg = r[s:s + n] - r[s:s + n].mean(0)
            X = np.fft.rfft(seg * win[:, None], axis=0)
            S += np.einsum("fi,fj->fij", X.conj(), X).real
            count += 1
    if count == 0:
        raise ValueError(f"no residual is {n} frames long")
    S *= 2.0 / (norm * count)  # one-sided density
    S[0] /= 2.0
    if n % 2 == 0:
        S[-1] /= 2.0
    f = np.fft.rfftfreq(n, 1.0 / fps)
    C = np.einsum("f,fij->ij", band_weight(f, cutoff_hz), S) * (fps / n)  # high-band cov.
    vals, vecs = np.linalg.eigh(C)
    order = np.argsort(vals)[::-1]
    vals, vecs = np.clip(vals[order], 0, None), vecs[:, order]
    k = int(np.searchsorted(np.cumsum(vals) / max(vals.sum(), 1e-300), KEEP) + 1)
    basis = vecs[:, :min(k, D)].T
    psd = np.clip(np.einsum("ki,fij,kj->kf", basis, S, basis), 0, None)
    gains = (1.0, 1.0) if speech is None else _gains(residuals, speech, basis, fps, cutoff_hz)
    return FastMotion(basis, psd, fps, float(cutoff_hz), 1.0, *gains)


def _gains(residuals, speech, basis: np.ndarray, fps: float, cutoff_hz: float
           ) -> tuple[float, float]:
    """The amplitudes in speech and in pauses over the mean: the square roots of the
    high-band power (along ``basis``) in speech frames and in pause frames over all
    frames'; 1 for a kind of frame there is none of."""
    power, is_speech = [], []
    for r, m in zip(residuals, speech, strict=True):
        r = np.asarray(r, np.float64) @ basis.T
        f = np.fft.rfftfreq(len(r), 1.0 / fps)
        high = np.fft.irfft(np.fft.rfft(r - r.mean(0), axis=0)
                            * np.sqrt(band_weight(f, cutoff_hz))[:, None], len(r), axis=0)
        power.append((high ** 2).sum(1))
        is_speech.append(np.asarray(m, bool))
    power, is_speech = np.concatenate(power), np.concatenate(is_speech)
    mean = max(float(power.mean()), 1e-300)
    return tuple(float(np.sqrt(power[sel].mean() / mean)) if sel.any() else 1.0
                 for sel in (is_speech, ~is_speech))


def motion_seed(phones: Sequence[tuple[str, float, float]] | None, n_frames: int) -> int:
    """A seed from what is said (and its length), so the same sentence gets the same
    fast motion and different ones differ."""
    text = " ".join(p for p, _, _ in phones) if phones else ""
    return zlib.crc32(f"{n_frames}:{text}".encode())
