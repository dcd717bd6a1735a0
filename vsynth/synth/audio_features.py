"""Per-video-frame features of a recording, for the audio-driven learned mode.

The acoustic frames (:func:`vsynth.speech.acoustic.acoustic_frames`, 100 Hz) are sampled
in a window around each video frame: taps every ``step_ms`` from ``-window_ms`` to
``+window_ms`` around the frame's sample time, each tap the mean of the acoustic frames
in its ``step_ms`` (so no frame between taps is thrown away). The window is symmetric:
the mouth moves ahead of the sound it makes (it opens before a vowel is heard, closes
before a /b/ bursts), so the regression needs the sound after the frame as much as the
sound before it; the lag between face and sound is learned, not assumed. Beyond the
recording's ends the edge frames are held (recordings start and end in silence).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from vsynth.codebook import frame_times
from vsynth.errors import SpeechError
from vsynth.speech.acoustic import HOP_S, AcousticSpec, acoustic_times

__all__ = ["AudioSpec", "audio_features", "n_audio_features"]


@dataclass(frozen=True)
class AudioSpec:
    """The audio window of the learned model.

    Attributes
    ----------
    window_ms : int
        Taps reach this far either side of the frame.
    step_ms : int
        Spacing of the taps (a multiple of 10 ms); each tap averages its step.
    n_mels : int
        Mel bands of the acoustic analysis (:class:`~vsynth.speech.acoustic.AcousticSpec`).
    """

    window_ms: int = 200
    step_ms: int = 20
    n_mels: int = 40

    def __post_init__(self):
        if self.step_ms < 10 or self.step_ms % 10 or self.window_ms < 0 \
                or self.window_ms % self.step_ms:
            raise ValueError("step_ms must be a positive multiple of 10 and window_ms a "
                             "multiple of step_ms")

    @property
    def acoustic(self) -> AcousticSpec:
        return AcousticSpec(n_mels=self.n_mels)

    @property
    def taps(self) -> int:
        return 2 * (self.window_ms // self.step_ms) + 1

    def to_dict(self) -> dict:
        return asdict(self)


def n_audio_features(spec: AudioSpec) -> int:
    """Columns of :func:`audio_features` for ``spec``."""
    return spec.taps * spec.acoustic.n_columns


def audio_features(acoustic: np.ndarray, n_frames: int, fps: float, spec: AudioSpec
                   ) -> np.ndarray:
    """The audio window of every video frame.

    Parameters
    ----------
    acoustic : ndarray, shape (n_acoustic, spec.n_mels + 3)
        :func:`~vsynth.speech.acoustic.acoustic_frames` of the recording (starting at the
        video's first frame).
    n_frames : int
        Video frames.
    fps : float
    spec : AudioSpec

    Returns
    -------
    X : ndarray, shape (n_frames, n_audio_features(spec)), float32
        Tap-major: the first ``n_mels + 3`` columns are the earliest tap.
    """
    A = np.asarray(acoustic, np.float64)
    if A.ndim != 2 or A.shape[1] != spec.acoustic.n_columns or len(A) == 0:
        raise SpeechError(f"acoustic frames must be (n, {spec.acoustic.n_columns}), got "
                          f"{A.shape}")
    per = spec.step_ms // 10
    # Box mean over each tap's step: cumulative sums, edges held.
    half_lo, half_hi = (per - 1) // 2, per // 2
    n = len(A)
    c = np.vstack([np.zeros((1, A.shape[1])), np.cumsum(A, 0)])
    lo = np.clip(np.arange(n) - half_lo, 0, n)
    hi = np.clip(np.arange(n) + half_hi + 1, 0, n)
    box = (c[hi] - c[lo]) / (hi - lo)[:, None]
    t0 = acoustic_times(1)[0]
    centre = np.rint((frame_times(n_frames, fps) - t0) / HOP_S).astype(np.int64)
    J = spec.window_ms // spec.step_ms
    offsets = np.arange(-J, J + 1) * per
    idx = np.clip(centre[:, None] + offsets[None], 0, n - 1)
    return box[idx].reshape(n_frames, -1).astype(np.float32)
