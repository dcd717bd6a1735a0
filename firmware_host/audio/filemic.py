"""``file://clip.wav?loop=0&rate=16000`` -- the sound of a file, paced as a microphone.

Any file PyAV decodes (WAV, FLAC, the sound of an ``.mpg`` or ``.mp4``). Sample 0 is due
when the microphone is first read; ``loop=1`` starts again at the end, else the
microphone is gone there (:class:`MicrophoneGone`).
"""

from __future__ import annotations

import os
import time

import numpy as np

from firmware_host.audio.base import (
    AudioChunk,
    Microphone,
    MicrophoneGone,
    MicrophoneMissing,
)
from firmware_host.urls import DeviceURL, Spec
from vsynth.errors import VsynthError
from vsynth.speech.audio import load_audio, to_int16

__all__ = ["FileMicrophone"]


class FileMicrophone(Microphone):
    """A sound file as a microphone (chunks paced by the monotonic clock)."""

    FORM = "file://PATH"
    OPTIONS = {"loop": Spec(bool, False, "start again at the end"),
               "rate": Spec(int, 16000, "samples per second", minval=8000, maxval=96000,
                            unit="Hz"),
               "chunk": Spec(float, 0.02, "seconds a chunk", above=0, maxval=1, unit="s")}

    @classmethod
    def check(cls, url: DeviceURL, deep: bool = False) -> None:
        if not os.path.isfile(url.path) or not os.access(url.path, os.R_OK):
            raise ValueError(f"file microphone: {url.path}: not a readable file")

    def __init__(self, url: DeviceURL) -> None:
        super().__init__()
        o = url.read(self.OPTIONS)
        self.rate, self.loop = o["rate"], o["loop"]
        try:
            self.sound = to_int16(load_audio(url.path, self.rate))
        except VsynthError as e:
            raise MicrophoneMissing(f"file microphone: {e}") from None
        self.chunk = max(1, int(round(o["chunk"] * self.rate)))
        self._i = 0
        self._t0: float | None = None

    def read(self, timeout: float = 1.0) -> AudioChunk:
        if self.closed:
            raise MicrophoneGone("file microphone: closed")
        i, n = self._i, self.chunk
        if i >= len(self.sound) and not self.loop:
            raise MicrophoneGone(f"file microphone: end of file after {i} samples")
        if self._t0 is None:
            self._t0 = time.monotonic()
        self._wait_until(self._t0 + (i + n) / self.rate, timeout)
        self._i += n
        idx = np.arange(i, i + n)
        part = (self.sound[idx % len(self.sound)] if self.loop
                else self.sound[i:i + n])
        return self._chunk(part, self._t0 + i / self.rate, i)

    def info(self) -> dict:
        return {**super().info(), "kind": "file", "samples": len(self.sound)}
