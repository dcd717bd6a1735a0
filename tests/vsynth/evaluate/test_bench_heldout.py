"""The synthesis and enrolment benches score no clip the tracking model learned from."""

import pytest

from tools.bench import enrol, synthesis
from vsynth.model import load_model
from vsynth.model.provenance import clips_seen
from vsynth.paths import default_model_path


@pytest.fixture(scope="module")
def seen():
    return clips_seen(load_model(default_model_path()))


def test_the_synthesis_bench_skips_test_clips_the_tracking_model_learned_from(seen):
    learned = sorted(seen)[:3]
    names = ["zz_never_seen_a", *learned, "zz_never_seen_b"]
    kept, skipped = synthesis.held_out(names, seen)
    assert kept == ["zz_never_seen_a", "zz_never_seen_b"]
    assert skipped == learned


def test_the_enrolment_bench_holds_out_only_clips_the_model_never_learned_from(seen):
    names = sorted(seen)[:30] + [f"zz{i:03d}" for i in range(270)]
    held, order = enrol.split(names, 20, 0, seen)
    assert len(held) == 20 and not set(held) & seen
    assert sorted(held + order) == sorted(names)
    # spread over the unseen clips by name, not their first 20
    assert held[0] == "zz000" and held[-1] > "zz250"
    # fewer unseen clips than asked: all of them, and still none the model learned from
    held, order = enrol.split(sorted(seen)[:30] + ["zz1", "zz2"], 20, 0, seen)
    assert held == ["zz1", "zz2"] and len(order) == 30


def test_the_enrolment_curve_steps_are_paired_on_the_same_sentences():
    base = [0.5, 0.7, 0.6, 0.8]
    curve = {"100": {"per_sentence": base},
             "50": {"per_sentence": [x - 0.05 for x in base]},
             "20": {"per_sentence": [x - 0.1 + 0.02 * (i % 2) for i, x in enumerate(base)]}}
    st = enrol.steps(curve)
    assert list(st) == ["50", "100"]           # by size, each over the size before it
    assert st["50"]["gain"] == pytest.approx(0.04)
    assert st["50"]["ci95"][0] < 0.04 < st["50"]["ci95"][1]
    # the same gain on every sentence: no spread, however much the sentences differ
    assert st["100"]["gain"] == pytest.approx(0.05)
    assert st["100"]["ci95"] == pytest.approx([0.05, 0.05])
