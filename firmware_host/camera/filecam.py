"""``file://clip.mpg?loop=1&fps=25&scale=2`` -- a video file played as a paced camera.

Options: ``loop`` (0: the camera is gone at the end of the file; 1: start again), ``fps``
(pace; default the file's rate, 0 = as fast as read), ``scale`` (resize factor, e.g. 2 to
make a 360x288 GRID clip a 720x576 camera).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import cv2

from firmware_host.camera.base import Camera, CameraGone, CameraMissing, CameraTimeout, Frame
from firmware_host.urls import DeviceURL, Spec
from vsynth.errors import VideoError
from vsynth.video import read_frames, video_info

__all__ = ["FileCamera", "MAX_SIDE"]

#: Largest frame side a file camera delivers (pixels, after scaling).
MAX_SIDE = 4096


class FileCamera(Camera):
    """A video file as a camera (frames paced by the monotonic clock)."""

    FORM = "file://PATH"
    OPTIONS = {"loop": Spec(bool, False, "start again at the end"),
               "fps": Spec(float, None, "pace (default the file's rate; 0: as fast as read)",
                           minval=0),
               "scale": Spec(float, 1.0, "resize factor", above=0, maxval=8)}

    @classmethod
    def check(cls, url: DeviceURL, deep: bool = False) -> None:
        """A readable regular file whose first frame decodes, and not bigger than
        :data:`MAX_SIDE` pixels a side once scaled."""
        if not os.path.isfile(url.path) or not os.access(url.path, os.R_OK):
            raise ValueError(f"file camera: {url.path}: not a readable file")
        cap = cv2.VideoCapture(url.path)
        try:
            ok, img = cap.read()
        finally:
            cap.release()
        if not ok or img is None:
            raise ValueError(f"file camera: {url.path}: not a video (no frame decodes)")
        side = max(img.shape[:2]) * url.read(cls.OPTIONS)["scale"]
        if side > MAX_SIDE:
            raise ValueError(f"file camera: {url.path} scaled is {side:.0f} pixels a side "
                             f"(at most {MAX_SIDE})")

    def __init__(self, url: DeviceURL, controls: dict | None = None) -> None:
        super().__init__()
        o = url.read(self.OPTIONS)
        path = Path(url.path)
        if not path.is_file():
            raise CameraMissing(f"file camera: {path}: no such file")
        try:
            info = video_info(path)
            self.frames = read_frames(path)
        except VideoError as e:
            raise CameraMissing(f"file camera: {e}") from e
        self.loop = o["loop"]
        self.fps = float(info["fps"] or 25.0) if o["fps"] is None else o["fps"]
        s = o["scale"]
        h, w = self.frames.shape[1:3]
        self.height, self.width = int(round(h * s)), int(round(w * s))
        self._n = 0
        self._t0 = None

    def read(self, timeout: float = 1.0) -> Frame:
        if self.closed:
            raise CameraGone("file camera: closed")
        n = self._n
        if n >= len(self.frames) and not self.loop:
            raise CameraGone(f"file camera: end of file after {n} frames")
        now = time.monotonic()
        if self._t0 is None:
            self._t0 = now
        if self.fps > 0:
            due = self._t0 + n / self.fps
            if due - now > timeout:
                time.sleep(max(timeout, 0))
                self.stats["timeouts"] += 1
                raise CameraTimeout("file camera: next frame not due yet")
            if due > now:
                time.sleep(due - now)
        self._n += 1
        img = self.frames[n % len(self.frames)]
        if img.shape[:2] != (self.height, self.width):
            img = cv2.resize(img, (self.width, self.height), interpolation=cv2.INTER_LINEAR)
        return self._check(img, n, time.monotonic(), n - 1 if n else None)

    def info(self) -> dict:
        return {**super().info(), "kind": "file", "frames": len(self.frames)}
