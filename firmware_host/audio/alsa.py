"""``alsa://hw:CARD[,DEV]?rate=16000&channels=1`` -- an ALSA capture device through PyAV.

A UVC camera's microphone is an ALSA card of its own (``arecord -l`` lists it; the udev
rules can name it). FFmpeg's ALSA input (``av.open('hw:1', format='alsa')``) stamps each
packet with the wall clock at its first sample, the driver's buffering already taken off;
the stamps are moved onto ``time.monotonic()``, the camera's clock, by the two clocks'
difference at reading. A thread reads the device into a queue, so no sound is lost while
the caller waits on the camera.
"""

from __future__ import annotations

import queue
import threading
import time

import av
import numpy as np

from firmware_host.audio.base import (
    AudioChunk,
    Microphone,
    MicrophoneGone,
    MicrophoneMissing,
    MicrophoneTimeout,
)
from firmware_host.urls import DeviceURL, Spec

__all__ = ["AlsaMicrophone"]


class AlsaMicrophone(Microphone):
    """An ALSA capture device (see the module docstring for the URL)."""

    FORM = "alsa://hw:CARD[,DEV]"
    OPTIONS = {"rate": Spec(int, 16000, "samples per second", minval=8000, maxval=96000,
                            unit="Hz"),
               "channels": Spec(int, 1, "channels captured (averaged to mono)", minval=1,
                                maxval=8),
               "queue": Spec(float, 10.0, "seconds of sound held for a slow reader",
                             above=0, maxval=120, unit="s")}

    @classmethod
    def check(cls, url: DeviceURL, deep: bool = False) -> None:
        if not url.location:
            raise ValueError(f"alsa microphone URL {url.url!r}: no device (alsa://hw:1,0)")

    def __init__(self, url: DeviceURL, opener=av.open) -> None:
        super().__init__()
        o = url.read(self.OPTIONS)
        self.device = url.location
        self.rate = o["rate"]
        try:
            self._c = opener(self.device, format="alsa",
                             options={"sample_rate": str(o["rate"]),
                                      "channels": str(o["channels"])})
        except (av.error.FFmpegError, OSError) as e:
            raise MicrophoneMissing(f"alsa microphone {self.device}: {e}") from None
        self._q: queue.Queue = queue.Queue(maxsize=max(4, int(o["queue"] * 50)))
        self._error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._reader, name="alsa-mic", daemon=True)
        self._thread.start()

    def _reader(self) -> None:
        """Decode every packet to mono int16 at ``rate`` and queue it with its stamp."""
        res = av.AudioResampler(format="s16", layout="mono", rate=self.rate)
        index = 0
        try:
            stream = self._c.streams.audio[0]
            for frame in self._c.decode(stream):
                if self._stop.is_set():
                    return
                shift = time.monotonic() - time.time()  # wall clock -> monotonic, now
                stamp = frame.time + shift if frame.time is not None else time.monotonic()
                for out in res.resample(frame):
                    a = out.to_ndarray().reshape(-1).astype(np.int16)
                    self._q.put((a, stamp, index))
                    index += len(a)
                    stamp += len(a) / self.rate
        except (av.error.FFmpegError, OSError) as e:
            self._error = str(e)
        self._error = self._error or "the device stopped"

    def read(self, timeout: float = 1.0) -> AudioChunk:
        if self.closed:
            raise MicrophoneGone(f"alsa microphone {self.device}: closed")
        try:
            a, stamp, index = self._q.get(timeout=timeout) if timeout > 0 \
                else self._q.get_nowait()
        except queue.Empty:
            if self._error and not self._thread.is_alive():
                raise MicrophoneGone(f"alsa microphone {self.device}: {self._error}") from None
            self.stats["timeouts"] += 1
            raise MicrophoneTimeout(f"alsa microphone {self.device}: no sound for "
                                    f"{timeout:.2f} s") from None
        return self._chunk(a, stamp, index)

    def close(self) -> None:
        self._stop.set()
        try:
            self._c.close()
        except (av.error.FFmpegError, OSError):
            pass
        super().close()

    def info(self) -> dict:
        return {**super().info(), "kind": "alsa", "device": self.device}
