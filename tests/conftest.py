"""Shared fixtures: the real data in ../shared/data, skipped with a message when absent."""

from __future__ import annotations

from pathlib import Path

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
