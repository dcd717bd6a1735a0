"""``v4l2:///dev/videoN``: the received face as a webcam, through a v4l2loopback device.

The device is opened for writing, its output format set with ``VIDIOC_S_FMT``
(``V4L2_BUF_TYPE_VIDEO_OUTPUT``, packed YUYV 4:2:2 at the output size: what video
applications read from webcams), then every frame is one ``write`` of ``sizeimage``
bytes. Options: ``format`` (``YUYV``, or ``BGR3`` for raw BGR). The ioctl and open
functions are injectable (tests use a fake device node).
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import stat
from pathlib import Path

import cv2
import numpy as np

from firmware_host.camera.base import fourcc
from firmware_host.camera.controls import iowr
from firmware_host.receive.sink import FrameSink, OutputFormat
from firmware_host.urls import DeviceURL, Spec, read_options, split_url

__all__ = ["V4L2Output", "VIDIOC_S_FMT", "V4L2Format", "check_v4l2_url", "check_v4l2_device",
           "FOURCC"]

V4L2_BUF_TYPE_VIDEO_OUTPUT = 2
V4L2_FIELD_NONE = 1
V4L2_COLORSPACE_SRGB = 8


def _fourcc(s: str) -> int:
    return int.from_bytes(s.encode(), "little")


#: Pixel formats written: name -> (fourcc, bytes a pixel).
FOURCC = {"YUYV": (_fourcc("YUYV"), 2), "BGR3": (_fourcc("BGR3"), 3)}


class V4L2PixFormat(ctypes.Structure):
    _fields_ = [(n, ctypes.c_uint32) for n in (
        "width", "height", "pixelformat", "field", "bytesperline", "sizeimage", "colorspace",
        "priv", "flags", "ycbcr_enc", "quantization", "xfer_func")]


class _FmtUnion(ctypes.Union):
    # the kernel's union holds pointers (struct v4l2_window): 8-byte aligned, 200 bytes
    _fields_ = [("pix", V4L2PixFormat), ("raw", ctypes.c_uint8 * 200),
                ("_align", ctypes.c_uint64)]


class V4L2Format(ctypes.Structure):
    """``struct v4l2_format`` (208 bytes on 64-bit Linux)."""

    _fields_ = [("type", ctypes.c_uint32), ("fmt", _FmtUnion)]


VIDIOC_S_FMT = iowr("V", 5, ctypes.sizeof(V4L2Format))   # 0xC0D05605


_OPTIONS = {"format": Spec(fourcc, "YUYV", "pixel format written", choices=tuple(FOURCC))}


def check_v4l2_url(url: str) -> tuple[str, str]:
    """``(device, format)`` of a ``v4l2:///dev/videoN?format=YUYV`` output URL."""
    u, opts = split_url(url, "output", V4L2Output.FORM, ValueError)
    fmt = read_options(opts, _OPTIONS, "v4l2", "output", ValueError)["format"]
    if not u.path.startswith("/dev/"):
        raise ValueError(f"v4l2:// output needs a device path, e.g. v4l2:///dev/video10: "
                         f"{url!r}")
    return u.path, fmt


def check_v4l2_device(device: str) -> None:
    """``device`` is a character device that opens for writing, non-blocking (as a
    v4l2loopback device does; nothing is written); ValueError naming it otherwise."""
    try:
        st = os.stat(device)
        if not stat.S_ISCHR(st.st_mode):
            raise ValueError(f"v4l2:// output {device}: not a character device (is "
                             f"{os.path.realpath(device)} a v4l2loopback device?)")
        os.close(os.open(device, os.O_WRONLY | os.O_NONBLOCK | os.O_CLOEXEC))
    except OSError as e:
        raise ValueError(f"v4l2:// output {device}: {e.strerror or e} (is v4l2loopback "
                         "loaded? modprobe v4l2loopback)") from None


class V4L2Output(FrameSink):
    """Write frames to a v4l2loopback device.

    Parameters
    ----------
    url : str
    size : (int, int)
        Output ``(height, width)``; frames of another size are resized.
    ioctl, opener : callable, optional
        :func:`fcntl.ioctl` and :func:`os.open` (injectable).
    """

    FORM = "v4l2:///dev/videoN"
    OPTIONS = _OPTIONS

    @classmethod
    def check(cls, url: DeviceURL, deep: bool = False) -> None:
        """The device opens as at start (:func:`check_v4l2_device`)."""
        check_v4l2_device(check_v4l2_url(url.url)[0])

    @classmethod
    def from_url(cls, url: DeviceURL, fmt: OutputFormat) -> V4L2Output:
        return cls(url.url, fmt.size)

    def __init__(self, url: str, size: tuple[int, int], ioctl=None, opener=None) -> None:
        super().__init__()
        self.device, self.format = check_v4l2_url(url)
        self.height, self.width = size
        fourcc, bpp = FOURCC[self.format]
        self._ioctl = ioctl or fcntl.ioctl
        try:
            self.fd = (opener or os.open)(self.device, os.O_WRONLY | os.O_CLOEXEC)
        except OSError as e:
            raise ValueError(f"v4l2:// output {self.device}: {e.strerror or e} (is "
                             "v4l2loopback loaded? modprobe v4l2loopback)") from None
        f = V4L2Format()
        f.type = V4L2_BUF_TYPE_VIDEO_OUTPUT
        p = f.fmt.pix
        p.width, p.height, p.pixelformat, p.field = self.width, self.height, fourcc, \
            V4L2_FIELD_NONE
        p.bytesperline, p.sizeimage = self.width * bpp, self.width * self.height * bpp
        p.colorspace = V4L2_COLORSPACE_SRGB
        try:
            self._ioctl(self.fd, VIDIOC_S_FMT, f)
        except OSError as e:
            os.close(self.fd)
            what = "not a V4L2 output device" if e.errno == errno.ENOTTY else e.strerror
            raise ValueError(f"v4l2:// output {self.device}: VIDIOC_S_FMT failed: {what}") \
                from None
        self.sizeimage = int(f.fmt.pix.sizeimage) or self.width * self.height * bpp
        self.stats = {"write_errors": 0}

    def _pixels(self, frame: np.ndarray) -> bytes:
        if frame.shape[:2] != (self.height, self.width):
            frame = cv2.resize(frame, (self.width, self.height), interpolation=cv2.INTER_AREA)
        if self.format == "YUYV":
            frame = cv2.cvtColor(frame, cv2.COLOR_BGR2YUV_YUY2)
        return np.ascontiguousarray(frame).tobytes()[: self.sizeimage]

    def write(self, frame: np.ndarray) -> None:
        """One frame; a failed write is counted, never fatal (no reader, a full queue)."""
        data = self._pixels(frame)
        try:
            os.write(self.fd, data)
        except OSError:
            self.stats["write_errors"] += 1
            return
        self.last = frame
        self.n_frames += 1

    def close(self) -> Path | None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
        return None
