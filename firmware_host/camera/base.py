"""What every camera delivers: :class:`Frame`, the :class:`Camera` interface, its errors.

A camera is opened from a URL (see :func:`firmware_host.camera.open_camera`) and read with
:meth:`Camera.read`, which always returns the *newest* frame (older undelivered frames are
dropped and counted, never queued) with a monotonic timestamp and the device's sequence
number, so gaps are visible as ``Frame.dropped``.

A frame is delivered as the device sent it: an MJPEG buffer (what UVC cameras send at
720x576 and 25 fps), packed YUYV 4:2:2, or an already decoded BGR image. The consumer
decodes it with :meth:`Frame.decode`, at full size or straight at 1/2, 1/4 or 1/8 of it
(libjpeg's scaled IDCT: the tracker needs the face near its model's scale, and a reduced
decode costs a third of a full one), so the decode is part of the consumer's timed work.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import cv2
import numpy as np

from firmware_host.urls import Backend

__all__ = ["Frame", "Camera", "CameraError", "CameraMissing", "CameraGone", "CameraTimeout",
           "CorruptFrame", "FORMATS", "encode_frame", "fourcc"]

#: Frame formats: fourcc -> what ``Frame.data`` holds.
FORMATS = {"MJPG": "JPEG bytes", "YUYV": "packed 4:2:2 bytes (2 per pixel)",
           "BGR": "a decoded (H, W, 3) uint8 image"}

_REDUCED = {0: cv2.IMREAD_COLOR, 1: cv2.IMREAD_REDUCED_COLOR_2,
            2: cv2.IMREAD_REDUCED_COLOR_4, 3: cv2.IMREAD_REDUCED_COLOR_8}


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
    """One captured frame, as the device delivered it.

    Attributes
    ----------
    data : bytes or ndarray
        See :data:`FORMATS`.
    seq : int
        The device's frame sequence number (consecutive frames differ by one).
    timestamp : float
        ``time.monotonic()`` seconds at capture.
    dropped : int
        Frames the device produced since the previous delivered frame and never delivered.
    format : str
        A key of :data:`FORMATS`.
    width, height : int
        The size the camera was configured for; a buffer of another size is corrupt.
    """

    data: object
    seq: int
    timestamp: float
    dropped: int = 0
    format: str = "BGR"
    width: int = 0
    height: int = 0

    def __post_init__(self) -> None:
        if self.format == "BGR" and not self.width:
            self.height, self.width = np.shape(self.data)[:2]

    @property
    def image(self) -> np.ndarray:
        """The frame decoded at full size, (height, width, 3) uint8 BGR."""
        return self.decode(0)

    def decode(self, octave: int = 0) -> np.ndarray:
        """The frame decoded at ``1 / 2**octave`` of its size (octave 0-3).

        Returns
        -------
        image : ndarray, shape (ceil(height / 2**octave), ceil(width / 2**octave), 3), uint8

        Raises
        ------
        CorruptFrame
            For a buffer that is truncated, undecodable or of another size or format.
        """
        octave = min(max(int(octave), 0), 3)
        f = 2 ** octave
        want = (-(-self.height // f), -(-self.width // f))
        if self.format == "MJPG":
            buf = np.frombuffer(self.data, np.uint8)
            # A UVC transfer that lost packets ends early: no end-of-image marker.
            if len(buf) < 4 or buf[0] != 0xFF or buf[1] != 0xD8 or bytes(buf[-2:]) != b"\xff\xd9":
                raise CorruptFrame(f"frame {self.seq}: truncated or not a JPEG "
                                   f"({len(buf)} bytes)")
            img = cv2.imdecode(buf, _REDUCED[octave])
        elif self.format == "YUYV":
            buf = np.frombuffer(self.data, np.uint8)
            if buf.size != self.height * self.width * 2:
                raise CorruptFrame(f"frame {self.seq}: {buf.size} YUYV bytes, expected "
                                   f"{self.height * self.width * 2}")
            img = cv2.cvtColor(buf.reshape(self.height, self.width, 2), cv2.COLOR_YUV2BGR_YUYV)
            if f > 1:
                img = cv2.resize(img, want[::-1], interpolation=cv2.INTER_AREA)
        elif self.format == "BGR":
            img = self.data
            if f > 1 and isinstance(img, np.ndarray) and img.ndim == 3:
                img = cv2.resize(img, want[::-1], interpolation=cv2.INTER_AREA)
        else:
            raise CorruptFrame(f"frame {self.seq}: unknown format {self.format!r}")
        if (not isinstance(img, np.ndarray) or img.dtype != np.uint8 or img.ndim != 3
                or img.shape[:2] != want):
            raise CorruptFrame(f"frame {self.seq}: decodes to {getattr(img, 'shape', None)}, "
                               f"expected {want} ({self.format} {self.width}x{self.height})")
        return img


def encode_frame(image: np.ndarray, fmt: str, quality: int = 85):
    """What a camera of format ``fmt`` would send for ``image`` (H, W, 3) uint8 BGR."""
    if fmt == "MJPG":
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
        if not ok:
            raise ValueError("JPEG encoding failed")
        return buf.tobytes()
    if fmt == "YUYV":
        return cv2.cvtColor(image, cv2.COLOR_BGR2YUV_YUYV).tobytes()
    if fmt == "BGR":
        return image
    raise ValueError(f"unknown camera format {fmt!r} (one of {', '.join(FORMATS)})")


def fourcc(text: str) -> str:
    """A four-character pixel format code as cameras name it (``mjpg`` -> ``MJPG``)."""
    return text.upper()


class Camera(Backend, ABC):
    """Base class: opened from its URL, ``read(timeout)``, ``close``, counters in ``stats``.

    A subclass is constructed as ``Camera(url, controls=None)`` from a parsed
    :class:`~firmware_host.urls.DeviceURL`; ``controls`` are V4L2 controls to lock (a
    camera without controls, a file or the mock, ignores them).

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

    def _check(self, data, seq: int, timestamp: float, last_seq: int | None,
               fmt: str = "BGR") -> Frame:
        """Validate one frame and count sequence gaps; raises :class:`CorruptFrame`.

        A decoded image is checked here; an encoded buffer is only checked to be bytes (its
        decode, :meth:`Frame.decode`, checks the rest)."""
        if fmt == "BGR":
            bad = (not isinstance(data, np.ndarray) or data.dtype != np.uint8 or data.ndim != 3
                   or data.shape != (self.height, self.width, 3))
        else:
            bad = not isinstance(data, (bytes, bytearray, memoryview, np.ndarray)) or not len(data)
        if bad:
            self.stats["corrupt"] += 1
            shape = getattr(data, "shape", None)
            raise CorruptFrame(f"frame {seq}: unusable {fmt} frame (shape {shape}, expected "
                               f"{self.width}x{self.height})")
        dropped = 0 if last_seq is None else max(0, seq - last_seq - 1)
        self.stats["dropped"] += dropped
        self.stats["frames"] += 1
        return Frame(data, seq, timestamp, dropped, fmt, self.width, self.height)
