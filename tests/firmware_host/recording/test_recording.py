"""Crash-safe recordings: stamped names, chunked parameter logs, fragmented video,
recovery of crash leftovers, retention; and ``kill -9`` of both daemons mid-recording."""

from __future__ import annotations

import hashlib
import os
import secrets
import signal
import time

import msgpack
import numpy as np

from firmware_host.recording import (
    Retention,
    SegmentedVideo,
    StreamRecorder,
    leftovers,
    load_stream,
    prune,
    read_log,
    recordings,
    recover,
    stamped_path,
)
from firmware_host.recording.memory import release_memory
from vsynth.video import VideoWriter, iter_frames

from ..fakes import FakeManager
from ..harness import free_udp_port
from ..test_e2e import _spawn


def _frame(i, h=64, w=80):
    img = np.zeros((h, w, 3), np.uint8)
    img[:, (i * 3) % w] = 255
    return img


def _count(path) -> int:
    """Frames decodable from a video, up to its first unreadable part."""
    n = 0
    try:
        for _ in iter_frames(path):
            n += 1
    except Exception:
        pass
    return n


def test_stamped_names_never_collide(tmp_path):
    base = tmp_path / "rx.mp4"
    a = stamped_path(base, now=0)
    a.write_bytes(b"x")
    b = stamped_path(base, now=0)
    assert a.name == "rx.19700101T000000Z.mp4" and b.name == "rx.19700101T000000Z-1.mp4"
    b.write_bytes(b"y")
    assert recordings(base) == [a, b]


def test_stream_chunks_and_recovery_after_a_crash(tmp_path):
    base = tmp_path / "p.npz"
    r = StreamRecorder(base, {"role": "t"}, chunk_rows=4)
    for i in range(10):
        r.add(i, i / 25, np.full(3, i, np.float32), True, seq=i)
    assert len(r.files) == 2            # two full chunks finished, the third in its log
    log_path = r.log_path
    assert len(read_log(log_path)[1]) == 2
    # a crash: the process dies without close; a torn record at the end
    r._f.write(msgpack.packb({"index": 10})[:2])
    r._f.flush()
    before = {p: p.read_bytes() for p in r.files}
    r2 = StreamRecorder(base, {"role": "t"}, chunk_rows=4)     # the restart
    assert not log_path.exists() and leftovers(base) == []
    assert all(p.read_bytes() == b for p, b in before.items())  # old files untouched
    r2.add(100, 4.0, np.zeros(3), True, seq=100)
    r2.close()
    header, a = load_stream(base)
    assert list(a["index"]) == [*range(10), 100]
    assert a["params"].shape == (11, 3) and len(header["files"]) == 4


def test_old_partial_log_is_recovered(tmp_path):
    base = tmp_path / "p.npz"
    part = tmp_path / "p.npz.partial"           # what earlier versions left behind
    part.write_bytes(b"".join(msgpack.packb({"index": i, "timestamp": 0.0, "converged": True,
                                             "params": np.ones(2, np.float32).tobytes()})
                              for i in range(3)))
    made = recover(base)
    assert len(made) == 1 and not part.exists()
    assert len(load_stream(made[0])[1]["index"]) == 3


def test_crashed_fragmented_video_is_readable_and_recovered(tmp_path):
    base = tmp_path / "v.mp4"
    w = VideoWriter(stamped_path(base), 25, fragmented=True)
    for i in range(60):
        w.write(_frame(i))
    tmp = w._tmp
    size = tmp.stat().st_size
    with open(tmp, "r+b") as f:             # a torn last fragment
        f.truncate(size - 100)
    n = _count(tmp)
    assert n >= 60 - 25, n                  # readable to within a second before recovery
    w._c = None                             # abandoned, as after kill -9
    made = recover(base)
    assert len(made) == 1 and not tmp.exists()
    assert _count(made[0]) == n
    (tmp_path / ".v.mp4.abc.tmp.mp4").write_bytes(b"\0" * 48)   # unreadable leftover
    assert recover(base) == [] and leftovers(base) == []


def test_segments_and_retention(tmp_path):
    base = tmp_path / "v.mp4"
    v = SegmentedVideo(base, 25, segment_s=1.0)
    for i in range(60):
        v.write(_frame(i))
    v.close()
    files = recordings(base)
    assert [_count(p) for p in files] == [25, 25, 10]
    sizes = [p.stat().st_size for p in files]
    removed = prune(files, keep_mb=(sizes[-1] + sizes[-2] + 1) / 1e6)
    assert removed == files[:1] and recordings(base) == files[1:]
    old = files[1]
    os.utime(old, (time.time() - 3 * 86400,) * 2)
    assert Retention(keep_days=2).apply(base) == [old]
    assert recordings(base) == files[2:]    # the newest is always kept


def test_retention_keeps_the_disk_from_filling(tmp_path, monkeypatch, caplog):
    import firmware_host.recording.retention as retention

    base = tmp_path / "p.npz"
    files = [base.with_name(f"p.20261222T01000{i}Z.npz") for i in range(4)]
    for f in files:
        f.write_bytes(b"x" * 1000)
    free = {"mb": 499.9985}                       # 1.5 kB short of the 500 MB floor

    def fake_free(path):
        return free["mb"] + 0.001 * sum(not f.exists() for f in files)

    monkeypatch.setattr(retention, "free_mb", fake_free)
    keep = Retention(keep_free_mb=500)
    assert keep.apply(base) == files[:2]           # each deletion frees 1 kB: two go
    assert recordings(base) == files[2:]
    assert "under 500 MB free on the disk" in caplog.text
    free["mb"] = 10_000
    assert keep.apply(base) == []                  # room enough: nothing deleted
    free["mb"] = 0
    assert keep.apply(base) == files[2:3]          # a full disk: all but the newest go


# ---- a full disk -----------------------------------------------------------------------
_FULL_DISK = r"""
import json, resource, signal, sys, time
import numpy as np
from firmware_host.recording import SegmentedVideo, StreamRecorder

signal.signal(signal.SIGXFSZ, signal.SIG_IGN)     # a write past the limit: EFBIG, like ENOSPC
soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
folder = sys.argv[1]
video = SegmentedVideo(folder + "/v.mp4", 25, segment_s=0)
rows = StreamRecorder(folder + "/p.npz", {"role": "test"}, chunk_rows=10_000)
for r in (video, rows):
    r.pause.retry_s = 0.5
rng = np.random.default_rng(0)
for i in range(150):
    if i == 50:                                     # the disk fills up...
        resource.setrlimit(resource.RLIMIT_FSIZE, (60_000, hard))
    if i == 100:                                    # ... and is cleared
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        time.sleep(0.6)
    video.write(rng.integers(0, 255, (96, 128, 3), np.uint8))    # noise: big frames
    rows.add(i, i / 25, np.full(200, i, np.float32))
video.close()
rows.close()
print(json.dumps({"video": video.pause.stats(), "rows": rows.pause.stats(),
                  "written": video.n_frames, "rows_written": rows.n}))
"""


def test_a_full_disk_pauses_recording_and_keeps_what_was_written(tmp_path):
    import json
    import subprocess
    import sys

    from ..conftest import REPO

    out = subprocess.run([sys.executable, "-c", _FULL_DISK, str(tmp_path)], cwd=REPO,
                         env={**os.environ, "PYTHONPATH": str(REPO)}, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr          # the writer's caller never sees an error
    r = json.loads(out.stdout.splitlines()[-1])
    assert "paused for 0.5 s" in out.stderr
    for kind in ("video", "rows"):
        assert r[kind]["errors"] >= 1 and r[kind]["dropped"] >= 1
    assert r["written"] + r["video"]["dropped"] == 150
    assert r["rows_written"] + r["rows"]["dropped"] == 150
    assert not leftovers(tmp_path / "v.mp4") and not leftovers(tmp_path / "p.npz")
    videos = recordings(tmp_path / "v.mp4")
    assert len(videos) >= 2                         # the failed file, then a new one
    frames = [_count(v) for v in videos]
    # every frame written before a failure, but for its unfinished fragment (half a second)
    assert 0 <= r["written"] - sum(frames) <= 13 * r["video"]["errors"], (frames, r)
    assert frames[0] >= 20                          # the failed file, recovered
    assert frames[-1] == 50                         # after the disk was cleared
    index = load_stream(tmp_path / "p.npz")[1]["index"]
    assert len(index) == r["rows_written"] and index[0] == 0 and index[-1] == 149
    assert np.all(np.diff(index) > 0)


def test_release_memory_runs():
    assert release_memory() in (True, False)


def test_a_paused_recording_shows_in_the_status_line():
    from firmware_host.recording import Pause, paused_note

    a, b = Pause("a", retry_s=0.3), Pause("b")
    assert paused_note(a, b, None) == ""
    a.failed(OSError(28, "No space left on device"))
    assert paused_note(None, a, b) == ", recording paused (disk)" and a.paused()
    time.sleep(0.35)
    assert paused_note(a, b) == "" and not a.paused()
    assert a.stats() == {"errors": 1, "dropped": 2}     # the failed write and one paused


# ---- kill -9 of both daemons ----------------------------------------------------------
def _digest(paths):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in paths}


def test_kill_9_leaves_readable_recordings_and_restarts_into_new_files(box_model, mock_base,
                                                                         tmp_path):
    key = tmp_path / "link.key"
    key.write_text(secrets.token_hex(32) + "\n")
    key.chmod(0o600)
    port = free_udp_port()
    d = tmp_path / "rec"
    rx_cfg, tx_cfg = tmp_path / "rx.toml", tmp_path / "tx.toml"
    rx_cfg.write_text(f'[link]\nkey_file = "{key}"\n[output]\nwidth = 180\nheight = 144\n')
    tx_cfg.write_text(f'[link]\nkey_file = "{key}"\n[record]\nframes = "{d}/tx.mp4"\n')
    bases = {k: d / k for k in ("rx.mp4", "rx.npz", "tx.mp4", "tx.npz")}

    def start(tag, tx_args=(), rx_args=()):
        mgr_rx, mgr_tx = FakeManager(tmp_path / f"rx{tag}.sock"), FakeManager(
            tmp_path / f"tx{tag}.sock")
        rx = _spawn("firmware_host.receive",
                    ["-c", str(rx_cfg), "--link", f"udp://@:{port}", "--model", str(box_model),
                     "--output", f"file:{bases['rx.mp4']}", "--record-params",
                     str(bases["rx.npz"]), *rx_args], mgr_rx.env(), tmp_path / f"rx{tag}.log")
        tx = _spawn("firmware_host.capture",
                    ["-c", str(tx_cfg), "--camera", mock_base, "--link",
                     f"udp://127.0.0.1:{port}", "--model", str(box_model), "--record-params",
                     str(bases["tx.npz"]), *tx_args], mgr_tx.env(), tmp_path / f"tx{tag}.log")
        return rx, tx, mgr_rx, mgr_tx

    # earlier recordings of every kind, which nothing may touch
    old = set()
    for k, b in bases.items():
        p = stamped_path(b, now=0)
        p.parent.mkdir(parents=True, exist_ok=True)
        if k.endswith(".mp4"):
            with VideoWriter(p, 25) as w:
                w.write(_frame(0))
        else:
            r = StreamRecorder(b, {"role": "old"})
            r.add(0, 0.0, np.zeros(3))
            p = r.close()
        old.add(p)
    digest = _digest(old)
    procs = []
    try:
        # run B: killed mid-recording
        rx, tx, mrx, mtx = start("b")
        procs += [rx, tx]
        assert mrx.wait_for("READY", 120, "1"), (tmp_path / "rxb.log").read_text()
        t_ready = time.monotonic()
        assert mtx.wait_for("READY", 120, "1"), (tmp_path / "txb.log").read_text()
        time.sleep(2.0)
        for p in (tx, rx):
            p.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        for p in (tx, rx):
            p.wait(10)
        left = {k: leftovers(b) for k, b in bases.items()}
        assert all(len(v) == 1 for v in left.values()), left
        # every recording readable up to within a second (25 frames) of the kill
        tx_rows = len(read_log(left["tx.npz"][0])[1])
        rx_rows = len(read_log(left["rx.npz"][0])[1])
        assert tx_rows >= 25 and rx_rows >= tx_rows - 25, (tx_rows, rx_rows)
        n_tx_video = _count(left["tx.mp4"][0])
        assert n_tx_video >= tx_rows - 25, (n_tx_video, tx_rows)
        n_rx_video = _count(left["rx.mp4"][0])
        assert n_rx_video >= 25 * (t_kill - t_ready) - 25, (n_rx_video, t_kill - t_ready)
        # run C: the restart recovers B's files and records into new ones
        rx, tx, mrx, mtx = start("c")
        procs += [rx, tx]
        assert mrx.wait_for("READY", 120, "1") and mtx.wait_for("READY", 120, "1")
        time.sleep(2.0)     # the new session's handshake, then frames into every recording
        for p in (tx, rx):
            p.send_signal(signal.SIGTERM)
        assert tx.wait(60) == 0 and rx.wait(60) == 0, (tmp_path / "rxc.log").read_text()
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    assert _digest(old) == digest                         # run A's files untouched
    for b in bases.values():
        assert len(recordings(b)) == 3 and leftovers(b) == [], (b, recordings(b))
    print(f"rows at kill: tx {tx_rows}, rx {rx_rows}; video frames readable: tx {n_tx_video}, "
          f"rx {n_rx_video} of {25 * (t_kill - t_ready):.0f} ticks")
    recovered = {b: recordings(b)[1] for b in bases.values()}
    assert _count(recovered[bases["tx.mp4"]]) == n_tx_video
    assert len(load_stream(recovered[bases["tx.npz"]])[1]["index"]) == tx_rows
    assert len(load_stream(recovered[bases["rx.npz"]])[1]["index"]) == rx_rows
    assert _count(recovered[bases["rx.mp4"]]) >= n_rx_video - 1
    assert "recovered" in (tmp_path / "rxc.log").read_text()
