"""Fake device layers for tests: a V4L2 capture + control ioctls, and a pyusb backend."""

from __future__ import annotations

import ctypes
import errno
import threading
import time

import cv2
import numpy as np
import usb.backend

from firmware_host.camera.base import encode_frame
from firmware_host.camera.controls import CONTROLS, VIDIOC_G_CTRL, VIDIOC_S_CTRL


class FakeV4L2:
    """A V4L2 device: ``capture_factory``, ``ioctl``, ``opener`` and ``exists`` for V4L2Camera.

    Frames are produced at ``fps`` on the monotonic clock; ``gaps`` are sequence numbers the
    "driver" skips; ``fail`` are sequence numbers whose read fails (corrupt); ``stall()`` and
    ``unplug()`` model a wedged and a vanished device.
    """

    def __init__(self, width=720, height=576, fps=25.0, gaps=(), fail=(), controls=None):
        self.width, self.height, self.fps = width, height, fps
        self.gaps, self.fail = set(gaps), set(fail)
        self.present = True
        self.stalled = False
        self.props: dict[int, float] = {}
        self.controls = dict(controls if controls is not None else
                             {CONTROLS[k]: 0 for k in CONTROLS if "focus" not in k})
        self.set_log: list[tuple[str, int]] = []
        self.opened = 0
        self.released = 0
        self.buffersize = None

    # --- capture ------------------------------------------------------------------------
    def capture_factory(self, device, timeout_ms):
        self.opened += 1
        return _FakeCapture(self, timeout_ms / 1000.0)

    def exists(self, path) -> bool:
        return self.present

    # --- controls -----------------------------------------------------------------------
    def opener(self, path):
        if not self.present:
            raise FileNotFoundError(errno.ENOENT, "no such device", path)
        return 99

    def ioctl(self, fd, request, buf):
        names = {v: k for k, v in CONTROLS.items()}
        cid, value = buf.id, buf.value
        if cid not in self.controls:
            raise OSError(errno.EINVAL, "Invalid argument")
        if request == VIDIOC_S_CTRL:
            self.controls[cid] = value
            self.set_log.append((names[cid], value))
        elif request == VIDIOC_G_CTRL:
            buf.value = ctypes.c_int32(self.controls[cid]).value
        else:
            raise OSError(errno.ENOTTY, "bad ioctl")
        return 0


class _FakeCapture:
    def __init__(self, dev: FakeV4L2, timeout: float):
        self.dev, self.timeout = dev, timeout
        self.t0 = time.monotonic()
        self.n = 0
        self.pos = 0.0
        self.open = True
        self.w, self.h = dev.width, dev.height

    def isOpened(self):
        return self.open and self.dev.present

    def set(self, prop, value):
        if prop == cv2.CAP_PROP_BUFFERSIZE:
            self.dev.buffersize = value
        self.dev.props[prop] = value
        return True

    def get(self, prop):
        if prop == cv2.CAP_PROP_FRAME_WIDTH:
            return float(self.w)
        if prop == cv2.CAP_PROP_FRAME_HEIGHT:
            return float(self.h)
        if prop == cv2.CAP_PROP_POS_MSEC:
            return self.pos
        return self.dev.props.get(prop, 0.0)

    def read(self):
        d = self.dev
        if not d.present:
            time.sleep(0.01)
            return False, None
        if d.stalled:
            time.sleep(self.timeout)
            return False, None
        while self.n in d.gaps:
            self.n += 1
        due = self.t0 + self.n / d.fps
        time.sleep(max(0.0, due - time.monotonic()))
        n = self.n
        self.n += 1
        self.pos = 1000.0 * due
        if n in d.fail:
            return False, None
        img = np.full((self.h, self.w, 3), n % 256, np.uint8)
        if self.dev.props.get(cv2.CAP_PROP_CONVERT_RGB, 1) == 0:
            # Like OpenCV's V4L2 backend: the driver's buffer, undecoded.
            fourcc = int(self.dev.props.get(cv2.CAP_PROP_FOURCC, 0))
            fmt = fourcc.to_bytes(4, "little").decode("ascii", "replace")
            data = encode_frame(img, fmt if fmt in ("MJPG", "YUYV") else "MJPG")
            img = (np.frombuffer(data, np.uint8).reshape(self.h, self.w, 2) if fmt == "YUYV"
                   else np.frombuffer(data, np.uint8).reshape(1, -1))
        return True, img

    def release(self):
        self.open = False
        self.dev.released += 1


# ---- pyusb ------------------------------------------------------------------------------
class _Desc:
    def __init__(self, **kw):
        self.__dict__.update(kw)


class FakeUSBBackend(usb.backend.IBackend):
    """Enumerates UVC cameras (and one non-video device) with the given descriptors.

    Each device is a dict ``vendor``, ``product``, ``serial``, ``manufacturer``,
    ``name``, ``bus``, ``address``. Claims, resets and control transfers are recorded;
    :attr:`claimed` must stay empty (pyusb must never claim the streaming interface).
    """

    def __init__(self, devices):
        self.devices = [dict(d) for d in devices] + [
            {"vendor": 0x0403, "product": 0x6001, "serial": "FTDI1", "manufacturer": "FTDI",
             "name": "serial adapter", "bus": 1, "address": 9, "video": False}]
        self.claimed: list[int] = []
        self.resets: list[int] = []
        self.wedged = set()

    def enumerate_devices(self):
        return list(range(len(self.devices)))

    def get_device_descriptor(self, dev):
        d = self.devices[dev]
        return _Desc(bLength=18, bDescriptorType=1, bcdUSB=0x0200, bDeviceClass=0xEF,
                     bDeviceSubClass=2, bDeviceProtocol=1, bMaxPacketSize0=64,
                     idVendor=d["vendor"], idProduct=d["product"], bcdDevice=0x0100,
                     iManufacturer=1, iProduct=2, iSerialNumber=3, bNumConfigurations=1,
                     address=d["address"], bus=d["bus"], port_number=1, port_numbers=(1,),
                     speed=3)

    def get_configuration_descriptor(self, dev, config):
        n = 2 if self.devices[dev].get("video", True) else 1
        return _Desc(bLength=9, bDescriptorType=2, wTotalLength=100, bNumInterfaces=n,
                     bConfigurationValue=1, iConfiguration=0, bmAttributes=0x80,
                     bMaxPower=250, extra_descriptors=[])

    def get_interface_descriptor(self, dev, intf, alt, config):
        video = self.devices[dev].get("video", True)
        if intf >= (2 if video else 1) or alt > 0:
            raise IndexError("no such interface")
        cls, sub = (0x0E, 1 + intf) if video else (0xFF, 0)
        return _Desc(bLength=9, bDescriptorType=4, bInterfaceNumber=intf,
                     bAlternateSetting=0, bNumEndpoints=1, bInterfaceClass=cls,
                     bInterfaceSubClass=sub, bInterfaceProtocol=0, iInterface=0,
                     extra_descriptors=[])

    def get_endpoint_descriptor(self, dev, ep, intf, alt, config):
        if ep > 0:
            raise IndexError("no such endpoint")
        return _Desc(bLength=7, bDescriptorType=5, bEndpointAddress=0x81 + intf,
                     bmAttributes=3 if intf == 0 else 5, wMaxPacketSize=512, bInterval=4,
                     bRefresh=0, bSynchAddress=0, extra_descriptors=[])

    def open_device(self, dev):
        return dev

    def close_device(self, handle):
        pass

    def claim_interface(self, handle, intf):
        self.claimed.append(intf)

    def release_interface(self, handle, intf):
        pass

    def reset_device(self, handle):
        self.resets.append(handle)
        if handle in self.wedged:
            raise usb.core.USBError("reset failed")

    def ctrl_transfer(self, handle, bmRequestType, bRequest, wValue, wIndex, data, timeout):
        assert bRequest == 0x06, "only GET_DESCRIPTOR is expected"
        kind, index = wValue >> 8, wValue & 0xFF
        assert kind == 3, "only string descriptors are read"
        d = self.devices[handle]
        if index == 0:
            raw = bytes([4, 3, 0x09, 0x04])
        else:
            s = {1: d["manufacturer"], 2: d["name"], 3: d["serial"]}[index]
            enc = s.encode("utf-16-le")
            raw = bytes([2 + len(enc), 3]) + enc
        n = min(len(raw), len(data))
        data[:n] = type(data)(data.typecode, raw[:n])
        return n


class FakeManager:
    """A fake service manager: an AF_UNIX datagram socket collecting sd_notify messages."""

    def __init__(self, path):
        import socket

        self.path = str(path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.settimeout(0.1)
        self.messages: list[tuple[float, dict]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._loop, daemon=True)
        self._t.start()

    def _loop(self):
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except OSError:
                continue
            fields = dict(line.split("=", 1) for line in data.decode().splitlines() if "=" in line)
            self.messages.append((time.monotonic(), fields))

    def env(self, watchdog_sec: float | None = None) -> dict:
        e = {"NOTIFY_SOCKET": self.path}
        if watchdog_sec:
            e["WATCHDOG_USEC"] = str(int(watchdog_sec * 1e6))
        return e

    def times(self, key: str, value: str | None = None) -> list[float]:
        return [t for t, f in self.messages if key in f and (value is None or f[key] == value)]

    def statuses(self) -> list[str]:
        return [f["STATUS"] for _, f in self.messages if "STATUS" in f]

    def wait_for(self, key: str, timeout: float, value: str | None = None) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.times(key, value):
                return True
            time.sleep(0.02)
        return False

    def watchdog_expired(self, watchdog_sec: float, now: float | None = None) -> float | None:
        """The time the watchdog expired (no ping for ``watchdog_sec``), else None."""
        pings = self.times("WATCHDOG", "1")
        if not pings:
            return None
        now = time.monotonic() if now is None else now
        for a, b in zip(pings, [*pings[1:], now], strict=True):
            if b - a > watchdog_sec:
                return a + watchdog_sec
        return None

    def close(self):
        self._stop.set()
        self._t.join(1)
        self.sock.close()
