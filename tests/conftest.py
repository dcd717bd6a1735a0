"""Shared fixtures: the real data in ../shared/data, skipped with a message when absent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"real data not available: {path} is missing (tests on real data need "
                    "../shared/data beside the repository)")
    return path


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return _need(DATA)


@pytest.fixture(scope="session")
def grid_dir() -> Path:
    return _need(DATA / "grid_s1")


@pytest.fixture(scope="session")
def landmarks_dir() -> Path:
    return _need(DATA / "landmarks_68")


@pytest.fixture(scope="session")
def yunet_path() -> Path:
    return _need(DATA / "models" / "face_detection_yunet_2026may.onnx")


@pytest.fixture(scope="session")
def grid_calibration(grid_dir, tmp_path_factory):
    """100 dlib-labelled frames from every 8th GRID clip (as ``vsynth calibrate`` does).

    Returns ``(folder, names, images, shapes, train_clip_names)``.
    """
    pytest.importorskip("dlib", reason="calibration needs the dlib extra")
    from vsynth.calibrate import label_videos, read_labelled
    from vsynth.corpus import list_clips

    clips = list_clips(grid_dir)[::8]
    folder = tmp_path_factory.mktemp("calibration")
    label_videos([c.video for c in clips], folder, n_frames=100, stride=5)
    names, images, shapes = read_labelled(folder)
    return folder, names, images, shapes, {c.name for c in clips}


@pytest.fixture(scope="session")
def grid_model(grid_calibration):
    """A face model built from the 100 calibrated GRID frames."""
    from vsynth.model import build_face_model

    _, _, images, shapes, _ = grid_calibration
    return build_face_model(images, shapes)


@pytest.fixture(scope="session")
def grid_heldout(grid_dir, grid_calibration):
    """dlib-labelled frames of GRID clips not used for calibration: ``(images, shapes)``."""
    from vsynth.calibrate import DlibLabeller
    from vsynth.corpus import list_clips
    from vsynth.video import read_frames

    train = grid_calibration[4]
    label = DlibLabeller()
    images, shapes = [], []
    for clip in [c for c in list_clips(grid_dir) if c.name not in train][3::25][:10]:
        frames = read_frames(clip.video)
        for i in range(0, len(frames), 12):
            pts = label(frames[i])
            if pts is not None:
                images.append(frames[i])
                shapes.append(pts)
    return images, np.stack(shapes)
