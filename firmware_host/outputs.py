"""Where the receiver's frames go: ``open_output(url, size, fps)``.

=====================  ===============================================================
``file:PATH.mp4``      H.264 fragmented MP4 segments ``STEM.STAMP.mp4`` beside PATH,
                       readable after a crash (:class:`firmware_host.recording.SegmentedVideo`)
``stdout:``            raw ``bgr24`` frames on standard output, for a player, e.g.
                       ``vsynth-receive ... | ffplay -f rawvideo -pixel_format bgr24
                       -video_size 720x576 -framerate 25 -``
``http://HOST:PORT/``  a live page of the face and the link state
                       (:mod:`firmware_host.liveview`; HOST must be given, e.g.
                       127.0.0.1)
``v4l2:///dev/videoN`` a v4l2loopback device: the face as a webcam
                       (:mod:`firmware_host.v4l2out`)
``null:``              a window-free sink that keeps the last frame and counts
=====================  ===============================================================
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

__all__ = ["FrameSink", "FileOutput", "StdoutOutput", "open_output"]


class FrameSink:
    """Keeps the last frame written and a count (no window, no file)."""

    def __init__(self) -> None:
        self.n_frames = 0
        self.last: np.ndarray | None = None

    def write(self, frame: np.ndarray) -> None:
        self.last = frame
        self.n_frames += 1

    def close(self) -> Path | None:
        return None


class FileOutput(FrameSink):
    """Fragmented MP4 segments named after ``path`` (crash leftovers recovered first)."""

    def __init__(self, path: str, fps: float, segment_s: float = 600.0,
                 retention=None) -> None:
        super().__init__()
        from firmware_host.recording import SegmentedVideo, recover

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


def open_output(url: str, fps: float = 25.0, size: tuple[int, int] = (576, 720),
                segment_s: float = 600.0, retention=None) -> FrameSink:
    """Open an output by URL (see the module docstring); ``size`` is (height, width)."""
    scheme, _, rest = url.partition(":")
    if scheme == "file":
        path = rest[2:] if rest.startswith("//") else rest
        if not path:
            raise ValueError(f"output {url!r}: file: needs a path")
        return FileOutput(path, fps, segment_s, retention)
    if scheme == "http":
        from firmware_host.liveview import LiveView

        return LiveView(url)
    if scheme == "v4l2":
        from firmware_host.v4l2out import V4L2Output

        return V4L2Output(url, size)
    if scheme == "stdout":
        return StdoutOutput()
    if scheme == "null":
        return FrameSink()
    raise ValueError(f"unknown output {url!r} (file:PATH.mp4, stdout:, http://HOST:PORT/, "
                     "v4l2:///dev/videoN, null:)")
