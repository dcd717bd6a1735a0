"""Cameras: ``open_camera(url)`` for V4L2 devices, video files and the mock camera.

==============================================================  =============================
``v4l2:///dev/video0?width=720&height=576&fps=25&format=MJPG``  a UVC camera (OpenCV V4L2)
``file://clip.mpg?loop=1&fps=25&scale=2``                       a video file, paced
``mock://?clips=DIR&missing=2&unplug_at=5&unplug_for=2``        corpus clips + faults
==============================================================  =============================

Every camera returns the newest :class:`Frame` from :meth:`Camera.read` with a monotonic
timestamp and counts what it skipped; device errors derive from ``OSError``.
"""

from __future__ import annotations

from firmware_host.camera.base import (
    Camera,
    CameraError,
    CameraGone,
    CameraMissing,
    CameraTimeout,
    CameraURL,
    CorruptFrame,
    Frame,
    parse_camera_url,
)

__all__ = ["open_camera", "Camera", "CameraError", "CameraGone", "CameraMissing",
           "CameraTimeout", "CorruptFrame", "Frame", "CameraURL", "parse_camera_url"]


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
    u = parse_camera_url(url)
    if u.scheme == "v4l2":
        from firmware_host.camera.v4l2 import V4L2Camera
        return V4L2Camera(u, controls=controls, **backend)
    if u.scheme == "file":
        from firmware_host.camera.filecam import FileCamera
        return FileCamera(u)
    if u.scheme == "mock":
        from firmware_host.camera.mock import MockCamera
        return MockCamera(u, url)
    raise ValueError(f"unknown camera scheme {u.scheme!r} in {url!r} (v4l2://, file://, "
                     "mock://)")
