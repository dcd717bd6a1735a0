"""`vsynth evaluate` end to end on the synthetic fixture: held-out run and leave-one-out."""

import json

import numpy as np

from tests.vsynth.synth_fixtures import eval_sentences, small_model
from vsynth.cli import main
from vsynth.speech import write_textgrid


def test_evaluate_writes_results_report_and_loo(tmp_path):
    model = small_model()
    model.save(tmp_path / "m.npz")
    data = tmp_path / "data"
    data.mkdir()
    for s in eval_sentences(model, 3):
        np.savez(data / f"{s.name}.npz", params=s.params)
        write_textgrid(data / f"{s.name}.TextGrid", [("x", 0.0, s.phones[-1][2])], s.phones)
    out = tmp_path / "out"
    assert main(["evaluate", "-m", str(tmp_path / "m.npz"), "--tracks", str(data),
                 "--alignments", str(data), "--holdout-every", "5", "-o", str(out),
                 "--grid", "quick", "--n", "1,2", "--modes", "separate", "--contexts", "1",
                 "--pixel-every", "0", "--loo", "2"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["test"] == ["s00", "s05", "s10"]
    assert not set(res["test"]) & set(res["validation"]["fit"] + res["validation"]["validation"])
    assert (out / "report.md").is_file()
    loo = json.loads((out / "loo.json").read_text())
    assert loo["protocol"] == "loo" and len(loo["sentences"]) == 2
    assert all(r["setting"]["kind"] != "learned" for r in loo["settings"])
