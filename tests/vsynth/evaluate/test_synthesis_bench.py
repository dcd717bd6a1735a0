"""The synthesis bench scores no clip the tracking model learned from."""

from tools.bench import synthesis as bench
from vsynth.model import load_model
from vsynth.model.provenance import clips_seen
from vsynth.paths import default_model_path


def test_the_bench_skips_test_clips_the_tracking_model_learned_from():
    seen = clips_seen(load_model(default_model_path()))
    learned = sorted(seen)[:3]
    names = ["zz_never_seen_a", *learned, "zz_never_seen_b"]
    kept, skipped = bench.held_out(names, seen)
    assert kept == ["zz_never_seen_a", "zz_never_seen_b"]
    assert skipped == learned
