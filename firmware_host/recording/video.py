"""Video recordings: fragmented MP4 segments, readable up to the last half second after a
``kill -9``.

A video (:class:`SegmentedVideo`) is written as a fragmented MP4 (one fragment a half
second, flushed as written) under a temporary name, renamed when the segment is closed;
a new segment starts every ``segment_s`` seconds of video.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from firmware_host.recording.memory import release_memory
from firmware_host.recording.names import stamped_path
from firmware_host.recording.recovery import Pause
from firmware_host.recording.retention import Retention
from vsynth.video import VideoWriter

__all__ = ["SegmentedVideo"]


class SegmentedVideo:
    """A video recording of ``base``: fragmented MP4 segments of ``segment_s`` seconds.

    Parameters
    ----------
    base : path-like
        ``.mp4`` or ``.mov``.
    fps : float
    segment_s : float
        Seconds of video a file (0: one file until closed).
    retention : Retention, optional
        Applied when each segment is finished.
    preset : str
        x264 preset: ``ultrafast`` (a third of ``veryfast``'s CPU time for files a fifth
        bigger) so a recording competes as little as possible with tracking and
        rendering on the box's CPU.
    """

    def __init__(self, base: str | os.PathLike, fps: float, segment_s: float = 600.0,
                 retention: Retention | None = None, preset: str = "ultrafast") -> None:
        self.preset = preset
        self.base, self.fps = Path(base), float(fps)
        self.base.parent.mkdir(parents=True, exist_ok=True)
        self.segment_frames = int(round(segment_s * fps)) if segment_s > 0 else 0
        self.retention = retention
        self.pause = Pause(str(self.base))
        self._w = None
        self._n = 0
        self.n_frames = 0
        self.files: list[Path] = []

    def write(self, frame: np.ndarray) -> None:
        """Append one ``(H, W, 3)`` uint8 BGR frame (dropped while :attr:`pause` is on)."""
        if self.pause.paused():
            return
        try:
            if self._w is None:
                self.pause.resume(self.base, self.retention)
                self._w = VideoWriter(stamped_path(self.base), self.fps, preset=self.preset,
                                      fragmented=True)
                self._n = 0
            self._w.write(frame)
        except OSError as e:
            if self._w is not None:
                self._w.abandon()
                self._w = None
            self.pause.failed(e)
            return
        self._n += 1
        self.n_frames += 1
        if self.segment_frames and self._n >= self.segment_frames:
            self._finish()

    def _finish(self) -> Path | None:
        w, self._w = self._w, None
        if w is None:
            return None
        try:
            path = w.close()
        except OSError as e:                 # the temporary file is kept (fragmented)
            self.pause.failed(e)
            return None
        self.files.append(path)
        if self.retention is not None:
            self.retention.apply(self.base)
        release_memory()              # the encoder's buffers: keep RSS flat over months
        return path

    def close(self) -> Path | None:
        """Finish the current segment; the last file written (None if none)."""
        self._finish()
        return self.files[-1] if self.files else None

    def abort(self) -> None:
        if self._w is not None:
            self._w.abort()
            self._w = None
