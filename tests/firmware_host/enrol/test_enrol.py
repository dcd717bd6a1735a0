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


def test_source_offset_sees_through_dropped_frames(grid_dir, tmp_path):
    """A take that started 3 frames into its clip and repeated 19 dropped frames, with its
    sound in sync: measured in sync, starting at 0.12 s (the whole-take rotation match
    this replaced said 120 ms)."""
    from firmware_host.enrol.sync import source_offset
    from firmware_host.enrol.take import write_wav
    from vsynth.speech.audio import load_audio, to_int16
    from vsynth.video import read_frames, write_video

    src = grid_dir / "video" / "sbwb3s.mpg"
    frames = read_frames(src)
    n = len(frames)
    # the source frame of each frame of a real take on a loaded machine (bench run):
    # 3 frames late, every dropped frame the one before repeated
    idx = [3, 4, 5, 6, 7, 7, 9, 9, 11, 12, 13, 13, 13, 13, 17, 18, 18, 20, 20, 22, 23, 24,
           25, 26, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39, 40, 42, 42, 43, 44,
           46, 47, 47, 47, 47, 51, 51, 51, 53, 54, 54, 56, 57, 59, 59, 60, 61, 61, 62, 62,
           62, 62, 62, 67, 69, 70, 70, 70, 70, 74, 74, 74, 74]
    assert len(idx) == n
    write_video(tmp_path / "take.mp4", [frames[i] for i in idx], 25.0)
    sound = to_int16(load_audio(src, 16000))[:n * 640]
    write_wav(tmp_path / "take.wav", np.roll(sound, -3 * 640), 16000)
    off = source_offset(tmp_path / "take.mp4", tmp_path / "take.wav", src)
    assert off["video_start_s"] == pytest.approx(0.12) and abs(off["offset_s"]) < 0.002
