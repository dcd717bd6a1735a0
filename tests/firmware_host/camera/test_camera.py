"""Cameras: the mock camera and its faults, the file camera, V4L2 on a fake layer, controls."""

from __future__ import annotations

import errno
import time

import cv2
import numpy as np
import pytest

from firmware_host.camera import (
    CameraGone,
    CameraMissing,
    CameraTimeout,
    CorruptFrame,
    Frame,
    open_camera,
)
from firmware_host.camera.base import encode_frame
from firmware_host.camera.controls import CONTROLS, V4L2Controls, lock_controls

from ..fakes import FakeV4L2


def _read_n(cam, n, timeout=1.0):
    out = []
    while len(out) < n:
        try:
            out.append(cam.read(timeout))
        except CorruptFrame:
            pass
    return out


def test_mock_plays_grid_at_720x576_25fps(mock_base):
    cam = open_camera(mock_base)
    frames = _read_n(cam, 13)
    assert all(f.image.shape == (576, 720, 3) and f.image.dtype == np.uint8 for f in frames)
    seqs = [f.seq for f in frames]
    ts = np.array([f.timestamp for f in frames])
    assert np.all(np.diff(seqs) > 0) and np.all(np.diff(ts) > 0)
    # a slow (loaded) reader skips frames, and each skip is counted
    assert all(b.dropped == b.seq - a.seq - 1 for a, b in zip(frames, frames[1:], strict=False))
    period = np.diff(ts) / np.diff(seqs)
    assert np.allclose(period, 0.04, atol=1e-6)         # paced at 25 fps on the device clock
    assert frames[0].image.std() > 10                     # a real picture, not a test card


def test_mock_delivers_newest_and_counts_dropped(mock_base):
    cam = open_camera(mock_base)
    a = cam.read()
    time.sleep(0.25)
    b = cam.read()
    assert b.seq - a.seq >= 5 and b.dropped == b.seq - a.seq - 1
    assert cam.stats["dropped"] == b.dropped


def test_mock_missing_then_present(mock_base):
    url = mock_base + "&missing=0.3"
    with pytest.raises(CameraMissing):
        open_camera(url)
    time.sleep(0.35)
    assert open_camera(url).read().image.shape == (576, 720, 3)


def test_mock_unplug_and_return(mock_base):
    url = mock_base + "&unplug_at=0.2&unplug_for=0.3"
    cam = open_camera(url)
    with pytest.raises(CameraGone):
        for _ in range(20):
            cam.read()
    with pytest.raises(CameraMissing):
        open_camera(url)
    time.sleep(0.35)
    assert open_camera(url).read() is not None


def _until(cam, t):
    while cam._t() < t:
        time.sleep(0.01)


def test_mock_stall_times_out_then_resumes(mock_base):
    cam = open_camera(mock_base + "&stall_at=0.3&stall_for=1.5")
    cam.read()
    _until(cam, 0.35)
    with pytest.raises(CameraTimeout):
        while cam._t() < 1.7:                 # (a starved test process may overshoot)
            cam.read(0.1)
    _until(cam, 1.85)
    f = cam.read(1.0)
    assert f.dropped >= 20       # what the device produced during the stall is gone


def test_mock_corrupt_frames_and_timestamp_jumps(mock_base):
    cam = open_camera(mock_base + "&corrupt_every=4&jump=" +
                      ",".join(f"{i}:5.0" for i in range(30, 36)))
    seen = []
    while not seen or seen[-1].seq < 45:
        seen.append(cam.read())
    truncated = [f for f in seen if f.seq % 4 == 0 and (f.seq // 4) % 2 and f.seq]
    assert truncated                  # delivered like a cut-short USB transfer ...
    for f in truncated:               # ... and refused when decoded
        with pytest.raises(CorruptFrame, match="truncated"):
            f.decode(1)
    noise = [f for f in seen if f.seq and f.seq % 8 == 0]
    assert all(f.image.std() > 45 for f in noise)          # noise: the tracker will lose it
    ts = {f.seq: f.timestamp for f in seen}
    assert any(30 <= n < 36 and ts[n] - (n / 25 + cam.epoch) > 4.0 for n in ts)


def test_mock_bgr_truncated_frames_refused_by_the_layer(mock_base):
    cam = open_camera(mock_base + "&format=BGR&corrupt=3,5")
    _read_n(cam, 8)
    assert cam.stats["corrupt"] >= 1


@pytest.mark.parametrize("fmt, tol", [("MJPG", 4.0), ("YUYV", 3.0)])
def test_mock_encoded_frames_decode_to_the_clip(grid_dir, fmt, tol):
    """MJPEG and YUYV buffers, at the clip's own size, decode to its frames (within the
    coding loss), in full and straight at half size."""
    from vsynth.video import read_frames

    clip = sorted((grid_dir / "video").glob("*.mpg"))[0]
    src = read_frames(clip)
    cam = open_camera(f"mock://?clips={grid_dir}&n=1&fps=200&format={fmt}")
    assert (cam.width, cam.height) == (360, 288)
    for f in _read_n(cam, 6):
        assert f.format == fmt and isinstance(f.data, bytes)
        full = f.decode(0)
        err = np.abs(full.astype(np.float32) - src[f.seq]).mean()
        assert full.shape == (288, 360, 3) and err < tol
        half = f.decode(1)
        ref = cv2.resize(src[f.seq], (180, 144), interpolation=cv2.INTER_AREA)
        assert half.shape == (144, 180, 3)
        assert np.abs(half.astype(np.float32) - ref).mean() < tol + 1.5


def test_frame_of_another_size_or_format_is_corrupt(grid_dir):
    cam = open_camera(f"mock://?clips={grid_dir}&n=1&fps=200&switch_at=4")
    frames = _read_n(cam, 8)
    for f in frames:
        if f.seq < 4:
            assert f.decode(1).shape == (144, 180, 3)
        else:
            with pytest.raises(CorruptFrame):
                f.decode(1)
    big = Frame(encode_frame(np.zeros((576, 720, 3), np.uint8), "MJPG"), 0, 0.0, 0, "MJPG",
                360, 288)
    with pytest.raises(CorruptFrame, match="expected"):
        big.decode(0)
    with pytest.raises(CorruptFrame):
        Frame(b"\xff\xd8garbage\xff\xd9", 0, 0.0, 0, "MJPG", 360, 288).decode(0)


def test_file_camera_scales_and_loops(grid_dir):
    clip = sorted((grid_dir / "video").glob("*.mpg"))[0]
    cam = open_camera(f"file://{clip}?loop=1&fps=0&scale=2")
    frames = [cam.read() for _ in range(80)]
    assert frames[0].image.shape == (576, 720, 3)
    assert frames[-1].seq == 79 and cam.stats["dropped"] == 0
    with pytest.raises(CameraGone):
        once = open_camera(f"file://{clip}?fps=0")
        for _ in range(100):
            once.read()


def test_bad_urls_name_the_problem():
    with pytest.raises(ValueError, match="unknown camera scheme"):
        open_camera("rtsp://x")
    with pytest.raises(ValueError, match="exposre"):
        open_camera("mock://?exposre=3")
    with pytest.raises(CameraMissing):
        open_camera("file:///nonexistent.mpg")


# ---- V4L2 on the fake layer -------------------------------------------------------------
def _v4l2(dev, **kw):
    url = "v4l2:///dev/video0?width=720&height=576&fps=25&format=MJPG&buffers=3&timeout=0.3"
    return open_camera(url, capture_factory=dev.capture_factory, ioctl=dev.ioctl,
                       opener=dev.opener, exists=dev.exists, **kw)


def test_v4l2_newest_frame_and_driver_gaps():
    dev = FakeV4L2(gaps={5, 6})
    cam = _v4l2(dev)
    try:
        assert dev.buffersize == 3
        frames = [cam.read(1.0) for _ in range(6)]
        seqs = [f.seq for f in frames]
        assert seqs == sorted(seqs) and 5 not in seqs and 6 not in seqs
        assert cam.stats["dropped"] >= 2
        time.sleep(0.2)                      # the consumer is slow: only the newest survives
        f = cam.read(1.0)
        assert f.dropped >= 3
        now = time.monotonic()
        assert now - 2.0 < f.timestamp <= now
    finally:
        cam.close()
    assert dev.released == 1


def test_v4l2_corrupt_stall_and_unplug():
    dev = FakeV4L2(fail={3})
    cam = _v4l2(dev)
    try:
        kinds = []
        for _ in range(6):
            try:
                kinds.append(cam.read(1.0).seq)
            except CorruptFrame:
                kinds.append("corrupt")
        assert cam.stats["corrupt"] == 1           # raised to the reader if it was waiting
        dev.stalled = True
        time.sleep(0.4)
        with pytest.raises(CameraTimeout):
            for _ in range(5):
                cam.read(0.35)
        dev.stalled = False
        assert cam.read(1.0) is not None
        dev.present = False
        with pytest.raises(CameraGone):
            for _ in range(50):
                cam.read(0.5)
    finally:
        cam.close()
    with pytest.raises(CameraMissing):
        _v4l2(dev)


def test_v4l2_locks_controls_auto_off_first():
    dev = FakeV4L2()
    cam = _v4l2(dev, controls={"exposure_time_absolute": 156, "white_balance_temperature": 4600,
                               "focus_absolute": 30, "gain": 0})
    cam.close()
    names = [n for n, _ in dev.set_log]
    assert names.index("auto_exposure") < names.index("exposure_time_absolute")
    assert names.index("white_balance_automatic") < names.index("white_balance_temperature")
    assert dev.controls[CONTROLS["auto_exposure"]] == 1
    assert cam.controls["exposure_time_absolute"] == 156
    assert "focus_absolute" not in cam.controls     # this camera has no focus: skipped, no crash


def test_controls_report_unsupported_and_errors():
    dev = FakeV4L2(controls={CONTROLS["gain"]: 0})
    ctl = V4L2Controls("/dev/video0", ioctl=dev.ioctl, opener=dev.opener)
    assert lock_controls(ctl, {"gain": 3, "brightness": 1}) == {"gain": 3}
    with pytest.raises(OSError) as e:
        ctl.get("brightness")
    assert e.value.errno == errno.EINVAL
    with pytest.raises(ValueError, match="unknown camera control"):
        ctl.set("zoom_magic", 1)
