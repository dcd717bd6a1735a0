"""Tracking clips: one tracker a process and setup, failures reported, clips read whole or
streamed a frame at a time."""

from __future__ import annotations

import numpy as np
import pytest

from vsynth.corpus import list_clips
from vsynth.errors import VideoError
from vsynth.fit import load_track
from vsynth.model import load_model
from vsynth.paths import default_model_path
from vsynth.pipelines.track import TrackerSetup, clip_tracker, track_clip
from vsynth.video import read_clip


@pytest.fixture(scope="module")
def setup():
    path = default_model_path()
    return TrackerSetup(str(path), load_model(path).model_id)


def test_a_process_keeps_one_tracker_per_setup(setup):
    a = clip_tracker(setup)
    assert clip_tracker(TrackerSetup(setup.model, setup.model_id)) is a
    other = clip_tracker(TrackerSetup(setup.model, setup.model_id, algorithm="project-out-ic"))
    assert other is not a and other.tracker.fitter.name == "project-out-ic"
    assert clip_tracker(setup) is not a       # the new setup replaced it


def test_a_clip_is_tracked_into_its_file_and_failures_are_reported(setup, grid_dir,
                                                                    tmp_path):
    clip = list_clips(grid_dir)[0]
    r = track_clip(setup, clip.video, tmp_path / "t.npz", min_frames=74)
    track = load_track(tmp_path / "t.npz", setup.model_id)
    assert r["error"] is None and r["frames"] == track.n_frames >= 74
    assert track.source == str(clip.video) and len(track.info["starts"]) == track.n_frames
    r = track_clip(setup, tmp_path / "missing.mpg", tmp_path / "m.npz")
    assert r["error"].startswith("VideoError") and not (tmp_path / "m.npz").exists()


def test_read_clip_refuses_a_truncated_clip(grid_dir):
    video = list_clips(grid_dir)[0].video
    frames, fps = read_clip(video)
    assert frames.ndim == 4 and frames.shape[-1] == 3 and fps == 25
    with pytest.raises(VideoError, match="truncated"):
        read_clip(video, min_frames=len(frames) + 1)


def test_stream_clip_yields_read_clips_frames_and_refuses_as_it_does(grid_dir):
    from vsynth.video import clip_fps, stream_clip

    video = list_clips(grid_dir)[0].video
    frames, fps = read_clip(video)
    streamed = list(stream_clip(video))
    assert clip_fps(video) == fps and len(streamed) == len(frames)
    assert all(np.array_equal(a, b) for a, b in zip(streamed, frames, strict=True))
    with pytest.raises(VideoError, match="truncated"):
        list(stream_clip(video, min_frames=len(frames) + 1))
