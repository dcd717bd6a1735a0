"""Finding the UVC camera with pyusb, reading its descriptors, resetting a wedged device.

pyusb never claims an interface here: the kernel's ``uvcvideo`` driver owns the streaming
interface and only a port reset (``USBDEVFS_RESET`` through :meth:`usb.core.Device.reset`)
is issued. The backend is injectable (tests enumerate a fake UVC device).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import usb.core
import usb.util

__all__ = ["UVC_CLASS", "find_camera", "describe", "reset_device", "video_nodes"]

log = logging.getLogger(__name__)

UVC_CLASS = 0x0E   # USB video class; subclass 1 = control, 2 = streaming


def _string(dev, index: int) -> str | None:
    if not index:
        return None
    try:
        return usb.util.get_string(dev, index)
    except (usb.core.USBError, ValueError, NotImplementedError):
        return None


def find_camera(vendor: int | None = None, product: int | None = None,
                serial: str | None = None, backend=None):
    """The first USB video device matching vendor / product / serial, or None.

    Parameters
    ----------
    vendor, product : int, optional
        ``idVendor`` / ``idProduct``.
    serial : str, optional
        Matched against the serial-number string descriptor.
    backend : usb.backend.IBackend, optional
    """
    kw = {}
    if vendor is not None:
        kw["idVendor"] = vendor
    if product is not None:
        kw["idProduct"] = product
    try:
        devices = list(usb.core.find(find_all=True, backend=backend, **kw))
    except usb.core.NoBackendError:
        log.warning("pyusb: no USB backend (libusb) available")
        return None
    for dev in devices:
        if not _is_video(dev):
            continue
        if serial is not None and _string(dev, dev.iSerialNumber) != serial:
            continue
        return dev
    return None


def _is_video(dev) -> bool:
    try:
        for cfg in dev:
            for intf in cfg:
                if intf.bInterfaceClass == UVC_CLASS:
                    return True
    except (usb.core.USBError, NotImplementedError):
        return False
    return False


def describe(dev) -> dict:
    """Descriptors of a device as a JSON-able dict (ids, strings, video interfaces)."""
    out = {"vendor": f"{dev.idVendor:04x}", "product": f"{dev.idProduct:04x}",
           "bcd_device": f"{dev.bcdDevice:04x}", "bus": dev.bus, "address": dev.address,
           "manufacturer": _string(dev, dev.iManufacturer),
           "product_name": _string(dev, dev.iProduct),
           "serial": _string(dev, dev.iSerialNumber), "interfaces": []}
    for cfg in dev:
        for intf in cfg:
            out["interfaces"].append({
                "number": intf.bInterfaceNumber, "alt": intf.bAlternateSetting,
                "class": intf.bInterfaceClass, "subclass": intf.bInterfaceSubClass,
                "endpoints": [f"{ep.bEndpointAddress:02x}" for ep in intf]})
    return out


def reset_device(dev) -> bool:
    """Reset a wedged camera (a USB port reset; no interface is claimed). True if it worked."""
    try:
        dev.reset()
        return True
    except (usb.core.USBError, NotImplementedError, OSError) as e:
        log.warning("USB reset of %04x:%04x failed: %s", dev.idVendor, dev.idProduct, e)
        return False
    finally:
        usb.util.dispose_resources(dev)


def video_nodes(dev, sysfs: str | os.PathLike = "/sys/class/video4linux") -> list[str]:
    """The ``/dev/videoN`` nodes of a USB device (matched on bus and address in sysfs)."""
    out = []
    root = Path(sysfs)
    if not root.is_dir():
        return out
    for node in sorted(root.iterdir()):
        p = (node / "device").resolve()
        for d in (p, *p.parents):
            bus, addr = d / "busnum", d / "devnum"
            if bus.is_file() and addr.is_file():
                try:
                    if (int(bus.read_text()) == dev.bus
                            and int(addr.read_text()) == dev.address):
                        out.append(f"/dev/{node.name}")
                except (OSError, ValueError):
                    pass
                break
    return out
