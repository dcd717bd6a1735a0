"""The learned mode: deterministic training, its file, continuity, timing, closure."""

import numpy as np
import pytest

from tests.vsynth.synth_fixtures import PHONE_SEQS, phone_value, sentence
from vsynth.codebook import build_codebook, load_codebook
from vsynth.errors import CodebookError, VsynthError
from vsynth.npzfile import load_npz, save_npz
from vsynth.synth import FALLBACK_MODE, Synthesiser, SynthesisOptions, n_frames_for
from vsynth.synth.features import FeatureSpec, frame_phones, phone_features
from vsynth.synth.learned import (
    LearnedConfig,
    LearnedModel,
    fit_offset,
    overlap_average,
    train_learned,
)
from vsynth.synth.lips import close_lips, closure_bumps

RIDGE = LearnedConfig(kind="ridge", ridge=1e-3)
SMALL_MLP = LearnedConfig(kind="mlp", hidden=(16,), epochs=3, dropout=0.1)


@pytest.fixture(scope="module")
def corpus(model):
    return [sentence(model, labels, seed=i) for i, labels in enumerate(PHONE_SEQS * 3)]


@pytest.fixture(scope="module")
def ridge(model, corpus):
    return train_learned([(p[:, 6:], ph) for p, ph in corpus], RIDGE, 25.0, model.n_shape)


def _with_learned(cb, lm):
    h, a = lm.to_record()
    cb.learned = {"header": h, "arrays": a}
    return cb


def test_training_is_deterministic(model, corpus):
    data = [(p[:, 6:], ph) for p, ph in corpus]
    for cfg in (RIDGE, SMALL_MLP):
        a = train_learned(data, cfg, 25.0, model.n_shape)
        b = train_learned(data, cfg, 25.0, model.n_shape)
        ha, aa = a.to_record()
        hb, ab = b.to_record()
        assert ha == hb and aa.keys() == ab.keys()
        for k in aa:
            np.testing.assert_array_equal(aa[k], ab[k], err_msg=k)
    c = train_learned(data, LearnedConfig(kind="mlp", hidden=(16,), epochs=3, seed=1), 25.0,
                      model.n_shape)
    assert not np.array_equal(c.members[0][0][0], a.members[0][0][0])  # the seed matters


def test_record_round_trips_through_the_codebook_file(model, codebook, ridge, corpus,
                                                     tmp_path):
    ridge = LearnedModel(**{**ridge.__dict__, "offset": fit_offset(corpus, 25.0, 0.1)})
    cb = _with_learned(build_codebook(model, [(codebook.names[s], codebook.params[
        codebook.offsets[s]:codebook.offsets[s + 1]], codebook.sentence_phones(s))
        for s in range(codebook.n_sentences)]), ridge)
    cb.save(tmp_path / "cb.npz")
    back = load_codebook(tmp_path / "cb.npz", model.model_id)
    phones = codebook.sentence_phones(1)
    o = SynthesisOptions(mode="learned")
    a = Synthesiser(model, cb).trajectory(phones, o)
    b = Synthesiser(model, back).trajectory(phones, o)
    np.testing.assert_allclose(a, b, atol=1e-5)
    assert back.info()["learned"]["config"]["kind"] == "ridge"
    # The take-mean model places the face: what is said moves the take's mean.
    rest = model.mean_params()
    c = Synthesiser(model, back).trajectory(phones, o, rest=rest)
    bare = LearnedModel(**{**ridge.__dict__, "offset": None})
    d = Synthesiser(model, cb, learned=bare).trajectory(phones, o, rest=rest)
    assert not np.allclose(c[:, 6:], d[:, 6:])
    other = codebook.sentence_phones(2)
    assert not np.allclose(ridge.offset(phones, 40, 25.0, rest[:4]),
                           ridge.offset(other, 40, 25.0, rest[:4]))


def _rewrite(src, dst, change):
    header, arrays = load_npz(src, "vsynth.codebook", (1,))
    change(header, arrays)
    save_npz(dst, header, arrays)


@pytest.mark.parametrize("what", ["truncated", "nan", "missing", "shape", "version"])
def test_corrupt_learned_model_is_refused(model, codebook, ridge, tmp_path, what):
    good = tmp_path / "good.npz"
    _with_learned(build_codebook(model, [(codebook.names[s], codebook.params[
        codebook.offsets[s]:codebook.offsets[s + 1]], codebook.sentence_phones(s))
        for s in range(3)]), ridge).save(good)
    bad = tmp_path / "bad.npz"
    if what == "truncated":
        bad.write_bytes(good.read_bytes()[:-300])
    elif what == "nan":
        _rewrite(good, bad, lambda h, a: a["learned__m0_W0"].__setitem__((0, 0), np.nan))
    elif what == "missing":
        _rewrite(good, bad, lambda h, a: a.pop("learned__basis"))
    elif what == "shape":
        _rewrite(good, bad, lambda h, a: a.__setitem__("learned__x_mean", a["learned__x_mean"][:5]))
    else:
        _rewrite(good, bad, lambda h, a: h["learned"].__setitem__("version", 99))
    with pytest.raises(CodebookError):
        cb = load_codebook(bad, model.model_id)
        Synthesiser(model, cb).trajectory(codebook.sentence_phones(0),
                                          SynthesisOptions(mode="learned"))


def test_learned_mode_needs_a_model_and_cannot_leave_out(model, codebook, ridge):
    phones = codebook.sentence_phones(0)
    with pytest.raises(VsynthError, match="no learned model"):
        Synthesiser(model, codebook).trajectory(phones, SynthesisOptions(mode="learned"))
    with pytest.raises(VsynthError, match="cannot leave"):
        Synthesiser(model, codebook, learned=ridge).trajectory(
            phones, SynthesisOptions(mode="learned"), exclude={0})


def test_auto_follows_the_recorded_choice(model, codebook, ridge):
    assert Synthesiser(model, codebook).default_mode() == "separate"
    lm = LearnedModel(**{**ridge.__dict__, "info": {"default_mode": "learned"}})
    syn = Synthesiser(model, codebook, learned=lm)
    assert syn.default_mode() == "learned"
    phones = codebook.sentence_phones(0)
    np.testing.assert_array_equal(syn.trajectory(phones),
                                  syn.trajectory(phones, SynthesisOptions(mode="learned")))


#: A recorded unit-selection setting (the keys of Setting.describe), not the defaults.
_UNITS = {"label": "combined_C2_n3", "kind": "synth", "mode": "combined", "n": 3,
          "context": 2, "decay": 1.0, "smoothing": 1.0, "centre": True, "overlap": 0.5,
          "pose_offset": True}


def test_auto_uses_the_recorded_unit_selection_setting(model, codebook, ridge):
    lm = LearnedModel(**{**ridge.__dict__, "info": {
        "default_mode": "combined", "choice": {"unit_selection": _UNITS}}})
    syn = Synthesiser(model, codebook, learned=lm)
    phones = codebook.sentence_phones(0)
    recorded = SynthesisOptions(mode="combined", n_best=3, context=2, smoothing=1.0)
    np.testing.assert_array_equal(syn.trajectory(phones), syn.trajectory(phones, recorded))
    assert not np.array_equal(syn.trajectory(phones),
                              syn.trajectory(phones, SynthesisOptions(mode="combined")))


def test_blend_mixes_the_recorded_unit_selection_and_the_learned_model(model, codebook, ridge):
    lm = LearnedModel(**{**ridge.__dict__, "info": {
        "default_mode": "blend", "choice": {"unit_selection": _UNITS,
                                            "blend": {"weight": 0.25}}}})
    syn = Synthesiser(model, codebook, learned=lm)
    phones = codebook.sentence_phones(0)
    rest = codebook.params[3]
    units = syn.trajectory(phones, SynthesisOptions(mode="combined", n_best=3, context=2,
                                                    smoothing=1.0), rest)
    learned = syn.trajectory(phones, SynthesisOptions(mode="learned"), rest)
    got = syn.trajectory(phones, rest=rest)
    np.testing.assert_allclose(got[:, 6:], 0.75 * units[:, 6:] + 0.25 * learned[:, 6:],
                               atol=1e-5)
    np.testing.assert_array_equal(got[:, :6], units[:, :6])
    # a codebook that chose no blend: half and half, unit selection in the fallback mode
    plain = Synthesiser(model, codebook, learned=ridge)
    fall = plain.trajectory(phones, SynthesisOptions(mode=FALLBACK_MODE), rest)
    np.testing.assert_allclose(plain.trajectory(phones, SynthesisOptions(mode="blend"), rest
                                                )[:, 6:], 0.5 * (fall + learned)[:, 6:],
                               atol=1e-5)


def _new_timing(labels, seed):
    r = np.random.default_rng(seed)
    d = r.uniform(0.07, 0.2, len(labels))
    d[0] = d[-1] = 0.3
    e = np.concatenate([[0], np.cumsum(d)])
    return [(p, float(a), float(b)) for p, a, b in zip(labels, e[:-1], e[1:], strict=True)]


def test_learned_trajectory_is_continuous_and_follows_the_timings(model, codebook, ridge):
    syn = Synthesiser(model, codebook, learned=ridge)
    labels = ["sil", "B", "L", "UW", "G", "R", "IY", "N", "sil"]
    sh = model.layout["shape"]
    for seed in (5, 6):
        phones = _new_timing(labels, seed)
        out = syn.trajectory(phones, SynthesisOptions(mode="learned", pose_offset=False))
        n = n_frames_for(phones, 25.0)
        assert out.shape == (n, model.n_params)
        # Continuous: no step at a phone boundary is larger than the real, smooth
        # trajectories' largest step.
        real, _ = sentence(model, labels, seed=seed)
        step = np.linalg.norm(np.diff(out[:, sh], axis=0), axis=1)
        real_step = np.linalg.norm(np.diff(real[:, sh], axis=0), axis=1)
        k, _ = frame_phones(phones, n, 25.0)
        at_boundary = np.nonzero(np.diff(k))[0]
        assert step[at_boundary].max() <= 1.5 * real_step.max()
        # Timed: at each phone's middle frame the face is nearest that phone's own target
        # among the phone and its neighbours.
        hits, total = 0, 0
        for i in range(1, len(phones) - 1):
            f = int(((phones[i][1] + phones[i][2]) / 2) * 25.0)
            tgt = [phone_value(model, phones[j][0])[sh] for j in (i - 1, i, i + 1)]
            d = [np.linalg.norm(out[f, sh] - t) for t in tgt]
            hits += int(np.argmin(d) == 1)
            total += 1
        assert hits >= 0.8 * total


def test_overlap_average_of_consistent_windows_is_the_signal():
    y = np.sin(np.linspace(0, 3, 20))[:, None]
    V = 2
    idx = np.clip(np.arange(20)[:, None] + np.arange(-V, V + 1)[None], 0, 19)
    windows = y[idx]  # every window predicts the true values
    np.testing.assert_allclose(overlap_average(windows), y, atol=1e-12)


def test_features_mark_the_frame_phone_and_stand_ins():
    phones = [("sil", 0.0, 0.2), ("ZH", 0.2, 0.3), ("IY", 0.3, 0.5), ("sil", 0.5, 0.7)]
    spec = FeatureSpec(frame_window=0, phone_context=-1, pause_edges=False)
    X = phone_features(phones, 17, 25.0, spec)
    from vsynth.speech import PHONES
    k, u = frame_phones(phones, 17, 25.0)
    assert np.all(X[np.arange(17), [PHONES.index(phones[i][0]) for i in k]] == 1)
    assert np.all((u >= 0) & (u <= 1))
    pmap = np.arange(len(PHONES))
    pmap[PHONES.index("ZH")] = PHONES.index("SH")  # an unseen phone borrows a stand-in
    Y = phone_features(phones, 17, 25.0, spec, pmap)
    f = np.nonzero(k == 1)[0]
    assert np.all(Y[f, PHONES.index("SH")] == 1) and np.all(Y[f, PHONES.index("ZH")] == 0)
    full = phone_features(phones, 17, 25.0)
    np.testing.assert_array_equal(full, phone_features(phones, 17, 25.0))
    assert np.all(np.isfinite(full))


def test_close_lips_reaches_the_target_smoothly():
    n = 30
    gap = 3.0 + np.sin(np.linspace(0, 3, n))
    speech = np.stack([gap, 2 * gap], 1)  # one unit of opening moves (1, 2)
    direction = np.array([1.0, 2.0])
    phones = [("sil", 0.0, 0.4), ("M", 0.4, 0.52), ("AA", 0.52, 1.2)]
    out = close_lips(speech, gap, phones, 25.0, direction, target=1.0, strength=1.0)
    f = np.nonzero(closure_bumps([np.arange(9, 15)], n)[0] == 1)[0]
    assert out[f, 0].min() == pytest.approx(1.0, abs=1e-9)
    assert np.abs(np.diff(out[:, 0])).max() < 1.5  # tapered, no jump
    np.testing.assert_array_equal(close_lips(speech, gap, phones, 25.0, direction, 1.0, 0.0),
                                  speech)
    far = close_lips(speech, gap, [("sil", 0.0, 1.2)], 25.0, direction, 1.0, 1.0)
    np.testing.assert_array_equal(far, speech)  # no bilabial, no change


def test_blocked_inputs_and_ridge_equal_the_whole_array_arithmetic():
    """Training holds its inputs as float32 and sums in blocks of rows; over several blocks
    it gives what standardising and solving the whole float64 array gives."""
    from vsynth.synth import learned

    rng = np.random.default_rng(3)
    n = 2 * learned._BLOCK + 123
    X = rng.normal(3.0, 2.0, (n, 7)).astype(np.float32).astype(np.float64)
    X[:, 4] = 5.0                                   # a constant column stays at zero
    Y = X[:, :3] @ rng.normal(size=(3, 2)) + rng.normal(0, 0.1, (n, 2))
    parts = np.array_split(X, 37)
    Z, mean, scale = learned._standardised_inputs(iter(parts), n)
    assert Z.dtype == np.float32 and Z.shape == X.shape
    want_scale = np.where(X.std(0) > 1e-6, X.std(0), 1.0)
    np.testing.assert_allclose(mean, X.mean(0), rtol=1e-12)
    np.testing.assert_allclose(scale, want_scale, rtol=1e-10)
    np.testing.assert_allclose(Z, (X - X.mean(0)) / want_scale, atol=1e-6)
    assert not Z[:, 4].any()
    (W, b), = learned._ridge(Z, Y, 1e-3)
    Zd = Z.astype(np.float64)
    G = Zd.T @ Zd + 1e-3 * n * np.eye(7)
    np.testing.assert_allclose(W, np.linalg.solve(G, Zd.T @ (Y - Y.mean(0))), rtol=1e-5,
                               atol=1e-6)
    np.testing.assert_allclose(b, Y.mean(0), rtol=1e-6)
    with pytest.raises(ValueError, match="frames"):
        learned._standardised_inputs(iter(parts), n + 1)


def test_fast_motion_travels_with_the_model_and_moves_only_the_high_band(model, codebook,
                                                                       ridge, tmp_path):
    from scipy.signal import welch

    from vsynth.synth.fast_motion import fit_fast_motion
    rng = np.random.default_rng(0)
    fm = fit_fast_motion([rng.standard_normal((75, ridge.n_speech)) * 0.05 for _ in range(20)],
                      25.0, cutoff_hz=6.0)
    moving = LearnedModel(**{**ridge.__dict__, "fast_motion": fm})
    cb = _with_learned(load_codebook_copy(codebook, tmp_path), moving)
    cb.save(tmp_path / "cb.npz")
    back = load_codebook(tmp_path / "cb.npz", model.model_id)
    phones = [(p, a * 3, b * 3) for p, a, b in codebook.sentence_phones(1)]  # a long one
    o = SynthesisOptions(mode="learned")
    a = Synthesiser(model, cb).trajectory(phones, o)
    np.testing.assert_allclose(Synthesiser(model, back).trajectory(phones, o), a, atol=1e-4)
    smooth = Synthesiser(model, cb).trajectory(phones, SynthesisOptions(mode="learned",
                                                                        fast_motion=False))
    plain = Synthesiser(model, cb, learned=ridge).trajectory(phones, o)
    np.testing.assert_allclose(smooth, plain, atol=1e-5)  # fast_motion=False: the smooth mean
    f, p = welch(a[:, 6:] - smooth[:, 6:], 25.0, nperseg=50, axis=0)
    assert p[f >= 6.0].sum() > 0 and p[f <= 4.0].sum() < 0.01 * p[f >= 6.0].sum()
    np.testing.assert_array_equal(a[:, :6], smooth[:, :6])  # pose and photometric untouched


def test_the_synthesisers_fast_motion_is_stiller_in_pauses(model, codebook, ridge, tmp_path):
    """A fast motion fitted with speech three times as strong as pauses: the synthesiser
    adds it by the sentence's own phones, so the mouth moves less in its pauses."""
    from vsynth.synth.fast_motion import fit_fast_motion
    from vsynth.synth.features import speech_frames
    rng = np.random.default_rng(1)
    masks = [np.arange(75) % 40 < 20 for _ in range(20)]
    res = [rng.standard_normal((75, ridge.n_speech)) * np.where(m, 0.15, 0.05)[:, None]
           for m in masks]
    fm = fit_fast_motion(res, 25.0, cutoff_hz=4.0, speech=masks)
    cb = _with_learned(load_codebook_copy(codebook, tmp_path),
                       LearnedModel(**{**ridge.__dict__, "fast_motion": fm}))
    phones = [(p, a * 3, b * 3) for p, a, b in codebook.sentence_phones(1)]
    added = (Synthesiser(model, cb).trajectory(phones, SynthesisOptions(mode="learned"))
             - Synthesiser(model, cb).trajectory(phones, SynthesisOptions(
                 mode="learned", fast_motion=False)))[:, 6:]
    speech = speech_frames(phones, len(added), 25.0)
    assert speech.any() and (~speech).sum() > 10
    rms = [np.sqrt((added[m] ** 2).mean()) for m in (speech, ~speech)]
    assert rms[0] > 1.8 * rms[1]


def load_codebook_copy(codebook, tmp_path):
    path = tmp_path / "plain.npz"
    codebook.save(path)
    return load_codebook(path)


@pytest.mark.parametrize("what", ["psd", "width"])
def test_a_corrupt_fast_motion_is_refused(model, codebook, ridge, tmp_path, what):
    from vsynth.synth.fast_motion import fit_fast_motion
    rng = np.random.default_rng(0)
    fm = fit_fast_motion([rng.standard_normal((75, ridge.n_speech)) for _ in range(5)], 25.0, 6.0)
    good = tmp_path / "good.npz"
    _with_learned(load_codebook_copy(codebook, tmp_path),
                  LearnedModel(**{**ridge.__dict__, "fast_motion": fm})).save(good)
    bad = tmp_path / "bad.npz"
    if what == "psd":
        _rewrite(good, bad, lambda h, a: a.__setitem__("learned__fast_motion_psd",
                                                      -a["learned__fast_motion_psd"]))
    else:
        _rewrite(good, bad, lambda h, a: a.__setitem__("learned__fast_motion_basis",
                                                      a["learned__fast_motion_basis"][:, :3]))
    with pytest.raises(CodebookError):
        cb = load_codebook(bad, model.model_id)
        Synthesiser(model, cb).trajectory(codebook.sentence_phones(0),
                                          SynthesisOptions(mode="learned"))
