"""V4L2 camera controls through ``VIDIOC_G_CTRL`` / ``VIDIOC_S_CTRL`` ioctls.

The head-mounted set-up needs a stable appearance, so exposure, white balance and focus
are *locked*: the automatic modes are switched off first, then the manual values set, then
every value read back. The ioctl function is injectable (tests use a fake V4L2 layer).
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import logging
import os

__all__ = ["CONTROLS", "AUTO_OFF", "VIDIOC_G_CTRL", "VIDIOC_S_CTRL", "V4L2Controls", "iowr",
           "lock_controls"]

log = logging.getLogger(__name__)

_BASE = 0x00980900          # V4L2_CID_BASE (user class)
_CAMERA = 0x009A0900        # V4L2_CID_CAMERA_CLASS_BASE

#: Control names (as ``v4l2-ctl`` spells them) to V4L2 control ids.
CONTROLS = {
    "brightness": _BASE + 0,
    "contrast": _BASE + 1,
    "saturation": _BASE + 2,
    "white_balance_automatic": _BASE + 12,
    "gain": _BASE + 19,
    "power_line_frequency": _BASE + 24,
    "white_balance_temperature": _BASE + 26,
    "sharpness": _BASE + 27,
    "auto_exposure": _CAMERA + 1,
    "exposure_time_absolute": _CAMERA + 2,
    "exposure_dynamic_framerate": _CAMERA + 3,
    "focus_absolute": _CAMERA + 10,
    "focus_automatic_continuous": _CAMERA + 12,
}

#: Automatic modes switched off before manual values are written (value = "off").
#: ``auto_exposure`` 1 is V4L2_EXPOSURE_MANUAL.
AUTO_OFF = {"auto_exposure": 1, "white_balance_automatic": 0,
            "focus_automatic_continuous": 0, "exposure_dynamic_framerate": 0}
_MANUAL_OF = {"exposure_time_absolute": "auto_exposure",
              "white_balance_temperature": "white_balance_automatic",
              "focus_absolute": "focus_automatic_continuous"}


class _Control(ctypes.Structure):
    _fields_ = [("id", ctypes.c_uint32), ("value", ctypes.c_int32)]


def iowr(kind: str, nr: int, size: int) -> int:
    """The number of a read-write ioctl (the kernel's ``_IOWR(kind, nr, size)``)."""
    return (3 << 30) | (size << 16) | (ord(kind) << 8) | nr


VIDIOC_G_CTRL = iowr("V", 27, ctypes.sizeof(_Control))   # 0xC008561B
VIDIOC_S_CTRL = iowr("V", 28, ctypes.sizeof(_Control))   # 0xC008561C


class V4L2Controls:
    """Get and set controls of a V4L2 device node.

    Parameters
    ----------
    device : str
        ``/dev/videoN``.
    ioctl : callable, optional
        ``ioctl(fd, request, buffer)`` like :func:`fcntl.ioctl` (the default).
    opener : callable, optional
        ``opener(path) -> fd`` (default ``os.open(path, O_RDWR | O_NONBLOCK)``).
    """

    def __init__(self, device: str, ioctl=None, opener=None) -> None:
        self.device = device
        self._ioctl = ioctl or fcntl.ioctl
        self._close = os.close if opener is None else (lambda fd: None)
        opener = opener or (lambda p: os.open(p, os.O_RDWR | os.O_NONBLOCK))
        self.fd = opener(device)

    @staticmethod
    def cid(name: str) -> int:
        try:
            return CONTROLS[name]
        except KeyError:
            raise ValueError(f"unknown camera control {name!r} (known: "
                             f"{', '.join(sorted(CONTROLS))})") from None

    def get(self, name: str) -> int:
        c = _Control(self.cid(name), 0)
        self._ioctl(self.fd, VIDIOC_G_CTRL, c)
        return int(c.value)

    def set(self, name: str, value: int) -> None:
        c = _Control(self.cid(name), int(value))
        self._ioctl(self.fd, VIDIOC_S_CTRL, c)

    def close(self) -> None:
        if self.fd is not None:
            self._close(self.fd)
            self.fd = None


def lock_controls(ctl: V4L2Controls, values: dict[str, int]) -> dict[str, int]:
    """Switch the automatic modes off, set ``values``, and read everything back.

    Controls the device does not have (``EINVAL``) are logged and skipped, as are values it
    refuses; the result says what the device reports afterwards.

    Returns
    -------
    applied : dict of str to int
        Each control touched and the value read back.
    """
    order = {k: v for k, v in AUTO_OFF.items()
             if k in values or any(_MANUAL_OF.get(m) == k for m in values)}
    order.update(values)
    out = {}
    for name, value in order.items():
        try:
            ctl.set(name, value)
            out[name] = ctl.get(name)
        except OSError as e:
            if e.errno in (errno.EINVAL, errno.ENOTTY):
                log.info("camera %s: control %s not supported", ctl.device, name)
            else:
                log.warning("camera %s: setting %s=%s failed: %s", ctl.device, name, value, e)
            continue
        if out[name] != int(value):
            log.warning("camera %s: %s reads back %d, not %d", ctl.device, name, out[name],
                        value)
    return out
