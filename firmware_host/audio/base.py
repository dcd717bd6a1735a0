"""What every microphone delivers: :class:`AudioChunk`, the :class:`Microphone` interface.

A microphone is opened from a URL (:func:`firmware_host.audio.open_microphone`) and read
with :meth:`Microphone.read`, which returns the *next* chunk of samples (sound is queued,
never dropped: a gap in it would shift every later sample) stamped on the same clock as
camera frames, ``time.monotonic()``: ``AudioChunk.timestamp`` is the capture time of its
first sample. Audio and picture of one recording are put side by side by those stamps
(:mod:`firmware_host.enrol.take`).
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from firmware_host.urls import Backend

__all__ = ["AudioChunk", "Microphone", "MicrophoneError", "MicrophoneMissing",
           "MicrophoneGone", "MicrophoneTimeout"]


class MicrophoneError(OSError):
    """A microphone cannot be opened or read (device errors derive from ``OSError``)."""


class MicrophoneMissing(MicrophoneError):
    """The microphone is not there (no such ALSA device, file or clips folder)."""


class MicrophoneGone(MicrophoneError):
    """The microphone vanished while streaming, or a file microphone reached its end."""


class MicrophoneTimeout(MicrophoneError):
    """No chunk became due within the read timeout."""


@dataclass
class AudioChunk:
    """Consecutive samples of a microphone.

    Attributes
    ----------
    samples : ndarray, shape (n_samples,), int16
        Mono PCM (a multi-channel device is averaged).
    timestamp : float
        ``time.monotonic()`` seconds at the capture of the first sample.
    index : int
        The first sample's number since the device was opened (gaps are visible).
    rate : int
        Samples per second.
    """

    samples: np.ndarray
    timestamp: float
    index: int
    rate: int

    @property
    def duration(self) -> float:
        """Seconds of sound in the chunk."""
        return len(self.samples) / self.rate


class Microphone(Backend, ABC):
    """Base class: opened from its URL, ``read(timeout)``, ``close``, counters in ``stats``.

    Attributes
    ----------
    rate : int
        Samples per second delivered.
    stats : dict of str to int
        ``chunks`` and ``samples`` delivered, ``gaps`` (samples the device lost),
        ``timeouts``.
    """

    rate = 16000

    def __init__(self) -> None:
        self.stats = {"chunks": 0, "samples": 0, "gaps": 0, "timeouts": 0}
        self.closed = False
        self._next_index = 0

    @abstractmethod
    def read(self, timeout: float = 1.0) -> AudioChunk:
        """The next chunk, waiting at most ``timeout`` seconds.

        Raises
        ------
        MicrophoneTimeout, MicrophoneGone
        """

    def drain(self) -> list[AudioChunk]:
        """Every chunk available now, without waiting (possibly none)."""
        out = []
        while True:
            try:
                out.append(self.read(0.0))
            except MicrophoneTimeout:
                self.stats["timeouts"] -= 1   # asking is not a stall
                return out

    def close(self) -> None:
        self.closed = True

    def _wait_until(self, due: float, timeout: float) -> None:
        """Sleep until ``due`` (``time.monotonic()`` s), or, when that is more than
        ``timeout`` away, for ``timeout`` and raise :class:`MicrophoneTimeout`."""
        wait = due - time.monotonic()
        if wait > timeout:
            if timeout > 0:
                time.sleep(timeout)
            self.stats["timeouts"] += 1
            raise MicrophoneTimeout(f"{type(self).__name__}: no chunk for {timeout:.2f} s")
        if wait > 0:
            time.sleep(wait)

    def info(self) -> dict:
        """What the microphone is (for logs)."""
        return {"rate": self.rate}

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _chunk(self, samples: np.ndarray, timestamp: float, index: int) -> AudioChunk:
        """Count one chunk (and any samples skipped before it) and wrap it."""
        self.stats["gaps"] += max(0, index - self._next_index)
        self._next_index = index + len(samples)
        self.stats["chunks"] += 1
        self.stats["samples"] += len(samples)
        return AudioChunk(np.asarray(samples, np.int16), float(timestamp), int(index),
                          int(self.rate))
