"""The capture service: SIGTERM stops cleanly (recordings flushed), a wedged V4L2 camera
is USB-reset and reopened by the camera thread."""

from __future__ import annotations

import json
import signal
import threading
import time

from firmware_host.camera import open_camera
from firmware_host.capture.camera_worker import CameraWorker, FrameQueue
from firmware_host.capture.settings import CameraSettings
from firmware_host.recording import load_stream

from ..fakes import FakeManager, FakeUSBBackend, FakeV4L2
from ..harness import KEY_FILE
from ..test_e2e import _spawn


def test_sigterm_flushes_and_exits_0(box_model, mock_base, tmp_path):
    mgr = FakeManager(tmp_path / "n.sock")
    try:
        p = _spawn("firmware_host.capture",
                   ["--camera", mock_base, "--link", "udp://127.0.0.1:9", "--key-file", KEY_FILE,
                    "--model",
                    str(box_model), "--record-params", str(tmp_path / "p.npz"),
                    "--stats-file", str(tmp_path / "s.json")],
                   mgr.env(watchdog_sec=10), tmp_path / "log")
        assert mgr.wait_for("READY", 180, "1"), (tmp_path / "log").read_text()
        time.sleep(1.0)
        p.send_signal(signal.SIGTERM)
        assert p.wait(60) == 0, (tmp_path / "log").read_text()
        assert mgr.wait_for("STOPPING", 2, "1")
    finally:
        if p.poll() is None:
            p.kill()
        mgr.close()
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["processed"] >= 5
    _, a = load_stream(tmp_path / "p.npz")
    assert len(a["index"]) == s["processed"]
    assert "signal SIGTERM: stopping" in (tmp_path / "log").read_text()


def test_wedged_v4l2_camera_is_usb_reset_and_reopened():
    dev = FakeV4L2()
    usb_be = FakeUSBBackend([{"vendor": 0x046D, "product": 0x0825, "serial": "HEAD01",
                              "manufacturer": "Logitech", "name": "C270", "bus": 1,
                              "address": 4}])

    def opener(url, controls=None):
        return open_camera(url, controls, capture_factory=dev.capture_factory,
                           ioctl=dev.ioctl, opener=dev.opener, exists=dev.exists)

    q, stop = FrameQueue(2), threading.Event()
    camera = CameraSettings(url="v4l2:///dev/video0?timeout=0.2", read_timeout=0.2,
                            reopen_interval=0.1, stall_reset=0.5, usb_vendor=0x046D,
                            usb_product=0x0825, usb_serial="HEAD01")
    w = CameraWorker(camera, q, stop, opener=opener, usb_backend=usb_be)
    w.start()
    try:
        assert q.get(2.0) is not None
        dev.stalled = True
        deadline = time.monotonic() + 5
        while w.stats["usb_resets"] == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert w.stats["usb_resets"] >= 1 and usb_be.resets and usb_be.claimed == []
        dev.stalled = False
        deadline = time.monotonic() + 5
        while w.state != "ok" and time.monotonic() < deadline:
            time.sleep(0.05)
        assert w.state == "ok" and w.stats["opens"] >= 2 and w.stats["stalls"] >= 1
        assert w.usb_info["serial"] == "HEAD01"      # descriptors logged at the first open
    finally:
        stop.set()
        w.join(5)
