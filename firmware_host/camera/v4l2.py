"""``v4l2:///dev/video0?width=720&height=576&fps=25&format=MJPG`` -- a UVC camera via V4L2.

Frames are read by OpenCV (``cv2.VideoCapture(device, cv2.CAP_V4L2)``) with a bounded
open and read timeout and 2-4 driver buffers, in a grabber thread that keeps only the
newest frame: :meth:`V4L2Camera.read` never returns a stale frame, and the frames it skips
(and those the driver skipped, seen as gaps in the buffer timestamps) are counted.
Timestamps are the driver's (``CLOCK_MONOTONIC``) when plausible, else the time of arrival.

Options: ``width``, ``height``, ``fps``, ``format`` (fourcc, ``MJPG`` or ``YUYV``),
``buffers`` (2-4), ``timeout`` (read timeout in seconds, 1.0).

The capture is asked for the format (``CAP_PROP_FOURCC``) and for the driver's buffers
undecoded (``CAP_PROP_CONVERT_RGB = 0``): OpenCV then hands over an MJPEG frame as a 1 x N
byte row and YUYV as (H, W, 2), and the consumer decodes only what it needs
(:meth:`~firmware_host.camera.base.Frame.decode`). A driver that ignores the request and
decodes itself delivers BGR images, which work too.

The capture object is made by an injectable ``capture_factory(device, timeout_ms)``
returning something with the ``cv2.VideoCapture`` interface (``isOpened``, ``read``,
``get``, ``set``, ``release``), and controls go through an injectable ``ioctl``; the tests
supply a fake V4L2 layer for both.
"""

from __future__ import annotations

import logging
import os
import stat
import threading
import time

import cv2

from firmware_host.camera.base import (
    Camera,
    CameraGone,
    CameraMissing,
    CameraTimeout,
    CorruptFrame,
    Frame,
    fourcc,
)
from firmware_host.camera.controls import V4L2Controls, lock_controls
from firmware_host.urls import DeviceURL, Spec

__all__ = ["V4L2Camera", "opencv_capture"]

log = logging.getLogger(__name__)


def opencv_capture(device: str, timeout_ms: int):
    """The real backend: an OpenCV V4L2 capture with bounded open/read timeouts."""
    params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, timeout_ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC,
              timeout_ms]
    return cv2.VideoCapture(device, cv2.CAP_V4L2, params)


class V4L2Camera(Camera):
    """A V4L2 camera (see the module docstring).

    Parameters
    ----------
    url : DeviceURL
    controls : dict of str to int, optional
        Controls to lock after opening (:func:`~firmware_host.camera.controls.lock_controls`).
    capture_factory, ioctl, opener : callable, optional
        Injectable backend (defaults: OpenCV, :func:`fcntl.ioctl`, :func:`os.open`).
    exists : callable, optional
        ``exists(path) -> bool`` for the device node (default :func:`os.path.exists`).
    """

    FORM = "v4l2:///dev/videoN"
    OPTIONS = {"width": Spec(int, 720, "frame width", minval=1),
               "height": Spec(int, 576, "frame height", minval=1),
               "fps": Spec(float, 25.0, "frame rate", above=0),
               "format": Spec(fourcc, "MJPG", "what the camera sends", choices=("MJPG", "YUYV")),
               "buffers": Spec(int, 2, "driver buffers (used: 2-4)", minval=1),
               "timeout": Spec(float, 1.0, "open and read timeout", above=0, unit="s")}

    @classmethod
    def check(cls, url: DeviceURL, deep: bool = False) -> None:
        """A device node that exists is a character device (a missing one is waited for:
        a USB camera may be plugged in later)."""
        device = url.path or "/dev/video0"
        try:
            mode = os.stat(device).st_mode
        except OSError:
            return
        if not stat.S_ISCHR(mode):
            raise ValueError(f"camera {device}: not a character device (a V4L2 camera is "
                             "a device node, e.g. /dev/video0)")

    def __init__(self, url: DeviceURL, controls: dict | None = None, capture_factory=None,
                 ioctl=None, opener=None, exists=None) -> None:
        super().__init__()
        o = url.read(self.OPTIONS)
        self.device = url.path or "/dev/video0"
        self.width, self.height, self.fps = o["width"], o["height"], o["fps"]
        self.format = o["format"]
        self.buffers = min(4, max(2, o["buffers"]))
        self.timeout = o["timeout"]
        self._exists = exists or os.path.exists
        if not self._exists(self.device):
            raise CameraMissing(f"camera {self.device}: no such device")
        factory = capture_factory or opencv_capture
        cap = factory(self.device, int(self.timeout * 1000))
        if cap is None or not cap.isOpened():
            raise CameraMissing(f"camera {self.device}: cannot be opened")
        cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*self.format))
        cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        cap.set(cv2.CAP_PROP_FPS, self.fps)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, self.buffers)
        got = (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))
        if got != (self.width, self.height):
            cap.release()
            raise CameraMissing(f"camera {self.device}: delivers {got[0]}x{got[1]}, not "
                                f"{self.width}x{self.height}")
        self.cap = cap
        self.controls: dict[str, int] = {}
        if controls:
            try:
                ctl = V4L2Controls(self.device, ioctl=ioctl, opener=opener)
                try:
                    self.controls = lock_controls(ctl, controls)
                finally:
                    ctl.close()
            except OSError as e:
                log.warning("camera %s: controls not set: %s", self.device, e)
        self._cv = threading.Condition()
        self._latest: tuple | None = None   # (image or None, seq, timestamp, error)
        self._delivered: int | None = None
        self._seq = -1
        self._t_first: float | None = None
        self._error: Exception | None = None
        self._warned = False
        self._thread = threading.Thread(target=self._grab_loop, daemon=True,
                                        name=f"v4l2 {self.device}")
        self._thread.start()

    # ---- grabber thread ----------------------------------------------------------------
    def _grab_loop(self) -> None:
        fails = 0
        period = 1.0 / self.fps
        while not self.closed:
            t0 = time.monotonic()
            try:
                ok, img = self.cap.read()
                pos = float(self.cap.get(cv2.CAP_PROP_POS_MSEC) or 0.0)
            except cv2.error as e:
                ok, img, pos = False, None, 0.0
                log.debug("camera %s: read error %s", self.device, e)
            now = time.monotonic()
            if self.closed:
                return
            if not ok or img is None:
                fails += 1
                gone = not self._exists(self.device) or fails >= 10
                slow = now - t0 >= 0.9 * self.timeout
                err = (CameraGone(f"camera {self.device}: device vanished") if gone else
                       CameraTimeout(f"camera {self.device}: read timed out") if slow else
                       CorruptFrame(f"camera {self.device}: frame could not be decoded"))
                if isinstance(err, CorruptFrame):
                    self.stats["corrupt"] += 1     # counted here, delivered or not
                with self._cv:
                    self._error = err
                    self._cv.notify_all()
                if gone:
                    return
                if not slow:
                    time.sleep(min(period, 0.05))
                continue
            fails = 0
            ts_dev = pos / 1000.0
            ts = ts_dev if 0 < now - ts_dev < 1.0 else now
            if ts_dev > 0:      # the driver's timestamp gives the sequence (gaps = drops)
                if self._t_first is None:
                    self._t_first = ts_dev
                    seq = 0
                else:
                    seq = max(self._seq + 1, int(round((ts_dev - self._t_first) * self.fps)))
            else:
                seq = self._seq + 1
            self._seq = seq
            with self._cv:
                self._latest = (img, seq, ts)
                self._error = None
                self._cv.notify_all()

    # ---- consumer ----------------------------------------------------------------------
    def read(self, timeout: float = 1.0) -> Frame:
        if self.closed:
            raise CameraGone(f"camera {self.device}: closed")
        deadline = time.monotonic() + timeout
        with self._cv:
            while True:
                lat = self._latest
                if lat is not None and (self._delivered is None or lat[1] > self._delivered):
                    break
                if self._error is not None and not isinstance(self._error, CameraTimeout):
                    err, self._error = self._error, None
                    raise err
                left = deadline - time.monotonic()
                if left <= 0:
                    self.stats["timeouts"] += 1
                    if not self._thread.is_alive():
                        raise CameraGone(f"camera {self.device}: device vanished")
                    raise CameraTimeout(f"camera {self.device}: no frame for {timeout:.2f} s")
                self._cv.wait(left)
            img, seq, ts = lat
            last, self._delivered = self._delivered, seq
        data, fmt = self._buffer(img)
        return self._check(data, seq, ts, last, fmt)

    def _buffer(self, img) -> tuple:
        """``(data, format)`` of what the driver handed over, by its layout."""
        if getattr(img, "ndim", 0) == 3 and img.shape[2] == 3:
            return img, "BGR"
        fmt = "YUYV" if getattr(img, "ndim", 0) == 3 and img.shape[2] == 2 else "MJPG"
        if fmt != self.format and not self._warned:
            self._warned = True
            log.warning("camera %s: delivers %s buffers, not the %s asked for", self.device,
                        fmt, self.format)
        return img.reshape(-1), fmt

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._thread.join(timeout=2 * self.timeout + 0.5)
        try:
            self.cap.release()
        except cv2.error:
            pass

    def info(self) -> dict:
        return {**super().info(), "kind": "v4l2", "device": self.device, "format": self.format,
                "buffers": self.buffers, "controls": self.controls}
