"""`vsynth codebook learn`: train the learned mode into a codebook; `say` then uses it."""

import json

import numpy as np

from tests.vsynth.synth_fixtures import PHONE_SEQS, sentence, small_model
from vsynth.cli import EXIT_DATA, main
from vsynth.codebook import build_codebook, load_codebook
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
    assert summary["default_mode"] in ("learned", "shape", "separate", "combined")
    cb = load_codebook(tmp_path / "learned.npz", model.model_id)
    assert cb.learned is not None and cb.n_sentences == 15
    assert load_codebook(tmp_path / "cb.npz").learned is None  # -o left the input alone
    phones = sents[0][2]
    write_textgrid(tmp_path / "p.TextGrid", [("x", phones[0][1], phones[-1][2])], phones)
    modes = sorted({"learned", "auto", "separate", summary["default_mode"]})
    for mode in modes:
        assert main(["say", "--phones", str(tmp_path / "p.TextGrid"), "--mode", mode,
                     "-m", str(tmp_path / "m.npz"), "--codebook", str(tmp_path / "learned.npz"),
                     "--still", "--params", str(tmp_path / f"t_{mode}.npz")]) == 0
    got = {}
    for m in modes:
        with np.load(tmp_path / f"t_{m}.npz", allow_pickle=False) as z:
            got[m] = z["params"]
    assert not np.allclose(got["learned"], got["separate"])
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
