"""Duration model, inventory and text_to_phones (no audio needed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vsynth.errors import SpeechError
from vsynth.speech import (
    ARPABET,
    DurationModel,
    PhoneContext,
    Segment,
    contexts_for_words,
    contexts_from_alignment,
    default_durations,
    evaluate_durations,
    fit_corpus,
    phone_inventory,
    text_to_phones,
    timed_phones,
    write_textgrid,
)
from vsynth.speech.phones import VOWELS

RNG_WORDS = [["B", "IH", "N"], ["B", "L", "UW"], ["AE", "T"], ["EH", "F"], ["T", "UW"],
             ["N", "AW"], ["S", "EH", "T"], ["G", "R", "IY", "N"], ["S", "UW", "N"]]


def _synthetic_corpus(n_utt: int, seed: int):
    """Utterances whose true durations follow known multiplicative effects."""
    rng = np.random.default_rng(seed)
    base = {p: 0.05 + 0.01 * (i % 7) + (0.04 if p in VOWELS else 0.0)
            for i, p in enumerate(ARPABET)}
    utts = []
    for _ in range(n_utt):
        prons = [RNG_WORDS[k] for k in rng.integers(0, len(RNG_WORDS), 5)]
        ctx = contexts_for_words(prons)
        t = 0.3
        words, phones = [Segment("sil", 0, 0.3)], [Segment("sil", 0, 0.3)]
        k = 0
        for w, pr in enumerate(prons):
            w0 = t
            for p in pr:
                c = ctx[k]
                d = base[p] * (1.6 if c.final_word and p in VOWELS else 1.0)
                d *= 1.3 if c.word_pos == "initial" else 1.0
                d *= float(np.exp(rng.normal(0, 0.1)))
                d = round(d, 3)
                phones.append(Segment(p, t, t + d))
                t += d
                k += 1
            words.append(Segment(f"w{w}", w0, t))
        words.append(Segment("sil", t, t + 0.3))
        phones.append(Segment("sil", t, t + 0.3))
        utts.append((words, phones))
    return utts, base


def test_fit_recovers_effects_and_beats_baseline():
    train, base = _synthetic_corpus(200, 1)
    test, _ = _synthetic_corpus(50, 2)
    model = fit_corpus(train)
    res = evaluate_durations(model, train, test)
    assert res["rms_ms"] < 0.7 * res["baseline_rms_ms"]
    # the sentence-final vowel lengthening (x1.6) and word-initial lengthening (x1.3)
    # are found
    mid = PhoneContext("UW", "L", "T", "final", "stressed", 1)
    fin = PhoneContext("UW", "L", "T", "final", "stressed", 1, final_word=True)
    ratio = model.predict([fin])[0] / model.predict([mid])[0]
    assert ratio == pytest.approx(1.6, rel=0.1)
    ini = PhoneContext("B", "sil", "L", "initial")
    med = PhoneContext("B", "sil", "L", "medial")
    assert model.predict([ini])[0] / model.predict([med])[0] == pytest.approx(1.3, rel=0.1)


def test_rate_and_floor():
    train, _ = _synthetic_corpus(50, 3)
    model = fit_corpus(train)
    ctx = [PhoneContext("AA"), PhoneContext("T", "AA", "sil", "final")]
    d1 = model.predict(ctx)
    d2 = model.predict(ctx, rate=2.0)
    assert np.allclose(np.maximum(d1 / 2, model.min_duration), d2)
    assert (model.predict(ctx, rate=100) >= model.min_duration).all()
    with pytest.raises(ValueError):
        model.predict(ctx, rate=0)
    # unseen phones get a finite prediction from their class
    assert np.isfinite(model.predict([PhoneContext("ZH"), PhoneContext("OY")])).all()


def test_save_load_and_bad_files(tmp_path):
    train, _ = _synthetic_corpus(30, 4)
    model = fit_corpus(train)
    p = tmp_path / "d.json"
    model.save(p)
    again = DurationModel.load(p)
    ctx = contexts_for_words(RNG_WORDS[:4])
    assert np.allclose(again.predict(ctx), model.predict(ctx))
    d = json.loads(p.read_text())
    d["format_version"] = 99
    p.write_text(json.dumps(d))
    with pytest.raises(SpeechError, match="format_version 99"):
        DurationModel.load(p)
    p.write_text("[1, 2")
    with pytest.raises(SpeechError, match="not valid JSON"):
        DurationModel.load(p)
    p.write_text('{"kind": "vsynth.durations", "format_version": 1}')
    with pytest.raises(SpeechError, match="malformed"):
        DurationModel.load(p)


def test_contexts_from_alignment_positions():
    words = [Segment("sil", 0, 0.2), Segment("bin", 0.2, 0.5), Segment("sp", 0.5, 0.6),
             Segment("now", 0.6, 0.9), Segment("sil", 0.9, 1.0)]
    phones = [Segment("sil", 0, 0.2), Segment("B", 0.2, 0.3), Segment("IH", 0.3, 0.4),
              Segment("N", 0.4, 0.5), Segment("sp", 0.5, 0.6), Segment("N", 0.6, 0.7),
              Segment("AW", 0.7, 0.9), Segment("sil", 0.9, 1.0)]
    ex = contexts_from_alignment(words, phones)
    ctx = [c for c, _ in ex]
    assert [c.phone for c in ctx] == ["B", "IH", "N", "N", "AW"]
    assert [c.word_pos for c in ctx] == ["initial", "medial", "final", "initial", "final"]
    assert ctx[0].after_pause and ctx[2].before_pause and ctx[3].after_pause
    assert ctx[2].right == "sil" and ctx[3].left == "sil" and ctx[4].final_word
    assert [round(d, 3) for _, d in ex] == [0.1, 0.1, 0.1, 0.1, 0.2]


def test_inventory_counts():
    utts = [[Segment("sil", 0, 1), Segment("B", 1, 2), Segment("IH", 2, 3),
             Segment("N", 3, 4), Segment("sp", 4, 5), Segment("sil", 5, 6)],
            [Segment("B", 0, 1), Segment("IH", 1, 2)]]
    inv = phone_inventory(utts)
    assert inv["phones"]["B"] == 2 and inv["phones"]["IH"] == 2 and inv["phones"]["N"] == 1
    assert inv["triphones"] == {"sil-B+IH": 2, "B-IH+N": 1, "IH-N+sil": 1, "B-IH+sil": 1}
    assert "ZH" in inv["missing"] and "B" not in inv["missing"]
    assert len(inv["missing"]) == 39 - 3


def test_text_to_phones_default_model():
    out = text_to_phones("Bin blue at F2 now.")
    assert out[0].label == "sil" and out[-1].label == "sil"
    assert [s.label for s in out[1:-1]] == ["B", "IH", "N", "B", "L", "UW", "AE", "T",
                                             "EH", "F", "T", "UW", "N", "AW"]
    assert all(a.end == pytest.approx(b.start) for a, b in zip(out, out[1:], strict=False))
    assert all(s.duration > 0 for s in out)
    fast = text_to_phones("Bin blue at F2 now.", rate=2.0)
    speech = out[-2].end - out[1].start
    assert fast[-2].end - fast[1].start == pytest.approx(speech / 2, rel=0.05)
    # phrase breaks become short pauses
    labels = [s.label for s in text_to_phones("Hello, world")]
    assert "sp" in labels
    with pytest.raises(SpeechError):
        text_to_phones("?!")
    assert default_durations().info.get("n_clips", 0) > 0


def test_timed_phones_from_textgrid(tmp_path):
    p = tmp_path / "given.TextGrid"
    write_textgrid(p, [("hi", 0.1, 0.4)], [("HH", 0.1, 0.2), ("AY1", 0.2, 0.4)],
                   xmin=0, xmax=0.5)
    assert timed_phones(p) == [Segment("sil", 0, 0.1), Segment("HH", 0.1, 0.2),
                               Segment("AY", 0.2, 0.4), Segment("sil", 0.4, 0.5)]
    with pytest.raises(SpeechError, match="transcript"):
        (tmp_path / "x.wav").write_bytes(b"")
        timed_phones(tmp_path / "x.wav")


def test_from_alignments_and_predict_words():
    train, _ = _synthetic_corpus(40, 5)
    a = DurationModel.from_alignments(train)
    b = fit_corpus(train)
    prons = RNG_WORDS[:3]
    assert np.allclose(a.predict_words(prons), b.predict_words(prons))
    assert a.predict_words(prons).shape == (sum(len(p) for p in prons),)
    slow = a.predict_words(prons, rate=0.5)
    assert (slow > a.predict_words(prons)).all()


def test_speech_phones_command(capsys, tmp_path):
    from vsynth.cli import main

    assert main(["-q", "speech", "phones", "set white with p nine again", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out[0][0] == "sil" and out[-1][0] == "sil" and out[1][0] == "S"
    assert main(["-q", "speech", "phones", "set white", "--rate", "2"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[1].split()[-1] == "S"
    assert main(["-q", "speech", "pronounce", "--no-g2p", "blue", "qqzzx"]) == 65
