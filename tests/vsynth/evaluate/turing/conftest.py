"""Fixtures for the Turing-test tests: small generated clips and study folders."""

from __future__ import annotations

import threading

import pytest
from turing_clips import sentence_clips

from vsynth.evaluate.turing import make_server, write_study
from vsynth.video import write_video


@pytest.fixture
def clip_folder(tmp_path):
    """DIR/<sentence>/real.mp4 and DIR/<sentence>/<mode>.mp4 for 3 sentences."""
    root = tmp_path / "clips"
    for s in sentence_clips(3):
        (root / s.sentence).mkdir(parents=True)
        write_video(root / s.sentence / "real.mp4", s.real)
        for m, f in s.synthetic.items():
            write_video(root / s.sentence / f"{m}.mp4", f)
    return root


@pytest.fixture
def study(tmp_path):
    """A study of 2 sentences x (real + 3 modes) = 8 clips."""
    return write_study(tmp_path / "study", sentence_clips(2), seed=7)


@pytest.fixture
def server(study):
    """A running server on a free loopback port; yields it (``srv.url`` is the base URL)."""
    srv = make_server(study.path, "127.0.0.1", 0)
    srv.url = f"http://127.0.0.1:{srv.server_address[1]}"
    th = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05},
                          daemon=True)
    th.start()
    yield srv
    srv.shutdown()
    srv.server_close()
    th.join(5)
