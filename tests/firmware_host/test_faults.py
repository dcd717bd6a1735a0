"""Faults the appliance survives, each visible in STATUS, counters and logs.

The real pipelines run in-process (camera thread + pipeline thread) with the real tracker
and codec, on the mock camera playing GRID clips at 720x576. Timings are measured, not
asserted tightly: the machine may be loaded.
"""

from __future__ import annotations

import logging
import os
import re
import threading
import time

import numpy as np
import pytest

from firmware_host.daemon.notify import Notifier
from tools.harness.ptyline import Line
from tools.harness.udpproxy import UdpProxy

from .fakes import FakeManager
from .harness import (
    Run,
    Watcher,
    capture_config,
    receive_config,
    received_matches_sent,
    wait_until,
)


@pytest.fixture
def watcher(box_model):
    w = Watcher(box_model)
    yield w
    w.close()


def test_camera_missing_at_start_then_unplugged_recovers(box_model, mock_base, watcher,
                                                          caplog):
    caplog.set_level(logging.INFO)
    cam = mock_base + "&missing=1.0&unplug_at=2.5&unplug_for=1.2"
    run = Run("capture", capture_config(box_model, cam, watcher.url,
                                        camera__reopen_interval=0.25,
                                        pipeline__status_interval=0.25))
    time.sleep(5.2)
    s = run.finish()
    assert s["camera_open_failures"] >= 3            # missing at start, and while unplugged
    assert s["camera_losses"] == 1 and s["camera_opens"] == 2
    assert s["processed"] > 20 and s["state"] in ("ok", "tracking_lost")
    codes = watcher.codes()
    assert "no_camera" in codes
    assert codes.index("no_camera") < len(codes) - 1 - codes[::-1].index("ok")  # ok again
    # frames flowed after the camera came back
    t_back = max(t for t, c, _ in watcher.status if c == "no_camera")
    assert any(t > t_back for t in watcher.arrival.values())
    # the log tells the story: missing at start, opened, lost once when unplugged, reopened
    changes = [m.groups() for m in (re.match(r"camera \S+: (missing|ok|stalled) \((.*)\)$",
                                             r.getMessage()) for r in caplog.records) if m]
    states = [state for state, _ in changes]
    assert states[:2] == ["missing", "ok"] and states[-1] == "ok", changes
    assert sum(d.startswith("lost:") for _, d in changes) == 1, changes
    assert s["taken"] + s["queue_dropped"] + s["queued_at_exit"] == s["camera_frames"]


def test_camera_stall_is_reset_and_recovers(box_model, mock_base, watcher):
    cam = mock_base + "&stall_at=1.0&stall_for=2.0"
    run = Run("capture", capture_config(box_model, cam, watcher.url, camera__read_timeout=0.3,
                                        camera__stall_reset=0.9,
                                        pipeline__status_interval=0.25))
    time.sleep(4.5)
    s = run.finish()
    assert s["camera_stalls"] >= 1 and s["camera_timeouts"] >= 2
    assert s["camera_opens"] >= 2                   # closed and reopened after stall_reset
    assert any(c == "no_camera" and t.startswith("camera stalled") for _, c, t in
               watcher.status)
    assert s["processed"] > 20


def test_corrupt_frames_timestamp_jumps_and_tracker_errors(box_model, mock_base, watcher):
    from firmware_host.capture.tracking import CameraTracker
    from vsynth.model import load_model

    class Flaky(CameraTracker):
        n = 0

        def track(self, image):
            self.n += 1
            if self.n % 17 == 0:
                raise RuntimeError("simulated tracker bug")
            return super().track(image)

    # 10 fps: every frame is processed even on a loaded machine (a dropped frame would take
    # its corruption or its glitch with it, and the counts below would not see it)
    cam = mock_base.replace("fps=25", "fps=10") + ("&corrupt_every=8&jump=" + ",".join(
        [f"{i}:5.0" for i in range(20, 26)] + [f"{i}:-3.0" for i in range(34, 40)]))
    run = Run("capture", capture_config(box_model, cam, watcher.url, pipeline__max_frames=60,
                                        pipeline__status_interval=0.25),
              tracker=Flaky(load_model(box_model)))
    assert run.wait(180)
    s = run.finish()
    assert s["undecodable"] >= 3                    # truncated MJPEG buffers dropped, counted
    assert s["timestamp_jumps"] >= 2                # bad device stamps replaced, counted
    assert s["processed"] + s["undecodable"] == 60   # every frame taken is accounted for
    assert s["processed"] == s["coded"] + s["tracking_lost"]
    assert s["coded"] >= 35                          # the face is tracked between faults
    assert s["tracker_errors"] == 3                  # logged, counted as lost, no crash
    assert "tracking_lost" in watcher.codes()
    assert s["frame_index"] == s["coded"]


def test_watchdog_expires_when_the_pipeline_hangs(box_model, mock_base, tmp_path):
    from firmware_host.capture.tracking import CameraTracker
    from vsynth.model import load_model

    release = threading.Event()

    class Hanging(CameraTracker):
        n = 0

        def track(self, image):
            self.n += 1
            if self.n == 30:
                self.hung_at = time.monotonic()
                release.wait(20)          # the pipeline hangs here
            return super().track(image)

    mgr = FakeManager(tmp_path / "notify")
    wd = 1.0
    try:
        tracker = Hanging(load_model(box_model))
        run = Run("capture", capture_config(box_model, mock_base, "udp://127.0.0.1:9"),
                  notifier=Notifier(mgr.env(watchdog_sec=wd)), tracker=tracker)
        assert mgr.wait_for("READY", 90, "1")
        assert wait_until(lambda: tracker.n >= 30, 90, step=0.05)
        time.sleep(2.5 * wd)
        pings = mgr.times("WATCHDOG", "1")
        assert [t for t in pings if t < tracker.hung_at], "pinged while frames flowed"
        assert not [t for t in pings if t > tracker.hung_at + 0.1], "pinged while hung"
        expired = mgr.watchdog_expired(wd)        # the manager would now kill and restart
        assert expired is not None and time.monotonic() - max(pings) > wd
        release.set()
        s = run.finish()
        assert s["notify"]["READY"] == 1 and s["notify"]["STATUS"] >= 1
    finally:
        release.set()
        mgr.close()


def _send_receive(box_model, mock_base, tmp_path, rx_url, tx_url, frames=90, **link):
    """Receiver on ``rx_url``, sender of ``frames`` mock frames to ``tx_url`` (both
    recording); returns the sender's and receiver's stats and (common, mismatched) recorded
    frames."""
    rx = Run("receive", receive_config(box_model, rx_url, record__params=str(tmp_path / "rx.npz"),
                                       **link))
    tx = Run("capture", capture_config(box_model, mock_base, tx_url, pipeline__max_frames=frames,
                                       record__params=str(tmp_path / "tx.npz"), **link))
    assert tx.wait(180)
    st = tx.finish()
    time.sleep(0.8)
    sr = rx.finish()
    return st, sr, received_matches_sent(tmp_path / "tx.npz", tmp_path / "rx.npz")


def test_udp_loss_10_percent(box_model, mock_base, tmp_path):
    rx_port_sock = __import__("socket").socket(2, 2)
    rx_port_sock.bind(("127.0.0.1", 0))
    port = rx_port_sock.getsockname()[1]
    rx_port_sock.close()
    proxy = UdpProxy(port, loss=0.10, seed=3)
    key = tmp_path / "link.key"
    key.write_text("hex:" + "5a" * 32 + "\n")     # signed packets (HMAC) through the loss
    key.chmod(0o600)
    try:
        st, sr, (common, mismatch) = _send_receive(
            box_model, mock_base, tmp_path, f"udp://127.0.0.1:{port}?listen=1", proxy.url,
            link__key_file=str(key))
    finally:
        proxy.close()
    assert mismatch == 0 and common == sr["frames_received"]
    last = sr["last_index"]
    # between the first and the last decoded frame every frame is decoded, a visible gap or
    # undecodable; before the first one (HELLO lost, refused) frames are undecodable or
    # lost on the wire unseen, so the whole count is bounded by what was coded
    accounted = sr["frames_received"] + sr["lost_frames"] + sr["undecodable"]
    assert last + 1 - sr["first_index"] <= accounted <= st["coded"]
    assert last + 1 <= st["coded"]
    share = proxy.stats["dropped"] / (proxy.stats["dropped"] + proxy.stats["forwarded"])
    assert 0.03 < share < 0.2
    assert sr["lost_frames"] > 0 and sr["concealed"] > 0
    assert sr["receiver"]["auth_failures"] == 0
    print(f"\nUDP 10% loss: sent {st['coded']} frames, proxy dropped "
          f"{proxy.stats['dropped']} packets, received {sr['frames_received']}, lost "
          f"{sr['lost_frames']}, concealed {sr['concealed']}, playout {sr['playout']}")


@pytest.fixture
def line(tmp_path):
    ln = Line(tmp_path)
    yield ln
    ln.close()


def test_serial_port_vanishes_and_returns(box_model, mock_base, line, tmp_path):
    rx = Run("receive", receive_config(box_model, f"serial://{line.b_link}?baud=19200",
                                       record__params=str(tmp_path / "rx.npz")))
    tx = Run("capture", capture_config(box_model, mock_base,
                                       f"serial://{line.a_link}?baud=19200&write_timeout=0.3",
                                       link__reopen_interval=0.25,
                                       record__params=str(tmp_path / "tx.npz")))
    assert wait_until(lambda: rx.pipe.stats["frames_received"] > 10, 90, step=0.05)
    line.vanish()
    t_gone = time.monotonic()
    assert wait_until(lambda: tx.pipe.link.stats["losses"] >= 1, 5, step=0.05)
    # retried while the port was gone (waited for, not slept on: a loaded machine's
    # sender may take longer than a second to get round to its first retry)
    assert wait_until(lambda: tx.pipe.link.stats["open_failures"] >= 1, 20, step=0.05)
    got_before = rx.pipe.stats["frames_received"]
    line.come_back()
    assert wait_until(lambda: rx.pipe.stats["frames_received"] > got_before + 10, 60, step=0.05)
    st = tx.finish()
    time.sleep(0.5)
    sr = rx.finish()
    assert st["link"]["losses"] >= 1 and st["link"]["opens"] >= 2
    assert st["processed"] > 0 and st["link"]["dropped_down"] > 0   # tracked, not blocked
    assert sr["lost_frames"] > 0                      # the outage is a visible gap
    pb = sr["playout"]
    # the outage is concealed: bridged when the playout buffer holds both sides of the gap
    # (a loaded machine's deep buffer), held or faded otherwise
    assert pb["interpolated"] + pb["held"] + pb["decaying"] + pb["link_lost"] > 0
    common, mismatch = received_matches_sent(tmp_path / "tx.npz", tmp_path / "rx.npz")
    assert mismatch == 0 and common > 20
    print(f"\nserial vanished for {time.monotonic() - t_gone:.1f} s: link {st['link']}")


def test_peer_stops_reading_sender_never_blocks(box_model, mock_base, line):
    tx = Run("capture", capture_config(box_model, mock_base,
                                       f"serial://{line.a_link}?baud=19200&write_timeout=0.2"
                                       "&queue=4", link__bundle=1))   # many packets
    assert wait_until(lambda: tx.pipe.stats["processed"] > 10, 90, step=0.05)
    line.paused.set()                      # nobody reads the line any more ...
    fd = os.open(os.ttyname(line.a_slave), os.O_WRONLY | os.O_NONBLOCK)
    try:                                   # ... and its buffer is full
        while True:
            os.write(fd, b"\0" * 1024)
    except BlockingIOError:
        pass
    finally:
        os.close(fd)
    link = tx.pipe.link.link
    assert wait_until(lambda: link.stats["write_timeouts"] >= 1, 15, step=0.05), link.stats
    n0, t0 = tx.pipe.stats["processed"], time.monotonic()      # the line is blocked now
    time.sleep(2.0)
    n1, t1 = tx.pipe.stats["processed"], time.monotonic()
    st = tx.finish()
    ls = st["link_stats"]
    assert n1 - n0 >= 10, "the pipeline kept tracking while the line was blocked"
    assert ls["write_timeouts"] >= 2 and ls["dropped"] >= 1
    print(f"\npeer not reading: {n1 - n0} frames processed in {t1 - t0:.1f} s, link {ls}")


def test_serial_bit_errors(box_model, mock_base, tmp_path):
    ln = Line(tmp_path, ber=2e-4, seed=5)
    try:
        st, sr, (common, mismatch) = _send_receive(
            box_model, mock_base, tmp_path, f"serial://{ln.b_link}?baud=19200",
            f"serial://{ln.a_link}?baud=19200", frames=150)   # room for a HELLO hit
    finally:
        ln.close()
    assert ln.flips > 0
    assert mismatch == 0                    # a corrupted packet is never decoded as a frame
    assert common == sr["frames_received"] > 50
    assert sr["frames_received"] + sr["lost_frames"] <= st["coded"]
    print(f"\nserial BER 2e-4: {ln.flips} bits flipped, {sr['frames_received']} frames "
          f"received, {sr['lost_frames']} lost, receiver {sr['receiver']}")
    assert np.isfinite(sr.get("latency_ms_p50", 0))
