"""What every camera delivers: :class:`Frame`, the :class:`Camera` interface, its errors.

A camera is opened from a URL (see :func:`firmware_host.camera.open_camera`) and read with
:meth:`Camera.read`, which always returns the *newest* frame (older undelivered frames are
dropped and counted, never queued) with a monotonic timestamp and the device's sequence
number, so gaps are visible as ``Frame.dropped``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from firmware_host.urls import convert_option, refuse_unknown, split_url

__all__ = ["Frame", "Camera", "CameraError", "CameraMissing", "CameraGone", "CameraTimeout",
           "CorruptFrame", "CameraURL", "parse_camera_url"]


class CameraError(OSError):
    """A camera cannot be opened or read (device errors derive from ``OSError``)."""


class CameraMissing(CameraError):
    """The camera is not there (not plugged in, no such device or file)."""


class CameraGone(CameraError):
    """The camera vanished while streaming (unplugged)."""


class CameraTimeout(CameraError):
    """No frame arrived within the read timeout (a stalled camera)."""


class CorruptFrame(CameraError):
    """A frame arrived but is unusable (wrong size, truncated, undecodable)."""


@dataclass
class Frame:
    """One captured frame.

    Attributes
    ----------
    image : ndarray, shape (H, W, 3), uint8, BGR
    seq : int
        The device's frame sequence number (consecutive frames differ by one).
    timestamp : float
        ``time.monotonic()`` seconds at capture.
    dropped : int
        Frames the device produced since the previous delivered frame and never delivered.
    """

    image: np.ndarray
    seq: int
    timestamp: float
    dropped: int = 0


@dataclass(frozen=True)
class CameraURL:
    """A parsed camera URL ``scheme://path?key=value``."""

    scheme: str
    path: str
    options: dict

    def get(self, name: str, default, typ=str):
        """Option ``name`` converted with ``typ``; :class:`ValueError` naming it if bad."""
        return convert_option(self.options, name, default, typ, "camera", ValueError)

    def check(self, allowed: set[str]) -> None:
        """Refuse unknown options, naming them."""
        refuse_unknown(self.options, allowed, f"{self.scheme}:// camera", ValueError)


def parse_camera_url(url: str) -> CameraURL:
    """Split ``v4l2:///dev/video0?width=720`` into scheme, path and options."""
    u, opts = split_url(url, "camera", "v4l2://, file://, mock://", ValueError)
    path = (u.netloc + u.path) if u.scheme == "mock" else u.path
    return CameraURL(u.scheme.lower(), path, opts)


class Camera(ABC):
    """Base class: ``open``, ``read(timeout)``, ``close`` and counters in ``stats``.

    Attributes
    ----------
    width, height : int
        Frame size delivered.
    fps : float
        Nominal frame rate.
    stats : dict of str to int
        ``frames`` delivered, ``dropped`` (sequence gaps), ``corrupt``, ``timeouts``.
    """

    width = 0
    height = 0
    fps = 25.0

    def __init__(self) -> None:
        self.stats = {"frames": 0, "dropped": 0, "corrupt": 0, "timeouts": 0}
        self.closed = False

    @abstractmethod
    def read(self, timeout: float = 1.0) -> Frame:
        """The newest frame, waiting at most ``timeout`` seconds.

        Raises
        ------
        CameraTimeout, CameraGone, CorruptFrame
        """

    def close(self) -> None:
        self.closed = True

    def info(self) -> dict:
        """What the camera is (for logs and STATUS)."""
        return {"width": self.width, "height": self.height, "fps": self.fps}

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _check(self, image, seq: int, timestamp: float, last_seq: int | None) -> Frame:
        """Validate one frame and count sequence gaps; raises :class:`CorruptFrame`."""
        if (not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.ndim != 3
                or image.shape != (self.height, self.width, 3)):
            self.stats["corrupt"] += 1
            shape = getattr(image, "shape", None)
            raise CorruptFrame(f"frame {seq}: unusable image (shape {shape}, expected "
                               f"{(self.height, self.width, 3)})")
        dropped = 0 if last_seq is None else max(0, seq - last_seq - 1)
        self.stats["dropped"] += dropped
        self.stats["frames"] += 1
        return Frame(image, seq, timestamp, dropped)
