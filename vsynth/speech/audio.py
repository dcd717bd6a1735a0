"""Reading audio from any container PyAV decodes (``.mpg``, ``.wav``, ...)."""

from __future__ import annotations

import os
from pathlib import Path

import av
import numpy as np

from vsynth.errors import SpeechError, missing_file

__all__ = ["load_audio", "to_int16"]


def load_audio(path: str | os.PathLike, sample_rate: int = 16000) -> np.ndarray:
    """Decode the first audio stream of a file, mixed to mono and resampled.

    Parameters
    ----------
    path : path-like
        Any file FFmpeg reads: the GRID ``.mpg`` (MP2 at 44.1 kHz stereo), WAV, ...
    sample_rate : int
        Output rate in Hz.

    Returns
    -------
    ndarray, shape (n_samples,), float32
        Samples in [-1, 1] (the channels' mean, clipped).

    Raises
    ------
    SpeechError
        If the file is missing, has no audio stream or cannot be decoded.
    """
    path = Path(path)
    if not path.is_file():
        raise missing_file(path, SpeechError)
    chunks: list[np.ndarray] = []
    try:
        with av.open(str(path)) as c:
            if not c.streams.audio:
                raise SpeechError(f"{path}: no audio stream")
            stream = c.streams.audio[0]
            # Resample planar at the source layout and average the channels here: FFmpeg's
            # own stereo-to-mono downmix adds them with gain and can exceed full scale.
            res = av.AudioResampler(format="fltp", rate=int(sample_rate))
            for frame in c.decode(stream):
                for out in res.resample(frame):
                    chunks.append(out.to_ndarray().mean(axis=0))
            for out in res.resample(None):
                chunks.append(out.to_ndarray().mean(axis=0))
    except av.error.FFmpegError as e:
        raise SpeechError(f"{path}: cannot decode audio ({e})") from e
    if not chunks:
        raise SpeechError(f"{path}: audio stream has no samples")
    return np.clip(np.concatenate(chunks), -1.0, 1.0).astype(np.float32)


def to_int16(audio: np.ndarray) -> np.ndarray:
    """Convert float audio in [-1, 1] (or int16 as is) to int16 PCM, clipping."""
    a = np.asarray(audio)
    if a.dtype == np.int16:
        return a
    if a.ndim != 1:
        raise SpeechError(f"audio must be mono 1-D, got shape {a.shape}")
    return (np.clip(a.astype(np.float32), -1.0, 1.0) * 32767.0).astype(np.int16)
