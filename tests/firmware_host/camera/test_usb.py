"""pyusb on a fake backend: finding the UVC camera, its descriptors, resetting it."""

from __future__ import annotations

from firmware_host.camera.usb import describe, find_camera, reset_device, video_nodes

from ..fakes import FakeUSBBackend

CAMS = [{"vendor": 0x046D, "product": 0x0825, "serial": "A1B2", "manufacturer": "Logitech",
         "name": "HD Webcam C270", "bus": 1, "address": 4},
        {"vendor": 0x046D, "product": 0x0825, "serial": "HEAD01", "manufacturer": "Logitech",
         "name": "HD Webcam C270", "bus": 2, "address": 7}]


def test_find_by_vendor_product_serial():
    be = FakeUSBBackend(CAMS)
    assert find_camera(0x046D, 0x0825, backend=be).bus == 1
    dev = find_camera(0x046D, 0x0825, "HEAD01", backend=be)
    assert (dev.bus, dev.address) == (2, 7)
    assert find_camera(0x046D, 0x0825, "NOPE", backend=be) is None
    assert find_camera(0x0403, 0x6001, backend=be) is None      # not a video device
    assert be.claimed == []


def test_descriptors():
    be = FakeUSBBackend(CAMS)
    d = describe(find_camera(serial="HEAD01", backend=be))
    assert d["vendor"] == "046d" and d["product"] == "0825"
    assert d["manufacturer"] == "Logitech" and d["product_name"] == "HD Webcam C270"
    assert d["serial"] == "HEAD01"
    assert [(i["class"], i["subclass"]) for i in d["interfaces"]] == [(0x0E, 1), (0x0E, 2)]
    assert be.claimed == []        # reading descriptors claims nothing


def test_reset_never_claims_streaming_interface():
    be = FakeUSBBackend(CAMS)
    dev = find_camera(serial="A1B2", backend=be)
    assert reset_device(dev)
    assert be.resets == [0] and be.claimed == []
    be.wedged.add(1)
    assert not reset_device(find_camera(serial="HEAD01", backend=be))   # logged, no raise


def test_video_nodes_from_sysfs(tmp_path):
    be = FakeUSBBackend(CAMS)
    dev = find_camera(serial="HEAD01", backend=be)
    usbdev = tmp_path / "devices" / "usb2" / "2-1"
    intf = usbdev / "2-1:1.0"
    intf.mkdir(parents=True)
    (usbdev / "busnum").write_text("2\n")
    (usbdev / "devnum").write_text("7\n")
    v4l = tmp_path / "video4linux"
    for n in ("video0", "video1"):
        (v4l / n).mkdir(parents=True)
        (v4l / n / "device").symlink_to(intf)
    other = tmp_path / "devices" / "usb1" / "1-1"
    (other / "1-1:1.0").mkdir(parents=True)
    (other / "busnum").write_text("1\n")
    (other / "devnum").write_text("4\n")
    (v4l / "video2").mkdir()
    (v4l / "video2" / "device").symlink_to(other / "1-1:1.0")
    assert video_nodes(dev, v4l) == ["/dev/video0", "/dev/video1"]
