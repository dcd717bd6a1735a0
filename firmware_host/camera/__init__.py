"""Cameras: ``open_camera(url)`` for V4L2 devices, video files and the mock camera.

==============================================================  =============================
``v4l2:///dev/video0?width=720&height=576&fps=25&format=MJPG``  a UVC camera (OpenCV V4L2)
``file://clip.mpg?loop=1&fps=25&scale=2``                       a video file, paced
``mock://?clips=DIR&missing=2&unplug_at=5&unplug_for=2``        corpus clips + faults
==============================================================  =============================

:data:`CAMERAS` maps each scheme to its class, which declares its options
(``OPTIONS``). Every camera returns the newest :class:`Frame` from :meth:`Camera.read`
with a monotonic timestamp and counts what it skipped; device errors derive from
``OSError``. ``usb``: pyusb discovery, descriptors and resets of a wedged UVC camera.
"""

from __future__ import annotations

from firmware_host.camera.base import (
    Camera,
    CameraError,
    CameraGone,
    CameraMissing,
    CameraTimeout,
    CorruptFrame,
    Frame,
)
from firmware_host.camera.filecam import FileCamera
from firmware_host.camera.mock import MockCamera
from firmware_host.camera.v4l2 import V4L2Camera
from firmware_host.urls import Registry

__all__ = ["open_camera", "CAMERAS", "Camera", "CameraError", "CameraGone", "CameraMissing",
           "CameraTimeout", "CorruptFrame", "Frame"]

#: URL scheme -> camera class (a bad camera URL is a ``ValueError``).
CAMERAS = Registry("camera", ValueError,
                   {"v4l2": V4L2Camera, "file": FileCamera, "mock": MockCamera})


def open_camera(url: str, controls: dict | None = None, **backend) -> Camera:
    """Open the camera named by ``url``.

    Parameters
    ----------
    url : str
        See the module docstring.
    controls : dict of str to int, optional
        V4L2 controls to lock (V4L2 cameras only).
    **backend
        Injectable V4L2 backend (``capture_factory``, ``ioctl``, ``opener``, ``exists``).

    Raises
    ------
    CameraMissing
        The device (or file, or clips folder) is not there.
    ValueError
        A malformed URL or an unknown option (named).
    """
    cls, u = CAMERAS.backend(url)
    return cls(u, controls=controls, **backend)
