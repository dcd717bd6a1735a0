"""Enrolment of real GRID sentences through the mock camera and microphone: the speaker
it installs is the one ``vsynth say`` uses, an interrupted enrolment resumes, and the
takes' sound and picture are in sync (within one frame) against the source clips."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(REPO / "tools" / "box"))

N = 3  # sentences enrolled


@pytest.fixture(scope="module")
def enrolment(grid_dir, box_model, tmp_path_factory):
    """An enrolment of the first 3 GRID clips, stopped after 2 takes and resumed."""
    from enrol import STOPPED, main

    from firmware_host.camera.mock import reset_mock_devices

    reset_mock_devices()
    out = tmp_path_factory.mktemp("enrol")
    url = f"mock://?clips={grid_dir}&first={{index}}&n=1&session={{take}}&start=0.3"
    args = ["--corpus", str(grid_dir), "--count", str(N), "--seconds", "3", "--auto",
            "-m", str(box_model), "-o", str(out), "-j", "1", "--camera", url + "&format=MJPG",
            "--mic", url]
    first = main([*args, "--limit", "2"])        # interrupted after two takes
    session = out / "session"
    stamps = {p.name: p.stat().st_mtime_ns for p in session.iterdir()}
    second = main(args)
    return {"out": out, "args": args, "first": first, "second": second, "stopped": STOPPED,
            "stamps": stamps, "main": main}


def test_interrupted_enrolment_resumes(enrolment):
    e = enrolment
    assert e["first"] == e["stopped"] and e["second"] == 0
    session = e["out"] / "session"
    assert len(e["stamps"]) == 2 * 4           # two complete takes after the first run
    for name, stamp in e["stamps"].items():    # the resumed run did not record them again
        assert (session / name).stat().st_mtime_ns == stamp
    assert len(list(session.glob("*.take.json"))) == N
    record = json.loads((e["out"] / "work" / "enrol.json").read_text())["steps"]
    assert record["track"]["tracked"] == N and record["align"]["aligned"] == N
    # interrupted while processing: a track and the installation lost; only they are redone
    victim = sorted((e["out"] / "work" / "tracks").glob("*.npz"))[0]
    victim.unlink()
    (e["out"] / "speaker" / "speaker.json").unlink()
    assert e["main"](e["args"]) == 0
    record = json.loads((e["out"] / "work" / "enrol.json").read_text())["steps"]
    assert record["track"]["tracked"] == 1 and record["track"]["reused"] == N - 1
    assert record["align"]["aligned"] == 0 and record["align"]["reused"] == N
    assert victim.is_file() and (e["out"] / "speaker" / "speaker.json").is_file()


def test_takes_are_in_sync_with_their_source(enrolment, grid_dir):
    """Each take's picture and sound start at the same instant of its source clip (the
    frames matched, the sounds cross-correlated): the recording's A/V offset is within
    one frame (40 ms); the target is 20 ms."""
    from firmware_host.enrol.sync import source_offset

    session = enrolment["out"] / "session"
    for info in sorted(session.glob("*.take.json")):
        name = info.name.split(".")[0]
        off = source_offset(session / f"{name}.mp4", session / f"{name}.wav",
                            grid_dir / "video" / f"{name}.mpg")
        assert abs(off["offset_s"]) <= 0.020, (name, off)
        meta = json.loads(info.read_text())
        assert meta["frames"] == 75 and meta["audio_gaps"] == 0


def test_say_uses_the_enrolled_codebook(enrolment, tmp_path):
    """``vsynth say -s SPEAKER`` draws from the enrolment's codebook: its units are the
    takes', and its trajectory is not the bundled speaker's."""
    from vsynth.codebook import load_codebook
    from vsynth.paths import codebook_path, default_codebook_path, model_path

    speaker = enrolment["out"] / "speaker"
    cb = load_codebook(codebook_path(speaker))
    session = sorted(p.name.split(".")[0] for p in (enrolment["out"] / "session")
                     .glob("*.take.json"))
    assert sorted(cb.names) == session
    assert model_path(speaker).is_file()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    text = "bin blue at f two now"
    runs = {}
    for label, where in (("enrolled", ["-s", str(speaker)]),
                         ("bundled", ["-m", str(model_path(speaker)), "--codebook",
                                      str(default_codebook_path())])):
        params = tmp_path / f"{label}.npz"
        r = subprocess.run([sys.executable, "-m", "vsynth.cli", "say", text, "--no-audio",
                            "--params", str(params), *where], cwd=REPO, env=env,
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        with np.load(params, allow_pickle=False) as z:
            runs[label] = z["params"]
    assert len(runs["enrolled"]) > 25
    n = min(len(runs["enrolled"]), len(runs["bundled"]))
    assert not np.allclose(runs["enrolled"][:n], runs["bundled"][:n], atol=1e-3)
