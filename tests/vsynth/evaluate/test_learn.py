"""Choosing on validation: the split, its separation from the test, the new mouth metrics,
and a whole small run."""

import json
from dataclasses import replace

import numpy as np
import pytest

from tests.vsynth.synth_fixtures import eval_sentences
from vsynth.evaluate.learn import (
    BLEND_WEIGHTS,
    QUICK_GRID,
    VALIDATION_EVERY,
    VALIDATION_OFFSET,
    Choice,
    choose,
    split_sentences,
    validation_split,
)
from vsynth.evaluate.metrics import amplitude_ratio, av_lag, bilabial_gap_ratio
from vsynth.evaluate.protocol import TIE, EvalSentence, Sweep, default_settings
from vsynth.evaluate.run import ReportOptions, evaluate_corpus
from vsynth.synth.learned import train_learned
from vsynth.synth.lips import lip_gap


@pytest.fixture(scope="module")
def corpus(model):
    return eval_sentences(model, 4)


def test_validation_split_is_deterministic_disjoint_and_complete():
    names = [f"n{i:03d}" for i in range(37)][::-1]
    fit, val = validation_split(names)
    assert not set(fit) & set(val) and sorted(fit + val) == list(range(37))
    assert len(val) == 7  # every 5th
    shuffled = list(np.random.default_rng(0).permutation(names))
    again = validation_split(shuffled)[1]
    assert {names[i] for i in val} == {shuffled[i] for i in again}  # by name, not position


def test_validation_never_touches_the_test_sentences(model, corpus, tmp_path):
    train, test = corpus[4:], corpus[:4]
    sweep = default_settings([1, 2], ["separate"], [1])
    choice, _ = choose(model, train, QUICK_GRID[:1], sweep)
    train_ids = {s.name for s in train}
    test_ids = {s.name for s in test}
    assert set(choice.fit) | set(choice.validation) == train_ids
    assert not set(choice.fit) & set(choice.validation)
    assert not (set(choice.fit) | set(choice.validation)) & test_ids
    line = evaluate_corpus(model, train, test, tmp_path,
                           Sweep(ns=[1, 2], modes=["separate"], contexts=[1]), QUICK_GRID,
                           pixel_every=0, report=ReportOptions(sheets=1))
    res = json.loads((tmp_path / "results.json").read_text())
    v = res["validation"]
    assert not (set(v["fit"]) | set(v["validation"])) & set(res["test"])
    assert set(res["heldout"]["sentences"]) == test_ids == set(res["test"])
    assert set(res["train"]) == train_ids
    # The learned model was trained on the training sentences only.
    assert line["sentences"] == 4 and line["mode"] in ("learned", "blend", "separate")
    for key in ("corr_mouth3_mean", "corr_shape5_mean", "rms_landmarks_mouth_px",
                "baseline_phone_mean_pose_rms_landmarks_mouth_px",
                "unit_selection_corr_mouth3_mean", "mouth_amplitude_ratio",
                "bilabial_gap_ratio", "av_lag_ms", "ms_per_3s_sentence"):
        assert key in line
    assert line["ms_per_3s_sentence"] > 0
    report = (tmp_path / "report.md").read_text()
    assert "Chosen on validation" in report and "sheet_s00.png" in report
    assert (tmp_path / "sheet_s00.png").stat().st_size > 1000
    assert (tmp_path / "lips_heldout.png").is_file()


@pytest.mark.parametrize("learned, blend, mode", [
    (0.70 + TIE / 2, 0.70 + 1.5 * TIE, "blend"),   # blend beats the tie with unit selection
    (0.70 + 2 * TIE, 0.70 + 2.5 * TIE, "learned"),  # blend within a tie of learned
    (0.70 + 2 * TIE, 0.70 + 3.5 * TIE, "blend"),
    (0.70 - TIE, 0.70 + TIE / 2, "combined"),        # neither beats unit selection
])
def test_the_default_mode_needs_to_beat_the_simpler_one(learned, blend, mode):
    # the searches' one-fold scores (0.9, 0.5) are not what the mode is chosen by
    c = Choice([], [], unit_selection={"mode": "combined", "score": 0.9},
               learned={"label": "l", "score": 0.5, "gain": 1.0, "closure_strength": 0.0},
               blend={"weight": 0.5, "score": blend,
                      "cv": {"unit_selection": 0.70, "learned": learned}})
    assert c.choose_default() == mode == c.default_mode


def test_validation_chooses_a_blend_weight(model, corpus):
    choice, _ = choose(model, corpus[4:], QUICK_GRID[:1],
                       default_settings([1, 2], ["separate"], [1]))
    cv = choice.blend["cv"]
    assert cv["folds"] == VALIDATION_EVERY
    assert choice.blend["score"] == max(cv["blend"].values())
    assert choice.blend["score"] == cv["blend"][f"{choice.blend['weight']:g}"]
    # the searches' fold keeps its rows of every weight
    assert len([r for r in choice.rows if r["kind"] == "blend"]) == len(BLEND_WEIGHTS)
    assert choice.to_dict(full=False)["blend"] == choice.blend


def test_a_chosen_ensemble_is_trained_whole_at_its_chosen_epochs(model, corpus):
    net = replace(QUICK_GRID[1], epochs=10, hidden=(32,), ensemble=2)
    _, lm = choose(model, corpus[4:], (net,), default_settings([1], ["separate"], [1]),
                   gains=(1.0,), strengths=(0.0,))
    assert len(lm.members) == 2 and lm.config.epochs in (5, 10)
    fit = [(np.asarray(s.params, np.float64)[:, 6:], s.phones)  # speech, as choose trains
           for s in split_sentences(corpus[4:])[0]]
    alone = train_learned(fit, lm.config, 25.0, model.n_shape, lm.phone_map)
    for (a, _), (b, _) in zip(lm.members[1], alone.members[1], strict=True):
        np.testing.assert_array_equal(a, b)  # the second network, at the chosen epochs


def test_every_sentence_validates_in_one_fold():
    names = [f"s{i:02d}" for i in range(23)]
    folds = [validation_split(names, offset=k)[1] for k in range(VALIDATION_EVERY)]
    assert sorted(i for f in folds for i in f) == list(range(len(names)))
    assert validation_split(names)[1] == folds[VALIDATION_OFFSET]


def test_amplitude_ratio_and_lag_on_known_signals():
    t = np.arange(100)
    real = np.sin(2 * np.pi * t / 20)
    assert amplitude_ratio(real, 0.5 * real + 3) == pytest.approx(0.5)
    late = np.sin(2 * np.pi * (t - 2) / 20)  # two frames late
    assert av_lag(real, late, 25.0) * 1000 == pytest.approx(80.0, abs=8)
    assert av_lag(real, np.sin(2 * np.pi * (t + 1) / 20), 25.0) * 1000 == pytest.approx(
        -40.0, abs=8)
    assert np.isnan(amplitude_ratio(np.ones(10), real[:10]))


def test_bilabial_gap_ratio():
    fps = 25.0
    phones = [("sil", 0.0, 0.2), ("B", 0.2, 0.32), ("AA", 0.32, 0.6), ("sil", 0.6, 0.8)]
    real = np.full(20, 6.0)
    real[5:8] = 1.0  # closes at the B
    assert bilabial_gap_ratio(real, real, phones, fps) == pytest.approx(1.0)
    half = real.copy()
    half[5:8] = 3.0
    assert bilabial_gap_ratio(real, half, phones, fps) == pytest.approx(3.0)
    assert np.isnan(bilabial_gap_ratio(real, half, [("sil", 0.0, 0.8)], fps))


def test_lip_gap_is_the_opening_along_the_mouth_vertical():
    pts = np.zeros((1, 68, 2))
    pts[0, 60], pts[0, 64] = (0, 0), (10, 0)
    for u, lo in zip((61, 62, 63), (67, 66, 65), strict=True):
        pts[0, u] = (5, -1.0)
        pts[0, lo] = (5, 2.0)
    assert lip_gap(pts)[0] == pytest.approx(3.0)
    c, s = np.cos(0.4), np.sin(0.4)  # head roll does not change it
    rolled = pts @ np.array([[c, s], [-s, c]])
    assert lip_gap(rolled)[0] == pytest.approx(3.0)


def test_repeatability_of_identical_takes_at_other_timings_is_perfect():
    from vsynth.evaluate.ceiling import repeatability

    def take(name, durs):
        labels = ["sil", "B", "IH", "N", "B", "L", "UW", "sil"]
        e = np.concatenate([[0], np.cumsum(durs)])
        phones = [(p, float(a), float(b)) for p, a, b in zip(labels, e[:-1], e[1:],
                                                            strict=True)]
        words = [("sil", 0.0, e[1]), ("bin", e[1], e[4]), ("blue", e[4], e[7]),
                 ("sil", e[7], e[8])]
        t = (np.arange(int(e[-1] * 25)) + 0.5) / 25
        # The same trajectory in each phone's own time: position within the phone.
        k = np.clip(np.searchsorted(e, t, side="right") - 1, 0, 7)
        u = (t - e[k]) / (e[k + 1] - e[k])
        m = np.stack([np.sin(k + u), np.cos(2 * (k + u)), (k + u) ** 2 / 10], 1)
        return EvalSentence(name, np.zeros((len(t), 1)), phones, words=words), m

    a, ma = take("a", [0.3, 0.08, 0.12, 0.1, 0.06, 0.1, 0.2, 0.3])
    b, mb = take("b", [0.25, 0.12, 0.08, 0.14, 0.1, 0.07, 0.15, 0.3])
    rng = np.random.default_rng(0)
    out = repeatability([b], [a], {"a": ma, "b": mb},
                        {"noise": {"a": rng.normal(size=ma.shape)}, "same": {"a": ma}})
    assert out["pairs"] >= 1
    assert out["take_mean"] > 0.97 and out["same_mean"] == pytest.approx(1.0)
    assert abs(out["noise_mean"]) < 0.5


def test_the_fast_motion_is_chosen_against_the_discriminator_within_its_budget(model):
    """Real tracks that are a ridge model's own prediction plus a little fast jitter: every
    option (none among them) is scored on validation, and the choice is the one the
    one-standard-error rule makes of their scores, inside the budget."""
    from vsynth.evaluate.learn import (
        CRITERION,
        FAST_MOTION_BUDGET,
        FAST_MOTIONS,
        _speech,
        choose_tail,
        evaluator,
    )
    from vsynth.evaluate.protocol import background_frame
    from vsynth.synth import Synthesiser, SynthesisOptions
    smooth = eval_sentences(model, 6)  # 30 sentences: 6 validate
    fit, _ = split_sentences(smooth)
    lm = train_learned(_speech(fit), QUICK_GRID[0], 25.0, model.n_shape)
    syn = Synthesiser(model, evaluator(model, smooth).cb, learned=lm)
    rng = np.random.default_rng(0)
    sentences = []
    for s in smooth:
        P = s.params.copy()
        pred = syn.trajectory(s.phones, SynthesisOptions(mode="learned"),
                              rest=background_frame(P))
        P[:, 6:] = pred[:len(P), 6:]
        white = rng.standard_normal(P[:, 6:].shape) * P[:, 6:].std(0) * 0.3
        P[:, 6:] += np.diff(white, axis=0, prepend=white[:1])  # fast, zero-mean motion
        sentences.append(replace(s, params=P))
    fit, _ = split_sentences(sentences)
    ev = evaluator(model, sentences)
    table = Choice([], [])
    moving, record = choose_tail(ev, fit, lm, "ridge", table)
    rows = [r for r in table.rows if r["kind"] == "learned_fast_motion"]
    plain = rows[0]
    assert plain["label"].endswith("_fm_none") and len(rows) == 1 + len(FAST_MOTIONS)
    base = plain["summary"][CRITERION]["mean"]
    eligible = [r for r in rows if r["summary"][CRITERION]["mean"] >= base - FAST_MOTION_BUDGET]
    # The one-standard-error rule: the best score among the eligible options (none
    # included) the discriminator finds no easier, beyond a standard error, than the
    # hardest one.
    acc = {r["label"]: r["summary"]["discriminator_accuracy"] for r in eligible}
    hardest = min(acc.values(), key=lambda a: a["mean"])
    under = [r for r in eligible if acc[r["label"]]["mean"] <= hardest["mean"] + hardest["se"]]
    chosen = max(under, key=lambda r: r["summary"][CRITERION]["mean"])
    assert record["score"] == chosen["summary"][CRITERION]["mean"]
    if chosen is plain:
        assert record["fast_motion"] is None and moving.fast_motion is None
    else:
        assert record["fast_motion"]["accuracy"] == acc[chosen["label"]]["mean"]
        assert moving.fast_motion.cutoff_hz == record["fast_motion"]["cutoff_hz"]
        assert moving.fast_motion.strength == record["fast_motion"]["strength"]


def test_the_one_standard_error_rule_prefers_the_better_score_within_the_noise():
    from vsynth.evaluate.learn import one_se_choice
    # (accuracy, standard error, score): the hardest is 1 (0.55 +- 0.03); 2 is within
    # its error and scores better; 0 (none) is not within it.
    assert one_se_choice([(0.63, 0.03, 0.676), (0.55, 0.03, 0.667), (0.57, 0.04, 0.671),
                          (0.60, 0.02, 0.675)]) == 2
    # None of them helps beyond the noise: the best score, no fast motion, is kept.
    assert one_se_choice([(0.60, 0.05, 0.70), (0.58, 0.05, 0.69)]) == 0
    assert one_se_choice([(0.6, 0.0, 0.7), (0.6, 0.0, 0.7)]) == 0  # the first of equals
