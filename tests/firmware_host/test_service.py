"""Service behaviour: SIGTERM stops cleanly (recordings flushed), a wedged V4L2 camera is
USB-reset and reopened."""

from __future__ import annotations

import json
import signal
import threading
import time

import numpy as np

from firmware_host.camera import open_camera
from firmware_host.sender import CameraWorker, FrameQueue

from .fakes import FakeManager, FakeUSBBackend, FakeV4L2
from .harness import KEY_FILE
from .test_e2e import _spawn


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
    from firmware_host.record import load_stream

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
    w = CameraWorker("v4l2:///dev/video0?timeout=0.2", q, stop, read_timeout=0.2,
                     reopen_interval=0.1, stall_reset=0.5,
                     usb={"vendor": 0x046D, "product": 0x0825, "serial": "HEAD01",
                          "backend": usb_be}, opener=opener)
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


def test_stdout_output_survives_a_closed_pipe():
    import os

    from firmware_host.outputs import StdoutOutput, open_output

    r, wfd = os.pipe()
    out = StdoutOutput(os.fdopen(wfd, "wb", buffering=0))
    img = np.zeros((4, 6, 3), np.uint8)
    out.write(img)
    assert len(os.read(r, 1000)) == img.nbytes
    os.close(r)                       # the player went away
    out.write(img)
    out.write(img)
    assert out.broken and out.n_frames == 1
    assert open_output("null:").write(img) is None
