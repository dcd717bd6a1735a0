import json

import numpy as np
import pytest

from tests.vsynth.synth_fixtures import eval_sentences
from vsynth.codebook import build_codebook
from vsynth.errors import VsynthError
from vsynth.evaluate.baselines import DominanceBaseline, PhoneMeanBaseline, oracle_selections
from vsynth.evaluate.metrics import MouthBasis, correlation, mean_ci, rms_pixels, rms_points
from vsynth.evaluate.protocol import (
    Evaluator,
    Setting,
    best_setting,
    default_settings,
)
from vsynth.evaluate.report import plot_correlation, plot_rms, write_json
from vsynth.geometry import apply_similarity
from vsynth.synth import SynthesisOptions


@pytest.fixture(scope="module")
def sentences(model):
    return eval_sentences(model, 2)


# ---- metrics on hand-made cases -----------------------------------------------------------
def test_identical_tracks_correlate_perfectly_with_zero_error():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(50, 4))
    np.testing.assert_allclose(correlation(a, a), 1.0)
    pts = rng.normal(size=(50, 68, 2)) * 20
    assert rms_points(pts, pts) == 0.0
    img = rng.integers(0, 255, (20, 30, 3), dtype=np.uint8)
    sse, n = rms_pixels(img, img, np.ones((20, 30), bool))
    assert sse == 0 and n == 20 * 30 * 3


def test_shifted_tracks_give_the_known_error():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(40, 3))
    # An offset and a gain leave correlation at 1; a sign flip gives -1.
    np.testing.assert_allclose(correlation(a, 3 * a + 7), 1.0)
    np.testing.assert_allclose(correlation(a, -a), -1.0)
    pts = rng.normal(size=(10, 68, 2))
    assert rms_points(pts, pts + [3.0, 4.0]) == pytest.approx(5.0)
    moved = pts.copy()
    moved[:, 48:68] += [0.0, 2.0]  # only the mouth moves, by 2 px
    assert rms_points(pts, moved, np.arange(48, 68)) == pytest.approx(2.0)
    assert rms_points(pts, moved) == pytest.approx(np.sqrt(20 / 68 * 4))
    img = np.full((8, 8, 3), 100, np.uint8)
    mask = np.zeros((8, 8), bool)
    mask[2:5] = True
    sse, n = rms_pixels(img, img + 10, mask)
    assert np.sqrt(sse / n) == pytest.approx(10.0)


def test_constant_track_has_undefined_correlation():
    a = np.stack([np.arange(10.0), np.ones(10)], 1)
    r = correlation(a, a)
    assert r[0] == pytest.approx(1.0) and np.isnan(r[1])
    with pytest.raises(ValueError):
        correlation(a, a[:5])


def test_mean_ci():
    s = mean_ci([1.0, 2.0, 3.0, np.nan])
    assert s["mean"] == pytest.approx(2.0) and s["n"] == 3
    assert s["lo"] < 2.0 < s["hi"]
    assert mean_ci([])["n"] == 0


def test_mouth_basis_ignores_head_pose():
    rng = np.random.default_rng(2)
    base = rng.normal(size=(68, 2)) * 10
    open_ = np.zeros((68, 2))
    open_[57:60, 1] = 3.0
    open_[65:68, 1] = 2.0
    amount = np.sin(np.linspace(0, 6, 80))
    frames = base + amount[:, None, None] * open_ + rng.normal(scale=0.01, size=(80, 68, 2))
    mb = MouthBasis(frames, k=2)
    assert mb.variance_share[0] > 0.95
    q = np.array([1.3 * np.cos(0.2), 1.3 * np.sin(0.2), 40.0, -15.0])
    moved = np.stack([apply_similarity(q, f) for f in frames])
    np.testing.assert_allclose(mb.params(moved), mb.params(frames), atol=1e-6)
    assert abs(correlation(mb.params(frames)[:, :1], amount[:, None])[0]) > 0.99


# ---- protocol -----------------------------------------------------------------------------
def test_leave_one_out_never_selects_units_from_the_test_sentence(model, sentences):
    ev = Evaluator(model, sentences, None, pixel_every=0)
    cb = ev.cb
    assert len(ev.tests) == len(sentences)
    for i, (sent, excl) in enumerate(ev.tests):
        assert excl == frozenset({i}) and cb.names[i] == sent.name
        for mode in ("shape", "separate", "combined"):
            for n in (1, 3, 10):
                for c in (0, 1, 2):
                    sel = ev.synth.selections(sent.phones, SynthesisOptions(
                        mode=mode, n_best=n, context=c), exclude=excl)
                    used = np.concatenate([s.units for s in sel])
                    assert not np.any(cb.unit_sentence[used] == i)


def test_baselines_refit_without_the_test_sentence(model, sentences):
    full = build_codebook(model, [(s.name, s.params, s.phones) for s in sentences])
    rest = build_codebook(model, [(s.name, s.params, s.phones) for s in sentences[1:]])
    ph = sentences[0].phones
    a = PhoneMeanBaseline(full).trajectory(ph, exclude={0})
    b = PhoneMeanBaseline(rest).trajectory(ph)
    np.testing.assert_allclose(a, b, atol=1e-6)
    a = DominanceBaseline(full).trajectory(ph, exclude={0})
    b = DominanceBaseline(rest).trajectory(ph)
    np.testing.assert_allclose(a, b, atol=1e-4)


def test_oracle_selection_is_a_ceiling_and_respects_exclusion(model, sentences):
    ev = Evaluator(model, sentences, None, pixel_every=0)
    sent, excl = ev.tests[0]
    sel = oracle_selections(ev.cb, sent.phones, sent.params[:, 6:].astype(np.float64), 3, excl)
    used = np.concatenate([s.units for s in sel])
    assert len(sel) == len(sent.phones) and not np.any(ev.cb.unit_sentence[used] == 0)
    # Without cross-fades and smoothing the oracle minimises exactly this: the error of the
    # sentence-centred shape parameters.
    o = SynthesisOptions(n_best=1, overlap=0.0, smoothing=0.0, pose_offset=False)
    shape, err = model.layout["shape"], {}
    for kind in ("synth", "oracle"):
        syn = ev.synthetic_track(Setting(kind, kind, o), sent, excl)[:, shape]
        real = sent.params[:, shape]
        err[kind] = np.square((syn - syn.mean(0)) - (real - real.mean(0))).sum()
    assert err["oracle"] < err["synth"]


def test_heldout_refuses_sentences_in_the_codebook(model, sentences):
    with pytest.raises(VsynthError, match="in the codebook"):
        Evaluator(model, sentences, sentences[:2])


def test_real_against_itself_is_perfect(model, sentences):
    ev = Evaluator(model, sentences[2:], sentences[:2], pixel_every=5)
    real = sentences[0].params
    m = ev.metrics(real, real)
    assert m["corr_shape5_mean"] == pytest.approx(1.0)
    assert m["rms_landmarks_face_px"] == 0 and m["rms_landmarks_mouth_px"] == 0


def test_run_and_outputs(model, sentences, tmp_path):
    ev = Evaluator(model, sentences[2:], sentences[:2], pixel_every=5)
    sets = default_settings(ns=[1, 2], modes=["separate", "shape"], contexts=[1])
    res = ev.run(sets)
    assert res["protocol"] == "heldout" and res["sentences"] == ["s00", "s01"]
    labels = [r["setting"]["label"] for r in res["settings"]]
    assert "baseline_phone_mean" in labels and "separate_C1_n2" in labels
    for r in res["settings"]:
        s = r["summary"]
        assert s["rms_landmarks_mouth_px"]["n"] == 2
        assert np.isfinite(s["rms_landmarks_face_px"]["mean"])
        assert np.isfinite(s["rms_pixels_face"]["mean"])
    write_json(tmp_path / "r.json", res)
    assert json.loads((tmp_path / "r.json").read_text())["protocol"] == "heldout"
    plot_correlation(res, tmp_path / "c.png")
    plot_rms(res, tmp_path / "r.png")
    assert (tmp_path / "c.png").stat().st_size > 1000


def _row(label, corr, pix):
    mode, c, n = label.split("_")
    return {"setting": {"label": label, "kind": "synth", "mode": mode, "context": int(c[1:]),
                        "n": int(n[1:])},
            "summary": {"corr_mouth3_mean": {"mean": corr}, "rms_pixels_face": {"mean": 1.0},
                        "rms_pixels_mouth": {"mean": pix}}}


def test_best_setting_keeps_the_default_unless_another_is_really_better():
    rows = [_row("shape_C1_n10", 0.709, 5.9), _row("separate_C1_n10", 0.706, 5.6),
            _row("separate_C1_n5", 0.690, 5.0)]
    default = SynthesisOptions(mode="separate", n_best=10, context=1)
    assert best_setting({"settings": rows}, default=default)["setting"]["label"] == \
        "separate_C1_n10"
    rows[0]["summary"]["corr_mouth3_mean"]["mean"] = 0.72  # a clear winner
    assert best_setting({"settings": rows}, default=default)["setting"]["label"] == \
        "shape_C1_n10"
