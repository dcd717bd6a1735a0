"""Forced alignment on real GRID clips (skipped when ../shared/data is absent)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from vsynth.cli import main
from vsynth.errors import SpeechError
from vsynth.speech import (
    PHONES,
    Aligner,
    load_audio,
    read_align,
    read_textgrid,
    timed_phones,
)
from vsynth.speech.batch import (
    align_corpus,
    boundary_summary,
    find_clips,
    grid_transcript,
    word_boundary_errors,
)

CLIPS = ["bbaf2n", "bbiz2p", "lbad9a", "pbac3a"]  # one with a pause, a "lay", a "place"


@pytest.fixture(scope="module")
def aligner():
    return Aligner()


def _clip(grid_dir, name):
    p = grid_dir / "video" / f"{name}.mpg"
    if not p.is_file():
        pytest.skip(f"{p} missing")
    return p, grid_dir / "align" / f"{name}.align"


def test_load_audio(grid_dir):
    a = load_audio(grid_dir / "video" / "bbaf2n.mpg")
    assert a.dtype == np.float32 and a.ndim == 1
    assert 2.9 < len(a) / 16000 < 3.05
    assert 0.01 < float(np.abs(a).max()) <= 1.0
    b = load_audio(grid_dir / "video" / "bbaf2n.mpg", sample_rate=8000)
    assert abs(len(b) * 2 - len(a)) < 200


def test_load_audio_errors(tmp_path):
    with pytest.raises(SpeechError, match="no such file"):
        load_audio(tmp_path / "nope.wav")
    bad = tmp_path / "bad.wav"
    bad.write_bytes(b"RIFF0000WAVEjunkjunk")
    with pytest.raises(SpeechError, match="bad.wav"):
        load_audio(bad)


@pytest.mark.parametrize("name", CLIPS)
def test_align_clip_matches_corpus_words(grid_dir, aligner, name):
    media, align = _clip(grid_dir, name)
    ref = read_align(align)
    audio = load_audio(media)
    al = aligner.align(audio, 16000, [s.label for s in ref])
    # both tiers cover the audio without gaps, and use the phone set
    for tier in (al.words, al.phones):
        assert tier[0].start == 0 and tier[-1].end == pytest.approx(len(audio) / 16000)
        assert all(a.end == pytest.approx(b.start) for a, b in zip(tier, tier[1:],
                                                                   strict=False))
    assert {p.label for p in al.phones} <= set(PHONES)
    assert al.phones[0].label == "sil" and al.phones[-1].label == "sil"
    err = word_boundary_errors(ref, al.words)
    assert err.size == 12
    assert np.median(err) <= 0.04, err
    # the phones regroup into the words' pronunciations
    inner = [p.label for p in al.phones if p.label not in ("sil", "sp")]
    assert inner == [p for pron in al.prons for p in pron]


def test_align_with_word_bounds(grid_dir, aligner):
    media, align = _clip(grid_dir, "bbiz2p")
    ref = read_align(align)
    words = [s for s in ref if s.label not in ("sil", "sp")]
    audio = load_audio(media)
    al = aligner.align(audio, 16000, [w.label for w in words],
                       word_bounds=[(w.start, w.end) for w in words])
    got = [w for w in al.words if w.label not in ("sil", "sp")]
    assert [(round(w.start, 2), round(w.end, 2)) for w in got] == \
        [(round(w.start, 2), round(w.end, 2)) for w in words]
    assert [s.label for s in al.words].count("sp") == 1  # the corpus pause is kept
    # the .align segments themselves (with sil / sp) can be passed as the spans
    again = aligner.align(audio, 16000, [s.label for s in ref], word_bounds=ref)
    assert again.words == al.words
    with pytest.raises(SpeechError, match="spans"):
        aligner.align(audio, 16000, "bin blue", word_bounds=[(0.1, 0.5)])


def test_align_resamples_and_rejects_bad_input(grid_dir, aligner):
    media, _ = _clip(grid_dir, "bbaf2n")
    a16 = load_audio(media)
    a44 = load_audio(media, sample_rate=44100)
    w16 = aligner.align(a16, 16000, "bin blue at f two now").words
    w44 = aligner.align(a44, 44100, "bin blue at f two now").words
    assert np.abs(np.array([w.start for w in w16]) - [w.start for w in w44]).max() <= 0.03
    with pytest.raises(SpeechError, match="too short"):
        aligner.align(a16[:1600], 16000, "bin blue at f two now")
    with pytest.raises(SpeechError, match="empty"):
        aligner.align(a16, 16000, "sil sp")


def test_grid_transcript():
    assert grid_transcript("bbaf2n") == ["bin", "blue", "at", "f", "two", "now"]
    assert grid_transcript("swwz9s") == ["set", "white", "with", "z", "nine", "soon"]
    assert grid_transcript("lwbsza") == ["lay", "white", "by", "s", "zero", "again"]
    assert grid_transcript("id2_vcd_swwp2s")[0] == "set"
    with pytest.raises(SpeechError):
        grid_transcript("xxxxxx")


def test_timed_phones_for_a_recording(grid_dir):
    media, _ = _clip(grid_dir, "bbaf2n")
    phones = timed_phones(media)  # transcript from ../align/bbaf2n.align
    assert [p.label for p in phones if p.label != "sil"][:3] == ["B", "IH", "N"]


def test_align_command_reports_failures(grid_dir, tmp_path):
    corpus = tmp_path / "corpus"
    (corpus / "video").mkdir(parents=True)
    (corpus / "align").mkdir()
    for name in ("bbaf2n", "bgaa7s"):
        media, align = _clip(grid_dir, name)
        (corpus / "video" / media.name).symlink_to(media)
        (corpus / "align" / align.name).symlink_to(align)
    (corpus / "video" / "broken.mpg").write_bytes(b"not a video")
    (corpus / "video" / "broken.txt").write_text("bin blue")
    out = tmp_path / "out"
    report = tmp_path / "report.json"
    rc = main(["-q", "align", str(corpus), "-o", str(out), "-j", "2",
               "--report", str(report)])
    assert rc == 1
    rep = json.loads(report.read_text())
    assert list(rep["failures"]) == ["broken"] and "broken.mpg" in rep["failures"]["broken"]
    assert rep["summary"]["clips"] == 2
    tg = read_textgrid(out / "bbaf2n.TextGrid")
    assert [w.label for w in tg["words"] if w.label not in ("sil", "")][0] == "bin"
    # inventory and durations commands on the aligned folder
    assert main(["-q", "speech", "inventory", str(out), "--json", str(tmp_path / "i.json")]) == 0
    inv = json.loads((tmp_path / "i.json").read_text())
    assert inv["n_utterances"] == 2 and inv["phones"]["B"] >= 3
    model = tmp_path / "d.json"
    assert main(["-q", "speech", "durations", str(out), "-o", str(model), "--holdout", "0"]) == 0
    assert json.loads(model.read_text())["info"]["n_clips"] == 2
    shutil.rmtree(out)


def test_align_corpus_in_process(grid_dir):
    clips = [c for c in find_clips(grid_dir) if c.name in ("bbaf2n", "bbiz2p")]
    res = align_corpus(clips, jobs=1, show_progress=False)
    s = boundary_summary(res)
    assert s["clips"] == 2 and s["failed"] == 0 and s["boundaries"] == 24
    assert s["within_50ms"] >= 0.75


def test_speech_phones_command_with_audio(grid_dir, tmp_path, capsys):
    media, _ = _clip(grid_dir, "bbaf2n")
    tg = tmp_path / "x.TextGrid"
    assert main(["-q", "speech", "phones", "bin blue at f two now", "--audio", str(media),
                 "--textgrid", str(tg), "--json"]) == 0
    phones = json.loads(capsys.readouterr().out)
    assert phones[0][0] == "sil" and [p[0] for p in phones[1:4]] == ["B", "IH", "N"]
    assert [w.label for w in read_textgrid(tg)["words"]][1] == "bin"


def test_alignment_does_not_depend_on_order(grid_dir):
    a, _ = _clip(grid_dir, "bbaf2n")
    b, _ = _clip(grid_dir, "lbad9a")
    first = Aligner()
    r1 = first.align(load_audio(a), 16000, "bin blue at f two now").phones
    other = Aligner()
    other.align(load_audio(b), 16000, "lay blue at d nine again")
    r2 = other.align(load_audio(a), 16000, "bin blue at f two now").phones
    assert r1 == r2
