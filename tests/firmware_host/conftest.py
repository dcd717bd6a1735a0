"""Fixtures for the appliance tests: a tracker-calibrated model, mock camera URLs."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def box_model(grid_dir, tmp_path_factory) -> Path:
    """A face model the tracker can use on GRID s1 (the calibration the box tool does).

    The bundled model is used as it is when it already carries the fitter's calibration
    (detector map and failure threshold); otherwise the box calibration tool's
    :func:`calibrate_tracker` adds them from a few dlib-labelled GRID frames.
    """
    from vsynth.fit import FAILURE_KEY
    from vsynth.model import load_model
    from vsynth.paths import default_model_path

    model = load_model(default_model_path())
    if FAILURE_KEY in model.extras:
        return default_model_path()
    pytest.importorskip("dlib", reason="calibrating the tracker needs the dlib extra")
    import sys

    sys.path.insert(0, str(REPO / "tools" / "box"))
    from calibrate_on_box import calibrate_tracker, label_frames

    from vsynth.corpus import list_clips
    from vsynth.video import read_frames

    frames = [f for c in list_clips(grid_dir)[::64] for f in read_frames(c.video)[[5, 40]]]
    images, shapes = label_frames(frames)
    calibrate_tracker(model, images, shapes, "project-out-ic")
    path = tmp_path_factory.mktemp("box") / "model.npz"
    model.save(path, float16=True)
    return path


@pytest.fixture(scope="session")
def mock_base(grid_dir) -> str:
    """The mock camera on two real GRID clips at 720x576, 25 fps."""
    return f"mock://?clips={grid_dir}&n=2&width=720&height=576&fps=25"


@pytest.fixture(autouse=True)
def _fresh_mock_devices():
    from firmware_host.camera.mock import reset_mock_devices

    reset_mock_devices()
    yield
