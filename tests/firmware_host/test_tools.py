"""Box tools: recordings for codebook updates, live streams as track files, capture."""

from __future__ import annotations

import sys
import time

import numpy as np

from .conftest import REPO
from .harness import Run, Watcher, capture_config

sys.path.insert(0, str(REPO / "tools" / "box"))


def test_recordings_become_tracks(box_model, mock_base, tmp_path):
    from update_codebook import gather, stream_to_track

    from firmware_host.recording import load_stream, recordings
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
    assert s["frame_recorder"]["errors"] == 0
    assert s["params_recorder"] == {"rows": 40, "errors": 0, "dropped": 0}
    (tmp_path / "s1.txt").write_text("bin blue at f two now\n")
    streams = gather(tmp_path, tmp_path / "corpus")      # the stamped names become s1
    assert streams == {"s1": tmp_path / "s1.params.npz"}
    speech = tmp_path / "corpus" / "speech"
    assert (speech / "s1.mp4").resolve() == videos[0].resolve()
    assert (speech / "s1.txt").read_text().startswith("bin blue")
    assert not list((tmp_path / "corpus" / "video").iterdir())   # the stream is the track
    model = load_model(box_model)
    assert stream_to_track(streams["s1"], model, tmp_path / "s1.npz") == 40
    t = load_track(tmp_path / "s1.npz", model.model_id)
    assert t.n_frames == 40 and t.landmarks.shape == (40, 68, 2)


def test_sessions_become_a_corpus_to_align_and_to_track(tmp_path, caplog):
    from update_codebook import gather

    s = tmp_path / "sessions"
    s.mkdir()
    for name in ("a.20261222T010000Z.mp4", "a.txt",                  # a video: tracked
                 "b.20261222T010000Z.mp4", "b.20261222T011000Z.mp4", "b.txt", "b.wav",
                 "c.mp4",                                             # no words
                 "d.mpg", "d.align", "d.params.20261222T010000Z-1.npz",
                 "e.wav", "e.txt", "e.params.20261222T010000Z.npz",   # no video needed
                 "f.txt"):                                            # words only: ignored
        (s / name).write_bytes(b"x")
    corpus = tmp_path / "corpus"
    streams = gather(s, corpus)

    def names(d):
        return sorted(p.name for p in (corpus / d).iterdir())

    assert names("speech") == ["a.mp4", "a.txt", "d.align", "d.mpg", "e.txt", "e.wav"]
    assert names("video") == ["a.mp4"]
    assert streams == {"d": s / "d.params.npz", "e": s / "e.params.npz"}
    assert "b: left out (2 video files and no live stream)" in caplog.text
    assert "c: left out (no NAME.txt" in caplog.text
    assert "f:" not in caplog.text
    (s / "b.params.20261222T010000Z.npz").write_bytes(b"x")         # now b has a track
    assert "b" in gather(s, corpus) and "b.wav" in names("speech")  # links replaced


def test_calibration_capture_step(mock_base, tmp_path):
    from calibrate_on_box import capture_video

    from vsynth.video import read_frames

    t0 = time.monotonic()
    n = capture_video(mock_base, tmp_path / "video" / "capture.mp4", 1.0)
    assert time.monotonic() - t0 < 60 and 1 <= n <= 30     # fewer on a loaded machine
    frames = read_frames(tmp_path / "video" / "capture.mp4")
    assert frames.shape[1:] == (576, 720, 3) and len(frames) == n     # the camera's own size


def test_a_rerun_in_the_same_folder_scores_its_own_recordings(tmp_path):
    # readers of a recording's base concatenate every stamped file of it: a bench rerun
    # into the same folder must not find the last run's session before its own
    from tools.harness.daemons import clear_recordings

    old = ["sent.20261224T073722Z.npz", "display.20261224T073719Z.npz",
           "received.20261224T073719Z.mp4", "received.20261224T073719Z-1.mp4"]
    kept = ["link.key", "capture.toml", "receive.json"]
    for n in old + kept:
        (tmp_path / n).write_bytes(b"x")
    clear_recordings(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(kept)
