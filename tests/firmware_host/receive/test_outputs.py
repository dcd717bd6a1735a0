"""The receiver's live outputs: the HTTP page in headless Chromium, a v4l2loopback device
(a fake node), the bounded live-view server."""

from __future__ import annotations

import ctypes
import os
import secrets
import socket
import time
import urllib.error
import urllib.request

import cv2
import numpy as np
import pytest

from firmware_host.receive.liveview import MAX_CLIENTS, LiveView
from firmware_host.receive.outputs import StdoutOutput, open_output
from firmware_host.receive.pipeline import ReceivePipeline
from firmware_host.receive.v4l2out import FOURCC, VIDIOC_S_FMT, V4L2Format, V4L2Output
from tests.browser import chromium_page
from vsynth.codec import PlayoutState
from vsynth.paths import default_model_path

from ..harness import Run, TrajectorySender, free_udp_port, receive_config


@pytest.fixture
def browser_page(tmp_path):
    yield from chromium_page(tmp_path / "chromium-profile", 800, 400)


def _until(page, expr, timeout=20.0):
    end = time.monotonic() + timeout
    while not page.evaluate(expr):
        assert time.monotonic() < end, f"timed out waiting for {expr}"
        time.sleep(0.05)


def test_live_page_shows_the_face_changing(browser_page, tmp_path):
    key = secrets.token_bytes(32)
    (tmp_path / "k").write_text(key.hex())
    (tmp_path / "k").chmod(0o600)
    port = free_udp_port()
    view = LiveView("http://127.0.0.1:0/")
    assert view.address[0] == "127.0.0.1"
    model = default_model_path()
    rx = Run("receive", receive_config(model, f"udp://@:{port}",
                                       link__key_file=str(tmp_path / "k")), output=view)
    tx = TrajectorySender(model, port, key)
    errors = []
    browser_page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        browser_page.goto(f"http://127.0.0.1:{view.address[1]}/")
        _until(browser_page, "document.getElementById('link').textContent === 'good'")
        face = browser_page.locator("#face")
        seen0 = browser_page.evaluate("window.liveSeen.size")
        a = cv2.imdecode(np.frombuffer(face.screenshot(), np.uint8), cv2.IMREAD_COLOR)
        time.sleep(2.0)
        b = cv2.imdecode(np.frombuffer(face.screenshot(), np.uint8), cv2.IMREAD_COLOR)
        seen1 = browser_page.evaluate("window.liveSeen.size")
        bitrate = browser_page.evaluate("document.getElementById('bitrate').textContent")
        page_errors = browser_page.evaluate("window.liveErrors")
    finally:
        tx.close()
        rx.finish()
    assert a.shape == b.shape == (144, 180, 3)          # the receiver's output size
    assert np.abs(a.astype(int) - b.astype(int)).mean() > 0.5     # the face moved
    assert seen1 - seen0 >= 20, (seen0, seen1)          # frames kept coming for 2 s
    assert bitrate.endswith("bit/s") and int(bitrate.split()[0]) > 100
    assert errors == [] and page_errors == 0


def test_live_view_bounds_its_connections():
    view = LiveView("http://127.0.0.1:0/")
    socks = []
    try:
        for _ in range(MAX_CLIENTS):          # streaming clients hold every slot
            s = socket.create_connection(view.address)
            s.sendall(b"GET /stream HTTP/1.1\r\nHost: x\r\n\r\n")
            socks.append(s)
        time.sleep(0.2)
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(f"http://127.0.0.1:{view.address[1]}/state", timeout=5)
        assert e.value.code == 503 and view.summary()["refused"] >= 1
    finally:
        for s in socks:
            s.close()
    time.sleep(1.5)                           # the streams notice their clients gone
    assert urllib.request.urlopen(f"http://127.0.0.1:{view.address[1]}/state",
                                  timeout=5).status == 200
    view.close()


def test_v4l2_output_sets_the_format_then_writes_frames(tmp_path):
    node = tmp_path / "video10"              # the fake device node: a real file
    calls = []

    def ioctl(fd, request, arg):
        assert fd >= 0
        f = V4L2Format.from_buffer_copy(bytes(arg))
        calls.append((request, f.type, f.fmt.pix.width, f.fmt.pix.height,
                      f.fmt.pix.pixelformat, f.fmt.pix.sizeimage))
        return 0

    def opener(path, flags):
        assert path == "/dev/video10" and flags & os.O_WRONLY
        return os.open(node, os.O_WRONLY | os.O_CREAT, 0o600)

    out = V4L2Output("v4l2:///dev/video10", (144, 180), ioctl=ioctl, opener=opener)
    frames = [np.full((144, 180, 3), (40 * i, 100, 200 - 40 * i), np.uint8) for i in range(3)]
    for f in frames:
        out.write(f)
    out.write(np.zeros((288, 360, 3), np.uint8))        # another size is scaled
    out.close()
    assert ctypes.sizeof(V4L2Format) == 208 and VIDIOC_S_FMT == 0xC0D05605
    assert calls == [(VIDIOC_S_FMT, 2, 180, 144, FOURCC["YUYV"][0], 180 * 144 * 2)]
    data = node.read_bytes()
    assert len(data) == 4 * 180 * 144 * 2 and out.n_frames == 4
    yuyv = np.frombuffer(data[:180 * 144 * 2], np.uint8).reshape(144, 180, 2)
    back = cv2.cvtColor(yuyv, cv2.COLOR_YUV2BGR_YUY2)
    assert np.abs(back.astype(int) - frames[0].astype(int)).max() <= 8


def test_v4l2_output_refuses_a_node_that_is_no_v4l2_device(tmp_path):
    node = tmp_path / "video11"
    node.write_bytes(b"")
    with pytest.raises(ValueError, match="not a V4L2 output device"):
        V4L2Output("v4l2:///dev/video11", (144, 180),
                   opener=lambda p, fl: os.open(node, os.O_WRONLY))   # real ioctl: ENOTTY


def test_auth_failed_overlay_gives_way_to_link_lost():
    pipe = ReceivePipeline.__new__(ReceivePipeline)     # only the overlay's state
    pipe.remote_status, pipe.local_status, pipe._local_at = "", "auth_failed", 100.0
    lost = PlayoutState.LINK_LOST
    assert pipe._label_text(lost, now=100.5) == "AUTH_FAILED"    # while forgeries arrive
    assert pipe._label_text(lost, now=103.0) == "LINK LOST"      # then: nothing arrives
    assert pipe._label_text(PlayoutState.GOOD, now=100.5) == ""


def test_stdout_output_survives_a_closed_pipe():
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


def test_every_output_shows_the_same_picture(tmp_path, grid_dir):
    """file:, stdout:, http:// and v4l2:// carry the pipeline's frames as they are (no
    output draws anything of its own): each decodes back to the frames written, within
    its format's own loss."""
    import io

    from firmware_host.receive.outputs import FileOutput
    from vsynth.video import read_frames

    clip = sorted((grid_dir / "video").glob("*.mpg"))[0]
    frames = [cv2.resize(f, (180, 144), interpolation=cv2.INTER_AREA)
              for f in read_frames(clip)[:12]]
    raw = io.BytesIO()
    node = tmp_path / "video10"
    v4l2 = V4L2Output("v4l2:///dev/video10", (144, 180), ioctl=lambda fd, req, arg: 0,
                      opener=lambda p, f: os.open(node, os.O_WRONLY | os.O_CREAT, 0o600))
    live = LiveView("http://127.0.0.1:0/")
    files = FileOutput(str(tmp_path / "out.mp4"), 25.0)
    sinks = [StdoutOutput(raw), v4l2, live, files]
    for f in frames:
        for s in sinks:
            s.write(f)
    jpeg = live.next_jpeg(0, 1.0)[2]
    for s in sinks:
        s.close()
    got = {
        "stdout": np.frombuffer(raw.getvalue(), np.uint8).reshape(-1, 144, 180, 3)[-1],
        "v4l2": cv2.cvtColor(np.frombuffer(node.read_bytes(), np.uint8)[-144 * 180 * 2:]
                             .reshape(144, 180, 2), cv2.COLOR_YUV2BGR_YUY2),
        "http": cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR),
        "file": read_frames(next(tmp_path.glob("out.*.mp4")))[-1],
    }
    assert np.array_equal(got["stdout"], frames[-1])
    for name, img in got.items():
        assert img.shape == frames[-1].shape, name
        err = np.abs(img.astype(float) - frames[-1]).mean(-1)
        blocks = err.reshape(18, 8, 20, 9).mean((1, 3))     # nothing drawn anywhere
        assert err.mean() < 4 and blocks.max() < 12, (name, err.mean(), blocks.max())
