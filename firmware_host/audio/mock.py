"""``mock://`` -- a paced microphone playing the sound of corpus clips, on the mock camera's
clock.

``mock://?clips=DIR&n=2&first=0&rate=16000&chunk=0.02`` plays the sound of the clips the
mock camera of the same ``clips``, ``first``, ``n`` and ``session`` shows, in the same loop
(each clip's sound cut or padded to its picture's length, so the loop never drifts) and on
the same time line (:func:`firmware_host.camera.mock.device_epoch`): sample ``i`` is due at
``epoch + i / rate``. Chunks of ``chunk`` seconds are queued, never dropped (a reader
that falls behind gets every one of them, late).

``offset=S`` models a device whose sound is ``S`` seconds late against its own time
stamps (a converter's latency nobody compensated): the chunk stamped ``t`` holds the
clips' sound of ``t - S``. A recording's A/V offset is measured from what it holds (the
click-and-flash test), so such a device is caught, not assumed away.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import av
import numpy as np

from firmware_host.audio.base import (
    AudioChunk,
    Microphone,
    MicrophoneGone,
    MicrophoneMissing,
)
from firmware_host.camera.mock import DEVICE_OPTIONS, clip_paths, device_epoch, mock_device
from firmware_host.urls import DeviceURL, Spec
from vsynth.errors import VsynthError
from vsynth.speech.audio import load_audio, to_int16

__all__ = ["MockMicrophone", "clip_sound"]

_SOUND: dict[tuple, np.ndarray] = {}
_LOCK = threading.Lock()


def _frames_and_rate(path: Path) -> tuple[int, float]:
    """A clip's number of video frames (its packets: no decoding) and frame rate."""
    with av.open(str(path)) as c:
        v = c.streams.video[0]
        fps = float(v.average_rate or v.guessed_rate or 25)
        return sum(1 for p in c.demux(v) if p.size), fps


def clip_sound(paths: list[Path], rate: int) -> np.ndarray:
    """The clips' sound, mono int16 at ``rate``, each clip cut or padded with silence to
    its picture's duration, end to end: shape (n_samples,). Cached per process."""
    key = (tuple(str(p) for p in paths), rate)
    with _LOCK:
        if key not in _SOUND:
            parts = []
            for p in paths:
                n_frames, fps = _frames_and_rate(p)
                want = int(round(n_frames / fps * rate))
                try:
                    a = to_int16(load_audio(p, rate))
                except VsynthError:      # a clip without sound plays silence
                    a = np.zeros(0, np.int16)
                parts.append(np.pad(a[:want], (0, max(0, want - len(a)))))
            _SOUND[key] = np.concatenate(parts)
        return _SOUND[key]


class MockMicrophone(Microphone):
    """The mock camera's microphone (see the module docstring for the URL)."""

    FORM = "mock://?clips=DIR"
    OPTIONS = {
        **DEVICE_OPTIONS,
        "rate": Spec(int, 16000, "samples per second", minval=8000, maxval=96000,
                     unit="Hz"),
        "chunk": Spec(float, 0.02, "seconds a chunk", above=0, maxval=1, unit="s"),
        "offset": Spec(float, 0.0, "seconds the sound is late against its stamps",
                       minval=-1, maxval=1, unit="s"),
        "start": Spec(float, 0.0, "seconds the device's epoch is shifted by"),
    }

    @classmethod
    def check(cls, url: DeviceURL, deep: bool = False) -> None:
        o = url.read(cls.OPTIONS)
        folder = o["clips"] or os.environ.get("VSYNTH_MOCK_CLIPS", "")
        if folder:
            try:
                clip_paths(folder, o["n"], o["first"])
            except OSError as e:
                raise ValueError(f"mock microphone: {e}") from None

    def __init__(self, url: DeviceURL) -> None:
        super().__init__()
        o = url.read(self.OPTIONS)
        folder = o["clips"] or os.environ.get("VSYNTH_MOCK_CLIPS", "")
        if not folder:
            raise MicrophoneMissing("mock microphone: no clips folder (clips=DIR or "
                                    "$VSYNTH_MOCK_CLIPS)")
        try:
            paths = clip_paths(folder, o["n"], o["first"])
        except OSError as e:
            raise MicrophoneMissing(f"mock microphone: {e}") from None
        self.rate = o["rate"]
        self.sound = clip_sound(paths, self.rate)
        self.chunk = max(1, int(round(o["chunk"] * self.rate)))
        self.lag = int(round(o["offset"] * self.rate))
        self.epoch = device_epoch(f"mic:{url.url}", mock_device(folder, o), o["start"])
        # the first chunk is the one being captured when the device is opened
        self._i = max(0, int((time.monotonic() - self.epoch) * self.rate)
                      // self.chunk * self.chunk)

    def read(self, timeout: float = 1.0) -> AudioChunk:
        if self.closed:
            raise MicrophoneGone("mock microphone: closed")
        i, n = self._i, self.chunk
        self._wait_until(self.epoch + (i + n) / self.rate, timeout)  # its last sample
        self._i += n
        idx = (np.arange(i, i + n) - self.lag) % len(self.sound)
        return self._chunk(self.sound[idx], self.epoch + i / self.rate, i)

    def info(self) -> dict:
        return {**super().info(), "kind": "mock", "loop_s": len(self.sound) / self.rate}
