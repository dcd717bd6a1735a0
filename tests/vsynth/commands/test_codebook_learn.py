"""`vsynth codebook learn`: train the learned mode into a codebook; `say` then uses it."""

import json

import numpy as np

from tests.vsynth.synth_fixtures import PHONE_SEQS, sentence, small_model
from vsynth.cli import EXIT_DATA, main
from vsynth.codebook import build_codebook, load_codebook
from vsynth.speaker.hashing import npz_content_id
from vsynth.speech import write_textgrid


def test_learn_stores_a_model_that_say_uses(tmp_path, capsys):
    model = small_model()
    model.save(tmp_path / "m.npz")
    sents = [(f"s{i:02d}",) + sentence(model, labels, seed=i)
             for i, labels in enumerate(PHONE_SEQS * 3)]
    build_codebook(model, sents).save(tmp_path / "cb.npz")
    assert main(["codebook", "learn", str(tmp_path / "cb.npz"), "-m", str(tmp_path / "m.npz"),
                 "--grid", "quick", "-o", str(tmp_path / "learned.npz")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["trained_on_sentences"] == 15
    assert summary["default_mode"] in ("learned", "blend", "shape", "separate", "combined")
    cb = load_codebook(tmp_path / "learned.npz", model.model_id)
    assert cb.learned is not None and cb.n_sentences == 15
    assert load_codebook(tmp_path / "cb.npz").learned is None  # -o left the input alone
    phones = sents[0][2]
    write_textgrid(tmp_path / "p.TextGrid", [("x", phones[0][1], phones[-1][2])], phones)
    modes = sorted({"learned", "auto", "blend", "separate", summary["default_mode"]})
    # auto is the recorded choice with its settings: a unit-selection mode at its n, C, ...
    us = cb.learned["header"]["info"]["choice"]["unit_selection"]
    recorded = ["--n", str(us["n"]), "--context", str(us["context"]), "--smoothing",
                str(us["smoothing"])]
    for mode in modes:
        assert main(["say", "--phones", str(tmp_path / "p.TextGrid"), "--mode", mode,
                     "-m", str(tmp_path / "m.npz"), "--codebook", str(tmp_path / "learned.npz"),
                     "--still", "--params", str(tmp_path / f"t_{mode}.npz")]
                    + (recorded if mode == summary["default_mode"] == us["mode"] else [])) == 0
    got = {}
    for m in modes:
        with np.load(tmp_path / f"t_{m}.npz", allow_pickle=False) as z:
            got[m] = z["params"]
    assert not np.allclose(got["learned"], got["separate"])
    assert not np.allclose(got["blend"], got["learned"])
    np.testing.assert_array_equal(got["auto"], got[summary["default_mode"]])


def test_learn_refuses_a_codebook_too_small_or_corrupt(tmp_path):
    model = small_model()
    model.save(tmp_path / "m.npz")
    sents = [(f"s{i:02d}",) + sentence(model, labels, seed=i)
             for i, labels in enumerate(PHONE_SEQS)]
    build_codebook(model, sents).save(tmp_path / "cb.npz")
    assert main(["codebook", "learn", str(tmp_path / "cb.npz"), "-m",
                 str(tmp_path / "m.npz")]) == EXIT_DATA
    (tmp_path / "bad.npz").write_bytes((tmp_path / "cb.npz").read_bytes()[:200])
    assert main(["codebook", "learn", str(tmp_path / "bad.npz"), "-m",
                 str(tmp_path / "m.npz")]) == EXIT_DATA


def _learn_as_the_build_does(tasks, tmp_path, names) -> dict:
    """The speaker build's learn tasks run one after another: each clip's acoustic frames,
    then every part of the quick validation search; returns the part files by name."""
    from vsynth.pipelines.codebook import hears, search_names, searched_by, tail_names

    heard = {n: str(tmp_path / "acoustics" / f"{n}.npz") for n in names}
    for n in names:
        assert "error" not in tasks.acoustics(str(tmp_path / "rec" / f"{n}.wav"), heard[n])
    grid, tails, parts = search_names("quick"), tail_names(), {}
    for name in grid + tails:
        parts[name] = str(tmp_path / "parts" / f"{name}.npz")
        searched = [parts[n] for n in searched_by(name, grid)] if name in tails else []
        r = tasks.learn_part(str(tmp_path / "cb.npz"), str(tmp_path / "m.npz"), name,
                             parts[name], "quick", heard if hears(name) else None, searched)
        assert "error" not in r, r
    return parts


def test_learn_with_recordings_stores_audio_models_that_say_hears(tmp_path, capsys):
    import wave

    from tests.vsynth.synth_fixtures import sentence_audio
    from vsynth.speaker import tasks

    model = small_model()
    model.save(tmp_path / "m.npz")
    sents = [(f"s{i:02d}",) + sentence(model, labels, seed=i)
             for i, labels in enumerate(PHONE_SEQS * 3)]
    build_codebook(model, sents).save(tmp_path / "cb.npz")
    (tmp_path / "rec").mkdir()
    for name, _, phones in sents:
        with wave.open(str(tmp_path / "rec" / f"{name}.wav"), "wb") as w:
            w.setnchannels(1)
            w.setsampwidth(2)
            w.setframerate(16000)
            a = sentence_audio(phones, seed=int(name[1:]))
            w.writeframes((a * 32767).astype("<i2").tobytes())
    assert main(["codebook", "learn", str(tmp_path / "cb.npz"), "-m", str(tmp_path / "m.npz"),
                 "--grid", "quick", "--audio-dir", str(tmp_path / "rec"),
                 "-o", str(tmp_path / "heard.npz")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert sorted(summary["audio_models"]) == ["audio", "audio_phones"]
    cb = load_codebook(tmp_path / "heard.npz", model.model_id)
    assert sorted(cb.audio) == ["audio", "audio_phones"] and cb.learned is not None
    assert cb.audio["audio"]["header"]["config"]["phones"] is False
    # the speaker build's tasks, part by part, make the very same codebook
    parts = _learn_as_the_build_does(tasks, tmp_path, [n for n, _, _ in sents])
    out = tasks.learn_codebook(str(tmp_path / "cb.npz"), str(tmp_path / "m.npz"),
                               str(tmp_path / "built.npz"), False, parts)
    assert sorted(out["learned"]["audio_models"]) == ["audio", "audio_phones"]
    assert npz_content_id(tmp_path / "built.npz") == npz_content_id(tmp_path / "heard.npz")
    # say hears a recording with no transcript
    assert main(["say", "--audio", str(tmp_path / "rec" / "s03.wav"), "-m",
                 str(tmp_path / "m.npz"), "--codebook", str(tmp_path / "heard.npz"), "--still",
                 "--params", str(tmp_path / "t.npz")]) == 0
    with np.load(tmp_path / "t.npz", allow_pickle=False) as z:
        assert len(z["params"]) == int(np.ceil(sents[3][2][-1][2] * 25))
    # --keep-learned keeps the phone-driven model and retrains only the audio ones
    assert main(["codebook", "learn", str(tmp_path / "heard.npz"), "-m", str(tmp_path / "m.npz"),
                 "--grid", "quick", "--audio-dir", str(tmp_path / "rec"), "--keep-learned",
                 "-o", str(tmp_path / "kept.npz")]) == 0
    kept = load_codebook(tmp_path / "kept.npz", model.model_id)
    for k, v in cb.learned["arrays"].items():
        np.testing.assert_array_equal(v, kept.learned["arrays"][k], err_msg=k)
