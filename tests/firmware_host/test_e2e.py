"""End to end: mock camera (real GRID clips, 720x576, 25 fps) -> ``vsynth-capture`` -> a
real pty serial pair paced at 19200 baud, or UDP on loopback -> ``vsynth-receive`` -> an
MP4. Both daemons run as processes under a fake service manager.

Asserted: every frame accounted for at each stage, the received parameter track equal to
the sender's decoded track, the output video holding every rendered frame, READY / STATUS
/ WATCHDOG received. Measured and printed (not asserted: the machine may be loaded): the
camera-timestamp-to-rendered-frame latency and the sender's CPU time per frame.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

import pytest

from tools.harness.ptyline import Line

from .conftest import REPO
from .fakes import FakeManager
from .harness import KEY_FILE, received_matches_sent

N_FRAMES = 100      # 4 s of camera


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _spawn(module, args, env, log):
    e = {**os.environ, **env, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-m", module, *args], cwd=REPO, env=e,
                            stdout=subprocess.DEVNULL, stderr=open(log, "w"))


@pytest.mark.parametrize("transport", ["udp", "serial"])
def test_end_to_end(transport, box_model, mock_base, tmp_path):
    line = Line(tmp_path) if transport == "serial" else None
    if line is not None:
        rx_link = f"serial://{line.b_link}?baud=19200&write_timeout=0.5"
        tx_link = f"serial://{line.a_link}?baud=19200&write_timeout=0.5"
    else:
        port = _free_udp_port()
        rx_link, tx_link = f"udp://@:{port}", f"udp://127.0.0.1:{port}"
    mgr_rx, mgr_tx = FakeManager(tmp_path / "rx.sock"), FakeManager(tmp_path / "tx.sock")
    out = tmp_path / "received.mp4"
    rx = tx = None
    try:
        rx = _spawn("firmware_host.receive",
                    ["--link", rx_link, "--key-file", KEY_FILE, "--output", f"file:{out}",
                     "--model", str(box_model),
                     "--idle-exit", "1.0", "--stats-file", str(tmp_path / "rx.json"),
                     "--record-params", str(tmp_path / "rx.npz")],
                    mgr_rx.env(watchdog_sec=5), tmp_path / "rx.log")
        assert mgr_rx.wait_for("READY", 180, "1"), (tmp_path / "rx.log").read_text()
        tx = _spawn("firmware_host.capture",
                    ["--camera", mock_base, "--link", tx_link, "--key-file", KEY_FILE,
                     "--model", str(box_model),
                     "--max-frames", str(N_FRAMES), "--stats-file", str(tmp_path / "tx.json"),
                     "--record-params", str(tmp_path / "tx.npz")],
                    mgr_tx.env(watchdog_sec=5), tmp_path / "tx.log")
        assert tx.wait(300) == 0, (tmp_path / "tx.log").read_text()
        assert rx.wait(120) == 0, (tmp_path / "rx.log").read_text()
    finally:
        for p in (tx, rx):
            if p is not None and p.poll() is None:
                p.kill()
        if line is not None:
            line.close()
    st = json.loads((tmp_path / "tx.json").read_text())
    sr = json.loads((tmp_path / "rx.json").read_text())

    # --- the sender: every camera frame is processed or dropped (and counted) ------------
    assert st["taken"] == N_FRAMES == st["processed"]
    assert st["camera_frames"] == st["taken"] + st["queue_dropped"] + st["queued_at_exit"]
    assert st["processed"] == st["coded"] + st["tracking_lost"]
    assert st["frame_index"] == st["coded"] and st["coded"] >= 0.9 * N_FRAMES
    link_dropped = st["link_stats"].get("dropped", 0)
    # --- the receiver: every coded frame is received, lost (seen as a gap) or undecodable -
    first, last = sr["first_index"], sr["last_index"]
    assert first is not None
    assert sr["frames_received"] + sr["lost_frames"] + sr["undecodable"] == last - first + 1
    assert last + 1 <= st["coded"]
    tail = st["coded"] - (last + 1)              # sent after the last frame that arrived
    # --- the received track is the sender's decoded track --------------------------------
    common, mismatch = received_matches_sent(tmp_path / "tx.npz", tmp_path / "rx.npz")
    assert mismatch == 0 and common == sr["frames_received"]
    assert sr["frames_received"] >= 0.8 * st["coded"]
    # --- rendering: every tick is a frame of the output video, each in one state ---------
    pb = sr["playout"]
    states = ("starting", "good", "interpolated", "held", "decaying", "link_lost")
    assert sum(pb[s] for s in states) == sr["ticks"] == sr["output_frames"]
    from firmware_host.recording import recordings
    from vsynth.video import video_info

    videos = recordings(out)
    assert len(videos) == 1, videos
    info = video_info(videos[0])
    assert (info["width"], info["height"]) == (720, 576)
    n_video = sum(1 for _ in __import__("vsynth.video", fromlist=["x"]).iter_frames(videos[0]))
    assert n_video == sr["ticks"]
    # --- the service manager heard both daemons ------------------------------------------
    for mgr in (mgr_tx, mgr_rx):
        assert mgr.times("READY", "1") and mgr.statuses() and mgr.times("WATCHDOG", "1")
        assert mgr.times("STOPPING", "1")
    mgr_rx.close()
    mgr_tx.close()
    print(f"\n[{transport}] sender: {st['camera_frames']} camera frames, {st['processed']} "
          f"processed, {st['queue_dropped']} dropped in the queue, {st['camera_dropped']} "
          f"skipped by the camera (newest frame), {st['coded']} coded, "
          f"{st['tracking_lost']} tracking lost, {st['packets']} packets "
          f"({st['packet_bytes']} B), link dropped {link_dropped}; "
          f"CPU {st['cpu_ms_per_frame']:.1f} ms/frame (p50 {st.get('cpu_ms_p50', 0):.1f}, "
          f"p99 {st.get('cpu_ms_p99', 0):.1f}; whole process "
          f"{st.get('process_cpu_ms_per_frame', 0):.1f} ms/frame), sustained "
          f"{st['fps_sustained']:.1f} fps")
    print(f"[{transport}] receiver: {sr['frames_received']} received, {sr['lost_frames']} "
          f"lost, {sr['undecodable']} undecodable, {tail} not arrived at the end; "
          f"{sr['ticks']} frames rendered ({pb}), concealed {sr['concealed']}; latency "
          f"camera->rendered p50 {sr.get('latency_ms_p50', float('nan')):.0f} ms, p99 "
          f"{sr.get('latency_ms_p99', float('nan')):.0f} ms (camera->decoded p50 "
          f"{sr.get('transit_ms_p50', float('nan')):.0f} ms); render "
          f"{sr['render_ms_per_frame']:.1f} ms/frame")
    time.sleep(0)
