"""What every output of the receiver is: a :class:`FrameSink`, opened from its URL.

The outputs (:mod:`firmware_host.receive.outputs`, the live view, the v4l2loopback
writer) derive from :class:`FrameSink`; it is also the ``null:`` output, which keeps the
last frame and counts.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_host.recording import Pause, Retention
from firmware_host.urls import Backend, DeviceURL

__all__ = ["FrameSink", "OutputFormat"]


@dataclass(frozen=True)
class OutputFormat:
    """What an output is opened with: the display rate, the frame ``size`` (height,
    width), and for a recorded output its segments and retention."""

    fps: float = 25.0
    size: tuple[int, int] = (576, 720)
    segment_s: float = 600.0
    retention: Retention | None = None


class FrameSink(Backend):
    """Keeps the last frame written and a count (no window, no file): ``null:``.

    Attributes
    ----------
    RECORDING : bool
        The URL names a recording's base (checked as a path written).
    pause : Pause or None
        A recorded output's pause after a disk failure.
    """

    FORM = "null:"
    RECORDING = False
    pause: Pause | None = None

    def __init__(self) -> None:
        self.n_frames = 0
        self.last: np.ndarray | None = None

    @classmethod
    def from_url(cls, url: DeviceURL, fmt: OutputFormat) -> FrameSink:
        """The output named by ``url`` (its class is the registry's for the scheme)."""
        return cls()

    def attach(self, pipe) -> None:
        """Told the receive pipeline writing to it (the live view shows its state)."""

    def write(self, frame: np.ndarray) -> None:
        self.last = frame
        self.n_frames += 1

    def close(self) -> Path | None:
        """Finish the output; the file written, if any."""
        return None
