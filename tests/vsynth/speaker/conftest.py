"""A small corpus (four GRID clips and one truncated one) and one speaker built from it.

The smallest honest setting: 20 calibration frames, chosen from every clip, labelled by
dlib; the model, tracks, alignments, codebook and stream coding are all real.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

CLIPS = ["bbaf2n", "bbal8p", "bbas2p", "bbaz4n"]
CORRUPT = "bgaa7s"  # its first 40%: decodes a handful of frames, fewer than --min-frames
SMALL = ["--every", "1", "--frames", "20", "--min-frames", "74"]


def build(corpus: Path, out: Path, *backend: str) -> tuple[int, dict]:
    """Run ``vsynth speaker build`` in this process; returns (exit code, manifest)."""
    from vsynth.cli import main

    rc = main(["speaker", "build", str(corpus), "-o", str(out), *SMALL, *backend])
    return rc, json.loads((out / "speaker.json").read_text())


@pytest.fixture(scope="session")
def small_corpus(grid_dir, tmp_path_factory) -> Path:
    pytest.importorskip("dlib", reason="calibration needs the dlib extra")
    root = tmp_path_factory.mktemp("corpus")
    for sub in ("video", "align"):
        (root / sub).mkdir()
    for n in CLIPS:
        (root / "video" / f"{n}.mpg").symlink_to(grid_dir / "video" / f"{n}.mpg")
        (root / "align" / f"{n}.align").symlink_to(grid_dir / "align" / f"{n}.align")
    data = (grid_dir / "video" / f"{CORRUPT}.mpg").read_bytes()
    (root / "video" / f"{CORRUPT}.mpg").write_bytes(data[: len(data) * 2 // 5])
    return root


@pytest.fixture(scope="session")
def local_speaker(small_corpus, tmp_path_factory) -> tuple[Path, int, dict]:
    """The speaker built by the local process pool: ``(folder, exit code, manifest)``."""
    out = tmp_path_factory.mktemp("speaker") / "local"
    rc, m = build(small_corpus, out, "-j", "2")
    return out, rc, m


@pytest.fixture
def speaker_copy(local_speaker, tmp_path) -> Path:
    """A private copy of the local speaker, free to damage."""
    out = tmp_path / "speaker"
    shutil.copytree(local_speaker[0], out, symlinks=True)
    return out
