"""Box tools: recordings for codebook updates, live streams as track files, capture."""

from __future__ import annotations

import sys
import time

import numpy as np

from .conftest import REPO
from .harness import Run, Watcher, capture_config

sys.path.insert(0, str(REPO / "tools" / "box"))


def test_recordings_become_tracks(box_model, mock_base, tmp_path):
    from update_codebook import stream_to_track

    from firmware_host.record import load_stream
    from firmware_host.recording import recordings
    from vsynth.fit import load_track
    from vsynth.model import load_model
    from vsynth.video import video_info

    w = Watcher(box_model)
    try:
        run = Run("capture", capture_config(
            box_model, mock_base, w.url, pipeline__max_frames=40,
            record__params=str(tmp_path / "s1.params.npz"),
            record__frames=str(tmp_path / "s1.mp4"), record__frames_every=2))
        assert run.wait(180)
        s = run.finish()
    finally:
        w.close()
    header, a = load_stream(tmp_path / "s1.params.npz")
    assert header["role"] == "sender" and len(a["index"]) == s["processed"] == 40
    n_params = load_model(box_model).n_params
    assert a["params"].shape == a["decoded"].shape == (40, n_params)
    ok = a["index"] >= 0
    assert np.all(np.isfinite(a["decoded"][ok]))
    assert not list(tmp_path.glob("*.log")) and not list(tmp_path.glob(".*.tmp.*"))
    videos = recordings(tmp_path / "s1.mp4")
    assert len(videos) == 1
    info = video_info(videos[0])
    assert (info["width"], info["height"]) == (720, 576)
    assert s["frame_recorder"]["written"] + s["frame_recorder"]["dropped"] == 20
    model = load_model(box_model)
    assert stream_to_track(tmp_path / "s1.params.npz", model, tmp_path / "s1.npz") == 40
    t = load_track(tmp_path / "s1.npz", model.model_id)
    assert t.n_frames == 40 and t.landmarks.shape == (40, 68, 2)


def test_calibration_capture_step(mock_base, tmp_path):
    from calibrate_on_box import capture_video

    from vsynth.video import read_frames

    t0 = time.monotonic()
    n = capture_video(mock_base, tmp_path / "video" / "capture.mp4", 1.0)
    assert time.monotonic() - t0 < 60 and 1 <= n <= 30     # fewer on a loaded machine
    frames = read_frames(tmp_path / "video" / "capture.mp4")
    assert frames.shape[1:] == (576, 720, 3) and len(frames) == n     # the camera's own size
