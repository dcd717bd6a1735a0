"""Where the receiver's frames go: ``open_output(url, fmt)`` through :data:`OUTPUTS`.

=====================  ===============================================================
``file:PATH.mp4``      H.264 fragmented MP4 segments ``STEM.STAMP.mp4`` beside PATH,
                       readable after a crash (:class:`firmware_host.recording.SegmentedVideo`)
``stdout:``            raw ``bgr24`` frames on standard output, for a player, e.g.
                       ``vsynth-receive ... | ffplay -f rawvideo -pixel_format bgr24
                       -video_size 720x576 -framerate 25 -``
``http://HOST:PORT/``  a live page of the face and the link state
                       (:mod:`firmware_host.receive.liveview`; HOST must be given, e.g.
                       127.0.0.1)
``v4l2:///dev/videoN`` a v4l2loopback device: the face as a webcam
                       (:mod:`firmware_host.receive.v4l2out`)
``null:``              a window-free sink that keeps the last frame and counts
=====================  ===============================================================
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from firmware_host.daemon.checks import check_device_url, check_recording
from firmware_host.receive.liveview import LiveView
from firmware_host.receive.sink import FrameSink, OutputFormat
from firmware_host.receive.v4l2out import V4L2Output
from firmware_host.recording import SegmentedVideo, recover
from firmware_host.urls import DeviceURL, Registry
from vsynth.video import CONTAINERS

__all__ = ["OUTPUTS", "FileOutput", "StdoutOutput", "open_output", "check_output_url"]


class FileOutput(FrameSink):
    """Fragmented MP4 segments named after ``path`` (crash leftovers recovered first)."""

    FORM = "file:PATH.mp4"
    RECORDING = True

    @classmethod
    def check(cls, url: DeviceURL, deep: bool = False) -> None:
        """A path whose suffix is a video format."""
        if not url.location:
            raise ValueError(f"output {url.url!r}: file: needs a path")
        suffix = Path(url.location).suffix.lower()
        if suffix not in CONTAINERS:
            raise ValueError(f"cannot write {suffix or 'a file without extension'} (video "
                             f"formats: {', '.join(CONTAINERS)})")

    @classmethod
    def from_url(cls, url: DeviceURL, fmt: OutputFormat) -> FileOutput:
        cls.check(url)
        return cls(url.location, fmt.fps, fmt.segment_s, fmt.retention)

    def __init__(self, path: str, fps: float, segment_s: float = 600.0,
                 retention=None) -> None:
        super().__init__()
        recover(path)
        if retention is not None:
            retention.apply(path)
        self._w = SegmentedVideo(path, fps, segment_s, retention)
        self.pause = self._w.pause      # a full disk pauses the recording, not the service

    def write(self, frame: np.ndarray) -> None:
        self._w.write(frame)
        self.n_frames += 1

    def close(self) -> Path | None:
        if not self.n_frames:
            self._w.abort()
            return None
        return self._w.close()


class StdoutOutput(FrameSink):
    """Raw frames on standard output (a broken pipe ends the output, not the service)."""

    FORM = "stdout:"

    def __init__(self, stream=None) -> None:
        super().__init__()
        self._s = stream or sys.stdout.buffer
        self.broken = False

    def write(self, frame: np.ndarray) -> None:
        if self.broken:
            return
        try:
            self._s.write(np.ascontiguousarray(frame).tobytes())
            self._s.flush()
            self.n_frames += 1
        except (BrokenPipeError, OSError):
            self.broken = True
            try:   # keep the interpreter from failing on the closed pipe at exit
                os.dup2(os.open(os.devnull, os.O_WRONLY), self._s.fileno())
            except (OSError, ValueError, AttributeError):
                pass


#: URL scheme -> output class.
OUTPUTS = Registry("output", ValueError, {"file": FileOutput, "stdout": StdoutOutput,
                                          "http": LiveView, "v4l2": V4L2Output,
                                          "null": FrameSink})


def open_output(url: str, fmt: OutputFormat | None = None) -> FrameSink:
    """Open an output by URL (see the module docstring) in format ``fmt`` (default
    :class:`OutputFormat`'s)."""
    cls, u = OUTPUTS.backend(url)
    u.read(cls.OPTIONS)
    return cls.from_url(u, fmt or OutputFormat())


def check_output_url(url: str, what: str, settings) -> None:
    """The output URL (:data:`OUTPUTS`); a recorded output's path as a recording's."""
    cls, u = check_device_url(OUTPUTS, url, what)
    if cls.RECORDING:
        check_recording(u.location, what, settings)
