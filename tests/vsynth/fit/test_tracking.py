"""The Tracker, track files and the ``vsynth track`` command on real GRID clips."""

from __future__ import annotations

import os

import numpy as np
import pytest

from vsynth.cli import main
from vsynth.fit import (
    FaceDetector,
    Track,
    Tracker,
    TrackError,
    blank_face,
    load_track,
    make_fitter,
    save_track,
)
from vsynth.video import read_frames


@pytest.fixture(scope="module")
def clip(fit_data):
    return fit_data.held_out_clips[40]


def test_tracker_converges_and_is_deterministic(fit_data, clip):
    frames = read_frames(clip.video)[:30]
    tracker = Tracker(make_fitter(fit_data.model), FaceDetector())
    a = tracker.track(frames)
    b = tracker.track(frames)
    assert all(s.result.converged for s in a), [s.result.residual for s in a]
    assert a[0].start == "detector" and all(s.start == "warm" for s in a[1:])
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.result.params, y.result.params)


def test_tracker_flags_blanked_frames_and_recovers(fit_data, clip):
    frames = read_frames(clip.video)[:20].copy()
    tracker = Tracker(make_fitter(fit_data.model), FaceDetector())
    first = tracker.track(frames[:1])[0].result
    for i in range(8, 12):
        frames[i] = blank_face(frames[i], first.landmarks)
    steps = tracker.track(frames)
    conv = np.array([s.result.converged for s in steps])
    assert not conv[8:12].any(), "blanked frames must be flagged"
    assert conv[:8].all() and conv[12:].all(), conv
    assert steps[12].start in ("warm", "detector")


def test_track_file_roundtrip_and_refusals(tmp_path):
    n, k, p = 5, 20, 68
    rng = np.random.default_rng(0)
    t = Track(rng.normal(size=(n, k)), rng.normal(size=(n, p, 2)), rng.random(n),
              np.array([1, 1, 0, 1, 1], bool), 25.0, "abc", "clip.mpg", "cootes-gd")
    path = tmp_path / "t.npz"
    save_track(path, t)
    u = load_track(path, "abc")
    np.testing.assert_array_equal(u.params, t.params)
    assert u.lost.tolist() == [2] and u.fps == 25.0 and u.source == "clip.mpg"
    with pytest.raises(TrackError, match="not def"):
        load_track(path, "def")
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(TrackError, match="corrupt"):
        load_track(path)
    with pytest.raises(ValueError):
        Track(np.zeros((3, 4)), np.zeros((2, 68, 2)), np.zeros(3), np.zeros(3, bool), 25, "x")


def test_cli_tracks_clips_reports_bad_ones_and_resumes(fit_data, clip, tmp_path):
    good = clip.video
    data = good.read_bytes()
    truncated = tmp_path / "truncated.mpg"
    truncated.write_bytes(data[: len(data) // 2])
    corrupt = tmp_path / "corrupt.mpg"
    rng = np.random.default_rng(0)
    bad = bytearray(data)
    bad[100_000:140_000] = rng.integers(0, 256, 40_000, dtype=np.uint8).tobytes()
    corrupt.write_bytes(bytes(bad))
    out = tmp_path / "tracks"
    argv = ["track", str(good), str(truncated), str(corrupt), "-m", str(fit_data.model_path),
            "-o", str(out), "--min-frames", "74", "-j", "2"]
    rc = main(argv)
    assert rc == 1  # two clips failed
    assert sorted(p.name for p in out.glob("*.npz")) == [f"{clip.name}.npz"]
    t = load_track(out / f"{clip.name}.npz", fit_data.model.model_id)
    assert t.n_frames >= 74 and t.params.shape[1] == fit_data.model.n_params
    assert t.converged.all() and t.fps == pytest.approx(25.0)
    assert t.landmarks.shape == (t.n_frames, 68, 2)
    # Resume: the finished clip is not redone.
    mtime = os.stat(out / f"{clip.name}.npz").st_mtime_ns
    assert main(["track", str(good), "-m", str(fit_data.model_path), "-o", str(out),
                 "-j", "1"]) == 0
    assert os.stat(out / f"{clip.name}.npz").st_mtime_ns == mtime


def test_cli_error_messages_name_the_clip(fit_data, tmp_path, caplog):
    data = fit_data.held_out_clips[0].video.read_bytes()
    trunc = tmp_path / "cut.mpg"
    trunc.write_bytes(data[: len(data) // 2])
    corrupt = tmp_path / "noise.mpg"
    corrupt.write_bytes(np.random.default_rng(5).bytes(5000))   # the same noise every run
    rc = main(["track", str(trunc), str(corrupt), "-m", str(fit_data.model_path),
               "-o", str(tmp_path / "t"), "--min-frames", "74", "-j", "1"])
    assert rc == 1
    text = caplog.text
    # noise is refused either as undecodable or, when FFmpeg takes it for some container,
    # as one without a video stream: both name the clip
    assert "cut.mpg: truncated" in text
    assert "noise.mpg: cannot decode" in text or "noise.mpg: no video stream" in text


def test_overlay_video(fit_data, clip, tmp_path):
    ov = tmp_path / "review.mp4"
    rc = main(["track", str(clip.video), "-m", str(fit_data.model_path), "-o",
               str(tmp_path / "t"), "--overlay", str(ov), "-j", "1"])
    assert rc == 0
    frames = read_frames(ov)
    assert len(frames) >= 74
    # Green landmark dots are drawn on the face.
    t = load_track(tmp_path / "t" / f"{clip.name}.npz")
    x, y = np.round(t.landmarks[10, 30]).astype(int)
    b, g, r = frames[10][y - 1:y + 2, x - 1:x + 2].reshape(-1, 3).astype(int).mean(0)
    assert g > 150 and g > r + 50 and g > b + 50


def test_cli_calibrate_stores_detector_map_and_threshold(fit_data, clip, tmp_path):
    import shutil

    import cv2

    from vsynth.geometry import write_pts
    from vsynth.model import load_model

    model_path = tmp_path / "m.npz"
    shutil.copy(fit_data.model_path, model_path)
    m = load_model(model_path)
    m.extras.clear()
    m.save(model_path)
    lab = tmp_path / "labelled"
    lab.mkdir()
    for i in range(0, len(fit_data.train_images), 8):
        cv2.imwrite(str(lab / f"f{i:03d}.png"), fit_data.train_images[i])
        write_pts(lab / f"f{i:03d}.pts", fit_data.train_shapes[i])
    rc = main(["track", str(clip.video), "-m", str(model_path), "-o", str(tmp_path / "t"),
               "--calibrate", str(lab), "-j", "1"])
    assert rc == 0
    m2 = load_model(model_path)
    assert m2.model_id == fit_data.model.model_id
    assert {"fit_init_map_haar", "fit_failure_threshold"} <= set(m2.extras)
    assert 0.1 < float(m2.extras["fit_failure_threshold"][0]) < 0.95
