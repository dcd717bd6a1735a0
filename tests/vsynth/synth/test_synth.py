import numpy as np
import pytest

from tests.vsynth.synth_fixtures import sentence, small_model
from vsynth.codebook import build_codebook
from vsynth.errors import VsynthError
from vsynth.synth import Synthesiser, SynthesisOptions, concatenate_units, select_units
from vsynth.synth.select import Selection


def test_blend_weights_sum_to_one(codebook):
    phones = codebook.sentence_phones(0)
    for n in (1, 3, 7):
        for sel in select_units(codebook, "separate", phones, n_best=n, context=1):
            assert len(sel.units) <= n
            assert np.isclose(sel.weights.sum(), 1.0) and np.all(sel.weights >= 0)
    assert np.allclose(Selection(np.array([1, 2]), np.zeros(2)).weights, 0.5)


def test_leave_one_out_never_uses_the_test_sentence(codebook):
    for s in range(codebook.n_sentences):
        for sel in select_units(codebook, "shape", codebook.sentence_phones(s), 5, 2,
                                exclude={s}):
            assert s not in set(codebook.unit_sentence[sel.units])


def test_context_prefers_matching_triphones(codebook):
    # "B IH N" occurs in sentences 0 and 4 (and their copies): with C = 1 the IH units
    # chosen for that context come from those sentences.
    phones = [("sil", 0, .3), ("B", .3, .4), ("IH", .4, .5), ("N", .5, .6), ("sil", .6, .9)]
    sel = select_units(codebook, "separate", phones, 2, 1)[2]
    assert set(codebook.unit_sentence[sel.units]) <= {0, 4, 5, 9}
    assert np.all(sel.scores > 0.99)


def test_time_warp_keeps_segment_ends(codebook):
    u = 3
    a, b = codebook.unit_start[u], codebook.unit_end[u]
    s = codebook.unit_sentence[u]
    tr = codebook.trajectory("separate", s)
    # A target phone sampled exactly at its start and (almost) its end: fps chosen so frame
    # times hit the boundaries.
    target = [(codebook.phone_set[codebook.unit_phone[u]], 0.0, 1.0)]
    fps = 1000.0
    out = concatenate_units(codebook, target, [Selection(np.array([u]), np.ones(1))], fps,
                            SynthesisOptions(mode="separate", centre=False, overlap=0.0))
    np.testing.assert_allclose(out[0], tr(np.array([a + 0.0005 * (b - a)]))[0], atol=1e-6)
    np.testing.assert_allclose(out[-1], tr(np.array([b - 0.0005 * (b - a)]))[0], atol=1e-6)


def test_single_unit_synthesis_stays_near_its_source(model):
    params, phones = sentence(model, ["sil", "B", "IH", "N", "sil"], seed=3)
    cb = build_codebook(model, [("only", params, phones)])
    syn = Synthesiser(model, cb)
    L = model.layout
    sl = slice(L["shape"].start, L["appearance"].stop)
    raw = syn.trajectory(phones, SynthesisOptions(n_best=1, smoothing=0.0))
    np.testing.assert_allclose(raw[:, sl], params[:len(raw), sl], atol=1e-4)
    smooth = syn.trajectory(phones, SynthesisOptions(n_best=1))
    err = np.abs(smooth[:, sl] - params[:len(smooth), sl]).mean()
    spread = np.abs(params[:, sl] - params[:, sl].mean(0)).mean()
    assert err < 0.15 * spread


@pytest.mark.parametrize("mode", ["shape", "separate", "combined"])
def test_modes_and_unseen_phones(model, codebook, mode):
    syn = Synthesiser(model, codebook)
    # ZH, OY and NG never occur in the codebook: stand-ins are used.
    phones = [("sil", 0, .2), ("ZH", .2, .3), ("OY", .3, .5), ("NG", .5, .6), ("sil", .6, .8)]
    tr = syn.trajectory(phones, SynthesisOptions(mode=mode))
    assert tr.shape == (20, model.n_params) and np.all(np.isfinite(tr))
    np.testing.assert_allclose(tr[:, :6], np.broadcast_to(model.mean_params()[:6], (20, 6)))


def test_bad_input(model, codebook):
    syn = Synthesiser(model, codebook)
    with pytest.raises(VsynthError, match="no phones"):
        syn.trajectory([])
    with pytest.raises(VsynthError, match="unknown mode"):
        syn.trajectory(codebook.sentence_phones(0), SynthesisOptions(mode="x"))
    with pytest.raises(VsynthError, match="not in the codebook"):
        syn.trajectory([("QQ", 0, 1)])
    with pytest.raises(VsynthError, match="belongs to model"):
        Synthesiser(small_model(seed=7), codebook)
