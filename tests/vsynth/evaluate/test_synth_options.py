"""The synthesis options the evaluation introduced: centring, cross-fade, pose offset."""

from dataclasses import replace

import numpy as np

from tests.vsynth.synth_fixtures import PHONE_SEQS, sentence
from vsynth.codebook import build_codebook
from vsynth.synth import Synthesiser, SynthesisOptions, concatenate_units, select_units
from vsynth.synth.concatenate import pooled_mean, pose_features, pose_mean


def test_the_papers_joins_are_the_options_turned_off(model, codebook):
    phones = codebook.sentence_phones(2)
    sel = select_units(codebook, "separate", phones, 3, 1, exclude={2})
    paper = SynthesisOptions(mode="separate", centre=False, overlap=0.0)
    a = concatenate_units(codebook, phones, sel, codebook.fps, paper)
    np.testing.assert_array_equal(a, concatenate_units(codebook, phones, sel, codebook.fps,
                                                       paper))
    ours = concatenate_units(codebook, phones, sel, codebook.fps,
                             SynthesisOptions(mode="separate"), exclude={2})
    assert a.shape == ours.shape and not np.allclose(a, ours)


def test_centring_a_single_sentence_returns_it(model):
    params, phones = sentence(model, ["sil", "B", "IH", "N", "sil"], seed=3)
    params[:, 6:] += 5.0  # an offset that centring must carry through the pooled mean
    cb = build_codebook(model, [("only", params, phones)])
    out = Synthesiser(model, cb).trajectory(
        phones, SynthesisOptions(n_best=1, smoothing=0.0, overlap=0.0, centre=True))
    np.testing.assert_allclose(out[:, 6:], params[:len(out), 6:], atol=1e-4)


def test_pooled_mean_leaves_out_excluded_sentences(codebook):
    m_all = pooled_mean(codebook, "shape")
    m_ex = pooled_mean(codebook, "shape", {0})
    rows = slice(codebook.offsets[1], codebook.offsets[-1])
    np.testing.assert_allclose(m_ex, codebook.params[rows, codebook.columns("shape")].mean(0),
                               rtol=1e-5, atol=1e-6)
    assert not np.allclose(m_all, m_ex)


def test_crossfade_of_a_sentence_with_itself_changes_nothing(model):
    # Units read through the cross-fade extend into their own source context: when every
    # unit comes from the one sentence at its own timing the fade joins identical values.
    params, phones = sentence(model, ["sil", "B", "IH", "N", "B", "L", "UW", "sil"], seed=4)
    cb = build_codebook(model, [("only", params, phones)])
    sel = select_units(cb, "separate", phones, 1, 1)
    o = SynthesisOptions(mode="separate", centre=False)
    hard = concatenate_units(cb, phones, sel, cb.fps, replace(o, overlap=0.0))
    soft = concatenate_units(cb, phones, sel, cb.fps, replace(o, overlap=0.5))
    np.testing.assert_allclose(soft, hard, atol=1e-6)


def test_crossfade_blends_neighbours_near_boundaries_only(codebook):
    phones = codebook.sentence_phones(3)
    sel = select_units(codebook, "separate", phones, 2, 1, exclude={3})
    o = SynthesisOptions(mode="separate", centre=False)
    hard = concatenate_units(codebook, phones, sel, codebook.fps, replace(o, overlap=0.0))
    soft = concatenate_units(codebook, phones, sel, codebook.fps, replace(o, overlap=0.25))
    assert np.all(np.isfinite(soft)) and not np.allclose(soft, hard)
    t = (np.arange(len(hard)) + 0.5) / codebook.fps
    bounds = np.array([b for _, _, b in phones[:-1]])
    dur = np.array([b - a for _, a, b in phones])
    reach = 0.25 * np.maximum(dur[:-1], dur[1:])
    far = np.all(np.abs(t[:, None] - bounds[None]) > reach[None] + 1e-9, axis=1)
    np.testing.assert_allclose(soft[far], hard[far], atol=1e-9)


def test_pose_mean_recovers_a_linear_pose_offset(model):
    rng = np.random.default_rng(5)
    sents, k = [], model.n_shape
    for i, labels in enumerate(PHONE_SEQS * 2):
        params, phones = sentence(model, labels, seed=i)
        pose = np.array([1 + 0.1 * rng.normal(), 0.05 * rng.normal(), 5 * rng.normal(),
                         5 * rng.normal()])
        params[:, :4] = pose
        f = pose_features(pose)
        params[:, 6:6 + k] += 10 * f[2] + 20 * f[0]  # an offset that follows the pose
        sents.append((f"s{i}", params, phones))
    cb = build_codebook(model, sents)
    for s in range(cb.n_sentences):
        pose = cb.params[cb.offsets[s], :4]
        want = cb.params[cb.offsets[s]:cb.offsets[s + 1], 6:6 + k].mean(0)
        got = pose_mean(cb, "shape", pose, exclude={s}, ridge=1e-9)
        spread = np.abs(want - pooled_mean(cb, "shape", {s})).max()
        assert np.abs(got - want).max() < 0.25 * spread
