"""Acoustic features of a recording at 100 Hz: log-mel bands, energy, voicing and pitch.

The audio-driven synthesis mode (:mod:`vsynth.synth.learned` with an
:class:`~vsynth.synth.features.AudioSpec`) reads the mouth from the sound itself. Each
10 ms *acoustic frame* (25 ms Hann window) is described by

- ``n_mels`` log-mel band energies (a triangular filterbank on the mel scale between
  ``fmin`` and ``fmax``),
- the log frame energy,
- the voicing strength: the highest normalised autocorrelation of a 40 ms window at lags
  of 60-400 Hz (near 1 for a vowel, low for noise and silence),
- the log pitch (of that lag) relative to 120 Hz, weighted by the voicing strength so an
  unvoiced frame reads as 0 rather than as a random pitch.

Level does not count: every log energy is given relative to the recording's loud frames
(its 90th percentile frame energy), so a quieter or louder recording of the same speech
gives the same features. Everything is numpy, deterministic, with no model files (the
Hann window is computed here, as ``scipy.signal.get_window("hann", n)`` computes it: this
module is imported by ``vsynth say``, and ``scipy.signal`` took half a second to import).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsynth.errors import SpeechError
from vsynth.speech.audio import load_audio

__all__ = ["AcousticSpec", "acoustic_frames", "acoustic_times", "recording_acoustics",
           "N_EXTRA", "RATE", "HOP_S"]

#: Sample rate (Hz) the features are computed at.
RATE = 16000
#: Acoustic frame hop (s): 100 frames a second.
HOP_S = 0.01
#: Columns after the mel bands: log energy, voicing, log pitch.
N_EXTRA = 3
_WIN_S = 0.025
_PITCH_WIN_S = 0.04
_F0_RANGE = (60.0, 400.0)
_LOG_FLOOR = 1e-10


@dataclass(frozen=True)
class AcousticSpec:
    """The acoustic analysis.

    Attributes
    ----------
    n_mels : int
        Mel bands.
    fmin, fmax : float
        Band edges of the filterbank (Hz).
    """

    n_mels: int = 40
    fmin: float = 60.0
    fmax: float = 7600.0

    @property
    def n_columns(self) -> int:
        return self.n_mels + N_EXTRA


def _mel(f):
    return 2595.0 * np.log10(1.0 + np.asarray(f, np.float64) / 700.0)


def _mel_filterbank(n_mels: int, n_fft: int, rate: int, fmin: float, fmax: float
                    ) -> np.ndarray:
    """Triangular mel filters (n_mels, n_fft // 2 + 1), each summing to 1."""
    edges = 700.0 * (10 ** (np.linspace(_mel(fmin), _mel(fmax), n_mels + 2) / 2595.0) - 1)
    freqs = np.arange(n_fft // 2 + 1) * rate / n_fft
    lo, mid, hi = edges[:-2, None], edges[1:-1, None], edges[2:, None]
    fb = np.maximum(0.0, np.minimum((freqs - lo) / (mid - lo), (hi - freqs) / (hi - mid)))
    return fb / np.maximum(fb.sum(1, keepdims=True), 1e-12)


def _hann(n: int) -> np.ndarray:
    """The periodic Hann window (n,) (for spectra), bit for bit ``scipy.signal``'s."""
    if n <= 1:
        return np.ones(max(n, 0))
    fac = np.linspace(-np.pi, np.pi, n + 1)
    w = np.zeros(n + 1)
    w += 0.5 * np.cos(0 * fac)
    w += 0.5 * np.cos(fac)
    return w[:-1]


def _frames(x: np.ndarray, length: int, hop: int, n: int) -> np.ndarray:
    """``n`` windows (n, length) of ``x`` starting every ``hop`` samples (zero-padded)."""
    need = (n - 1) * hop + length
    xp = np.pad(x, (0, max(0, need - len(x))))
    idx = np.arange(n)[:, None] * hop + np.arange(length)[None]
    return xp[idx]


def acoustic_times(n_frames: int) -> np.ndarray:
    """Centre time (s) of each acoustic frame: ``i * HOP_S + 12.5 ms``."""
    return np.arange(n_frames) * HOP_S + _WIN_S / 2


def acoustic_frames(audio: np.ndarray, sample_rate: int = RATE,
                    spec: AcousticSpec = AcousticSpec()) -> np.ndarray:
    """The acoustic features of a recording.

    Parameters
    ----------
    audio : ndarray, shape (n_samples,)
        Mono samples in [-1, 1] at ``sample_rate`` (:func:`vsynth.speech.load_audio`
        resamples any file to 16 kHz).
    sample_rate : int
        Must be :data:`RATE` (resample first).
    spec : AcousticSpec

    Returns
    -------
    A : ndarray, shape (n_frames, spec.n_mels + 3), float32
        One row per 10 ms (``n_frames = ceil(duration / 10 ms)``): log-mel bands, log
        energy (both relative to the recording's loud frames), voicing, weighted log pitch.

    Raises
    ------
    SpeechError
        For another sample rate, or audio that is not 1-D or holds no samples.
    """
    x = np.asarray(audio, np.float64)
    if sample_rate != RATE:
        raise SpeechError(f"acoustic features are computed at {RATE} Hz, not {sample_rate}")
    if x.ndim != 1 or len(x) == 0:
        raise SpeechError(f"audio must be mono 1-D with samples, got shape {x.shape}")
    hop, win = int(round(HOP_S * RATE)), int(round(_WIN_S * RATE))
    n = max(1, int(np.ceil(len(x) / hop)))
    n_fft = 512
    fr = _frames(x, win, hop, n) * _hann(win)
    power = np.abs(np.fft.rfft(fr, n_fft)) ** 2
    fb = _mel_filterbank(spec.n_mels, n_fft, RATE, spec.fmin, spec.fmax)
    logmel = np.log(power @ fb.T + _LOG_FLOOR)
    energy = np.log(power.sum(1) / n_fft + _LOG_FLOOR)
    ref = float(np.percentile(energy, 90))  # the loud frames set the level
    voicing, logf0 = _pitch(x, hop, n)
    return np.column_stack([logmel - ref, energy - ref, voicing, voicing * logf0]).astype(
        np.float32)


def recording_acoustics(path, n_mels: int = 40) -> np.ndarray:
    """:func:`acoustic_frames` (n_frames, n_mels + 3) of a file's first audio stream (any
    container :func:`~vsynth.speech.load_audio` reads), resampled to 16 kHz."""
    return acoustic_frames(load_audio(path, RATE), RATE, AcousticSpec(n_mels=n_mels))


def _pitch(x: np.ndarray, hop: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Voicing strength (n,) in [0, 1] and log(f0 / 120 Hz) (n,) of 40 ms windows centred
    on the acoustic frames, by normalised autocorrelation."""
    length = int(round(_PITCH_WIN_S * RATE))
    shift = (length - int(round(_WIN_S * RATE))) // 2  # same centre as the 25 ms frame
    xp = np.pad(x, (shift, 0))
    fr = _frames(xp, length, hop, n)
    fr = (fr - fr.mean(1, keepdims=True)) * _hann(length)
    spec = np.fft.rfft(fr, 2 * length)
    ac = np.fft.irfft(np.abs(spec) ** 2, 2 * length)[:, :length]
    # Divide by the window's own autocorrelation, so long lags are not penalised.
    w = _hann(length)
    wac = np.fft.irfft(np.abs(np.fft.rfft(w, 2 * length)) ** 2, 2 * length)[:length]
    lo, hi = int(RATE / _F0_RANGE[1]), int(RATE / _F0_RANGE[0])
    r = ac[:, lo:hi + 1] / np.maximum(ac[:, :1], 1e-12) * (wac[0] / wac[lo:hi + 1])
    # The shortest lag within 10 % of the best: multiples of the period score as high
    # (octave errors); then the peak just there.
    best = r.max(1, keepdims=True)
    k0 = np.argmax(r >= 0.9 * best, 1)
    near = np.clip(k0[:, None] + np.arange(12)[None], 0, r.shape[1] - 1)
    k = near[np.arange(n), np.argmax(np.take_along_axis(r, near, 1), 1)]
    voicing = np.clip(r[np.arange(n), k], 0.0, 1.0)
    quiet = ac[:, 0] < 1e-8 * length  # digital silence: no voicing
    voicing[quiet] = 0.0
    logf0 = np.log(RATE / (k + lo) / 120.0)
    return voicing, logf0
